"""The generated-C interval backend: the same enclosures as the numpy rules, and sound.

References: the numpy evaluator of navsym.certify.interval (the same rules: bounds equal to a
few ulp relative, since libm's and numpy's exp/log may differ in the last bits; flags equal),
and CasADi's own point evaluation of the same functions at sampled points of every box
(containment).  Real functions: the certifier's f_box / f_log / f_point / f_exp of
triangle_complete (relative coordinates) and of a one-obstacle scenario (absolute coordinates).
"""

from __future__ import annotations

import functools
import json
import pickle
import subprocess
import sys
import zlib

import casadi as ca
import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify.cinterval import CIntervalFunction, generate_c
from navsym.certify.interval import IntervalFunction
from navsym.certify.problem import Problem, Spec
from navsym.errors import BuildError

pytestmark = pytest.mark.skipif(__import__("shutil").which("gcc") is None and __import__("shutil").which("cc") is None,
                                reason="no C compiler")

X, Y = ca.SX.sym("x"), ca.SX.sym("y")

# (name, expression, x range, y range): every SX operation of the interval module, plus the
# cases whose conventions matter (0 in a divisor, infinite bounds, branch points inside boxes)
CASES = [
    ("add", X + Y, (-3, 3), (-3, 3)),
    ("sub", X - Y, (-3, 3), (-3, 3)),
    ("mul", X * Y, (-3, 3), (-3, 3)),
    ("div", X / Y, (-3, 3), (0.1, 3)),
    ("div_neg", X / Y, (-3, 3), (-3, -0.1)),
    ("div_zero_in", X / Y, (-3, 3), (-1, 1)),
    ("neg", -X, (-3, 3), (0, 1)),
    ("sq", X**2, (-3, 3), (0, 1)),
    ("twice", 2 * X, (-3, 3), (0, 1)),
    ("sqrt", ca.sqrt(X), (0, 4), (0, 1)),
    ("exp", ca.exp(X), (-5, 5), (0, 1)),
    ("log", ca.log(X), (0.01, 5), (0, 1)),
    ("inv", 1 / X, (0.1, 3), (0, 1)),
    ("inv_zero_in", 1 / X, (-1, 1), (0, 1)),
    ("pow", X**Y, (0.0, 2), (-1.5, 1.5)),
    ("powmul", X * X**Y, (0.0, 2), (-1.5, 0.5)),
    ("fabs", ca.fabs(X), (-3, 3), (0, 1)),
    ("fmin", ca.fmin(X, Y), (-3, 3), (-3, 3)),
    ("fmax", ca.fmax(X, Y), (-3, 3), (-3, 3)),
    ("lt", ca.if_else(X < Y, X * Y, X + Y), (-3, 3), (-3, 3)),
    ("le", ca.if_else(X <= Y, ca.exp(X), Y), (-3, 3), (-3, 3)),
    ("not", ca.if_else(ca.logic_not(X < 0.5), X, -X), (-3, 3), (0, 1)),
    ("and_or", ca.if_else(ca.logic_and(X < Y, ca.logic_or(X > -1, Y > 2)), X, Y), (-3, 3), (-3, 3)),
    ("eq", ca.if_else(X == Y, 1.0, X), (-1, 1), (-1, 1)),
    ("ne", ca.if_else(X != Y, X, 2.0), (-1, 1), (-1, 1)),
    ("if_else_zero", ca.if_else(X < 0.2, X**3, 0), (-3, 3), (0, 1)),
    ("chain_piecewise", ca.if_else(X < 1, ca.exp(-X * X) * (X + 2) / (1 + X * X), ca.log(1 + X) - 2) + Y,
     (-3, 3), (0, 1)),
    ("mixed", ca.sqrt(X * X + Y * Y) * ca.exp(-X / (1 + Y * Y)) - ca.fmax(X, 0.1) ** (Y * Y), (-2, 2), (-2, 2)),
]


def _boxes(rng, r, B):
    a, b = rng.uniform(r[0], r[1], B), rng.uniform(r[0], r[1], B)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    hi[:5] = lo[:5]           # point intervals
    lo[5:10] = r[0]           # touching the range's end
    lo[10:15], hi[10:15] = 0.0, 0.0  # exactly zero (a divisor, a condition)
    return lo, hi


def _close(a, b, rel=2.0**-44):
    """Equal to a few ulp of the output's magnitude (exp/log of two libraries round differently in
    the last bits, and a difference of two such terms keeps their absolute error), infinities
    equal exactly."""
    a, b = np.asarray(a), np.asarray(b)
    same = (a == b) | (np.isinf(a) & np.isinf(b) & (np.sign(a) == np.sign(b)))
    fin = np.isfinite(a) & np.isfinite(b)
    scale = np.max(np.abs(np.where(fin, a, 0.0)), axis=0, initial=0.0)  # per output column
    with np.errstate(invalid="ignore", over="ignore"):
        near = fin & (np.abs(a - b) <= rel * (np.maximum(np.abs(a), np.abs(b)) + scale) + 1e-300)
    return same | near


def _compare(F, C, lo, hi):
    fn, fc = {}, {}
    rn = F(lo, hi, fn)
    rc = C(lo, hi, fc)
    assert len(rn) == len(rc)
    for (nl, nh), (cl, ch) in zip(rn, rc):
        assert nl.shape == cl.shape and nh.shape == ch.shape
        bad = ~(_close(nl, cl) & _close(nh, ch))
        assert not bad.any(), (np.flatnonzero(bad.any(1))[:5], nl[bad][:5], cl[bad][:5], nh[bad][:5], ch[bad][:5])
        assert not np.isnan(cl).any() and not np.isnan(ch).any()
    assert np.array_equal(fn["clamped"], fc["clamped"]) and np.array_equal(fn["empty"], fc["empty"])
    assert fc["clamped"].dtype == bool
    return rc, fc


@functools.cache
def _all_cases(monotone: bool):
    """One function with every case as an output: one compilation for all of them (the numpy and
    C evaluators are compared on every output, whatever the boxes)."""
    f = ca.Function("cases", [X, Y], [c[1] for c in CASES])
    F = IntervalFunction(f, monotone=monotone)
    return f, F, CIntervalFunction(F)


@pytest.mark.parametrize("monotone", [False, True])
@pytest.mark.parametrize("i", range(len(CASES)), ids=[c[0] for c in CASES])
def test_small_functions_equal_numpy_and_contain_samples(i, monotone):
    name, expr, rx, ry = CASES[i]
    fall, F, C = _all_cases(monotone)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    B = 400
    (xl, xh), (yl, yh) = _boxes(rng, rx, B), _boxes(rng, ry, B)
    res, _ = _compare(F, C, [xl[:, None], yl[:, None]], [xh[:, None], yh[:, None]])
    lo, hi = res[i]
    f = ca.Function("f", [X, Y], [expr])
    u, v = rng.random((2, 40, B))
    xs, ys = (xl + u * (xh - xl)).reshape(-1), (yl + v * (yh - yl)).reshape(-1)
    vals = np.asarray(f.map(B * 40)(xs[None], ys[None])).reshape(40, B)
    ok = np.isfinite(vals)
    assert ok.mean() > 0.8
    assert np.all((lo[:, 0] <= vals) | ~ok) and np.all((vals <= hi[:, 0]) | ~ok), name
    if monotone and name == "chain_piecewise":
        assert F.chains


@pytest.mark.parametrize("lanes", [1, 2, 4])
def test_other_vector_widths_give_the_same_bounds(lanes):
    name, expr, rx, ry = CASES[-1]
    F = IntervalFunction(ca.Function("f", [X, Y], [expr + ca.if_else(X < 0.3, ca.exp(X * Y), X / Y)]), monotone=True)
    C = CIntervalFunction(F, lanes=lanes)
    rng = np.random.default_rng(3)
    B = 37  # not a multiple of the lanes: the padded last vector
    (xl, xh), (yl, yh) = _boxes(rng, rx, B), _boxes(rng, ry, B)
    _compare(F, C, [xl[:, None], yl[:, None]], [xh[:, None], yh[:, None]])


def test_subdivided_chains_equal_numpy():
    # chains whose derivative enclosure has no sign on wide boxes: exp(-x^2) (x + 2) / (1 + x^2)
    f = ca.Function("f", [X, Y], [ca.if_else(X < 1, ca.exp(-X * X) * (X + 2) / (1 + X * X), ca.log(1 + X) - 2) + Y])
    rng = np.random.default_rng(8)
    (xl, xh), (yl, yh) = _boxes(rng, (-3, 3), 300), _boxes(rng, (0, 1), 300)
    args = ([xl[:, None], yl[:, None]], [xh[:, None], yh[:, None]])
    F1, F3 = IntervalFunction(f, monotone=True), IntervalFunction(f, monotone=True, subdivide=3)
    (a1, b1), = _compare(F1, CIntervalFunction(F1), *args)[0]
    (a3, b3), = _compare(F3, CIntervalFunction(F3), *args)[0]
    assert np.all(a3 >= a1) and np.all(b3 <= b1) and np.any(b3 < b1 - 1e-3)  # the subdivision acts


def test_chains_act_in_C_as_in_numpy():
    # if_else(x < 1, x^2 + x, 2) on [0.5, 2]: fused rule [0.75, 6], chain rule [0.75, 2]
    f = ca.Function("f", [X, Y], [ca.if_else(X < 1, X * X + X, 2.0)])
    args = ([np.array([[0.5]]), np.array([[0.0]])], [np.array([[2.0]]), np.array([[0.0]])])
    F = IntervalFunction(f, monotone=True)
    assert F.chains
    (lo, hi), = CIntervalFunction(F)(*args)
    assert 0.74 <= lo[0, 0] <= 0.75 and 2.0 <= hi[0, 0] <= 2.01
    (lo, hi), = CIntervalFunction(IntervalFunction(f))(*args)
    assert 6.0 <= hi[0, 0] <= 6.01


def test_infinite_bounds_and_broadcast_inputs():
    f = ca.Function("f", [X, Y], [ca.exp(-X) * Y / X + ca.sqrt(X) - 1 / (1 + X), X * Y])
    F = IntervalFunction(f, monotone=True)
    C = CIntervalFunction(F)
    xl = np.array([0.5, 1.0, 0.0, -np.inf, 2.0, np.inf])[:, None]
    xh = np.array([np.inf, np.inf, np.inf, np.inf, 3.0, np.inf])[:, None]
    yl, yh = np.array([-1.0]), np.array([2.0])  # (nnz,) inputs broadcast over the boxes
    (r0, r1), _ = _compare(F, C, [xl, yl], [xh, yh])
    assert r1[1][0, 0] == np.inf and r1[0][0, 0] == -np.inf  # [0.5, inf] * [-1, 2]
    assert C([xl, yl], [xh, yh])[0][0].shape == (6, 1)


def test_clamps_flags_and_empty_replacement():
    x = ca.SX.sym("x", 2)
    s = x[0] ** 2 + x[1] ** 2
    f = ca.Function("f", [x], [ca.sqrt(s) + 1 / s])
    F = IntervalFunction(f)
    want = {((0, 0), (0, 0)): 1, ((0, 1), (0, 1)): 1}
    (v,) = [v for v, P in F.quadratics().items() if P == want]
    F.clamp(v, 0.25, 4.0)
    C = CIntervalFunction(F)
    lo = np.array([[0.0, 0.0], [1.0, 1.0], [0.1, 0.1], [3.0, 3.0], [-1.0, -1.0]])
    hi = np.array([[0.1, 0.1], [1.2, 1.2], [2.0, 2.0], [4.0, 4.0], [1.0, 1.0]])
    _, fl = _compare(F, C, [lo], [hi])
    assert fl["empty"].tolist() == [True, False, False, True, False]
    assert fl["clamped"].tolist() == [True, False, True, True, True]
    with pytest.raises(TypeError):
        C.clamp(v, 0.0, 1.0)


def _problems():
    tc = navsym.load_scenario("triangle_complete")
    d = tc.to_dict()
    d["name"] = "triangle_complete_obstacle"
    d["obstacles"] = [[0.0, -0.45]]
    ob = navsym.Scenario.from_dict(d)
    region = Region(epsilon=0.02, boundary_clearance=0.2)
    out = []
    for sc, coords in ((tc, "relative"), (ob, "absolute")):
        spec = Spec(json.dumps(sc.to_dict(), sort_keys=True), json.dumps(region.to_dict(), sort_keys=True),
                    "S", coords, True, mean_value=True, log_form=True, model_form=True, expanded_form="square",
                    backend="numpy")
        out.append((sc, Problem(spec)))
    return out


def _real_boxes(sc, pb, rng, B):
    q0 = sc.formation().reshape(sc.n_agents, sc.dim)
    base = (q0[1:] - q0[0]).reshape(-1) if pb.relative else q0.reshape(-1)
    c = base + rng.uniform(-0.35, 0.35, (B, pb.Dq))
    half = rng.choice([1e-4, 3e-3, 0.02, 0.08], (B, 1)) * rng.uniform(0.2, 1.0, (B, pb.Dq))
    if pb.relative:  # agents 2 and 3 near the clearance epsilon and near d (if_else branch point)
        u = rng.normal(size=(B, 2))
        r = rng.choice([0.02, 0.2, 0.25], (B, 1))
        c[:, 2:] = c[:, :2] + r * u / np.linalg.norm(u, axis=1, keepdims=True)
    xl, xh = c - half, c + half
    t_lo = rng.choice([0.0, 1.0 / 300, 1.0 / 30], B)  # t = 0: k_hi = inf
    t_hi = t_lo + rng.choice([0.0, 1e-3, 0.02], B)
    with np.errstate(divide="ignore"):
        kl, kh = 1.0 / t_hi, np.where(t_lo > 0, 1.0 / np.where(t_lo > 0, t_lo, 1.0), np.inf)
    kl = np.minimum(kl, kh)
    kl = np.where(np.isinf(kl), 1e6, kl)
    return xl, xh, kl[:, None], kh[:, None]


@pytest.mark.slow
def test_the_certifiers_functions_equal_numpy_and_contain_model_values():
    rng = np.random.default_rng(11)
    for sc, pb in _problems():
        xl, xh, kl, kh = _real_boxes(sc, pb, rng, 600)
        names = [n for n in ("f_box", "f_log", "f_point", "f_exp", "f_r3") if getattr(pb, n, None) is not None]
        assert {"f_box", "f_log", "f_point", "f_exp"} <= set(names)
        for name in names:
            F = getattr(pb, name)
            C = CIntervalFunction(F)
            res, fl = _compare(F, C, [xl, kl], [xh, kh])
            if name == "f_box":
                assert fl["clamped"].any() and F.chains
            if name == "f_r3":
                continue  # compared with numpy above; its outputs are parts of f_exp's
            # containment: CasADi's point values at sampled points of box ∩ region, finite k
            f = _point_function(pb, name)
            lo, hi = res[0]
            m = 20
            fin = np.flatnonzero(np.isfinite(kh[:, 0]))
            u = rng.random((m, len(fin), pb.Dq))
            xs = xl[fin] + u * (xh[fin] - xl[fin])
            ks = kl[fin, 0] + rng.random((m, len(fin))) * (kh[fin, 0] - kl[fin, 0])
            vals = np.asarray(f.map(m * len(fin))(xs.reshape(-1, pb.Dq).T, ks.reshape(1, -1))).reshape(m, len(fin))
            inside = _in_region(pb, xs)
            ok = np.isfinite(vals) & inside
            assert ok.mean() > 0.3
            assert np.all((lo[fin, 0] <= vals) | ~ok) and np.all((vals <= hi[fin, 0]) | ~ok), name


def _point_function(pb, name):
    """The certifier's function ``name`` as a CasADi function of (x, k) (rebuilt as Problem does)."""
    from navsym.certify.problem import log_derivative_P
    from navsym.model import symbolic_functions

    sc = pb.scenario
    x, kk = ca.SX.sym("x", pb.Dq), ca.SX.sym("k")
    q = ca.vertcat(ca.DM.zeros(pb.n), x) if pb.relative else x
    if name in ("f_box", "f_point"):
        sym = symbolic_functions(sc.replace(R=4.0 * sc.R + 4.0 * sc.d + 1.0)) if pb.relative else symbolic_functions(sc)
        out = sym["S"](q, ca.vertcat(kk, sc.K))
    else:
        expanded = False if name == "f_log" else pb.spec.expanded_form
        out = ca.sum1(log_derivative_P(sc, q, kk, boundary=not pb.relative, expanded=expanded))
    return ca.Function("pt", [x, kk], [out])


def _in_region(pb, xs):
    """Points (any leading shape, last axis Dq) in the region: pair and obstacle clearances, boundary."""
    shp = xs.shape[:-1]
    x = xs.reshape(-1, pb.Dq)
    q = x.reshape(len(x), -1, pb.n)
    if pb.relative:
        q = np.concatenate([np.zeros((len(x), 1, pb.n)), q], 1)
    ok = np.ones(len(x), bool)
    eps2 = pb.region.epsilon ** 2 * (1 + 1e-9)
    for a in range(pb.N):
        for b in range(a + 1, pb.N):
            ok &= ((q[:, a] - q[:, b]) ** 2).sum(1) >= eps2
        for p in pb.obst:
            ok &= ((q[:, a] - p) ** 2).sum(1) >= eps2
        if not pb.relative:
            ok &= (q[:, a] ** 2).sum(1) <= (pb.scenario.R - pb.region.boundary_margin) ** 2 * (1 - 1e-9)
    return ok.reshape(shp)


def test_cache_reuse_in_another_process(tmp_path):
    f = ca.Function("cachef", [X, Y], [ca.exp(X) * Y + 0.123456])
    C1 = CIntervalFunction(IntervalFunction(f), cache=tmp_path)
    assert not C1.reused and C1.path.is_file()
    C2 = CIntervalFunction(IntervalFunction(f), cache=tmp_path)
    assert C2.reused and C2.key == C1.key
    code = ("import casadi as ca, pickle, sys; from navsym.certify.cinterval import CIntervalFunction;"
            "from navsym.certify.interval import IntervalFunction;"
            "x, y = ca.SX.sym('x'), ca.SX.sym('y');"
            "C = CIntervalFunction(IntervalFunction(ca.Function('cachef', [x, y], [ca.exp(x) * y + 0.123456])),"
            " cache=sys.argv[1]); print(C.reused, C.key)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", C1.key]
    C3 = pickle.loads(pickle.dumps(C1))  # a pickled copy reloads the cached library
    assert C3.reused
    a = [np.array([[0.5]]), np.array([[2.0]])]
    assert np.array_equal(C3(a, a)[0][0], C1(a, a)[0][0])


def test_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("NAVSYM_CC", str(tmp_path / "no-such-cc"))
    f = ca.Function("nocc", [X], [X + 1])
    with pytest.raises(BuildError, match="C compiler"):
        CIntervalFunction(IntervalFunction(f), cache=tmp_path)


def test_problem_uses_C_lazily_and_falls_back_to_numpy_without_a_compiler(tmp_path, monkeypatch):
    from navsym.certify import cinterval

    sc = navsym.load_scenario("triangle_complete")
    region = Region(epsilon=0.02, boundary_clearance=0.2)
    args = (json.dumps(sc.to_dict(), sort_keys=True), json.dumps(region.to_dict(), sort_keys=True),
            "S", "relative", False)
    forms = dict(mean_value=False, model_form=True, log_form=True, expanded_form=False)
    ref = Problem(Spec(*args, **forms, backend="numpy"))
    assert isinstance(ref.f_box, IntervalFunction)
    with pytest.raises(ValueError, match="backend"):
        Problem(Spec(*args, backend="fortran"))
    monkeypatch.setenv("NAVSYM_CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(cinterval, "_WARNED", [])
    pb = Problem(Spec(*args, **forms))  # default backend "c": nothing compiled yet
    assert isinstance(pb.f_box, CIntervalFunction) and pb.f_box._fn is None
    assert pb.f_abs is not None and isinstance(pb.f_abs, IntervalFunction)
    rng = np.random.default_rng(1)
    q0 = sc.formation().reshape(3, 2)
    c = (q0[1:] - q0[0]).reshape(-1) + rng.uniform(-0.2, 0.2, (50, 4))
    lo, hi = c - 0.01, c + 0.01
    k = np.full((50, 1), 100.0)
    with pytest.warns(RuntimeWarning, match="numpy"):
        got = pb.enclose(lo, hi, k, k)
    assert pb.f_box.numpy
    want = ref.enclose(lo, hi, k, k)
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    monkeypatch.delenv("NAVSYM_CC")
    pc = Problem(Spec(*args, **forms))
    got = pc.enclose(lo, hi, k, k)  # compiled now
    assert pc.f_box._fn is not None and not pc.f_box.numpy
    assert np.all(_close(got[0], want[0])) and np.all(_close(got[1], want[1]))


def test_source_guards_against_fast_math(tmp_path):
    src = generate_c(IntervalFunction(ca.Function("g", [X], [X * X])))
    assert "__FAST_MATH__" in src
    p = tmp_path / "g.c"
    p.write_text(src)
    cc = __import__("shutil").which("gcc") or "cc"
    out = subprocess.run([cc, "-O2", "-ffast-math", "-fPIC", "-shared", str(p), "-o", str(tmp_path / "g.so")],
                         capture_output=True, text=True)
    assert out.returncode != 0 and "fast-math" in out.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux") or __import__("platform").machine() != "x86_64",
                    reason="FE_DOWNWARD value of glibc x86_64")
def test_a_changed_rounding_mode_is_refused():
    import ctypes

    libm = ctypes.CDLL("libm.so.6")
    C = CIntervalFunction(IntervalFunction(ca.Function("rm", [X], [X * X])))
    a = [np.array([[0.1]])]
    assert libm.fegetround() == 0
    libm.fesetround(0x400)  # FE_DOWNWARD
    try:
        with pytest.raises(ArithmeticError, match="round-to-nearest"):
            C(a, a)
    finally:
        libm.fesetround(0)
    assert libm.fegetround() == 0
    C(a, a)
