"""Robustness of closed-loop properties: against an independent dense resampling, and its sensitivities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import navsym
from navsym.errors import ParameterError
from navsym.properties import Collision, Monotone, Workspace, evaluate, fixed_step_robustness, make_property


def _reference_run(model, q0, t_end, n=40001):
    """An independent trajectory: scipy DOP853 at rtol 1e-12 on the model's u, resampled at n times."""
    sol = solve_ivp(lambda t, y: model.call("u", y), (0.0, t_end), np.ravel(q0), method="DOP853",
                    rtol=1e-12, atol=1e-14, dense_output=True)
    t = np.linspace(0.0, t_end, n)
    return t, sol.sol(t).T.reshape(n, model.n_agents, model.dim)


@pytest.mark.slow
def test_collision_robustness_equals_a_dense_resampling(get_model):
    m = get_model("triangle_k1.2")
    prop = Collision(t_final=20.0)
    rho, tr = evaluate(m, prop)
    _, X = _reference_run(m, m.scenario.positions, tr.t_end)
    iu, ju = np.triu_indices(m.n_agents, 1)
    d_ref = np.linalg.norm(X[:, iu] - X[:, ju], axis=2).min()
    assert rho == pytest.approx(d_ref - prop.contact_tol, abs=2e-6)
    # The recorded steps alone overestimate the minimum (it falls between steps): the dense value is lower.
    assert rho + prop.contact_tol < tr.pair_distances.min() - 1e-5


@pytest.mark.slow
def test_workspace_and_monotone_robustness_equal_a_dense_resampling(get_model):
    m = get_model("diamond")
    rho_w, tr = evaluate(m, Workspace())
    _, X = _reference_run(m, m.scenario.positions, tr.t_end)
    ref_w = (m.scenario.R - np.linalg.norm(X, axis=2)).min() - 1e-3
    assert rho_w == pytest.approx(ref_w, abs=2e-6)
    prop = Monotone(tol=0.0)
    rho_m, tr = evaluate(m, prop)
    _, X = _reference_run(m, m.scenario.positions, tr.t_end, n=8001)
    phi = np.asarray(m.functions["phi"].map(X.shape[0])(X.reshape(X.shape[0], -1).T, m.params)).ravel()
    rise_ref = float(np.max(phi - np.minimum.accumulate(phi)))
    assert rise_ref > 1e-3  # the diamond's phi rises (documented in the scenario)
    assert -rho_m == pytest.approx(rise_ref, rel=1e-4)


def test_contact_run_has_negative_collision_robustness(get_model):
    sc = navsym.Scenario(positions=[[-0.3, 0.0], [0.3, 0.0]], edges=[(0, 1, (0.1, 0.0))], R=1.0, d=0.2, k=1.2,
                         name="headon")
    m = get_model(sc)
    rho, tr = evaluate(m, Collision())
    assert tr.stop_reason == "contact"
    # A distance in [0, contact_tol) was reached on the step into contact: -contact_tol <= rho < 0.
    assert -1e-3 <= rho < 0


def test_convergence_robustness_sign_follows_the_deadline(get_model):
    m = get_model("triangle_k1.2")
    late, tr = evaluate(m, make_property("convergence", t_final=20.0))
    early, tr_e = evaluate(m, make_property("convergence", t_final=1.0))
    assert late == pytest.approx(1e-4 - tr.edge_errors[-1].max())
    assert late > 0 > early


@pytest.mark.parametrize("name", ["collision", "monotone", "convergence"])
def test_fixed_step_sensitivities_agree_with_finite_differences(get_model, name):
    m = get_model("triangle_k1.2")
    prop = make_property(name, t_final=4.0)
    f = fixed_step_robustness(m, prop, 200)
    q0 = m.scenario.positions.ravel().copy()
    k = 1.2
    rho, g, gk = (np.asarray(v, dtype=float).ravel() for v in f(q0, k))
    h = 1e-6
    fd = np.array([(float(f(q0 + h * e, k)[0]) - float(f(q0 - h * e, k)[0])) / (2 * h) for e in np.eye(q0.size)])
    fdk = (float(f(q0, k + h)[0]) - float(f(q0, k - h)[0])) / (2 * h)
    scale = max(1e-3, float(np.abs(fd).max()))
    assert np.max(np.abs(g - fd)) < 1e-5 * scale
    assert abs(gk[0] - fdk) < 1e-5 * max(1e-3, abs(fdk))
    assert np.any(np.abs(g) > 1e-4)  # not a trivially flat robustness


def test_fixed_step_robustness_approximates_the_adaptive_one(get_model):
    m = get_model("triangle_k1.2")
    prop = Collision(t_final=20.0)
    rho, _ = evaluate(m, prop)
    f = fixed_step_robustness(m, prop, 2000)
    rho_fs = float(f(m.scenario.positions.ravel(), 1.2)[0])
    assert rho_fs == pytest.approx(rho, abs=5e-4)


def test_bad_property_arguments():
    with pytest.raises(ParameterError, match="unknown property"):
        make_property("liveness")
    with pytest.raises(ParameterError, match="t_final"):
        make_property("collision", t_final=-1.0)
    with pytest.raises(ParameterError, match="formation_tol"):
        make_property("convergence", formation_tol=0.0)
