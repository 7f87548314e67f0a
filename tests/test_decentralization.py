"""u_i depends only on what agent i may know: itself, its graph neighbours, what it senses within d."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_configuration

import navsym


def _far_agents(sc, q, i):
    """Agents that are neither graph neighbours of i nor within d of it."""
    return [j for j in range(sc.n_agents)
            if j != i and j not in sc.neighbours(i) and np.linalg.norm(q[i] - q[j]) >= sc.d]


def _move_far(sc, q, i, j, rng):
    """Move agent j somewhere else that is still >= d from agent i and inside the workspace."""
    for _ in range(1000):
        new = q.copy()
        new[j] = q[j] + rng.normal(scale=0.2, size=sc.dim)
        if np.linalg.norm(new[j]) < sc.R * 0.95 and np.linalg.norm(new[j] - q[i]) > sc.d * 1.01:
            return new
    raise RuntimeError("could not move the agent")


@pytest.mark.parametrize("case", ["diamond", "random2", "random3"])
def test_u_i_bit_for_bit_unchanged_when_a_far_agent_moves(case, backend, get_model, make_random_scenario, rng):
    if case == "diamond":
        sc = navsym.load_scenario("diamond")
    else:
        # A path graph, so most pairs are not neighbours.
        base = make_random_scenario(rng, n_agents=7, dim=int(case[-1]), n_obstacles=3)
        sc = base.replace(edges=[(a, a + 1, base.formation()[a] - base.formation()[a + 1]) for a in range(6)])
    m = get_model(sc, backend)
    checked = 0
    for _ in range(20):
        q = random_configuration(sc, rng)
        for i in range(sc.n_agents):
            for j in _far_agents(sc, q, i):
                q2 = _move_far(sc, q, i, j, rng)
                u1, u2 = m.u(q)[i], m.u(q2)[i]
                assert np.array_equal(u1, u2), (i, j, u1 - u2)
                assert not np.array_equal(m.u(q)[j], m.u(q2)[j])  # the move itself is visible
                checked += 1
    assert checked > 20


def test_moving_a_neighbour_or_a_sensed_agent_does_change_u_i(get_model, rng):
    sc = navsym.load_scenario("diamond")
    m = get_model(sc, "compiled")
    q = sc.formation()
    q = q - q.mean(axis=0) + 0.01  # the formation inside the workspace (outside, u is undefined)
    q[0] += [0.02, -0.01]  # agent 1 off its formation place: at gamma_d1 = 0, u_1 = 0 whatever it senses
    assert (np.linalg.norm(q, axis=1) < sc.R - sc.d).all()
    # neighbour
    q2 = q.copy()
    q2[1] += [0.01, 0.0]
    assert not np.array_equal(m.u(q)[0], m.u(q2)[0])
    # a non-neighbour sensed within d: agents 1 and 4 are not joined by an edge
    assert 3 not in sc.neighbours(0)
    q3 = q.copy()
    q3[3] = q[0] + [0.1, 0.05]
    q4 = q3.copy()
    q4[3] += [0.01, 0.0]
    assert not np.array_equal(m.u(q3)[0], m.u(q4)[0])


def test_dependency_map_is_within_what_is_allowed(get_model, make_random_scenario, rng):
    for sc in [navsym.load_scenario("diamond"), make_random_scenario(rng, n_agents=6, dim=2, n_obstacles=2)]:
        m = get_model(sc, "compiled")
        for _ in range(10):
            q = random_configuration(sc, rng)
            deps, allowed = m.dependencies(q), m.allowed_dependencies(q)
            for i in range(sc.n_agents):
                assert deps[i] <= allowed[i]
                assert set(sc.neighbours(i)) | {i} <= deps[i]
                sensed = {j for j in range(sc.n_agents) if j != i and np.linalg.norm(q[i] - q[j]) < sc.d}
                assert sensed <= deps[i]  # sensed agents really enter u_i
