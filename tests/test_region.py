"""Regions: membership, CasADi constraints and sampling agree with one definition."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import navsym
from navsym.errors import ParameterError
from navsym.region import (
    Region,
    RegionError,
    clearance,
    default_region,
    edge_labels,
    goal_gradients,
    tightest_clearance,
)


@pytest.fixture(scope="module")
def diamond():
    return navsym.load_scenario("diamond")


@pytest.mark.parametrize("method", ["sobol", "random"])
def test_samples_lie_in_the_region(diamond, method):
    region = Region(epsilon=0.03, delta=0.05)
    Q = region.sample(diamond, 500, method=method, seed=3)
    assert Q.shape == (500, 4, 2)
    # Independent membership test, written out constraint by constraint.
    for q in Q[:50]:
        assert np.all(np.linalg.norm(q, axis=1) <= diamond.R - 0.03)
        for i in range(4):
            for j in range(i + 1, 4):
                assert np.linalg.norm(q[i] - q[j]) >= 0.03
            assert np.all(np.linalg.norm(q[i] - diamond.obstacles, axis=1) >= 0.03)
        for i, j, c in diamond.edges:
            assert np.sum((q[i] - q[j] - c) ** 2) >= 0.05**2
    assert region.contains(diamond, Q).all()
    assert clearance(diamond, Q).min() >= 0.03


def test_samples_fill_the_workspace_in_3d(make_random_scenario, rng):
    sc = make_random_scenario(rng, n_agents=3, dim=3, n_obstacles=2)
    Q = Region(epsilon=0.01).sample(sc, 4000, seed=1)
    r = np.linalg.norm(Q, axis=2)
    assert r.max() <= sc.R - 0.01
    # Uniform in the ball: P(|q| < (R - eps) / 2) = 1/8 (minus the few rejected draws).
    frac = np.mean(r < (sc.R - 0.01) / 2)
    assert 0.09 < frac < 0.16


def test_same_seed_same_samples(diamond):
    r = Region(epsilon=0.02)
    a, b = r.sample(diamond, 100, seed=7), r.sample(diamond, 100, seed=7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, r.sample(diamond, 100, seed=8))
    assert not np.array_equal(a, r.sample(diamond, 100, method="random", seed=7))


def test_membership_of_constructed_configurations(diamond):
    region = Region(epsilon=0.05, delta=0.1)
    q = diamond.formation() * 0 + np.array([[0.0, -0.6], [0.5, 0.0], [-0.5, 0.0], [0.0, 0.6]])
    assert region.contains(diamond, q)
    near_obstacle = q.copy()
    near_obstacle[1] = diamond.obstacles[2] + [0.04, 0.0]  # 0.04 < epsilon from an obstacle
    assert not region.contains(diamond, near_obstacle)
    near_wall = q.copy()
    near_wall[0] = [0.0, -(diamond.R - 0.04)]
    assert not region.contains(diamond, near_wall)
    at_formation = diamond.formation()  # every label 0 < delta^2
    assert not region.contains(diamond, at_formation)
    assert Region(epsilon=0.0).contains(diamond, at_formation) == bool(clearance(diamond, at_formation)[0] >= 0)


def test_casadi_constraints_agree_with_numpy_margins(diamond):
    region = Region(epsilon=0.04, delta=0.08, gamma_floor=0.3, grad_floor=0.2, box=(-0.9, 0.8))
    x = ca.SX.sym("x", 8)
    g, lbg, ubg = region.constraints(diamond, x)
    lbx, ubx = region.variable_bounds(diamond)
    G = ca.Function("g", [x], [g])
    rng = np.random.default_rng(5)
    Q = rng.uniform(-0.9, 0.9, (400, 4, 2))
    inside_np = region.contains(diamond, Q)
    gv = np.array(G(Q.reshape(400, 8).T)).T
    inside_ca = np.all((gv >= lbg) & (gv <= ubg), axis=1) & np.all((Q.reshape(400, 8) >= lbx)
                                                                    & (Q.reshape(400, 8) <= ubx), axis=1)
    assert inside_ca.any() and (~inside_ca).any()
    assert np.array_equal(inside_np, inside_ca)


def test_goal_gradients_match_the_model(diamond, get_model, rng):
    m = get_model(diamond, "interpreted")
    q = rng.uniform(-0.7, 0.7, (4, 2))
    G = goal_gradients(diamond, q)[0]
    h = 1e-6
    for i in range(4):
        for a in range(2):
            e = np.zeros((4, 2))
            e[i, a] = h
            fd = (m.gamma_di(q + e, i) - m.gamma_di(q - e, i)) / (2 * h)
            assert G[i, a] == pytest.approx(fd, rel=1e-6, abs=1e-8)
    assert edge_labels(diamond, q).sum() == pytest.approx(m.gamma_d(q), rel=1e-12)


def test_box_and_grad_floor_sampling(diamond):
    region = Region(epsilon=0.02, box=(-0.5, 0.5), grad_floor=0.3)
    Q = region.sample(diamond, 200, seed=2)
    assert np.all(np.abs(Q) <= 0.5)
    assert np.all(np.linalg.norm(goal_gradients(diamond, Q), axis=2) >= 0.3)


def test_bad_regions_are_refused(diamond):
    with pytest.raises(RegionError):
        Region(epsilon=-0.1)
    with pytest.raises(RegionError):
        Region(delta=0.0)
    with pytest.raises(RegionError):
        Region(box=(1.0, -1.0))
    with pytest.raises(RegionError):
        Region(epsilon=0.6).sample(diamond, 10, max_draws=3)  # no room between 7 obstacles
    with pytest.raises(ValueError):  # RegionError is a ValueError: the CLI exits 2
        Region(epsilon=0.02).sample(diamond, 0)


def test_region_round_trip_and_description(diamond):
    r = Region(epsilon=0.03, delta=0.1, box=(-0.5, 0.5), grad_floor=0.2)
    assert Region.from_dict(r.to_dict()) == r
    text = r.describe(diamond)
    for piece in ("0.03", "delta^2 = 0.1^2", "[-0.5, 0.5]", "grad_i gamma_di"):
        assert piece in text
    assert default_region(diamond).epsilon == diamond.d / 10


def test_clustered_probes_lie_in_the_region_and_are_clustered(diamond):
    region = Region(epsilon=0.02)
    P = region.sample_clustered(diamond, 300, seed=4)
    assert P.shape == (300, 4, 2)
    assert region.contains(diamond, P).all()
    spread = np.linalg.norm(P - P.mean(axis=1, keepdims=True), axis=2).max(axis=1)
    assert spread.max() <= 2 * 3 * diamond.d  # every agent within the drawn radius of one centre
    assert np.median(spread) < np.median(np.linalg.norm(region.sample(diamond, 300, seed=4)
                                                        - region.sample(diamond, 300, seed=4).mean(axis=1,
                                                                                                  keepdims=True),
                                                        axis=2).max(axis=1))
    assert np.array_equal(P, region.sample_clustered(diamond, 300, seed=4))


@pytest.mark.parametrize("seed", [-1, 1.5, True, "3"])
def test_bad_seeds_are_parameter_errors(diamond, seed):
    # A negative seed used to reach numpy's SeedSequence and end in a traceback.
    for draw in (lambda: Region(epsilon=0.02).sample(diamond, 4, seed=seed),
                 lambda: Region(epsilon=0.02).sample_clustered(diamond, 4, seed=seed)):
        with pytest.raises(ParameterError, match="seed"):
            draw()


def test_region_errors_are_parameter_errors(diamond):
    with pytest.raises(ParameterError):  # the CLI prints one line and exits 2
        Region(epsilon=0.02).sample(diamond, -5)


def test_tightest_clearance_names_agents_and_obstacles_as_the_paper_does():
    sc = navsym.Scenario(positions=[[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0]], edges=[(0, 1, (0.5, 0.0))],
                         obstacles=[[0.0, 0.5], [0.5, 0.3]], R=1.0, d=0.2, k=2.0, name="three")
    q = np.array([[0.0, 0.0], [0.5, 0.02], [-0.5, 0.0]])
    assert tightest_clearance(sc, q) == (pytest.approx(0.28), "agent 2 and obstacle p2")
    q[2] = [-0.97, 0.0]
    assert tightest_clearance(sc, q) == (pytest.approx(0.03), "agent 3 and the boundary")
    q[1] = [0.01, 0.0]
    assert tightest_clearance(sc, q) == (pytest.approx(0.01), "agents 1 and 2")
    assert tightest_clearance(sc, q)[0] == pytest.approx(float(clearance(sc, q)[0]))
