"""The interval walk of SX graphs: every operation is sound, and outward rounding is real.

References: sampled values of the same CasADi function (points of the box), exact rational
arithmetic (fractions) for + - * / and sqrt, and python-flint's arb balls for exp, log and pow.
"""

from __future__ import annotations

from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

import navsym
from navsym.certify.interval import SUPPORTED_OPS, IntervalFunction, op_name
from navsym.model import symbolic_functions

flint = pytest.importorskip("flint")

X, Y = ca.SX.sym("x"), ca.SX.sym("y")

# (name, expression, x range, y range): ranges are where the operation is real-valued
CASES = [
    ("add", X + Y, (-3, 3), (-3, 3)),
    ("sub", X - Y, (-3, 3), (-3, 3)),
    ("mul", X * Y, (-3, 3), (-3, 3)),
    ("div", X / Y, (-3, 3), (0.1, 3)),
    ("div_neg", X / Y, (-3, 3), (-3, -0.1)),
    ("neg", -X, (-3, 3), (0, 1)),
    ("sq", X**2, (-3, 3), (0, 1)),
    ("twice", 2 * X, (-3, 3), (0, 1)),
    ("sqrt", ca.sqrt(X), (0, 4), (0, 1)),
    ("exp", ca.exp(X), (-5, 5), (0, 1)),
    ("log", ca.log(X), (0.01, 5), (0, 1)),
    ("inv", 1 / X, (0.1, 3), (0, 1)),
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
    ("if_else_zero", ca.if_else(X < 0.2, X**3, 0), (-3, 3), (0, 1)),
]


def _boxes(rng, rng_x, rng_y, B):
    def one(r):
        a = rng.uniform(r[0], r[1], B)
        b = rng.uniform(r[0], r[1], B)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        # some point intervals and some boxes touching the range ends
        lo[:5], hi[:5] = lo[:5], lo[:5]
        lo[5:10] = r[0]
        return lo, hi
    return one(rng_x), one(rng_y)


@pytest.mark.parametrize("name,expr,rx,ry", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("monotone", [False, True])
def test_enclosure_contains_sampled_values(name, expr, rx, ry, monotone):
    f = ca.Function("f", [X, Y], [expr])
    F = IntervalFunction(f, monotone=monotone)
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    B = 300
    (xl, xh), (yl, yh) = _boxes(rng, rx, ry, B)
    (lo, hi), = F([xl[:, None], yl[:, None]], [xh[:, None], yh[:, None]])
    fm = f.map(B * 40)
    u, v = rng.random((2, 40, B))
    xs = (xl + u * (xh - xl)).reshape(-1)
    ys = (yl + v * (yh - yl)).reshape(-1)
    vals = np.asarray(fm(xs[None], ys[None])).reshape(40, B)
    finite = np.isfinite(vals)
    assert finite.mean() > 0.9
    assert np.all((lo[:, 0] <= vals) | ~finite), name
    assert np.all((vals <= hi[:, 0]) | ~finite), name


def test_every_op_of_the_models_is_covered():
    for scen in ("triangle_complete", "diamond"):
        sym = symbolic_functions(navsym.load_scenario(scen))
        for name in ("S", "P", "gamma_d"):
            f = sym[name]
            used = {f.instruction_id(k) for k in range(f.n_instructions())}
            missing = used - SUPPORTED_OPS
            assert not missing, [op_name(o) for o in missing]
    tested = set()
    for _, expr, _, _ in CASES:
        f = ca.Function("f", [X, Y], [expr])
        tested |= {f.instruction_id(k) for k in range(f.n_instructions())}
    sym = symbolic_functions(navsym.load_scenario("diamond"))["S"]
    used = {sym.instruction_id(k) for k in range(sym.n_instructions())}
    assert used <= tested | {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST}, [op_name(o) for o in used - tested]


def _point(expr_fn, x, y=0.0):
    f = ca.Function("f", [X, Y], [expr_fn(X, Y)])
    (lo, hi), = IntervalFunction(f)([np.array([[x]]), np.array([[y]])], [np.array([[x]]), np.array([[y]])])
    return float(lo[0, 0]), float(hi[0, 0])


def test_outward_rounding_is_real_against_exact_rationals():
    # 0.1 + 0.2 rounds to nearest 0.30000000000000004, ABOVE the exact sum of the two doubles:
    # an interval [fl(x + y), fl(x + y)] would not contain the true value.
    exact = Fraction(0.1) + Fraction(0.2)
    assert Fraction(0.1 + 0.2) > exact
    lo, hi = _point(lambda x, y: x + y, 0.1, 0.2)
    assert Fraction(lo) <= exact <= Fraction(hi)
    assert lo < 0.1 + 0.2  # the lower end was moved below the rounded result
    # products, quotients, square roots: exact rational comparison
    rng = np.random.default_rng(5)
    for _ in range(300):
        x, y = rng.uniform(-10, 10, 2)
        for fn, ex in ((lambda a, b: a * b, Fraction(x) * Fraction(y)),
                       (lambda a, b: a / b, Fraction(x) / Fraction(y)),
                       (lambda a, b: a - b, Fraction(x) - Fraction(y))):
            lo, hi = _point(fn, x, y)
            assert Fraction(lo) <= ex <= Fraction(hi)
        ax = abs(x)
        lo, hi = _point(lambda a, b: ca.sqrt(a), ax)
        assert Fraction(lo) ** 2 <= Fraction(ax) <= Fraction(hi) ** 2
    # a case where nearest rounding of the product is above the exact value
    found = False
    for _ in range(1000):
        x, y = rng.uniform(0, 1, 2)
        if Fraction(x * y) > Fraction(x) * Fraction(y):
            lo, hi = _point(lambda a, b: a * b, x, y)
            assert Fraction(lo) <= Fraction(x) * Fraction(y) < Fraction(x * y)
            found = True
            break
    assert found


def test_exp_log_pow_against_arb():
    from flint import arb, ctx

    ctx.prec = 200
    rng = np.random.default_rng(9)
    for _ in range(200):
        x = float(rng.uniform(-20, 20))
        lo, hi = _point(lambda a, b: ca.exp(a), x)
        e = arb(x).exp()
        assert arb(lo) < e < arb(hi)
        p = float(rng.uniform(1e-3, 50))
        lo, hi = _point(lambda a, b: ca.log(a), p)
        v = arb(p).log()
        assert arb(lo) < v < arb(hi)
        yv = float(rng.uniform(-2, 2))
        lo, hi = _point(lambda a, b: a**b, p, yv)
        v = (arb(yv) * arb(p).log()).exp()
        assert arb(lo) < v < arb(hi)


def test_model_S_enclosures_contain_samples_and_arb_free_points():
    sc = navsym.load_scenario("triangle")
    f = symbolic_functions(sc)["S"]
    F = IntervalFunction(f, monotone=True)
    rng = np.random.default_rng(2)
    B = 200
    c = sc.formation().reshape(-1) + rng.uniform(-0.3, 0.3, (B, 6))
    w = rng.uniform(1e-4, 0.02, (B, 6))
    p = np.array([3.0, 1.0])
    (lo, hi), = F([c - w, p], [c + w, p])
    pts = (c - w)[:, None] + 2 * w[:, None] * rng.random((B, 30, 6))
    vals = np.asarray(f.map(B * 30)(pts.reshape(-1, 6).T, np.tile(p[:, None], (1, B * 30)))).reshape(B, 30)
    ok = np.isfinite(vals)
    assert np.all((lo <= vals) | ~ok) and np.all((vals <= hi) | ~ok)


def test_fused_if_else_and_the_piecewise_monotone_chain():
    # if_else(x < 1, x^2 + x, 2) on [0.5, 2]: the unfused sum hull(x^2 + x, 0) + hull(2, 0) would
    # be [0, 8]; the fused rule gives hull(x^2 + x, 2) = [0.75, 6]; the chain rule (pieces
    # [0.5, 1] where the derivative 2x + 1 > 0, and [1, 2] where f = 2) gives [0.75, 2]
    f = ca.Function("f", [X, Y], [ca.if_else(X < 1, X * X + X, 2.0)])
    args = ([np.array([[0.5]]), np.array([[0.0]])], [np.array([[2.0]]), np.array([[0.0]])])
    (lo, hi), = IntervalFunction(f)(*args)
    assert 0.74 <= lo[0, 0] <= 0.75 and 6.0 <= hi[0, 0] <= 6.01
    (lo, hi), = IntervalFunction(f, monotone=True)(*args)
    assert 0.74 <= lo[0, 0] <= 0.75 and 2.0 <= hi[0, 0] <= 2.01


def test_truth_values_of_numeric_conditions_and_nan_rounding():
    """Review findings: a condition interval is 'true everywhere' only when it excludes 0, and a NaN
    never becomes a finite bound (it would certify anything)."""
    from navsym.certify import interval as iv

    one = (np.array([-1.0]), np.array([1.0]))
    five = (np.array([5.0]), np.array([5.0]))
    lo, hi = iv.i_if_else_zero(one, five)  # if_else(y, 5, 0) on y in [-1, 1] takes 0 at y = 0
    assert lo[0] <= 0.0 and hi[0] >= 5.0
    lo, hi = iv.i_not((np.array([-1.0]), np.array([0.0])))  # not(y) on [-1, 0]: 1 at y = 0, 0 elsewhere
    assert (lo[0], hi[0]) == (0.0, 1.0)
    lo, hi = iv.i_and(one, (np.array([1.0]), np.array([1.0])))
    assert (lo[0], hi[0]) == (0.0, 1.0)
    lo, hi = iv.i_or((np.array([-2.0]), np.array([-1.0])), (np.array([0.0]), np.array([0.0])))
    assert (lo[0], hi[0]) == (1.0, 1.0)
    assert iv.down(np.array([np.nan]))[0] == -np.inf and iv.up(np.array([np.nan]))[0] == np.inf
    assert iv.down(np.array([np.inf]))[0] == np.finfo(float).max
