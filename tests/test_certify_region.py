"""Region(boundary_clearance=B): every agent satisfies ||q_i|| <= R - B; None keeps R - epsilon."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import navsym
from navsym.region import Region, RegionError


@pytest.fixture(scope="module")
def tri():
    return navsym.load_scenario("triangle")


def test_default_keeps_epsilon(tri):
    r = Region(epsilon=0.03)
    assert r.boundary_clearance is None and r.boundary_margin == 0.03
    q = np.array([[0.969, 0.0], [0.0, 0.5], [0.0, -0.5]])
    assert r.contains(tri, q)
    assert not r.contains(tri, q + [[0.002, 0.0], [0, 0], [0, 0]])


def test_boundary_clearance_in_margins_constraints_sampling_and_dict(tri):
    r = Region(epsilon=0.02, boundary_clearance=0.2)
    q_in = np.array([[0.79, 0.0], [0.0, 0.5], [0.0, -0.5]])
    q_out = np.array([[0.81, 0.0], [0.0, 0.5], [0.0, -0.5]])
    assert r.contains(tri, q_in) and not r.contains(tri, q_out)
    x = ca.SX.sym("x", 6)
    g, lb, ub = r.constraints(tri, x)
    gf = ca.Function("g", [x], [g])
    for q, inside in ((q_in, True), (q_out, False)):
        v = np.asarray(gf(q.reshape(-1))).ravel()
        assert bool(np.all((v >= lb) & (v <= ub))) == inside
    Q = r.sample(tri, 2000, seed=1)
    radii = np.linalg.norm(Q, axis=2)
    assert radii.max() <= 0.8 and radii.max() > 0.7
    Qc = r.sample_clustered(tri, 500, seed=1)
    assert np.linalg.norm(Qc, axis=2).max() <= 0.8
    assert Region.from_dict(r.to_dict()) == r
    assert r.to_dict()["boundary_clearance"] == 0.2
    assert "||q_i|| <= 1 - 0.2" in r.describe(tri)
    assert Region.from_dict({"epsilon": 0.02}).boundary_clearance is None


@pytest.mark.parametrize("bad", [-0.1, float("nan"), "x", True])
def test_bad_boundary_clearance(bad):
    with pytest.raises(RegionError, match="boundary_clearance"):
        Region(boundary_clearance=bad)


def test_boundary_clearance_too_large_to_sample(tri):
    with pytest.raises(RegionError, match="boundary_clearance"):
        Region(boundary_clearance=1.0).sample(tri, 10)
