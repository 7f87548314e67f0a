"""Interval evaluation of a CasADi SX graph, vectorised over many boxes, outward rounded.

:class:`IntervalFunction` reads the instructions of an SX ``casadi.Function`` (``n_instructions``,
``instruction_id``, ``instruction_input``, ``instruction_output``, ``instruction_constant``),
renames the reused work registers into single-assignment values, and evaluates the same graph
on intervals ``[lo, hi]`` held as numpy arrays of shape (B,), one entry per box.

Soundness
---------
Each operation has an interval rule that contains the exact real result of the operation on
every pair of real arguments in its input intervals, and every computed bound is then moved
outward:

* ``+ - * / sqrt`` (IEEE 754 correctly rounded): each bound moved outward by |x| 2^-51 + 2^-1074
  (at least one ulp, see :func:`down`);
* ``exp log`` (numpy's SIMD kernels, documented error a few ulp): a relative widening of
  2^-40 (about 4000 ulp) and an absolute one of 2^-1060 (a few ulp of a subnormal result), plus
  the step above;
* ``pow`` through ``exp(y log x)`` with the two rules above;
* comparisons give [0, 0], [1, 1] or [0, 1]; ``if_else_zero(c, x)`` is x, 0 or hull(x, 0);
  the pattern ``if_else_zero(c, x) + if_else_zero(!c, y)`` (CasADi's ``if_else``) is fused
  into hull(x, y) when c is undecided, instead of hull(x, 0) + hull(y, 0).

Infinite bounds are allowed (``k = 1/t`` with t -> 0); a NaN bound never survives an
operation: it becomes -inf (lower) or +inf (upper), except for the product 0 * inf in
multiplication and inf / inf in division, which ``fmin``/``fmax`` skip because the other
endpoint products already bound the real products.

Domain convention: sqrt, log and pow are enclosed on the part of their argument interval where
they are real (``sqrt([-1e-300, 4]) = [0, 2]``).  In navsym's graphs those arguments are squared
norms and proximity values, which are >= 0 at every real configuration, so the enclosure holds
at every point of the box where the function is defined (everywhere but exact contact).

Example
-------
>>> import casadi as ca, numpy as np
>>> x = ca.SX.sym("x")
>>> f = IntervalFunction(ca.Function("f", [x], [x * x - 2 * x]))
>>> lo, hi = f([np.array([[0.0]])], [np.array([[1.0]])])[0]
>>> bool(lo[0] <= -1.0 <= hi[0])
True
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

import casadi as ca
import numpy as np

__all__ = ["IntervalFunction", "down", "up", "LIB_REL", "LIB_ABS"]

_INF = np.inf
#: Relative widening applied to numpy's exp and log (their error is a few ulp).
LIB_REL = 2.0**-40
#: Absolute widening of the same results: covers a few ulp of a subnormal result (exp of an
#: argument below about -708), where the relative term vanishes.
LIB_ABS = 2.0**-1060


_REL = 2.0**-51   # >= 2 ulp relative to |x| for normal numbers
_ABS = 2.0**-1074  # the smallest subnormal: covers the absolute error of results near underflow


def down(x: np.ndarray) -> np.ndarray:
    """A lower bound of every real whose round-to-nearest result is x.

    For a correctly rounded operation with result x the exact value v satisfies
    |v - x| <= |x| 2^-53 (normal range) or <= 2^-1075 (subnormal range).  Then
    fl(x - (|x| 2^-51 + 2^-1074)) <= x - |x| 2^-51 + |x| (1 + 2^-50) 2^-53 < x - 2 |x| 2^-53 <= v
    (and x - 2^-1074 <= v in the subnormal range, where that subtraction is exact).  Written with
    plain arithmetic because ``np.nextafter`` is not vectorised (about 20x slower).  -inf stays;
    +inf (a result that overflowed) gets the largest finite double as its lower bound.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        r = x - (np.abs(x) * _REL + _ABS)
    if np.isnan(r).any():  # x = +inf (inf - inf): the largest double; x = NaN: nothing is known, -inf
        r = np.where(np.isnan(r), np.where(x == np.inf, np.finfo(float).max, -np.inf), r)
    return r


def up(x: np.ndarray) -> np.ndarray:
    """An upper bound of every real whose round-to-nearest result is x (see :func:`down`)."""
    with np.errstate(invalid="ignore", over="ignore"):
        r = x + (np.abs(x) * _REL + _ABS)
    if np.isnan(r).any():  # x = -inf: minus the largest double; x = NaN: nothing is known, +inf
        r = np.where(np.isnan(r), np.where(x == -np.inf, -np.finfo(float).max, np.inf), r)
    return r


def _lib_down(x: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        y = down(x - (np.abs(x) * LIB_REL + LIB_ABS))
    return np.where(np.isnan(y), -_INF, y)


def _lib_up(x: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        y = up(x + (np.abs(x) * LIB_REL + LIB_ABS))
    return np.where(np.isnan(y), _INF, y)


# --- interval rules: each takes and returns (lo, hi) pairs of arrays ------------------------

def i_add(a, b):
    with np.errstate(invalid="ignore", over="ignore"):
        lo, hi = a[0] + b[0], a[1] + b[1]
    # -inf + inf is NaN: the real sums are unbounded on that side
    return np.where(np.isnan(lo), -_INF, down(lo)), np.where(np.isnan(hi), _INF, up(hi))


def i_neg(a):
    return -a[1], -a[0]


def i_sub(a, b):
    return i_add(a, i_neg(b))


def i_mul(a, b):
    # fast paths by sign (checked on the whole batch): 2 products instead of 4 and no min/max
    if a[0].min() >= 0 and b[0].min() >= 0:
        with np.errstate(invalid="ignore", over="ignore"):
            lo, hi = a[0] * b[0], a[1] * b[1]
        if np.isnan(lo).any() or np.isnan(hi).any():  # 0 * inf: fall back to the general rule
            return _mul_general(a, b)
        return down(lo), up(hi)
    return _mul_general(a, b)


def _mul_general(a, b):
    with np.errstate(invalid="ignore", over="ignore"):
        p1, p2, p3, p4 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    if not (np.isnan(lo).any() or np.isnan(hi).any()):  # the usual case: no 0 * inf
        return down(lo), up(hi)
    lo = np.fmin(np.fmin(p1, p2), np.fmin(p3, p4))
    hi = np.fmax(np.fmax(p1, p2), np.fmax(p3, p4))
    # only 0 * inf gives NaN (inputs carry no NaN); all four NaN means [0,0] * [inf, inf]
    lo = np.where(np.isnan(lo), -_INF, lo)
    hi = np.where(np.isnan(hi), _INF, hi)
    return down(lo), up(hi)


def i_sq(a):
    # the smallest |x| on [lo, hi]: lo (lo >= 0), -hi (hi <= 0), 0 (straddling)
    m = np.maximum(np.maximum(a[0], -a[1]), 0.0)
    M = np.maximum(-a[0], a[1])
    with np.errstate(over="ignore"):
        lo, hi = m * m, M * M
    return np.maximum(down(lo), 0.0), up(hi)


def i_twice(a):
    return a[0] * 2.0, a[1] * 2.0  # exact (overflow goes to inf, still a bound)


def i_div(a, b):
    if b[0].min() > 0 and a[0].min() >= 0:  # both non-negative, divisor positive
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            lo, hi = a[0] / b[1], a[1] / b[0]
        if not (np.isnan(lo).any() or np.isnan(hi).any()):
            return np.maximum(down(lo), 0.0), up(hi)
    return _div_general(a, b)


def _div_general(a, b):
    zero_in = (b[0] <= 0) & (b[1] >= 0)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        q1, q2, q3, q4 = a[0] / b[0], a[0] / b[1], a[1] / b[0], a[1] / b[1]
    if not zero_in.any():
        lo = np.minimum(np.minimum(q1, q2), np.minimum(q3, q4))
        hi = np.maximum(np.maximum(q1, q2), np.maximum(q3, q4))
        if not (np.isnan(lo).any() or np.isnan(hi).any()):  # no inf / inf
            return down(lo), up(hi)
    lo = np.fmin(np.fmin(q1, q2), np.fmin(q3, q4))
    hi = np.fmax(np.fmax(q1, q2), np.fmax(q3, q4))
    lo = np.where(zero_in | np.isnan(lo), -_INF, down(lo))
    hi = np.where(zero_in | np.isnan(hi), _INF, up(hi))
    return lo, hi


def i_inv(a):
    one = np.ones_like(a[0])
    return i_div((one, one), a)


def i_sqrt(a):
    lo = np.sqrt(np.maximum(a[0], 0.0))
    hi = np.sqrt(np.maximum(a[1], 0.0))
    return np.maximum(down(lo), 0.0), up(hi)


def i_exp(a):
    with np.errstate(over="ignore"):
        lo, hi = np.exp(a[0]), np.exp(a[1])
    return np.maximum(_lib_down(lo), 0.0), _lib_up(hi)


def i_log(a):
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.log(np.maximum(a[0], 0.0))
        hi = np.log(np.maximum(a[1], 0.0))
    return _lib_down(lo), _lib_up(hi)


def i_pow(a, b):
    """x^y for x >= 0 (the real domain of a non-integer power): exp(y log x) and its limits at 0."""
    xl = np.maximum(a[0], 0.0)
    xh = np.maximum(a[1], 0.0)
    tiny = np.finfo(float).tiny
    pos = xl > 0
    lg = i_log((np.where(pos, xl, tiny), np.maximum(xh, tiny)))
    lo, hi = i_exp(i_mul(b, lg))
    # x = 0 in the interval: 0^y is 0 (y > 0), 1 (y = 0), inf (y < 0); as x -> 0+ the values
    # on [tiny, xh] already approach these except for the lower piece [0, tiny)
    at0 = ~pos
    lo = np.where(at0 & (b[1] > 0), 0.0, lo)
    lo = np.where(at0 & (b[0] <= 0) & (b[1] >= 0), np.minimum(lo, 0.0), lo)
    hi = np.where(at0 & (b[0] < 0), _INF, hi)
    hi = np.where(at0 & (b[0] <= 0), np.maximum(hi, 1.0), hi)
    return lo, hi


def i_powmul(x, e):
    """x * x^e for x >= 0, enclosed as x^(e + 1) (equal for x > 0; at x = 0 the product is
    0 * 0^e, undefined for e < 0, and x^(e + 1) is its continuous extension there)."""
    one = np.ones_like(e[0])
    return i_pow(x, i_add(e, (one, one)))


def i_fabs(a):
    straddle = (a[0] < 0) & (a[1] > 0)
    la, ha = np.abs(a[0]), np.abs(a[1])
    return np.where(straddle, 0.0, np.minimum(la, ha)), np.maximum(la, ha)


def i_fmin(a, b):
    return np.minimum(a[0], b[0]), np.minimum(a[1], b[1])


def i_fmax(a, b):
    return np.maximum(a[0], b[0]), np.maximum(a[1], b[1])


def _bool(true_all, false_all):
    lo = np.where(true_all, 1.0, 0.0)
    hi = np.where(false_all, 0.0, 1.0)
    return lo, hi


def i_lt(a, b):
    return _bool(a[1] < b[0], a[0] >= b[1])


def i_le(a, b):
    return _bool(a[1] <= b[0], a[0] > b[1])


def i_eq(a, b):
    point = (a[0] == a[1]) & (b[0] == b[1]) & (a[0] == b[0])
    return _bool(point, (a[1] < b[0]) | (a[0] > b[1]))


def i_ne(a, b):
    lo, hi = i_eq(a, b)
    return 1.0 - hi, 1.0 - lo


def _nonzero_all(a):
    """True where 0 is outside the interval a (every point of the box is 'true' for CasADi)."""
    return (a[0] > 0) | (a[1] < 0)


def _zero_all(a):
    """True where the interval a is exactly {0} (every point is 'false')."""
    return (a[0] == 0) & (a[1] == 0)


# Truth values: CasADi treats any nonzero number as true, so a condition interval is "true on the
# whole box" only when it excludes 0 and "false" only when it is exactly {0} (NaN bounds: neither).
def i_not(a):
    return _bool(_zero_all(a), _nonzero_all(a))


def i_and(a, b):
    return _bool(_nonzero_all(a) & _nonzero_all(b), _zero_all(a) | _zero_all(b))


def i_or(a, b):
    return _bool(_nonzero_all(a) | _nonzero_all(b), _zero_all(a) & _zero_all(b))


def i_if_else_zero(c, x):
    true_all = _nonzero_all(c)  # every point takes the branch
    false_all = _zero_all(c)
    lo = np.where(true_all, x[0], np.where(false_all, 0.0, np.minimum(x[0], 0.0)))
    hi = np.where(true_all, x[1], np.where(false_all, 0.0, np.maximum(x[1], 0.0)))
    return lo, hi


def i_if_else(c, x, y):
    """Fused ``if_else_zero(c, x) + if_else_zero(!c, y)``: x, y or hull(x, y)."""
    true_all = _nonzero_all(c)
    false_all = _zero_all(c)
    lo = np.where(true_all, x[0], np.where(false_all, y[0], np.minimum(x[0], y[0])))
    hi = np.where(true_all, x[1], np.where(false_all, y[1], np.maximum(x[1], y[1])))
    return lo, hi


_BINARY = {
    ca.OP_ADD: i_add, ca.OP_SUB: i_sub, ca.OP_MUL: i_mul, ca.OP_DIV: i_div, ca.OP_POW: i_pow,
    ca.OP_LT: i_lt, ca.OP_LE: i_le, ca.OP_EQ: i_eq, ca.OP_NE: i_ne, ca.OP_AND: i_and,
    ca.OP_OR: i_or, ca.OP_IF_ELSE_ZERO: i_if_else_zero, ca.OP_FMIN: i_fmin, ca.OP_FMAX: i_fmax,
}
_UNARY = {
    ca.OP_NEG: i_neg, ca.OP_SQ: i_sq, ca.OP_TWICE: i_twice, ca.OP_SQRT: i_sqrt, ca.OP_EXP: i_exp,
    ca.OP_LOG: i_log, ca.OP_INV: i_inv, ca.OP_NOT: i_not, ca.OP_FABS: i_fabs,
}
#: Every SX operation this module has a rule for (besides input, output, constant).
SUPPORTED_OPS = frozenset(_BINARY) | frozenset(_UNARY) | {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT}
_IF_ELSE = -1  # fused pseudo-op
_POWMUL = -3   # x * x^e, fused


def op_name(op: int) -> str:
    """CasADi's name of an SX operation code (``OP_ADD`` ...)."""
    for name in dir(ca):
        if name.startswith("OP_") and getattr(ca, name) == op:
            return name
    return str(op)


class IntervalFunction:
    """An SX ``casadi.Function`` evaluated on boxes in outward-rounded interval arithmetic.

    Parameters
    ----------
    f : casadi.Function
        An SX function (``f.is_a("SXFunction")``); every input and output dense.
    monotone : bool
        Enclose univariate chains of the graph by their monotonicity (see :class:`_Chain`),
        intersected with the natural enclosure.
    subdivide : int
        Where a chain's derivative enclosure has no sign on a box, split the root interval into
        this many parts and apply the monotone rule on each (1: no subdivision).

    Example
    -------
    >>> import casadi as ca, numpy as np
    >>> x = ca.SX.sym("x", 2)
    >>> f = IntervalFunction(ca.Function("f", [x], [ca.exp(x[0]) * x[1]]))
    >>> lo, hi = f([np.array([[0.0, 1.0]])], [np.array([[1.0, 2.0]])])[0]
    >>> bool(lo[0, 0] <= 1.0 <= 2 * np.e <= hi[0, 0])
    True
    """

    def __init__(self, f: ca.Function, monotone: bool = False, subdivide: int = 1):
        if not f.is_a("SXFunction"):
            raise TypeError("IntervalFunction needs an SX casadi.Function")
        self.name = f.name()
        self.n_in = f.n_in()
        self.n_out = f.n_out()
        self.sizes_in = [f.nnz_in(i) for i in range(self.n_in)]
        self.sizes_out = [f.nnz_out(i) for i in range(self.n_out)]
        reg: dict[int, int] = {}  # work register -> current SSA value
        prog: list[tuple] = []    # (op, out_value, args)
        producer: dict[int, tuple] = {}
        nval = 0
        self.ops_used: set[int] = set()
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            ins = f.instruction_input(k)
            outs = f.instruction_output(k)
            if op == ca.OP_OUTPUT:
                prog.append((op, None, (reg[ins[0]], outs[0], outs[1])))
                continue
            self.ops_used.add(op)
            if op == ca.OP_CONST:
                args = (float(f.instruction_constant(k)),)
            elif op == ca.OP_INPUT:
                args = (ins[0], ins[1])
            elif op in _UNARY:
                args = (reg[ins[0]],)
            elif op in _BINARY:
                args = (reg[ins[0]], reg[ins[1]])
            else:
                raise NotImplementedError(f"no interval rule for SX operation {op_name(op)}")
            v = nval
            nval += 1
            # fuse CasADi's if_else: if_else_zero(c, x) + if_else_zero(not c, y)
            if op == ca.OP_ADD:
                pa, pb = producer.get(args[0]), producer.get(args[1])
                if pa and pb and pa[0] == ca.OP_IF_ELSE_ZERO and pb[0] == ca.OP_IF_ELSE_ZERO:
                    ca_, cb = pa[1][0], pb[1][0]
                    na, nb = producer.get(ca_), producer.get(cb)
                    if nb and nb[0] == ca.OP_NOT and nb[1][0] == ca_:
                        op, args = _IF_ELSE, (ca_, pa[1][1], pb[1][1])
                    elif na and na[0] == ca.OP_NOT and na[1][0] == cb:
                        op, args = _IF_ELSE, (cb, pb[1][1], pa[1][1])
            # x * x^e (navsym computes beta^(1/k) as beta * beta^(1/k - 1), finite at contact
            # for k <= 1): enclose it as x^(e + 1), free of the dependency between the factors
            if op == ca.OP_MUL:
                pa, pb = producer.get(args[0]), producer.get(args[1])
                if pb and pb[0] == ca.OP_POW and pb[1][0] == args[0]:
                    op, args = _POWMUL, (args[0], pb[1][1])
                elif pa and pa[0] == ca.OP_POW and pa[1][0] == args[1]:
                    op, args = _POWMUL, (args[1], pa[1][1])
            producer[v] = (op, args)
            prog.append((op, v, args))
            reg[outs[0]] = v
        self.chains: dict[int, _Chain] = _univariate_chains(prog) if monotone else {}
        if int(subdivide) != subdivide or subdivide < 1:
            raise ValueError(f"subdivide must be a positive integer, got {subdivide!r}")
        for ch in self.chains.values():
            ch.subdivide = int(subdivide)
        # last use of every value, so that arrays are released as soon as possible
        last: dict[int, int] = {}
        for pos, (op, v, args) in enumerate(prog):
            if op in (ca.OP_CONST, ca.OP_INPUT):
                continue
            used = args[:1] if op == ca.OP_OUTPUT else args
            for a in used:
                last[a] = pos
            if v in self.chains:  # a chain head needs its root's interval
                last[self.chains[v].root] = pos
        self._prog = [(op, v, args, [a for a in ((args[:1] if op == ca.OP_OUTPUT else args)
                                                   if op not in (ca.OP_CONST, ca.OP_INPUT) else ())
                                     if last.get(a) == pos])
                      for pos, (op, v, args) in enumerate(prog)]
        self.n_values = nval
        #: value -> (lo, hi): the value's interval is intersected with [lo, hi] (see :meth:`clamp`)
        self.clamps: dict[int, tuple[float, float]] = {}

    def quadratics(self) -> dict[int, dict[tuple, Fraction]]:
        """The values that are polynomials of degree <= 2 in the inputs, exactly.

        Each value built from inputs and constants by ``+ - * sq twice neg`` only, with degree
        <= 2, is returned as its polynomial in exact rational arithmetic (constants are doubles,
        read as the rationals they are): a dict monomial -> coefficient, a monomial being a sorted
        tuple of input variables ``(input, nonzero)``.  Equality of two such dicts is equality of
        the real functions the values compute, which is what :meth:`clamp` needs to be sound.
        """
        poly: dict[int, dict[tuple, Fraction]] = {}

        def add(a, b, sign=1):
            out = dict(a)
            for m, c in b.items():
                out[m] = out.get(m, Fraction(0)) + sign * c
            return {m: c for m, c in out.items() if c != 0}

        def mul(a, b):
            if max((len(m) for m in a), default=0) + max((len(m) for m in b), default=0) > 2:
                return None
            out: dict[tuple, Fraction] = {}
            for ma, ca_ in a.items():
                for mb, cb in b.items():
                    m = tuple(sorted(ma + mb))
                    out[m] = out.get(m, Fraction(0)) + ca_ * cb
            return {m: c for m, c in out.items() if c != 0}

        for op, v, args, _ in self._prog:
            if op == ca.OP_CONST:
                poly[v] = {(): Fraction(args[0])} if args[0] != 0 else {}
                continue
            if op == ca.OP_INPUT:
                poly[v] = {((args[0], args[1]),): Fraction(1)}
                continue
            if op == ca.OP_OUTPUT or any(a not in poly for a in args):
                continue
            P = [poly[a] for a in args]
            if op == ca.OP_ADD:
                r = add(P[0], P[1])
            elif op == ca.OP_SUB:
                r = add(P[0], P[1], -1)
            elif op == ca.OP_NEG:
                r = add({}, P[0], -1)
            elif op == ca.OP_TWICE:
                r = add(P[0], P[0])
            elif op == ca.OP_MUL:
                r = mul(P[0], P[1])
            elif op == ca.OP_SQ:
                r = mul(P[0], P[0])
            else:
                r = None
            if r is not None:
                poly[v] = r
        return poly

    def clamp(self, value: int, lo: float, hi: float) -> None:
        """Intersect the interval of ``value`` with [lo, hi] in every evaluation.

        Sound for the points of a box where the value's real result lies in [lo, hi]: at every
        such point each value's interval still contains the value's real result (an
        intersection of two sets containing it), so the outputs enclose the function over the
        part of the box where the constraint holds (navsym: ``box ∩ region``, with the value a
        squared distance found by :meth:`quadratics`).  Boxes where the intersection is empty or
        changed the interval are reported by :meth:`__call__` through ``flags``.
        """
        old = self.clamps.get(value, (-_INF, _INF))
        self.clamps[value] = (max(old[0], lo), min(old[1], hi))

    def __call__(self, lo: Sequence[np.ndarray], hi: Sequence[np.ndarray],
                 flags: dict | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Enclose every output over B boxes.

        Parameters
        ----------
        lo, hi : sequence of arrays
            Per input, arrays of shape (B, nnz_in) (or (nnz_in,) for the same interval in
            every box) with lo <= hi.

        Returns
        -------
        list of (lo, hi)
            Per output, two arrays of shape (B, nnz_out).

        With clamps (:meth:`clamp`), the outputs enclose the function over the part of each box
        where every clamped value lies in its range; ``flags`` (a dict, if given) receives
        ``clamped`` (B,) bool, True where some clamp narrowed an interval, and ``empty`` (B,)
        bool, True where some clamp left nothing (no point of the box meets the constraints;
        the outputs are then meaningless).
        """
        B = max(np.atleast_2d(a).shape[0] for a in lo)
        ins_lo = [np.broadcast_to(np.atleast_2d(np.asarray(a, dtype=float)), (B, s))
                  for a, s in zip(lo, self.sizes_in)]
        ins_hi = [np.broadcast_to(np.atleast_2d(np.asarray(a, dtype=float)), (B, s))
                  for a, s in zip(hi, self.sizes_in)]
        out_lo = [np.empty((B, s)) for s in self.sizes_out]
        out_hi = [np.empty((B, s)) for s in self.sizes_out]
        val: dict[int, tuple] = {}
        clamped = np.zeros(B, bool)
        empty = np.zeros(B, bool)
        for op, v, args, dead in self._prog:
            if op == ca.OP_INPUT:
                val[v] = (ins_lo[args[0]][:, args[1]], ins_hi[args[0]][:, args[1]])
            elif op == ca.OP_CONST:
                c = np.full(B, args[0])
                val[v] = (c, c)
            elif op == ca.OP_OUTPUT:
                a = val[args[0]]
                out_lo[args[1]][:, args[2]] = a[0]
                out_hi[args[1]][:, args[2]] = a[1]
            elif op == _IF_ELSE:
                val[v] = i_if_else(val[args[0]], val[args[1]], val[args[2]])
            elif op == _POWMUL:
                val[v] = i_powmul(val[args[0]], val[args[1]])
            elif op in _UNARY:
                val[v] = _UNARY[op](val[args[0]])
            else:
                val[v] = _BINARY[op](val[args[0]], val[args[1]])
            if v in self.clamps:
                cl, ch = self.clamps[v]
                a0, a1 = val[v]
                nl, nh = np.maximum(a0, cl), np.minimum(a1, ch)
                emp = nl > nh
                clamped |= (nl > a0) | (nh < a1)
                if emp.any():
                    empty |= emp
                    nl, nh = np.where(emp, nh, nl), np.where(emp, nh, nh)
                val[v] = (nl, nh)
            if v in self.chains:
                val[v] = self.chains[v].tighten(val[self.chains[v].root], val[v])
            for a in dead:
                del val[a]
        if flags is not None:
            flags["clamped"] = clamped
            flags["empty"] = empty
        return list(zip(out_lo, out_hi))


def _args_of(op: int, args: tuple) -> tuple:
    if op in (ca.OP_CONST, ca.OP_INPUT):
        return ()
    if op == ca.OP_OUTPUT:
        return args[:1]
    return args


_COMPARE = (ca.OP_LT, ca.OP_LE)


class _Chain:
    """A value f(r) that depends on a single other value r through a chain of operations.

    On each piece of r's interval between the constants r is compared with, the comparisons
    are fixed, so f is a composition of continuous operations there.  Its derivative is
    enclosed on the piece (CasADi AD of the replayed chain); where the enclosure has one sign,
    f is monotone on the piece and its range is the hull of its enclosures at the two
    endpoints (point intervals, outward rounded).  The union over the pieces contains f on
    r's interval; it is intersected with the natural enclosure.
    """

    #: parts of the root interval tried where the derivative enclosure has no sign (1: none)
    subdivide = 1

    def __init__(self, root: int, breaks: list[float], pieces: list[IntervalFunction]):
        self.root = root
        self.breaks = breaks
        self.pieces = pieces

    def tighten(self, r: tuple, nat: tuple) -> tuple:
        a, b = r
        edges = [-_INF, *self.breaks, _INF]
        lo = np.full(a.shape, _INF)
        hi = np.full(a.shape, -_INF)
        for j, F in enumerate(self.pieces):
            sl, sh = np.maximum(a, edges[j]), np.minimum(b, edges[j + 1])
            idx = np.flatnonzero(sl <= sh)
            if not len(idx):
                continue
            l, h = sl[idx], sh[idx]
            m = len(idx)
            (flo, fhi), (dlo, dhi) = F([np.concatenate([l, l, h])[:, None]],
                                       [np.concatenate([h, l, h])[:, None]])
            flo, fhi, dlo, dhi = flo[:, 0], fhi[:, 0], dlo[:m, 0], dhi[:m, 0]
            nl, nh = flo[:m], fhi[:m]
            al, ah, bl, bh = flo[m:2 * m], fhi[m:2 * m], flo[2 * m:], fhi[2 * m:]
            inc, dec = dlo >= 0, dhi <= 0
            pl = np.where(inc, np.maximum(nl, al), np.where(dec, np.maximum(nl, bl), nl))
            ph = np.where(inc, np.minimum(nh, bh), np.where(dec, np.minimum(nh, ah), nh))
            rest = np.flatnonzero(~(inc | dec) & np.isfinite(l) & np.isfinite(h) & (l < h))
            if len(rest) and self.subdivide > 1:
                sl_, sh_ = self._subdivided(F, l[rest], h[rest])
                pl[rest] = np.maximum(pl[rest], sl_)
                ph[rest] = np.minimum(ph[rest], sh_)
            lo[idx] = np.minimum(lo[idx], pl)
            hi[idx] = np.maximum(hi[idx], ph)
        return np.maximum(nat[0], lo), np.minimum(nat[1], hi)

    def _subdivided(self, F: IntervalFunction, l: np.ndarray, h: np.ndarray) -> tuple:
        """The chain on [l, h] as the union over ``subdivide`` equal parts, each enclosed by its
        endpoint values where the derivative enclosure on the part has one sign, else by the
        natural enclosure of the part.  The parts share their endpoints (the same doubles), so
        they cover [l, h] exactly whatever the rounding of the split points."""
        m = self.subdivide
        r = len(l)
        t = np.arange(m + 1) / m
        pts = l[:, None] + (h - l)[:, None] * t[None, :]
        pts[:, 0], pts[:, -1] = l, h
        pts = np.maximum.accumulate(np.minimum(pts, h[:, None]), axis=1)  # monotone, inside [l, h]
        pl, ph = pts[:, :-1].ravel(), pts[:, 1:].ravel()
        e = pts.ravel()
        (flo, fhi), (dlo, dhi) = F([np.concatenate([pl, e])[:, None]], [np.concatenate([ph, e])[:, None]])
        M = r * m
        nl, nh, dl, dh = flo[:M, 0], fhi[:M, 0], dlo[:M, 0], dhi[:M, 0]
        el, eh = flo[M:, 0].reshape(r, m + 1), fhi[M:, 0].reshape(r, m + 1)
        al, ah = el[:, :-1].ravel(), eh[:, :-1].ravel()
        bl, bh = el[:, 1:].ravel(), eh[:, 1:].ravel()
        inc, dec = dl >= 0, dh <= 0
        ql = np.where(inc, np.maximum(nl, al), np.where(dec, np.maximum(nl, bl), nl))
        qh = np.where(inc, np.minimum(nh, bh), np.where(dec, np.minimum(nh, ah), nh))
        return ql.reshape(r, m).min(1), qh.reshape(r, m).max(1)


def _univariate_chains(prog: list[tuple], min_ops: int = 4) -> dict[int, _Chain]:
    """Find the heads of maximal univariate chains (see :class:`_Chain`) and build their pieces."""
    CONST = -2
    U: dict[int, int] = {}
    defs: dict[int, tuple] = {}
    consumers: dict[int, list[int]] = {}
    outputs: set[int] = set()
    for op, v, args in prog:
        if op == ca.OP_OUTPUT:
            outputs.add(args[0])
            continue
        defs[v] = (op, args)
        if op == ca.OP_CONST:
            U[v] = CONST
            continue
        if op == ca.OP_INPUT:
            U[v] = v
            continue
        for a in _args_of(op, args):
            consumers.setdefault(a, []).append(v)
        roots = {U[a] for a in _args_of(op, args)} - {CONST}
        U[v] = CONST if not roots else (roots.pop() if len(roots) == 1 else v)
    chains: dict[int, _Chain] = {}
    for v in defs:
        r = U[v]
        if r in (CONST, v):
            continue
        if not (v in outputs or any(U[w] != r for w in consumers.get(v, []))):
            continue  # not the end of its chain
        # collect the chain: ancestors of v with root r (and constants)
        members, stack, ok = set(), [v], True
        breaks: set[float] = set()
        while stack:
            u = stack.pop()
            if u in members or u == r:
                continue
            members.add(u)
            uop, uargs = defs[u]
            if uop in _COMPARE or uop in (ca.OP_EQ, ca.OP_NE):
                x, y = uargs
                if uop in _COMPARE and x == r and defs[y][0] == ca.OP_CONST:
                    breaks.add(defs[y][1][0])
                elif uop in _COMPARE and y == r and defs[x][0] == ca.OP_CONST:
                    breaks.add(defs[x][1][0])
                else:
                    ok = False
                    break
            stack.extend(a for a in _args_of(uop, uargs) if a != r)
        n_ops = sum(1 for u in members if defs[u][0] != ca.OP_CONST)
        if not ok or n_ops < min_ops:
            continue
        bl = sorted(breaks)
        pieces = []
        for j in range(len(bl) + 1):
            lo_e = -_INF if j == 0 else bl[j - 1]
            hi_e = _INF if j == len(bl) else bl[j]
            pieces.append(_replay(v, r, defs, members, lo_e, hi_e))
        chains[v] = _Chain(r, bl, pieces)
    return chains


def _replay(v: int, r: int, defs: dict, members: set, lo_e: float, hi_e: float) -> IntervalFunction:
    """The chain v(r) as an SX function of r on the piece [lo_e, hi_e], comparisons fixed, with
    its derivative."""
    x = ca.SX.sym("r")
    memo: dict[int, ca.SX] = {r: x}

    def side(c: float, r_first: bool) -> float:
        # on [lo_e, hi_e] with c a break point, the piece lies left of c (hi_e <= c) or right
        left = hi_e <= c
        return 1.0 if (left == r_first) else 0.0

    def get(u: int) -> ca.SX:
        if u in memo:
            return memo[u]
        op, args = defs[u]
        if op == ca.OP_CONST:
            e = ca.SX(args[0])
        elif op in _COMPARE:
            a, b = args
            if a == r:
                e = ca.SX(side(defs[b][1][0], True))
            else:
                e = ca.SX(side(defs[a][1][0], False))
        elif op == _IF_ELSE:
            c, p, q = (get(a) for a in args)
            e = ca.SX.binary(ca.OP_IF_ELSE_ZERO, c, p) + ca.SX.binary(
                ca.OP_IF_ELSE_ZERO, ca.SX.unary(ca.OP_NOT, c), q)
        elif op == _POWMUL:
            base = get(args[0])
            e = base * ca.SX.binary(ca.OP_POW, base, get(args[1]))
        elif op in _UNARY:
            e = ca.SX.unary(op, get(args[0]))
        else:
            e = ca.SX.binary(op, get(args[0]), get(args[1]))
        memo[u] = e
        return e

    # iterative warm-up of the memo in definition order keeps the recursion shallow
    for u in sorted(members):
        get(u)
    f = get(v)
    return IntervalFunction(ca.Function("chain", [x], [f, ca.gradient(f, x)]))
