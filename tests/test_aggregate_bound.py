"""The aggregate bound: ||grad gamma_d||^2 >= 4 lambda gamma_d and a finite k for every formation."""

from __future__ import annotations

import math

import numpy as np
import pytest

import navsym
from navsym import bounds
from navsym.check import check_condition
from navsym.region import Region, edge_labels, goal_gradients


def _ratio(sc, q):
    """||grad gamma_d||^2 / gamma_d from region.goal_gradients / edge_labels (not from bounds)."""
    G = goal_gradients(sc, q[None])[0]
    return float(np.sum(G * G)) / float(edge_labels(sc, q[None]).sum())


@pytest.mark.parametrize("name, lam2", [("triangle", 1.0), ("diamond", 2.0), ("triangle_complete", 3.0)])
def test_laplacian_floor_matches_the_hand_computed_connectivity(name, lam2):
    # path P3: eigenvalues 0, 1, 3; cycle C4: 0, 2, 2, 4; complete K3: 0, 3, 3 (textbook spectra)
    lam, info = bounds.laplacian_floor(navsym.load_scenario(name))
    assert lam <= lam2 and lam == pytest.approx(lam2, rel=1e-11)
    assert info["connected"]


def test_repeated_and_reversed_edges_count_in_the_laplacian():
    # (0, 1) and (1, 0) between the same pair: w_01 = 2, L = [[2, -2], [-2, 2]], lambda = 4.
    sc = navsym.Scenario(positions=[[0.3, 0.0], [-0.3, 0.0]], edges=[(0, 1, (0.3, 0.1)), (1, 0, (-0.3, -0.1))],
                         R=1.0, d=0.2, k=2.0)
    assert bounds.formation_laplacian(sc).tolist() == [[2.0, -2.0], [-2.0, 2.0]]
    lam, _ = bounds.laplacian_floor(sc)
    assert lam == pytest.approx(4.0, rel=1e-11)
    # by hand: gamma_d = 2 |y - c|^2, grad_0 = 4 (y - c) = -grad_1, ||grad||^2 = 32 |y - c|^2 = 16 gamma_d
    q = np.array([[0.1, 0.4], [-0.5, 0.2]])
    assert _ratio(sc, q) == pytest.approx(16.0, rel=1e-12)


def test_gradient_inequality_at_random_configurations_and_equality_along_fiedler(make_random_scenario):
    rng = np.random.default_rng(11)
    for _ in range(25):
        sc = make_random_scenario(rng, n_agents=int(rng.integers(2, 7)))
        lam, _ = bounds.laplacian_floor(sc)
        qs = sc.formation() + rng.normal(size=(200, sc.n_agents, sc.dim)) * rng.uniform(0.01, 0.5)
        worst = min(_ratio(sc, q) for q in qs)
        assert worst >= 4 * lam * (1 - 1e-10)
        # equality: q* + t v_2 (x) u with v_2 a Fiedler vector (numpy eigh, independent of the bound)
        w, V = np.linalg.eigh(bounds.formation_laplacian(sc))
        v2 = V[:, 1]
        u = rng.normal(size=sc.dim)
        q = sc.formation() + 0.1 * np.outer(v2, u / np.linalg.norm(u))
        assert _ratio(sc, q) == pytest.approx(4 * w[1], rel=1e-8)


@pytest.mark.parametrize("name", ["triangle", "diamond", "triangle_complete"])
def test_builtins_get_a_finite_bound_where_the_per_agent_bound_has_none(name):
    sc = navsym.load_scenario(name)
    agg = bounds.aggregate_k_bound(sc, 0.02)
    assert math.isfinite(agg.k) and agg.k > 1.0 and agg.reason == ""
    if name != "triangle_complete":
        assert bounds.corrected_k_details(sc, 0.02, sc.d / 4, floor="edge").k == math.inf
    # the fixed point: k = rho(k) sqrt(gamma_max n_e / lambda) m H_k(eps), recomputed from the formula
    H = bounds.repulsion_max(agg.k, 0.02, sc.d, sc.lam)
    rho = math.exp(1 - float(bounds.proximity_value(0.02, sc.d, sc.lam)) ** (agg.terms / agg.k))
    rhs = rho * math.sqrt(agg.gamma_max * agg.agents / agg.laplacian) * agg.terms * H
    assert agg.k >= rhs * (1 - 1e-9) and agg.k == pytest.approx(rhs, rel=1e-6)
    d = agg.to_dict()
    assert d["k"] == agg.k and d["assumptions"] and "consistent" in " ".join(d["assumptions"])


def test_inconsistent_offsets_need_a_gamma_floor():
    sc = navsym.Scenario(positions=[[0.3, 0.0], [-0.3, 0.0]], edges=[(0, 1, (0.6, 0.0)), (1, 0, (0.2, 0.0))],
                         R=1.0, d=0.2, k=2.0, allow_inconsistent_offsets=True)
    b = bounds.aggregate_k_bound(sc, 0.05)
    assert b.k == math.inf and "inconsistent" in b.reason
    # min gamma_d: y - 0.6 and y + 0.2 (y = q0 - q1, x-axis) -> y = 0.2, gamma_min = 2 * 0.4^2 = 0.32
    assert b.gamma_min == pytest.approx(0.32, rel=1e-9)
    b2 = bounds.aggregate_k_bound(sc, Region(epsilon=0.05, gamma_floor=0.64))
    assert math.isfinite(b2.k) and b2.c == pytest.approx(4 * 4.0 * 0.5, rel=1e-9)


def test_bad_arguments_are_parameter_errors():
    sc = navsym.load_scenario("triangle")
    for bad in (0.0, -1.0, 1.0, "x"):
        with pytest.raises(navsym.ParameterError):
            bounds.aggregate_k_bound(sc, bad)
    with pytest.raises(navsym.ParameterError):
        bounds.aggregate_k_bound(sc, 0.02, terms=0)
    with pytest.raises(navsym.ParameterError):
        bounds.aggregate_k_bound(sc, 0.02, gamma_max=-1.0)


@pytest.mark.slow
def test_checker_finds_no_violation_at_the_aggregate_bound_on_random_scenarios(make_random_scenario):
    """S > 0 at every sampled and IPOPT-optimised point at k = the bound (2-D and 3-D, obstacles)."""
    rng = np.random.default_rng(5)
    eps = 0.05
    violated_small_k = 0
    scenarios = [make_random_scenario(rng, n_agents=int(rng.integers(2, 5)), dim=2 + t % 2,
                                      n_obstacles=int(rng.integers(0, 3))) for t in range(9)]
    # and a 3-D multigraph: (0, 1) stored in both directions, a cycle 0-1-2, two obstacles
    tgt = np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 0.0], [0.1, -0.2, 0.1]])
    scenarios.append(navsym.Scenario(
        positions=[[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.5, 0.0]],
        edges=[(0, 1, tgt[0] - tgt[1]), (1, 0, tgt[1] - tgt[0]), (1, 2, tgt[1] - tgt[2]), (2, 0, tgt[2] - tgt[0])],
        obstacles=[[0.0, 0.0, 0.0], [0.3, 0.3, 0.0]], R=1.0, d=0.3, k=2.0))
    for t, sc in enumerate(scenarios):
        agg = bounds.aggregate_k_bound(sc, eps)
        assert math.isfinite(agg.k)
        model = navsym.build_model(sc, backend="interpreted")
        res = check_condition(model, Region(epsilon=eps), k=agg.k * 1.0001, samples=384, n_starts=3,
                              agents=False, seed=t, continuation=())
        assert res.holds and res.n_violating == 0, (t, res.worst.to_dict())
        small = check_condition(model, Region(epsilon=eps), k=1.0, samples=384, n_starts=3, agents=False, seed=t,
                                continuation=())
        violated_small_k += not small.holds
    assert violated_small_k >= 1  # the same search does find violations where k is too small


@pytest.mark.slow
def test_tightness_on_a_constructed_case(capsys):
    """Two agents, one edge, one obstacle: the bound against the k the checker needs (ratio printed)."""
    from navsym.kbound import empirical_k

    sc = navsym.Scenario(positions=[[0.3, 0.0], [-0.3, 0.0]], edges=[(0, 1, (0.25, 0.0))],
                         obstacles=[[0.0, 0.0]], R=1.0, d=0.3, k=2.0)
    eps = 0.05
    agg = bounds.aggregate_k_bound(sc, eps)
    model = navsym.build_model(sc, backend="interpreted")
    emp = empirical_k(model, Region(epsilon=eps), k_grid=(0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0), samples=1024,
                      n_starts=4, bisection_steps=4)
    assert emp.k is not None and emp.largest_failing_k is not None  # the region does need some k
    ratio = agg.k / emp.k
    with capsys.disabled():
        print(f"\naggregate bound {agg.k:.4g}, empirical k {emp.k:.4g}, ratio {ratio:.3g}")
    assert 1.0 <= ratio < 200.0


@pytest.mark.slow
def test_derivation_steps_are_earned():
    from derivations import aggregate_bound as ab

    assert all(ab.graph_steps().values())
    assert all(ab.repulsion_steps().values())
    spec = ab.builtin_spectra()
    assert spec["diamond"]["spectrum"] == ["0", "2", "2", "4"]          # C4, by hand
    assert all(v["L^2 - lambda_2 L psd"] and v["fails above lambda_2"] for v in spec.values())
    worst = ab.numeric_stress(cases=2, samples=8)
    assert set(worst) == {"G", "R2", "R4", "R5", "R6", "final"}
    assert all(v <= 1 + 1e-9 for v in worst.values()), worst
    assert worst["G"] > 0.5      # the stress test reaches the graph inequality's regime (tight at 1)


@pytest.mark.slow
def test_the_stress_test_sees_a_wrong_constant():
    from derivations import aggregate_bound as ab

    worst = ab.numeric_stress(cases=2, samples=6, lam_scale=1.1)
    assert worst["G"] > 1.05          # 4.4 lambda_2 gamma_d > ||grad||^2 along a Fiedler direction


@pytest.mark.slow
def test_verdict_is_unclear_when_a_step_fails(monkeypatch):
    from derivations import aggregate_bound as ab

    monkeypatch.setattr(ab, "numeric_stress", lambda: {"G": 1.0, "R2": 1.0, "R4": 1.0, "R5": 1.0, "R6": 0.3,
                                                       "final": 0.99})
    for name, broken in (("graph_steps", lambda: {"G5": False}), ("repulsion_steps", lambda: {"R7 sign": False})):
        ab.verdicts.cache_clear()
        with monkeypatch.context() as m:
            m.setattr(ab, name, broken)
            assert ab.verdicts()[0].status == "unclear"
    ab.verdicts.cache_clear()
    monkeypatch.setattr(ab, "numeric_stress", lambda: {"G": 1.2, "R2": 1.0, "R4": 1.0, "R5": 1.0, "R6": 0.3,
                                                       "final": 0.99})
    assert ab.verdicts()[0].status == "unclear"
    ab.verdicts.cache_clear()


def test_to_dict_is_strict_json_also_when_no_bound_exists():
    import json

    sc = navsym.Scenario(positions=[[0.3, 0.0], [-0.3, 0.0]], edges=[(0, 1, (0.6, 0.0)), (1, 0, (0.2, 0.0))],
                         R=1.0, d=0.2, k=2.0, allow_inconsistent_offsets=True)
    for b in (bounds.aggregate_k_bound(sc, 0.05), bounds.aggregate_k_bound(navsym.load_scenario("diamond"), 0.05)):
        data = json.loads(json.dumps(b.to_dict(), allow_nan=False))
        assert set(data) >= {"k", "assumptions", "details", "reason", "laplacian", "c"}
        assert len(str(b)) < 300


def test_laplacian_floor_is_below_an_irrational_connectivity():
    import sympy as sp

    # path P4: lambda_2 = 2 - sqrt(2) (textbook: 2 - 2 cos(pi / 4))
    sc = navsym.Scenario(positions=[[0.6, 0.0], [0.2, 0.0], [-0.2, 0.0], [-0.6, 0.0]],
                         edges=[(0, 1, (0.3, 0.0)), (1, 2, (0.3, 0.0)), (2, 3, (0.3, 0.0))], R=1.0, d=0.2, k=2.0)
    lam, info = bounds.laplacian_floor(sc)
    assert sp.Rational(lam) < 2 - sp.sqrt(2) and lam == pytest.approx(2 - math.sqrt(2), rel=1e-11)
    assert info["connected"]


def test_a_boundary_clearance_below_epsilon_is_the_clearance_that_counts():
    """Near the boundary h_k(r) grows as r -> 0: a region whose agents may come within b < epsilon of
    the boundary needs the bound at clearance b (review finding: it used to ignore b)."""
    import navsym
    from navsym.bounds import aggregate_k_bound
    from navsym.kbound import corrected_bound_for

    sc = navsym.load_scenario("triangle")
    wide = aggregate_k_bound(sc, navsym.Region(epsilon=0.02))
    tight = aggregate_k_bound(sc, navsym.Region(epsilon=0.02, boundary_clearance=0.001))
    assert tight.k == aggregate_k_bound(sc, 0.001).k
    assert tight.k > 2 * wide.k
    # the per-agent bound likewise (with a gradient floor so that it is finite)
    k_wide, _ = corrected_bound_for(sc, navsym.Region(epsilon=0.02, grad_floor=0.1), 0.05)
    k_tight, _ = corrected_bound_for(sc, navsym.Region(epsilon=0.02, grad_floor=0.1, boundary_clearance=0.001), 0.05)
    assert k_tight > k_wide
