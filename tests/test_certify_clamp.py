"""Constraint propagation (rule 0 on box ∩ region): the squared distances of the SX graph are
clamped to the region's ranges.

References: model S (CasADi, point evaluation, not the interval walk) at sampled points of
box ∩ region, the arb evaluator of the definitions with the same clamp, and the exact polynomial
identity that picks the clamped registers.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify import arb
from navsym.certify.problem import Problem, Spec
from navsym.model import symbolic_functions

pytest.importorskip("flint")

EPS = 0.02


def _problem(sc, region, coords, clamp=True):
    return Problem(Spec(json.dumps(sc.to_dict()), json.dumps(region.to_dict()), "S", coords, False, clamp=clamp))


def _obstacle_scenario():
    d = navsym.load_scenario("triangle_complete").to_dict()
    d["obstacles"] = [[0.0, -0.45]]
    return navsym.Scenario.from_dict(d)


def test_the_clamped_registers_are_the_constrained_squared_distances():
    tc = navsym.load_scenario("triangle_complete")
    pb = _problem(tc, Region(epsilon=EPS, boundary_clearance=0.2), "relative")
    assert pb.n_clamps == 3  # one register per agent pair, nothing else
    assert sorted(lo for lo, hi in pb.f_box.clamps.values()) == [pb.eps2_lo] * 3
    ob = _problem(_obstacle_scenario(), Region(epsilon=EPS, boundary_clearance=0.2), "absolute")
    # 3 pairs + 3 agent-obstacle distances + 3 boundary norms ||q_i||^2
    assert ob.n_clamps == 9
    assert sum(1 for lo, hi in ob.f_box.clamps.values() if np.isfinite(hi)) == 3
    assert _problem(tc, Region(epsilon=EPS, boundary_clearance=0.2), "relative", clamp=False).n_clamps == 0


def _straddling_boxes(rng, B, half):
    """Relative boxes of triangle_complete with agents 2 and 3 about epsilon apart (pair (2, 3)
    diagonal in these coordinates: the clearance boundary cuts every box)."""
    tc = navsym.load_scenario("triangle_complete")
    x = (tc.positions[1:] - tc.positions[0]).reshape(-1)
    cs = []
    for _ in range(B):
        c = x + rng.uniform(-0.1, 0.1, 4)
        u = rng.normal(size=2)
        c[2:] = c[:2] + (EPS + rng.uniform(-0.4, 0.4) * half) * u / np.linalg.norm(u)
        cs.append(c)
    c = np.array(cs)
    return c - half, c + half


def test_clamped_enclosure_contains_model_S_on_box_and_region():
    tc = navsym.load_scenario("triangle_complete")
    region = Region(epsilon=EPS, boundary_clearance=0.2)
    pb = _problem(tc, region, "relative")
    raw = _problem(tc, region, "relative", clamp=False)
    S = symbolic_functions(tc)["S"]
    rng = np.random.default_rng(5)
    lo, hi = _straddling_boxes(rng, 40, 0.004)
    k = 100.0
    kl = np.full((len(lo), 1), k)
    flo, fhi, _ = pb.enclose(lo, hi, kl, kl)
    rlo, _, _ = raw.enclose(lo, hi, kl, kl)
    assert np.all(flo >= rlo)  # the clamp only narrows
    assert np.mean(flo[:, 0] > rlo[:, 0] + 1e-9) > 0.5  # and it does act on straddling boxes
    checked = 0
    for b in range(len(lo)):
        a_lo, a_hi = arb.enclose(tc, "relative", lo[b], hi[b], k, k)  # unclamped arb: whole box
        pts = rng.uniform(lo[b], hi[b], size=(300, 4))
        for x in pts:
            q = np.vstack([np.zeros(2), x.reshape(2, 2)])
            dist = [np.linalg.norm(q[i] - q[j]) for i, j in ((0, 1), (0, 2), (1, 2))]
            if min(dist) < EPS:
                continue  # outside the region: nothing is claimed there
            q = q - q.mean(0)
            v = float(S(q.reshape(-1), [k, tc.K]))
            assert flo[b, 0] <= v <= fhi[b, 0], (b, x, v, flo[b, 0], fhi[b, 0])
            checked += 1
        # the arb evaluator with the region clamp encloses the same values
        clamped = _arb_clamped(tc, lo[b], hi[b], k)
        if clamped is not None:
            assert clamped[0] <= fhi[b, 0] and flo[b, 0] <= clamped[1]
        assert a_lo <= a_hi
    assert checked > 2000


def _arb_clamped(sc, lo, hi, k):
    from flint import arb as A
    from flint import ctx

    with ctx.workprec(arb.PRECISION):
        try:
            v = arb._evaluate(sc, "relative", np.asarray(lo), np.asarray(hi), arb._t_ball(k, k),
                              region=(A(EPS) ** 2, None))
        except arb._NoRegionPoint:
            return None
        if v.S is None:
            return None
        return arb._lower_float(v.S), arb._upper_float(v.S)


def test_arb_clamp_contains_sampled_values_and_rejects_an_empty_box():
    tc = navsym.load_scenario("triangle_complete")
    S = symbolic_functions(tc)["S"]
    rng = np.random.default_rng(11)
    lo, hi = _straddling_boxes(rng, 6, 0.003)
    k = 100.0
    for b in range(len(lo)):
        enc = _arb_clamped(tc, lo[b], hi[b], k)
        assert enc is not None
        for x in rng.uniform(lo[b], hi[b], size=(200, 4)):
            q = np.vstack([np.zeros(2), x.reshape(2, 2)])
            if min(np.linalg.norm(q[i] - q[j]) for i, j in ((0, 1), (0, 2), (1, 2))) < EPS:
                continue
            v = float(S((q - q.mean(0)).reshape(-1), [k, tc.K]))
            assert enc[0] <= v <= enc[1]
    # agents 2 and 3 closer than epsilon on the whole box: no region point
    x = (tc.positions[1:] - tc.positions[0]).reshape(-1)
    x[2:] = x[:2] + 0.005
    assert _arb_clamped(tc, x - 1e-3, x + 1e-3, k) is None


@pytest.mark.parametrize("name,coords,boundary", [("triangle_complete", "relative", False),
                                                  ("triangle", "absolute", True),
                                                  ("obstacle", "absolute", True)])
def test_log_derivative_forms_equal_the_model_P(name, coords, boundary):
    """The alternative algebraic forms intersected with the model graph are the same function:
    compared with the model's P (CasADi point evaluation of navsym.model) at region points."""
    import casadi as ca

    from navsym.certify.problem import log_derivative_P

    sc = _obstacle_scenario() if name == "obstacle" else navsym.load_scenario(name)
    N, n = sc.n_agents, sc.dim
    q = ca.SX.sym("q", N * n)
    k = ca.SX.sym("k")
    forms = [ca.Function("f", [q, k], [log_derivative_P(sc, q, k, boundary=boundary, expanded=e)])
             for e in (False, True)]
    P = symbolic_functions(sc)["P"]
    rng = np.random.default_rng(2)
    done = 0
    while done < 60:
        Q = rng.uniform(-0.75, 0.75, (N, n))
        if coords == "relative":
            Q = sc.positions + rng.normal(scale=0.08, size=(N, n))
        if min(np.linalg.norm(Q[i] - Q[j]) for i in range(N) for j in range(i)) < EPS:
            continue
        if np.linalg.norm(Q, axis=1).max() > sc.R - 0.2 or (
                sc.n_obstacles and np.min(np.linalg.norm(Q - np.asarray(sc.obstacles[0]), axis=1)) < EPS):
            continue
        kk = float(rng.choice([2.0, 30.0, 1000.0]))
        ref = np.asarray(P(Q.reshape(-1), [kk, sc.K])).reshape(-1)
        for F in forms:
            v = np.asarray(F(Q.reshape(-1), kk)).reshape(-1)
            assert np.allclose(v, ref, rtol=1e-9, atol=1e-12 * (1 + np.abs(ref).max())), (Q, kk, v, ref)
        done += 1
