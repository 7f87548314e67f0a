"""check and kbound on a SparseModel (navsym/sparse_check.py), against the dense model where both exist."""

from __future__ import annotations

import importlib
import math
from fractions import Fraction

import numpy as np
import pytest

import navsym
from navsym import bounds, formations
from navsym.check import check_condition
from navsym.evaluate import BatchEvaluator
from navsym.kbound import k_bounds
from navsym.region import Region, tightest_clearance
from navsym.search import ConditionChecker
from navsym.sparse import SparseModel
from navsym.sparse_check import (
    SparseConditionChecker,
    _ClusterNLP,
    _neighbour_lists,
    sparse_contains,
    sparse_fields,
    sparse_tightest_clearance,
)


@pytest.fixture(scope="module")
def triangle():
    sc = navsym.load_scenario("triangle")
    return sc, navsym.build_model(sc, form="dense", backend="interpreted"), SparseModel(sc, backend="interpreted")


def test_fields_match_the_dense_batch_evaluator(triangle):
    sc, dense, sparse = triangle
    Q = Region(epsilon=0.02).sample(sc, 64, seed=3)
    for k in (1.0, 4.0):
        a = BatchEvaluator(dense, chunk=64).evaluate(Q, k)
        b = sparse_fields(sparse.with_k(k), Q)
        for key in ("P", "P_scale", "S", "grad_norm", "gamma_d", "scale", "goal_grad_sq", "margin"):
            np.testing.assert_allclose(b[key], a[key], rtol=1e-11, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("region", [Region(epsilon=0.05), Region(epsilon=0.02, delta=0.1, gamma_floor=0.05),
                                    Region(epsilon=0.01, grad_floor=0.3, box=(-0.9, 0.9))])
def test_containment_and_clearance_match_the_region(region):
    sc = formations.random_geometric(9, seed=2)
    rng = np.random.default_rng(0)
    Q = sc.positions[None] + rng.normal(size=(300, *sc.positions.shape)) * sc.R * rng.random((300, 1, 1)) ** 3
    want = region.contains(sc, Q)
    got = np.array([sparse_contains(sc, region, q) for q in Q])
    assert want.any() and not want.all()
    np.testing.assert_array_equal(got, want)
    for q in Q[:40]:
        a, b = tightest_clearance(sc, q), sparse_tightest_clearance(sc, q)
        assert a[0] == pytest.approx(b[0], abs=1e-15) and a[1] == b[1]


def test_cluster_objective_is_the_sparse_S_inside_the_trust_ball():
    """The restricted NLP's S (kernel on the affected agents, the rest as constants) is the full S."""
    sc = formations.ring(60, seed=1)
    m = SparseModel(sc, backend="interpreted")
    Q0 = np.array(sc.positions)
    Q0[1] = Q0[0] + [0.05, 0.02]                      # a close pair: proximity terms active
    cl = [0, 1, 2]
    rho = sc.d / 2
    nlp = _ClusterNLP(m, Region(epsilon=0.02), Q0, cl, sc.k, rho, _neighbour_lists(sc))
    rng = np.random.default_rng(4)
    for _ in range(20):
        Q = Q0.copy()
        step = rng.normal(size=(3, 2))
        Q[cl] += step / np.linalg.norm(step, axis=1, keepdims=True) * rho * rng.random((3, 1))
        assert float(nlp.S(Q[cl].ravel())) == pytest.approx(m.S(Q), rel=1e-11, abs=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("k, expect", [(1.0, "violated"), (2.0, None)])
def test_sparse_check_finds_what_the_dense_check_finds(triangle, k, expect):
    sc, dense, sparse = triangle
    region = Region(epsilon=0.02, delta=0.05)
    rd = ConditionChecker(dense, region, samples=256, chunk=64).run(k, n_starts=2, agents=False)
    rs = SparseConditionChecker(sparse, region, samples=256).run(k, n_starts=2)
    if expect is not None:
        assert rd.verdict == expect
    assert rs.verdict == rd.verdict
    assert rs.evidence == "optimised" and rs.n_samples == rd.n_samples
    if rs.violated:  # the witness is judged by the dense model
        assert dense.with_k(k).S(rs.worst_configuration) < 0
        assert region.contains(sc, rs.worst_configuration, tol=1e-9)
    # the same samples: the sampled minimum agrees
    assert rs.sampled_min == pytest.approx(rd.sampled_min, rel=1e-10)


@pytest.mark.slow
def test_sparse_check_on_random_scenarios_agrees_with_dense():
    region = Region(epsilon=0.02)
    for seed in (0, 1):
        sc = formations.random_geometric(5, seed=seed, k=1.0)
        dense = navsym.build_model(sc, form="dense", backend="interpreted")
        sparse = SparseModel(sc, backend="interpreted")
        rd = check_condition(dense, region, samples=128, n_starts=2, agents=False, continuation=())
        rs = check_condition(sparse, region, samples=128, n_starts=2, continuation=())
        if rd.violated:
            assert rs.violated
        if rs.violated:
            assert dense.S(rs.worst_configuration) < 0


def test_kbound_numbers_equal_between_forms(triangle):
    sc, dense, sparse = triangle
    kw = dict(epsilons=(), k_grid=(1.0, 4.0), samples=64, n_starts=1, bisection_steps=1, confirm_factor=1)
    a = k_bounds(dense, **kw)
    b = k_bounds(sparse, **kw)
    assert b.paper_bound == a.paper_bound
    assert b.aggregate_bound == a.aggregate_bound
    assert b.corrected_bound == a.corrected_bound
    assert b.certify_skipped is None and b.certified is None  # no certify_time given


def test_kbound_skips_the_certifier_on_the_sparse_model(triangle):
    sc, _, sparse = triangle
    r = k_bounds(sparse, epsilons=(), k_grid=(4.0,), samples=32, n_starts=0, bisection_steps=0,
                 confirm_factor=1, certify_time=5.0)
    assert r.certified is None and "not attempted" in r.certify_skipped
    assert any(v.kind == "not attempted" for v in r.values())


# The sparse floor is nextafter(mu (1 - rel)) for the first rel in (1e-12, 1e-9, 1e-6, 1e-3) whose
# rational value passes the exact check L^2 - lam L >= 0, with mu from eigsh: so lam <= lambda_min^+
# and lam >= lambda_min^+ (1 - 1e-3) up to eigsh's error.  The references are independent of both
# eigsh and LAPACK where possible: the cycle C_170 has lambda_min^+ = 4 sin^2(pi / 170) exactly
# (compared in arb, a proved comparison); for the grid the reference is LAPACK's eigvalsh, whose
# eigenvalues are within c n eps ||L||_2 of the true ones (Weyl), so both sides get that tolerance
# (c = 64, n = 180, ||L||_2 <= 2 max degree <= 16): never an exact comparison across libraries.
FLOOR_REL = 1e-3


def test_sparse_laplacian_floor_of_a_ring_against_the_exact_eigenvalue():
    import flint

    sc = formations.ring(170)
    assert len(sc.edges) == 170 and all(abs(i - j) in (1, 169) for i, j, _ in sc.edges)  # the cycle C_170
    lam, info = bounds._laplacian_floor_sparse(sc)
    exact = 4 * flint.arb.pi().__truediv__(170).sin() ** 2
    q = flint.arb(flint.fmpq(*Fraction(lam).as_integer_ratio()))
    assert q < exact  # proved (arb): the floor is a lower bound
    assert q > exact * (1 - 2 * FLOOR_REL)  # and not a vacuous one
    assert info["zero_eigenvalues"] == 1


def test_sparse_laplacian_floor_of_a_grid_against_lapack_with_its_error_bound():
    sc = formations.grid(180, seed=1)
    lam, info = bounds._laplacian_floor_sparse(sc)
    L = bounds.formation_laplacian(sc)
    ev = np.linalg.eigvalsh(L)
    tol = 64 * L.shape[0] * np.finfo(float).eps * float(np.max(np.abs(ev)))
    n_zero = int(np.sum(ev < 1e-6))  # the gap: lambda_min^+ of a connected 180-grid is ~1e-2 >> 1e-6
    mu = ev[n_zero]
    assert info["zero_eigenvalues"] == n_zero
    assert lam <= mu + tol
    assert lam >= mu * (1 - 2 * FLOOR_REL) - tol


def test_sparse_psd_check_refutes_a_too_large_lambda():
    from fractions import Fraction

    import flint

    sc = formations.ring(12)
    L = bounds.formation_laplacian(sc).astype(int)
    L2 = L @ L
    mu = 2 * (1 - math.cos(2 * math.pi / 12))
    for lam, ok in ((mu * 0.999, True), (mu * 1.001, False)):
        q = Fraction(lam)
        rows = [{j: flint.fmpq(int(L2[i, j])) - flint.fmpq(q.numerator, q.denominator) * int(L[i, j])
                 for j in range(12) if L2[i, j] or L[i, j]} for i in range(12)]
        assert bounds._is_psd_exact_sparse(rows) is ok
        assert bounds.is_psd_exact([[Fraction(int(L2[i, j])) - q * int(L[i, j]) for j in range(12)]
                                    for i in range(12)]) is ok


@pytest.mark.slow
def test_large_ring_runs_without_the_dense_model(monkeypatch):
    import navsym.model

    def refuse(*a, **k):
        raise AssertionError("the dense model was built")

    monkeypatch.setattr(navsym.model, "symbolic_functions", refuse)
    sc = formations.ring(220)
    m = navsym.build_model(sc, backend="interpreted")
    assert isinstance(m, SparseModel)
    res = check_condition(m, samples=64, n_starts=1, continuation=())
    assert res.evidence == "optimised" and res.worst_configuration.shape == (220, 2)
    assert math.isfinite(res.worst_value)
    assert res.worst_value == pytest.approx(m.S(res.worst_configuration), rel=1e-12)
    kb = k_bounds(m, k_grid=(2.0,), samples=32, n_starts=0, bisection_steps=0, confirm_factor=1, certify_time=1.0)
    assert kb.aggregate_bound is not None and "not attempted" in kb.certify_skipped


# -- falsify and properties on the sparse model ------------------------------------------------------

from navsym import properties as props  # noqa: E402
from navsym.falsify import SearchSpace, _admissible, _violation, _violation_tree, falsify  # noqa: E402


@pytest.fixture(scope="module")
def diamond():
    sc = navsym.load_scenario("diamond")
    return sc, navsym.build_model(sc, form="dense"), SparseModel(sc)


@pytest.mark.parametrize("method", [{}, {"method": "rk4", "dt": 0.02}])
def test_sparse_simulator_dense_output_interpolates_the_steps(diamond, method):
    _, _, sparse = diamond
    tr = navsym.simulate(sparse, t_final=2.0, **method)
    X = tr.positions.reshape(len(tr.times), -1)
    assert tr.dense.shape == (len(tr.times) - 1, 5, X.shape[1])
    np.testing.assert_allclose(tr.dense[:, 0], X[:-1], rtol=0, atol=0)
    np.testing.assert_allclose(tr.dense.sum(axis=1), X[1:], rtol=0, atol=1e-13)
    # the slope at theta = 0 is h u(q): the interpolant follows the vector field
    h = np.diff(tr.times)
    U = np.array([sparse.u(q).ravel() for q in tr.positions[:-1]])
    np.testing.assert_allclose(tr.dense[:, 1], h[:, None] * U, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", ["collision", "workspace", "monotone", "convergence"])
def test_robustness_equals_dense_with_the_same_integrator(diamond, name):
    """RK4 with the same dt is the same integrator: the robustness agrees to round-off; the adaptive
    Dormand-Prince runs differ in their step-size control, so only to the integration tolerance."""
    _, dense, sparse = diamond
    p = props.make_property(name, t_final=8.0)
    a, ta = props.evaluate(dense, p, method="rk4", dt=0.01)
    b, tb = props.evaluate(sparse, p, method="rk4", dt=0.01)
    assert len(ta.times) == len(tb.times)
    assert b == pytest.approx(a, rel=1e-9, abs=1e-12)
    a, _ = props.evaluate(dense, p)
    b, _ = props.evaluate(sparse, p)
    assert b == pytest.approx(a, rel=1e-4, abs=1e-5)


@pytest.mark.parametrize("name", ["collision", "workspace"])
def test_pruned_robustness_equals_the_full_term_list(diamond, name):
    sc, _, _ = diamond
    ring = formations.ring(24, seed=3, perturbation=0.45)
    for scen in (sc, ring):
        m = SparseModel(scen)
        tr = navsym.simulate(m, t_final=3.0)
        p = props.make_property(name, t_final=3.0)
        pruned = p.robustness(tr)
        tr.info["model"] = "full"  # the generic path: every term at every sample
        full = p.robustness(tr)
        assert pruned == full


def test_large_n_admissibility_matches_the_pairwise_tests():
    sc = formations.ring(40, seed=1)
    rng = np.random.default_rng(2)
    for _ in range(30):
        q = sc.positions + rng.normal(size=sc.positions.shape) * rng.random() * 0.4
        v1, g1 = _violation_tree(sc, q, 0.05)
        # the O(N^2) loop on the same configuration
        fz = importlib.import_module("navsym.falsify")  # the module (navsym.falsify is also a function)
        saved, fz._LARGE = fz._LARGE, 10 ** 9
        try:
            v0, g0 = _violation(sc, q, 0.05)
            ok0 = _admissible(sc, q[None], 0.05)[0]
        finally:
            fz._LARGE = saved
        assert v1 == pytest.approx(v0, rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(g1, g0, atol=1e-12)
        assert _admissible(sc, q[None], 0.05)[0] == ok0


def test_large_n_search_space_samples_are_admissible_and_inside_the_box():
    sc = formations.ring(60, seed=0)
    sp = SearchSpace(sc, around=0.5)
    X = sp.sample(np.random.default_rng(0), 5)
    lo = np.array([b[0] for b in sp.bounds])
    hi = np.array([b[1] for b in sp.bounds])
    assert np.all(X >= lo) and np.all(X <= hi)
    assert all(sp.violation(sp.decode(x)[0]) == 0.0 for x in X)


@pytest.mark.slow
def test_falsify_on_the_sparse_model(diamond):
    sc, dense, sparse = diamond
    p = props.make_property("collision", t_final=5.0)
    space = SearchSpace(sc, around=0.05)
    r = falsify(sparse, p, space, budget=8, seed=1, workers=1, neighbourhood=())
    assert "local stage not run" in r.local_note and r.runs <= 8
    # the search's best nominal robustness is the one of an adaptive sparse run from the reported start
    again, _ = props.evaluate(sparse, p, r.start)
    assert again == pytest.approx(r.search_robustness, rel=1e-12)
    # and the dense model agrees on that start to the integration tolerance
    d, _ = props.evaluate(dense, p, r.start)
    assert d == pytest.approx(r.search_robustness, abs=1e-5)
    # the reported robustness is the confirmed (tight) run's distance minus the confirmation tolerance
    assert r.contact is not None and r.robustness == pytest.approx(r.contact["distance"] - r.contact["confirm_tol"])


@pytest.mark.slow
def test_large_ring_falsify_without_the_dense_model(monkeypatch):
    import navsym.model

    def refuse(*a, **k):
        raise AssertionError("the dense model was built")

    monkeypatch.setattr(navsym.model, "symbolic_functions", refuse)
    sc = formations.ring(220)
    m = navsym.build_model(sc)
    for name in ("collision", "monotone"):
        p = props.make_property(name, t_final=0.5)
        r = falsify(m, p, SearchSpace(sc, around=0.01), budget=2, seed=0, workers=1, neighbourhood=())
        assert math.isfinite(r.robustness) and r.runs >= 1


# -- the commands on a generated ring (sparse form) -------------------------------------------------

@pytest.fixture(scope="module")
def ring_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("ring") / "ring16.toml"
    p.write_text(formations.ring(16, seed=0).to_toml())
    return p


def test_verify_refuses_a_sparse_scenario_in_one_line(ring_file, capsys, tmp_path):
    from navsym.cli import main

    assert main(["verify", str(ring_file), "--quick", "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "need the dense model" in err and "16 agents" in err
    assert not (tmp_path / "v").exists()


def test_equilibria_says_why_it_does_not_run_on_the_sparse_model(ring_file, capsys):
    from navsym.cli import main

    assert main(["equilibria", str(ring_file)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "dense model" in err


@pytest.mark.slow
def test_check_and_kbound_commands_on_the_sparse_model(ring_file, capsys):
    import json

    from navsym.cli import main

    rc = main(["check", str(ring_file), "--samples", "64", "--starts", "1", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert rc == (1 if data["violated"] else 0)
    assert data["evidence"] == "optimised" and data["settings"]["model"] == "sparse"
    m = SparseModel(formations.ring(16, seed=0))
    assert data["worst_value"] == pytest.approx(m.S(np.array(data["worst_configuration"])), rel=1e-12)
    rc = main(["kbound", str(ring_file), "--samples", "32", "--starts", "0", "--k-grid", "2", "--bisection", "0",
               "--certify-time", "1"])
    out = capsys.readouterr().out
    assert "certifier not attempted" in out and rc in (0, 3)
