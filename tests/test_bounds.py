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
