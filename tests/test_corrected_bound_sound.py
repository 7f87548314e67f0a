"""Soundness of the corrected bound: the checker's sampled and optimised worst cases never violate it."""

from __future__ import annotations

import numpy as np
import pytest

from navsym import bounds
from navsym.check import check_condition
from navsym.region import Region


@pytest.mark.parametrize("name, eps, g", [("triangle", 0.15, 1.0), ("diamond", 0.15, 1.0)])
def test_checker_finds_no_violation_at_corrected_k(get_model, name, eps, g):
    m = get_model(name, "compiled")
    k = bounds.corrected_k_bound(m.scenario, eps, g, floor="gradient") * 1.0001
    res = check_condition(m, Region(epsilon=eps, grad_floor=g), k=k, samples=2048, n_starts=4, agents=True, seed=1)
    assert res.holds, res.worst.to_dict()
    assert res.worst_value > 0
    assert all(c.value > 0 for c in res.worst_cases if c.objective.startswith("P_"))


def test_checker_finds_no_violation_for_the_repeated_edge_floor(get_model):
    """Agent 1 joined to agent 2 by (1, 2) and (2, 1) with delta > rho: the derived floor 4 (delta - rho) holds."""
    import navsym

    sc = navsym.Scenario(positions=[[0.3, 0.0], [-0.3, 0.0], [0.0, 0.5]],
                         edges=[(0, 1, (0.6, 0.0)), (1, 0, (0.2, 0.0)), (1, 2, (0.3, -0.3))],
                         obstacles=[[0.0, 0.06]], R=1.0, d=0.2, k=2.0, allow_inconsistent_offsets=True)
    eps, delta = 0.05, 0.5                       # rho = 0.4: g_1 = 4 (0.5 - 0.4) = 0.4
    det = bounds.corrected_k_details(sc, eps, delta, floor="edge", i=0)
    assert det.gradient_floor[0] == pytest.approx(0.4)
    m = get_model(sc, "compiled").with_k(det.per_agent[0] * 1.0001)
    res = check_condition(m, Region(epsilon=eps, delta=delta), k=det.per_agent[0] * 1.0001, samples=2048,
                          n_starts=4, agents=True, seed=2)
    assert res.holds and not res.agents[0]["P_negative"] and res.agents[0]["min_P"] > 0, res.agents[0]
    # and a scan of the risky zone, which does see violations at a small k (k = 2: min P_1 = -0.044)
    worst, inside = _scan_near_obstacle(sc, m, Region(epsilon=eps, delta=delta))
    assert inside > 1000 and worst > 0, (inside, worst)
    assert _scan_near_obstacle(sc, m.with_k(2.0), Region(epsilon=eps, delta=delta))[0] < -0.04


def _scan_near_obstacle(sc, m, region) -> tuple[float, int]:
    """min P_1 with agent 1 within d of the obstacle, q_1 - q_2 around its zero-gradient point (0.2, 0)."""
    worst, inside = np.inf, 0
    for r in np.linspace(region.epsilon, sc.d, 10):
        for th in np.linspace(0, 2 * np.pi, 16, endpoint=False):
            q0 = sc.obstacles[0] + r * np.array([np.cos(th), np.sin(th)])
            for ph in np.linspace(0, 2 * np.pi, 16, endpoint=False):
                for t in np.linspace(0.3, 0.6, 12):        # |y - m| >= sqrt(delta^2 - rho^2) = 0.3 in the region
                    q = np.array([q0, q0 - np.array([0.2, 0.0]) - t * np.array([np.cos(ph), np.sin(ph)]), [0.0, 0.6]])
                    if region.contains(sc, q):
                        inside += 1
                        worst = min(worst, float(m.call("P", q)[0]))
    return worst, inside


@pytest.mark.slow
@pytest.mark.parametrize("name", ["triangle", "diamond", "triangle_complete"])
def test_checker_finds_no_violation_at_the_aggregate_bound_on_the_builtins(get_model, name):
    """No label floor, no gradient floor: the aggregate bound at epsilon = 0.02 (the checker is independent)."""
    m = get_model(name, "compiled")
    agg = bounds.aggregate_k_bound(m.scenario, 0.02)
    res = check_condition(m, Region(epsilon=0.02), k=agg.k * 1.0001, samples=2048, n_starts=4, agents=False,
                          seed=3)
    assert res.holds and res.n_violating == 0, res.worst.to_dict()
    # the same search at the empirical scale of k does find violations (kbound on main: 25 to 88)
    low = check_condition(m, Region(epsilon=0.02), k=4.0, samples=2048, n_starts=4, agents=False, seed=3)
    assert not low.holds
