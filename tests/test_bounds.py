"""navsym.bounds: properties of the paper's bound (23) and of the corrected bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

import navsym
from navsym import bounds


def test_paper_bound_scaling_and_degree():
    sc = navsym.load_scenario("triangle")
    b1, b2 = bounds.paper_k_bound(sc, 0.1), bounds.paper_k_bound(sc, 0.05)
    assert (b2 - 0.5) == pytest.approx(16 * (b1 - 0.5), rel=1e-12)
    per = [bounds.paper_k_bound(sc, 0.1, i) for i in range(3)]
    assert per[0] - 0.5 == pytest.approx((per[1] - 0.5) / 4, rel=1e-12)  # agent 1 has degree 2
    assert bounds.paper_k_bound(sc, 0.1) == max(per)
    with pytest.raises(ValueError):
        bounds.paper_k_bound(sc, 0.0)


def test_isolated_agent_gives_inf():
    sc = navsym.Scenario(positions=[[0.5, 0], [-0.5, 0], [0, 0.5]], edges=[(0, 1, (1.0, 0.0))], R=1, d=0.2, k=2)
    assert bounds.paper_k_bound(sc, 0.1, 2) == math.inf
    assert math.isnan(bounds.corrected_k_details(sc, 0.05, 0.1, floor="gradient").per_agent[2])
    assert bounds.corrected_k_bound(sc, 0.05, 0.1, floor="gradient", i=2) == math.inf


def test_grad_beta_max_against_dense_grid():
    for d in (0.2, 0.7, 1.0, 2.0):
        r = np.linspace(0, d, 400001)
        assert bounds.grad_beta_max(d) == pytest.approx(bounds.proximity_slope(r, d).max(), rel=1e-9)
        assert bounds.grad_beta_max(d) <= bounds.max_F(d)


def test_slope_is_the_derivative_of_the_value():
    d, r, h = 0.3, np.linspace(0.01, 0.29, 29), 1e-6
    fd = (bounds.proximity_value(r + h, d) - bounds.proximity_value(r - h, d)) / (2 * h)
    np.testing.assert_allclose(bounds.proximity_slope(r, d), fd, rtol=1e-7)


def test_repulsion_max_dominates_and_grows_with_k():
    d, eps = 0.2, 0.03
    r = np.linspace(eps, d, 20001)[:-1]
    prev = 0.0
    for k in (0.6, 1.0, 2.0, 3.0, 10.0, math.inf):
        H = bounds.repulsion_max(k, eps, d)
        assert H >= bounds.repulsion(r, k, d).max() * (1 - 1e-12)
        assert H >= prev
        prev = H
    assert bounds.repulsion_max(2.0, 0.25, 0.2) == 0.0


def test_corrected_bound_is_the_largest_fixed_point():
    sc = navsym.load_scenario("diamond")
    det = bounds.corrected_k_details(sc, 0.08, 0.5, floor="gradient")
    k = det.k
    coef = det.gamma_max * det.terms / 0.5
    assert coef * bounds.repulsion_max(k, 0.08, sc.d) == pytest.approx(k, rel=1e-8)
    for kk in (k * 1.01, k * 2, k * 100):
        assert kk > coef * bounds.repulsion_max(kk, 0.08, sc.d)
    assert k <= det.C_inf[0]


def test_edge_floor_certifies_only_degree_one():
    sc = navsym.load_scenario("triangle")
    det = bounds.corrected_k_details(sc, 0.05, 0.1, floor="edge")
    assert det.per_agent[0] == math.inf and math.isfinite(det.per_agent[1])
    assert det.gradient_floor[1] == pytest.approx(0.2)
    assert det.per_agent[1] == pytest.approx(bounds.corrected_k_bound(sc, 0.05, 0.2, floor="gradient", i=1))


def test_corrected_far_below_paper_and_monotone_in_epsilon():
    sc = navsym.load_scenario("triangle")
    ks = [bounds.corrected_k_bound(sc, e, 0.2, floor="gradient") for e in (0.02, 0.05, 0.1, 0.19)]
    assert all(a > b for a, b in zip(ks, ks[1:]))
    assert bounds.corrected_k_bound(sc, 0.2, 0.2, floor="gradient") == 0.0
    assert ks[1] < bounds.paper_k_bound(sc, 0.1) / 1e5


def test_bad_arguments():
    sc = navsym.load_scenario("triangle")
    for args in ((0.0, 0.1), (0.05, -1.0)):
        with pytest.raises(ValueError):
            bounds.corrected_k_bound(sc, *args)
    with pytest.raises(ValueError):
        bounds.corrected_k_bound(sc, 0.05, 0.1, floor="labels")
    with pytest.raises(ValueError):
        bounds.corrected_k_bound(sc, 0.05, 0.1, i=7)


# -- F2: the edge floor with two stored edges to one neighbour ------------------------------------------

def _two_edges_one_neighbour() -> navsym.Scenario:
    """Agent 1 (index 0) has one neighbour, agent 2, joined by both (0, 1) and (1, 0) (review F2)."""
    return navsym.Scenario(positions=[[0.3, 0.0], [0.0, 0.0], [-0.4, 0.3]],
                           edges=[(0, 1, (0.6, 0.0)), (1, 0, (0.2, 0.0)), (1, 2, (0.3, -0.3))],
                           obstacles=[[0.0, 0.06]], R=1.0, d=0.2, k=2.0, allow_inconsistent_offsets=True)


def _f2_configuration(m, r: float) -> tuple[np.ndarray, float]:
    """Agent 0 at distance r above the obstacle, q_0 - q_1 = (0.2, 0) + (0, t); the most negative P_0 over t."""
    best = (math.inf, None)
    for t in np.geomspace(1e-6, 1e-1, 400):
        q0 = np.array([0.0, 0.06 + r])
        q = np.array([q0, q0 - np.array([0.2, t]), [-0.6, -0.5]])
        p0 = float(m.P(q)[0])
        if p0 < best[0]:
            best = (p0, q)
    return best[1], best[0]


def test_F2_two_stored_edges_to_one_neighbour_are_not_certified(get_model):
    from navsym.region import Region

    sc = _two_edges_one_neighbour()
    det = bounds.corrected_k_details(sc, 0.05, 0.3, floor="edge", i=0)
    # old code: n_0 = |N_0| = 1 -> g = 2 delta = 0.6 and a finite k*_0 (4143.77); it is unsound:
    assert det.per_agent[0] == math.inf and math.isnan(det.gradient_floor[0])
    assert "stored edges to one neighbour" in det.reasons[0]
    old = bounds.corrected_k_details(sc, 0.05, 0.6, floor="gradient", i=0)
    assert old.per_agent[0] == pytest.approx(4143.77, rel=1e-5)
    k = 1.01 * old.per_agent[0]
    m = get_model(sc, "interpreted").with_k(k)
    q, p0 = _f2_configuration(m, 0.051)
    region = Region(epsilon=0.05, delta=0.3)
    assert region.contains(sc, q)
    labels = [float(np.sum((q[i] - q[j] - c) ** 2)) for i, j, c in sc.edges]
    assert min(labels[:2]) > 0.16 > 0.09            # both labels of agent 1 well above delta^2
    g0, g0i = m.grad_phi(q)[0], m.grad_phi_i(q, 0)
    assert p0 < -1e-6                               # measured -2.0e-6 at k = 4185.2
    assert p0 / (np.linalg.norm(g0) * np.linalg.norm(g0i)) < -0.99   # the two gradients are opposite


def test_edge_floor_for_repeated_edges_is_sound(rng):
    # offsets seen from agent 0: (0.6, 0) and -(0.2, 0): mean (0.2, 0), rho = 0.4
    sc = _two_edges_one_neighbour()
    assert math.isnan(bounds.edge_gradient_floor(sc, 0, 0.4)[0])
    for delta in (0.45, 0.6, 1.0):
        g, why = bounds.edge_gradient_floor(sc, 0, delta)
        assert why == "" and g == pytest.approx(4 * (delta - 0.4), rel=1e-12)
        # min of |grad_0 gamma_d0| = 4 |y - m| over y = q_0 - q_1 with both labels >= delta^2
        ang, rad = rng.uniform(0, 2 * np.pi, 200000), rng.uniform(0, 2.0, 200000)
        y = np.array([0.2, 0.0]) + rad[:, None] * np.c_[np.cos(ang), np.sin(ang)]
        ok = (np.sum((y - [0.6, 0.0]) ** 2, axis=1) >= delta**2) & (np.sum((y + [0.2, 0.0]) ** 2, axis=1) >= delta**2)
        grad = 4 * np.linalg.norm(y[ok] - [0.2, 0.0], axis=1)
        assert grad.min() >= g
        assert grad.min() == pytest.approx(4 * math.sqrt(delta**2 - 0.16), rel=2e-2)  # exact min, >= the floor
    # a single stored edge: 2 delta; two neighbours: none
    tri = navsym.load_scenario("triangle")
    assert bounds.edge_gradient_floor(tri, 1, 0.1) == (0.2, "")
    g, why = bounds.edge_gradient_floor(tri, 0, 0.1)
    assert math.isnan(g) and "2 neighbours" in why


# -- F3: repulsion_max never below the true supremum ------------------------------------------------------

def test_repulsion_max_is_an_upper_bound_of_the_mpmath_supremum():
    from derivations import corrected_bound

    rng = np.random.default_rng(0)
    below, checked = [], 0
    for _ in range(40):
        d = float(rng.uniform(0.1, 1.0))
        k = float(rng.choice([rng.uniform(0.6, 2.0), rng.uniform(2.0, 50.0), math.inf]))
        eps = float(rng.uniform(0.002, 0.9) * d)
        ours, exact = bounds.repulsion_max(k, eps, d), corrected_bound.H_max(k, eps, d, dps=40)
        checked += 1
        if ours < exact:
            below.append((d, k, eps, (ours - exact) / exact))
        assert ours <= exact * (1 + 1e-11)
    # without the round-up (bounds._ROUND_UP = 0), 20 of these 40 fell short of the supremum (by up to 6.3e-16)
    assert checked == 40 and not below, below


def test_parameter_errors_are_navsym_errors():
    from navsym.errors import ParameterError

    sc = navsym.load_scenario("triangle")
    calls = [lambda: bounds.paper_k_bound(sc, -1.0), lambda: bounds.corrected_k_bound(sc, 0.0, 0.1),
             lambda: bounds.corrected_k_bound(sc, 0.05, 0.1, floor="x"),
             lambda: bounds.corrected_k_bound(sc, 0.05, 0.1, i=3),
             lambda: bounds.corrected_k_bound(sc, 0.05, 0.1, gamma_max=-1.0),
             lambda: bounds.corrected_k_bound(sc, 0.05, 0.1, terms=0),
             lambda: bounds.repulsion_max(2.0, -0.1, 0.2), lambda: bounds.edge_gradient_floor(sc, 0, 0.0)]
    for call in calls:
        with pytest.raises(ParameterError):
            call()


def test_corrected_bound_rejects_epsilon_beyond_the_workspace_and_infinite_floors():
    from navsym import ParameterError, load_scenario
    from navsym.bounds import corrected_k_details

    sc = load_scenario("triangle")
    for eps, g in ((1.0, 0.1), (2.0, 0.1), (100.0, 0.1), (0.05, float("inf")), (0.05, float("nan"))):
        with pytest.raises(ParameterError):
            corrected_k_details(sc, eps, g, floor="gradient")
    assert corrected_k_details(sc, 0.05, 0.1, floor="gradient").k > 1.0
