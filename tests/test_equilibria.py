"""Equilibria: a hand-computable symmetric equilibrium, eigenvalues vs finite differences, residuals."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

import navsym
from navsym.equilibria import classify, find_equilibria

C, K_TUNE, D, R = 0.3, 1.0, 0.2, 1.0


def two_agents() -> navsym.Scenario:
    """Agent 1 must end 0.3 east of agent 2 but starts west of it, on the x axis."""
    return navsym.Scenario(positions=[[-0.3, 0.0], [0.3, 0.0]], edges=[(0, 1, (C, 0.0))], R=R, d=D, k=K_TUNE,
                           name="two")


def symmetric_equilibrium() -> float:
    """a with q1 = (-a, 0), q2 = (a, 0) an equilibrium, from the definitions (docs/maths.md) with sympy.

    By the mirror symmetry y -> -y the y-components of u vanish, and by the point symmetry
    q -> -q (with the agents swapped) u_2 = -u_1, so u = 0 reduces to d phi_1 / d x_1 = 0, one
    equation in a (the boundary term is 1 there: R - a > d).
    """
    x1, x2 = sp.symbols("x1 x2", real=True)
    a = sp.symbols("a", positive=True)
    lam = (1 + sp.Rational(D).limit_denominator() ** 4) / sp.Rational(D).limit_denominator() ** 4
    d2 = sp.Rational(D).limit_denominator() ** 2
    r2 = (x1 - x2) ** 2
    z = r2 - d2
    b12 = 1 - lam * z ** 2 / (z ** 2 + 1)
    gamma1 = (x1 - x2 - sp.Rational(C).limit_denominator()) ** 2
    phi1 = gamma1 * sp.exp(-b12 ** (1 / sp.Integer(1)))  # k = 1
    f = sp.diff(phi1, x1).subs({x1: -a, x2: a})
    # The root near the stall distance of the head-on run (a sign change between 0.083 and 0.091;
    # the other root near 0.03 is closer to contact).
    return float(sp.nsolve(f, a, (0.083, 0.091), solver="bisect", prec=30))


@pytest.mark.slow
def test_symmetric_equilibrium_is_found_and_classified(get_model):
    m = get_model(two_agents())
    a = symmetric_equilibrium()
    assert 0.0 < 2 * a < D  # inside the sensing range, where the repulsion balances the attraction
    res = find_equilibria(m, starts=10, seed=0, basin_radii=())
    target = np.array([[-a, 0.0], [a, 0.0]])
    match = [e for e in res.equilibria
             if np.max(np.abs((e.configuration - e.configuration.mean(axis=0)) - target)) < 1e-9]
    assert len(match) == 1
    e = match[0]
    assert e.translation_removed  # no obstacles, boundary inactive
    # Eigenvalues against a central finite-difference Jacobian of u with translations removed.
    q = e.configuration
    h = 1e-6
    J = np.column_stack([(m.u(q + h * v.reshape(q.shape)) - m.u(q - h * v.reshape(q.shape))).ravel() / (2 * h)
                         for v in np.eye(q.size)])
    T = np.array([[1, 0, 1, 0], [0, 1, 0, 1]], dtype=float).T / np.sqrt(2)
    Qc = np.linalg.svd(T, full_matrices=True)[0][:, 2:]
    ref = np.sort_complex(np.linalg.eigvals(Qc.T @ J @ Qc))
    got = np.sort_complex(e.eigenvalues)
    assert np.allclose(got, ref, rtol=1e-5, atol=1e-6 * np.abs(ref).max())
    # Head-on they cannot pass (stable along the line); sideways they slip past: a saddle.
    assert (ref.real > 0).any() and (ref.real < 0).any()
    assert e.kind == "saddle"


@pytest.mark.parametrize("name", ["triangle", "diamond"])
def test_every_reported_equilibrium_has_a_small_residual_and_is_not_the_formation(get_model, name):
    m = get_model(name)
    res = find_equilibria(m, starts=12, seed=1, basin_radii=())
    for e in res.equilibria:
        u = np.linalg.norm(m.u(e.configuration))  # recomputed, not the stored value
        assert u < res.residual_tol
        assert e.residual < res.residual_tol
        assert m.gamma_d(e.configuration) > 0 and e.gamma_d > 0
        eig, kind, _ = classify(m, e.configuration)
        assert kind == e.kind


def test_stable_equilibria_get_a_basin_estimate(get_model):
    m = get_model("diamond")
    res = find_equilibria(m, starts=12, seed=0, basin_radii=(0.01,), basin_samples=3)
    stable = [e for e in res.equilibria if e.kind == "stable"]
    for e in stable:
        assert e.basin and e.basin[0]["samples"] > 0
        assert np.all(e.eigenvalues.real < 0)


@pytest.mark.slow
def test_cli_equilibria_json(tmp_path, cache_dir):
    r = subprocess.run([sys.executable, "-m", "navsym.cli", "equilibria", "triangle", "--starts", "10", "--json",
                        "--out", str(tmp_path / "eq")], capture_output=True, text=True, cwd=tmp_path,
                       env={**__import__("os").environ, "NAVSYM_CACHE_DIR": cache_dir})
    d = json.loads(r.stdout)
    assert r.returncode == (1 if d["equilibria"] else 0), r.stderr  # 1: non-formation equilibria found
    for e in d["equilibria"]:
        assert set(e) >= {"configuration", "phi", "gamma_d", "residual", "eigenvalues", "kind"}
    assert (tmp_path / "eq" / "equilibria.json").exists()


def test_positive_real_eigenvalue_is_never_degenerate():
    from navsym import equilibria as eqm

    class M:  # a model stub whose jac_u has eigenvalues 1, 0 and -1
        class scenario:
            n_agents, dim, n_obstacles, R, d = 3, 1, 1, 1.0, 0.2

        @staticmethod
        def jac_u(q):
            return np.diag([1.0, 0.0, -1.0])

    _, kind, _ = eqm.classify(M, np.zeros((3, 1)))
    assert kind == "saddle"


@pytest.mark.slow
def test_counts_add_up(get_model):
    m = get_model("triangle")
    res = find_equilibria(m, starts=4, seed=0, basin_radii=())
    hits = sum(e.hits for e in res.equilibria)
    assert res.tried == res.converged_to_formation + res.failed + hits
    text = res.summary_text()
    assert f"{res.tried} tried: {res.converged_to_formation} reached the formation, {hits} reached a " \
           f"non-formation equilibrium, {res.failed} did not converge" in text
