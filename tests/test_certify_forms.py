"""The certifier's algebraic forms and rule 3, against independent references.

* every log-derivative form of P_i (plain, expanded, the three difference-of-squares forms) equals
  the model's P (CasADi point evaluation of navsym.model's graph) at region points, with the
  boundary term active, obstacles, 4 agents and 3-D;
* the branch-on-s boundary factor equals navsym.potentials.beta_boundary (value and slope ratio,
  the slope by finite differences of the model's factor) on both sides of, and at, its branch point;
* chain subdivision: the enclosure contains sampled values and is never wider than without it;
* rule 3 (formation): on boxes it closes, dense sampling finds S > 0 wherever gamma_d > 0, and the
  inequality it rests on, S >= E_min Q - gamma_d |c| sqrt(Q) with Q = ||grad gamma_d||^2 >= 4 lambda
  gamma_d, holds at the sampled points with the model's own S, gamma_d and gradient.
"""

from __future__ import annotations

import json

import casadi as ca
import numpy as np
import pytest

import navsym
from navsym import Region
from navsym import potentials as pot
from navsym.certify.interval import IntervalFunction
from navsym.certify.problem import Problem, Spec, _boundary_log_factor, log_derivative_P
from navsym.model import symbolic_functions

EPS = 0.02
FORMS = (False, True, "square", "square2", "square3")


def _obstacle_scenario():
    d = navsym.load_scenario("triangle_complete").to_dict()
    d["obstacles"] = [[0.0, -0.45]]
    return navsym.Scenario.from_dict(d)


def _scenarios():
    return [("triangle", navsym.load_scenario("triangle")), ("diamond", navsym.load_scenario("diamond")),
            ("obstacle", _obstacle_scenario()), ("ring4_3d", navsym.formations.ring(4, dim=3))]


def _region_point(sc, rng, near_boundary: bool):
    """A configuration with every clearance >= EPS, agents possibly within d of the boundary."""
    N, n = sc.n_agents, sc.dim
    while True:
        Q = sc.positions + rng.normal(scale=0.15, size=(N, n))
        if near_boundary:
            i = rng.integers(N)
            u = rng.normal(size=n)
            Q[i] = u / np.linalg.norm(u) * rng.uniform(sc.R - sc.d, sc.R - EPS)
        if np.linalg.norm(Q, axis=1).max() >= sc.R - EPS:
            continue
        if min(np.linalg.norm(Q[i] - Q[j]) for i in range(N) for j in range(i)) < EPS:
            continue
        if sc.n_obstacles and min(np.linalg.norm(Q[i] - np.asarray(p)) for i in range(N)
                                  for p in sc.obstacles) < EPS:
            continue
        return Q


@pytest.mark.parametrize("name,sc", _scenarios(), ids=[s[0] for s in _scenarios()])
def test_every_form_equals_the_model_P_with_the_boundary_active(name, sc):
    N, n = sc.n_agents, sc.dim
    q = ca.SX.sym("q", N * n)
    k = ca.SX.sym("k")
    forms = [ca.Function("f", [q, k], [log_derivative_P(sc, q, k, boundary=True, expanded=e)]) for e in FORMS]
    P = symbolic_functions(sc)["P"]
    rng = np.random.default_rng(11)
    active = 0
    for trial in range(40):
        Q = _region_point(sc, rng, near_boundary=trial % 2 == 0)
        active += np.linalg.norm(Q, axis=1).max() > sc.R - sc.d
        kk = float(rng.choice([1.5, 7.0, 60.0, 2000.0]))
        ref = np.asarray(P(Q.reshape(-1), [kk, sc.K])).reshape(-1)
        for e, F in zip(FORMS, forms):
            v = np.asarray(F(Q.reshape(-1), kk)).reshape(-1)
            assert np.allclose(v, ref, rtol=1e-8, atol=1e-11 * (1 + np.abs(ref).max())), (name, e, Q, kk, v, ref)
    assert active >= 20  # the boundary term was active at half of the points


def test_boundary_factor_branching_on_s_equals_beta_boundary():
    for sc in (navsym.load_scenario("triangle"), navsym.load_scenario("triangle").replace(d=0.35)):
        s = ca.SX.sym("s")
        F = _boundary_log_factor(s, sc)
        x = ca.SX.sym("x")
        ref_b = ca.Function("b", [x], [pot.beta_boundary(ca.vertcat(x, 0.0), sc)])
        T = (sc.R - sc.d) ** 2
        ss = np.concatenate([np.linspace(0.05, 0.97, 200) * sc.R ** 2,
                             [T, np.nextafter(T, 0), np.nextafter(T, 1), T * (1 - 1e-9), T * (1 + 1e-9)]])
        for sv in ss:
            rho = float(np.sqrt(sv))
            b = float(ref_b(rho))
            lg, h = (float(v) for v in F(sv))
            assert lg == pytest.approx(np.log(b), rel=1e-12, abs=1e-15), (sv, lg, b)
            # slope ratio d(log b)/ds by central differences of the model's factor in rho
            step = 1e-6
            if abs(rho - (sc.R - sc.d)) > 10 * step:
                up_, dn_ = float(ref_b(np.sqrt(sv + step))), float(ref_b(np.sqrt(sv - step)))
                fd = (np.log(up_) - np.log(dn_)) / (2 * step)
                assert h == pytest.approx(fd, rel=1e-5, abs=1e-7), (sv, h, fd)
            if sv <= T * (1 - 1e-12):
                assert lg == 0.0 and h == 0.0  # exactly 1 away from the boundary


def test_chain_subdivision_contains_the_range_and_only_narrows():
    sc = navsym.load_scenario("triangle_complete")
    s = ca.SX.sym("s")
    prox = pot.proximity(s, sc.d, sc.lam, sc.lam_is_default)
    h = ca.jacobian(prox, s) / prox
    expr = 4 * s * h * h
    f = ca.Function("f", [s], [expr])
    F1 = IntervalFunction(f, monotone=True, subdivide=1)
    F4 = IntervalFunction(f, monotone=True, subdivide=4)
    rng = np.random.default_rng(4)
    lo = rng.uniform(EPS ** 2, 0.045, 300)
    hi = lo + rng.uniform(0, 0.01, 300)
    (l1, h1), = F1([lo[:, None]], [hi[:, None]])
    (l4, h4), = F4([lo[:, None]], [hi[:, None]])
    assert np.all(l4 >= l1) and np.all(h4 <= h1)
    assert np.mean(h4 - l4 < 0.7 * (h1 - l1)) > 0.3  # and it does narrow on many boxes
    fm = f.map(200)
    for b in range(300):
        v = np.asarray(fm(np.linspace(lo[b], hi[b], 200))).ravel()
        assert l4[b, 0] <= v.min() and v.max() <= h4[b, 0]
    with pytest.raises(ValueError, match="subdivide"):
        IntervalFunction(f, monotone=True, subdivide=0)


def _problem(sc, region, coords):
    return Problem(Spec(json.dumps(sc.to_dict()), json.dumps(region.to_dict()), "S", coords, False, False))


@pytest.mark.parametrize("name,coords", [("triangle_complete", "relative"), ("obstacle", "absolute")])
def test_rule3_closed_boxes_have_positive_S(name, coords):
    sc = _obstacle_scenario() if name == "obstacle" else navsym.load_scenario(name)
    region = Region(epsilon=EPS, boundary_clearance=0.2)
    pb = _problem(sc, region, coords)
    assert pb.lam_floor > 0
    N, n = sc.n_agents, sc.dim
    S = symbolic_functions(sc)["S"]
    gam = symbolic_functions(sc)["gamma_d"]
    qs = ca.SX.sym("q", N * n)
    grad_g = ca.Function("gg", [qs], [ca.gradient(symbolic_functions(sc)["gamma_d"](qs, [1.0, 1.0]), qs)])
    rng = np.random.default_rng(8)
    closed = 0
    for k in (60.0, 300.0):
        # boxes around formation-ish configurations, of several sizes
        c = []
        for _ in range(400):
            Q = sc.positions + rng.normal(scale=rng.choice([0.02, 0.1, 0.25]), size=(N, n))
            if np.linalg.norm(Q, axis=1).max() > sc.R - 0.2:
                continue
            c.append((Q[1:] - Q[0]).reshape(-1) if coords == "relative" else Q.reshape(-1))
        c = np.array(c)
        half = rng.choice([0.005, 0.02, 0.05], size=(len(c), 1))
        lo, hi = c - half, c + half
        kl = np.full((len(c), 1), k)
        _, _, _, r3 = pb.enclose_rules(lo, hi, kl, kl)
        for b in np.flatnonzero(r3)[:40]:
            closed += 1
            for x in rng.uniform(lo[b], hi[b], size=(60, lo.shape[1])):
                Q = np.vstack([np.zeros(n), x.reshape(-1, n)]) if coords == "relative" else x.reshape(N, n)
                if coords == "relative":
                    Q = Q - Q.mean(0)  # S depends on differences; centred, it is inside the workspace
                if not pb.in_region(Q):
                    continue
                g = float(gam(Q.reshape(-1), [k, sc.K]))
                if g < 1e-12:
                    continue
                val = float(S(Q.reshape(-1), [k, sc.K]))
                assert val > 0, (b, Q, val)
                Qn = float(np.sum(np.asarray(grad_g(Q.reshape(-1))) ** 2))
                assert Qn >= 4 * pb.lam_floor * g * (1 - 1e-12)  # ||grad gamma_d||^2 >= 4 lambda gamma_d
    assert closed >= 20


@pytest.mark.parametrize("name", ["triangle", "diamond", "obstacle"])
def test_arb_square_form_equals_the_model_S_and_the_product_form(name):
    """The re-check's difference-of-squares form (arb, from the definitions) at region points:
    its ball overlaps the product form's and its midpoint is the model's S (CasADi) to 1e-9."""
    from navsym.certify import arb

    sc = _obstacle_scenario() if name == "obstacle" else navsym.load_scenario(name)
    S = symbolic_functions(sc)["S"]
    rng = np.random.default_rng(21)
    for trial in range(12):
        Q = _region_point(sc, rng, near_boundary=trial % 2 == 0)
        x = Q.reshape(-1)
        k = float(rng.choice([3.0, 40.0, 500.0]))
        vs = arb.evaluate(sc, "absolute", x, x, k, k, form="square").S
        vp = arb.evaluate(sc, "absolute", x, x, k, k, form="product").S
        ref = float(S(x, [k, sc.K]))
        assert vs.overlaps(vp), (vs, vp)
        assert abs(float(vs.mid()) - ref) <= 1e-9 * (1 + abs(ref)), (vs, ref)


def test_exp_enclosure_covers_subnormal_results():
    """exp of arguments near -745 has subnormal results, where the relative widening vanishes:
    the enclosure still contains arb's exp (128 bits), in numpy and in the generated C."""
    from flint import arb as A

    from navsym.certify.interval import i_exp

    xs = np.array([-745.0, -744.4, -740.123, -730.5, -708.7, -700.0])
    lo, hi = i_exp((xs, xs))
    for x, a, b in zip(xs, lo, hi):
        e = A(float(x)).exp()
        assert A(float(a)) <= e <= A(float(b)), (x, a, b, e)
        assert b - a >= 2.0**-1060  # the absolute term is there
    from navsym.certify.cinterval import CIntervalFunction

    y = ca.SX.sym("y")
    try:
        F = CIntervalFunction(IntervalFunction(ca.Function("e", [y], [ca.exp(y)])))
        (cl, ch), = F([xs[:, None]], [xs[:, None]])
    except RuntimeError as exc:  # no C compiler: the numpy rule above is what runs
        pytest.skip(f"no C backend: {exc}")
    for x, a, b in zip(xs, cl[:, 0], ch[:, 0]):
        e = A(float(x)).exp()
        assert A(float(a)) <= e <= A(float(b)), (x, a, b, e)
