"""Generated C for :class:`~navsym.certify.interval.IntervalFunction`: the same interval rules, one
loop over boxes in C.

:class:`CIntervalFunction` takes an :class:`IntervalFunction` (after its clamps are set), writes C
source that evaluates its SSA program (``F._prog``) box by box with exactly the rules of
:mod:`navsym.certify.interval` (``i_add``, ``i_mul``, ... the fused ``if_else`` and ``x * x^e``,
the clamps with their ``clamped``/``empty`` flags and the replacement of an empty intersection by
[hi, hi], and the monotone univariate chains of ``_Chain.tighten``, one C function per piece),
compiles it once into navsym's compile cache and calls it through ctypes (one call per batch; ctypes
releases the GIL).  It is a drop-in replacement: same call signature, same outputs, same ``flags``.

Soundness (the same argument as the numpy module)
-------------------------------------------------
* Every bound of ``+ - * / sqrt`` is the round-to-nearest IEEE 754 result moved outward by
  ``|x| 2^-51 + 2^-1074`` (at least one ulp; :func:`navsym.certify.interval.down`).  The C is compiled
  with ``-fno-fast-math -ffp-contract=off`` (no reassociation, no FMA contraction, NaN and infinity
  semantics kept) and the source refuses to compile under ``__FAST_MATH__`` or with
  ``FLT_EVAL_METHOD != 0`` (x87 double rounding).  Round-to-nearest is assumed as in numpy; every
  call checks it (``fegetround``) and, on x86, that the SSE flush-to-zero / denormals-are-zero
  modes are off (either would void the 2^-1074 absolute term); otherwise it raises.
* ``exp`` and ``log`` are glibc's libm: glibc documents their maximal known errors as at most a few
  ulp (exp, log: <= 1 ulp on x86_64 in the glibc manual's table "Known Maximum Errors in Math
  Functions"); the relative widening ``LIB_REL = 2^-40`` (about 4000 ulp) covers that with a wide
  margin, exactly as it covers numpy's SIMD kernels.  The C bounds differ from numpy's only where
  the two libraries round exp/log differently in the last bits.
* NaN and infinity conventions are those of the numpy rules (their general branches; numpy's
  batch-wide fast paths are optimisations with the same results, except the division fast path,
  which also clips a lower end at 0: the C takes that path box by box, numpy only when the whole
  batch qualifies, so the two can differ there by a subnormal, both sound).

Compiler flags
--------------
``-O1 -fno-fast-math -ffp-contract=off -fno-math-errno``.  Measured (gcc 12.2, this machine class,
``benchmarks/bench_cinterval.py --compile-times``) on triangle_complete's ``cert_box``
(~390 SSA values, 16 chains): -O1 compiles in ~0.5 s, -O2 in ~1.1 s; the evaluation speeds
differ by a few per cent (see the benchmark), so -O1 (a worker that finds the library
missing pays the compile once per content hash).

Cache
-----
The shared library is keyed by a SHA-256 of the generated source, the flags and the compiler's
identity, and stored in navsym's compile cache (:func:`navsym.build.cache_dir`), built with the
helpers of :mod:`navsym.build` (private build directory under an flock, atomic rename, SHA-256 of
the library checked on load).  A second process (a worker) finds the entry and only loads it.

Example
-------
>>> import casadi as ca, numpy as np
>>> from navsym.certify.interval import IntervalFunction
>>> x = ca.SX.sym("x")
>>> F = CIntervalFunction(IntervalFunction(ca.Function("f", [x], [x * x - 2 * x])))
>>> lo, hi = F([np.array([[0.0]])], [np.array([[1.0]])])[0]
>>> bool(lo[0, 0] <= -1.0 <= hi[0, 0])
True
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
import types
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from .. import build as _build
from ..errors import BuildError
from .interval import _BINARY, _IF_ELSE, _POWMUL, _UNARY, LIB_REL, IntervalFunction, op_name

__all__ = ["CIntervalFunction", "generate_c", "CFLAGS", "compile_c"]

#: Flags of the generated interval code (see the module docstring for the choice of -O1).
CFLAGS = ["-O1", "-fno-fast-math", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared"]

_ENTRY = "navsym_interval_eval"

_C_NAMES = {
    ca.OP_ADD: "i_add", ca.OP_SUB: "i_sub", ca.OP_MUL: "i_mul", ca.OP_DIV: "i_div", ca.OP_POW: "i_pow",
    ca.OP_LT: "i_lt", ca.OP_LE: "i_le", ca.OP_EQ: "i_eq", ca.OP_NE: "i_ne", ca.OP_AND: "i_and",
    ca.OP_OR: "i_or", ca.OP_IF_ELSE_ZERO: "i_if_else_zero", ca.OP_FMIN: "i_fmin", ca.OP_FMAX: "i_fmax",
    ca.OP_NEG: "i_neg", ca.OP_SQ: "i_sq", ca.OP_TWICE: "i_twice", ca.OP_SQRT: "i_sqrt", ca.OP_EXP: "i_exp",
    ca.OP_LOG: "i_log", ca.OP_INV: "i_inv", ca.OP_NOT: "i_not", ca.OP_FABS: "i_fabs",
}
assert set(_C_NAMES) == set(_BINARY) | set(_UNARY)

# The rules, one scalar box at a time.  Each mirrors the numpy function of the same name in
# navsym/certify/interval.py (its general branch); mn/mx are np.minimum/np.maximum (NaN
# propagating), fmn/fmx are np.fmin/np.fmax (NaN ignoring).
_PRELUDE = r"""
#include <math.h>
#include <float.h>
#include <fenv.h>
#if defined(__x86_64__) || defined(__i386__)
#include <xmmintrin.h>
#endif
#ifdef __FAST_MATH__
#error "navsym interval code must not be compiled with -ffast-math"
#endif
#if FLT_EVAL_METHOD != 0
#error "navsym interval code needs FLT_EVAL_METHOD == 0 (no extended precision)"
#endif

#define REL 0x1p-51
#define TINY 0x1p-1074
#define LIBREL %(librel)s

static inline __attribute__((always_inline)) double mn(double a, double b) { return a < b ? a : (a != a ? a : b); }
static inline __attribute__((always_inline)) double mx(double a, double b) { return a > b ? a : (a != a ? a : b); }
static inline __attribute__((always_inline)) double fmn(double a, double b) { return (a < b || b != b) ? a : b; }
static inline __attribute__((always_inline)) double fmx(double a, double b) { return (a > b || b != b) ? a : b; }
/* plain min/max, for operands known not to be NaN */
static inline __attribute__((always_inline)) double mn2(double a, double b) { return a < b ? a : b; }
static inline __attribute__((always_inline)) double mx2(double a, double b) { return a > b ? a : b; }

/* interval.down / interval.up */
static inline __attribute__((always_inline)) double dn(double x) {
    double r = x - (fabs(x) * REL + TINY);
    if (r != r) r = (x == INFINITY) ? DBL_MAX : -INFINITY;
    return r;
}
static inline __attribute__((always_inline)) double upr(double x) {
    double r = x + (fabs(x) * REL + TINY);
    if (r != r) r = (x == -INFINITY) ? -DBL_MAX : INFINITY;
    return r;
}
static inline __attribute__((always_inline)) double lib_dn(double x) { double y = dn(x - fabs(x) * LIBREL); return y != y ? -INFINITY : y; }
static inline __attribute__((always_inline)) double lib_up(double x) { double y = upr(x + fabs(x) * LIBREL); return y != y ? INFINITY : y; }

static inline __attribute__((always_inline)) void i_add(double al, double ah, double bl, double bh, double *l, double *h) {
    double lo = al + bl, hi = ah + bh;
    *l = lo != lo ? -INFINITY : dn(lo);
    *h = hi != hi ? INFINITY : upr(hi);
}
static inline __attribute__((always_inline)) void i_neg(double al, double ah, double *l, double *h) { *l = -ah; *h = -al; }
static inline __attribute__((always_inline)) void i_sub(double al, double ah, double bl, double bh, double *l, double *h) {
    i_add(al, ah, -bh, -bl, l, h);
}
static void i_mul_slow(double al, double ah, double bl, double bh, double *l, double *h) {
    double p1 = al * bl, p2 = al * bh, p3 = ah * bl, p4 = ah * bh;
    double lo = fmn(fmn(p1, p2), fmn(p3, p4)), hi = fmx(fmx(p1, p2), fmx(p3, p4));
    if (lo != lo) lo = -INFINITY;  /* all four products 0 * inf */
    if (hi != hi) hi = INFINITY;
    *l = dn(lo); *h = upr(hi);
}
/* general rule; without a NaN product (0 * inf) min/max of the four equal fmin/fmax, and numpy's
   sign fast path gives the same two products */
static inline __attribute__((always_inline)) void i_mul(double al, double ah, double bl, double bh, double *l, double *h) {
    double p1 = al * bl, p2 = al * bh, p3 = ah * bl, p4 = ah * bh;
    double s = (p1 + p2) + (p3 + p4);
    if (__builtin_expect(s != s, 0)) { i_mul_slow(al, ah, bl, bh, l, h); return; }
    *l = dn(mn2(mn2(p1, p2), mn2(p3, p4))); *h = upr(mx2(mx2(p1, p2), mx2(p3, p4)));
}
static inline __attribute__((always_inline)) void i_sq(double al, double ah, double *l, double *h) {
    double m = mx(mx(al, -ah), 0.0), M = mx(-al, ah);
    *l = mx(dn(m * m), 0.0); *h = upr(M * M);
}
static inline __attribute__((always_inline)) void i_twice(double al, double ah, double *l, double *h) { *l = al * 2.0; *h = ah * 2.0; }
static void i_div_slow(double al, double ah, double bl, double bh, double *l, double *h) {
    if (bl > 0 && al >= 0) {
        double lo = al / bh, hi = ah / bl;
        if (lo == lo && hi == hi) { *l = mx(dn(lo), 0.0); *h = upr(hi); return; }
    }
    if (bl <= 0 && bh >= 0) { *l = -INFINITY; *h = INFINITY; return; }
    double q1 = al / bl, q2 = al / bh, q3 = ah / bl, q4 = ah / bh;
    double lo = fmn(fmn(q1, q2), fmn(q3, q4)), hi = fmx(fmx(q1, q2), fmx(q3, q4));
    *l = lo != lo ? -INFINITY : dn(lo);
    *h = hi != hi ? INFINITY : upr(hi);
}
/* numpy's rule: fast path (a >= 0, b > 0: [a_lo / b_hi, a_hi / b_lo], lower end clipped at 0),
   else the general one; without a NaN or infinite quotient both are min/max of the four */
static inline __attribute__((always_inline)) void i_div(double al, double ah, double bl, double bh, double *l, double *h) {
    double q1 = al / bl, q2 = al / bh, q3 = ah / bl, q4 = ah / bh;
    double s = (q1 + q2) + (q3 + q4);
    if (__builtin_expect(s != s || fabs(s) == INFINITY, 0)) { i_div_slow(al, ah, bl, bh, l, h); return; }
    double lo = dn(mn2(mn2(q1, q2), mn2(q3, q4))), hi = upr(mx2(mx2(q1, q2), mx2(q3, q4)));
    int zin = bl <= 0 && bh >= 0, fast = bl > 0 && al >= 0;
    lo = fast ? mx2(lo, 0.0) : lo;
    *l = zin ? -INFINITY : lo;
    *h = zin ? INFINITY : hi;
}
static inline __attribute__((always_inline)) void i_inv(double al, double ah, double *l, double *h) { i_div(1.0, 1.0, al, ah, l, h); }
static inline __attribute__((always_inline)) void i_sqrt(double al, double ah, double *l, double *h) {
    double lo = sqrt(mx(al, 0.0)), hi = sqrt(mx(ah, 0.0));
    *l = mx(dn(lo), 0.0); *h = upr(hi);
}
static inline __attribute__((always_inline)) void i_exp(double al, double ah, double *l, double *h) {
    double lo = exp(al), hi = exp(ah);
    *l = mx(lib_dn(lo), 0.0); *h = lib_up(hi);
}
static inline __attribute__((always_inline)) void i_log(double al, double ah, double *l, double *h) {
    double lo = log(mx(al, 0.0)), hi = log(mx(ah, 0.0));
    *l = lib_dn(lo); *h = lib_up(hi);
}
static inline __attribute__((always_inline)) void i_pow(double al, double ah, double bl, double bh, double *l, double *h) {
    double xl = mx(al, 0.0), xh = mx(ah, 0.0);
    int pos = xl > 0;
    double gl, gh, ml, mh, lo, hi;
    i_log(pos ? xl : DBL_MIN, mx(xh, DBL_MIN), &gl, &gh);
    i_mul(bl, bh, gl, gh, &ml, &mh);
    i_exp(ml, mh, &lo, &hi);
    if (!pos) {  /* 0 in the interval: the limits of x^y at 0 */
        if (bh > 0) lo = 0.0;
        if (bl <= 0 && bh >= 0) lo = mn(lo, 0.0);
        if (bl < 0) hi = INFINITY;
        if (bl <= 0) hi = mx(hi, 1.0);
    }
    *l = lo; *h = hi;
}
static inline __attribute__((always_inline)) void i_powmul(double xl, double xh, double el, double eh, double *l, double *h) {
    double fl, fh;
    i_add(el, eh, 1.0, 1.0, &fl, &fh);
    i_pow(xl, xh, fl, fh, l, h);
}
static inline __attribute__((always_inline)) void i_fabs(double al, double ah, double *l, double *h) {
    int straddle = al < 0 && ah > 0;
    double la = fabs(al), ha = fabs(ah);
    *l = straddle ? 0.0 : mn(la, ha); *h = mx(la, ha);
}
static inline __attribute__((always_inline)) void i_fmin(double al, double ah, double bl, double bh, double *l, double *h) {
    *l = mn(al, bl); *h = mn(ah, bh);
}
static inline __attribute__((always_inline)) void i_fmax(double al, double ah, double bl, double bh, double *l, double *h) {
    *l = mx(al, bl); *h = mx(ah, bh);
}
static inline __attribute__((always_inline)) void cbool(int t, int f, double *l, double *h) { *l = t ? 1.0 : 0.0; *h = f ? 0.0 : 1.0; }
static inline __attribute__((always_inline)) void i_lt(double al, double ah, double bl, double bh, double *l, double *h) {
    cbool(ah < bl, al >= bh, l, h);
}
static inline __attribute__((always_inline)) void i_le(double al, double ah, double bl, double bh, double *l, double *h) {
    cbool(ah <= bl, al > bh, l, h);
}
static inline __attribute__((always_inline)) void i_eq(double al, double ah, double bl, double bh, double *l, double *h) {
    cbool(al == ah && bl == bh && al == bl, ah < bl || al > bh, l, h);
}
static inline __attribute__((always_inline)) void i_ne(double al, double ah, double bl, double bh, double *l, double *h) {
    double el, eh;
    i_eq(al, ah, bl, bh, &el, &eh);
    *l = 1.0 - eh; *h = 1.0 - el;
}
static inline __attribute__((always_inline)) int nz_all(double l, double h) { return l > 0 || h < 0; }
static inline __attribute__((always_inline)) int z_all(double l, double h) { return l == 0 && h == 0; }
static inline __attribute__((always_inline)) void i_not(double al, double ah, double *l, double *h) { cbool(z_all(al, ah), nz_all(al, ah), l, h); }
static inline __attribute__((always_inline)) void i_and(double al, double ah, double bl, double bh, double *l, double *h) {
    cbool(nz_all(al, ah) && nz_all(bl, bh), z_all(al, ah) || z_all(bl, bh), l, h);
}
static inline __attribute__((always_inline)) void i_or(double al, double ah, double bl, double bh, double *l, double *h) {
    cbool(nz_all(al, ah) || nz_all(bl, bh), z_all(al, ah) && z_all(bl, bh), l, h);
}
static inline __attribute__((always_inline)) void i_if_else_zero(double cl, double ch, double xl, double xh, double *l, double *h) {
    int t = nz_all(cl, ch), f = z_all(cl, ch);
    *l = t ? xl : (f ? 0.0 : mn(xl, 0.0));
    *h = t ? xh : (f ? 0.0 : mx(xh, 0.0));
}
static inline __attribute__((always_inline)) void i_if_else(double cl, double ch, double xl, double xh, double yl, double yh,
                             double *l, double *h) {
    int t = nz_all(cl, ch), f = z_all(cl, ch);
    *l = t ? xl : (f ? yl : mn(xl, yl));
    *h = t ? xh : (f ? yh : mx(xh, yh));
}
/* a clamp of interval.IntervalFunction.__call__: intersect, flag, replace an empty result */
static inline __attribute__((always_inline)) void clampv(double *l, double *h, double cl, double ch, int *clamped, int *empty) {
    double nl = mx(*l, cl), nh = mn(*h, ch);
    if (nl > *l || nh < *h) *clamped = 1;
    if (nl > nh) { *empty = 1; nl = nh; }
    *l = nl; *h = nh;
}
"""

_EPILOGUE = r"""
/* Returns 0, or 1 (rounding mode not to-nearest), 2 (SSE flush-to-zero or denormals-are-zero on). */
int %(entry)s(long B, const double *const *in_lo, const double *const *in_hi, const long *in_stride,
              double *const *out_lo, double *const *out_hi, unsigned char *clamped, unsigned char *empty)
{
    if (fegetround() != FE_TONEAREST) return 1;
#if defined(__x86_64__) || defined(__i386__)
    if (_mm_getcsr() & 0x8040) return 2;
#endif
    for (long b = 0; b < B; b++) {
        const double *il[%(nin)d], *ih[%(nin)d];
        double *ol[%(nout)d], *oh[%(nout)d];
        for (int i = 0; i < %(n_in)d; i++) {
            il[i] = in_lo[i] + b * in_stride[i];
            ih[i] = in_hi[i] + b * in_stride[i];
        }
%(outs)s
        int cl = 0, em = 0;
        %(main)s(il, ih, ol, oh, &cl, &em);
        clamped[b] = (unsigned char)cl;
        empty[b] = (unsigned char)em;
    }
    return 0;
}
"""


def _lit(x: float) -> str:
    """An exact C literal of a double."""
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return f"({x.hex()})"


class _Emitter:
    """Writes one C function per IntervalFunction (the main one and every chain piece)."""

    def __init__(self) -> None:
        self.parts: list[str] = []
        self.count = 0

    def function(self, F: IntervalFunction) -> str:
        """Emit the per-box function of F (and, first, what it calls); return its name."""
        name = f"box_{self.count}"
        self.count += 1
        chain_fns = {v: self.chain(ch) for v, ch in F.chains.items()}
        lines = [f"static void {name}(const double *const *il, const double *const *ih, "
                 f"double *const *ol, double *const *oh, int *clamped, int *empty)", "{"]
        lines.append("    (void)clamped; (void)empty;")
        if F.n_values:
            decl = ", ".join(f"l{v}, h{v}" for v in range(F.n_values))
            lines.append(f"    double {decl};")
        # structurally empty outputs have no nonzeros to write; nothing else to initialise
        for op, v, args, _dead in F._prog:
            if op == ca.OP_INPUT:
                lines.append(f"    l{v} = il[{args[0]}][{args[1]}]; h{v} = ih[{args[0]}][{args[1]}];")
            elif op == ca.OP_CONST:
                lines.append(f"    l{v} = h{v} = {_lit(args[0])};")
            elif op == ca.OP_OUTPUT:
                a, o, j = args
                lines.append(f"    ol[{o}][{j}] = l{a}; oh[{o}][{j}] = h{a};")
                continue
            elif op == _IF_ELSE:
                c, x, y = args
                lines.append(f"    i_if_else(l{c}, h{c}, l{x}, h{x}, l{y}, h{y}, &l{v}, &h{v});")
            elif op == _POWMUL:
                x, e = args
                lines.append(f"    i_powmul(l{x}, h{x}, l{e}, h{e}, &l{v}, &h{v});")
            elif op in _UNARY:
                a, = args
                lines.append(f"    {_C_NAMES[op]}(l{a}, h{a}, &l{v}, &h{v});")
            elif op in _BINARY:
                a, b = args
                lines.append(f"    {_C_NAMES[op]}(l{a}, h{a}, l{b}, h{b}, &l{v}, &h{v});")
            else:  # pragma: no cover - IntervalFunction refuses these already
                raise NotImplementedError(f"no C interval rule for {op_name(op)}")
            if v in F.clamps:
                cl, ch = F.clamps[v]
                lines.append(f"    clampv(&l{v}, &h{v}, {_lit(float(cl))}, {_lit(float(ch))}, clamped, empty);")
            if v in chain_fns:
                r = F.chains[v].root
                lines.append(f"    {chain_fns[v]}(l{r}, h{r}, &l{v}, &h{v});")
        lines.append("}")
        self.parts.append("\n".join(lines))
        return name

    def chain(self, ch) -> str:
        """Emit ``_Chain.tighten`` for one chain: nat (in *l, *h) intersected with the union over
        the pieces of the monotone (or natural) piece enclosures."""
        pieces = [self.function(P) for P in ch.pieces]
        for P in ch.pieces:
            if P.n_in != 1 or P.sizes_in != [1] or P.n_out != 2 or any(s > 1 for s in P.sizes_out):
                raise ValueError("a chain piece must map one scalar to (f, df/dr)")
        name = f"chain_{self.count}"
        self.count += 1
        edges = [-math.inf, *ch.breaks, math.inf]
        L = [f"static void {name}(double a, double b, double *l, double *h)", "{",
             "    double lo = INFINITY, hi = -INFINITY;"]
        for j, pname in enumerate(pieces):
            # a piece whose output is structurally zero (nnz 0) evaluates to [0, 0]
            L.append(f"""    {{
        double sl = mx(a, {_lit(edges[j])}), sh = mn(b, {_lit(edges[j + 1])});
        if (sl <= sh) {{
            double fl[3] = {{0, 0, 0}}, fh[3] = {{0, 0, 0}}, dl[3] = {{0, 0, 0}}, dh[3] = {{0, 0, 0}};
            const double xs_l[3] = {{sl, sl, sh}}, xs_h[3] = {{sh, sl, sh}};
            int c0 = 0, e0 = 0;
            for (int m = 0; m < 3; m++) {{
                const double *il[1] = {{&xs_l[m]}}, *ih[1] = {{&xs_h[m]}};
                double *ol[2] = {{&fl[m], &dl[m]}}, *oh[2] = {{&fh[m], &dh[m]}};
                {pname}(il, ih, ol, oh, &c0, &e0);
            }}
            int inc = dl[0] >= 0, dec = dh[0] <= 0;
            double pl = inc ? mx(fl[0], fl[1]) : (dec ? mx(fl[0], fl[2]) : fl[0]);
            double ph = inc ? mn(fh[0], fh[2]) : (dec ? mn(fh[0], fh[1]) : fh[0]);
            lo = mn(lo, pl); hi = mx(hi, ph);
        }}
    }}""")
        L += ["    *l = mx(*l, lo); *h = mn(*h, hi);", "}"]
        self.parts.append("\n".join(L))
        return name


def generate_c(F: IntervalFunction) -> str:
    """C source evaluating ``F`` (its program, clamps and chains) over boxes.

    The exported function ``navsym_interval_eval(B, in_lo, in_hi, in_stride, out_lo, out_hi,
    clamped, empty)`` reads input i of box b at ``in_lo[i] + b * in_stride[i]`` and writes output
    o at ``out_lo[o] + b * nnz_out[o]``.

    Example
    -------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> "i_exp" in generate_c(IntervalFunction(ca.Function("f", [x], [ca.exp(x)])))
    True
    """
    em = _Emitter()
    main = em.function(F)
    outs = "\n".join(f"        ol[{o}] = out_lo[{o}] + b * {s}L; oh[{o}] = out_hi[{o}] + b * {s}L;"
                     for o, s in enumerate(F.sizes_out))
    head = f"/* navsym interval evaluator of {F.name!r}: {len(F._prog)} instructions */\n"
    return (head + _PRELUDE % {"librel": _lit(LIB_REL)} + "\n\n".join(em.parts)
            + _EPILOGUE % {"entry": _ENTRY, "nin": max(F.n_in, 1), "nout": max(F.n_out, 1),
                           "n_in": F.n_in, "outs": outs, "main": main})


def compile_c(source: str, cache: str | os.PathLike | None = None, flags: Sequence[str] = CFLAGS
              ) -> tuple[Path, str, bool]:
    """Compile ``source`` into navsym's compile cache (or find it there): (library, key, reused).

    The steps of :func:`navsym.build.compile_library` with its helpers (cache root, compiler and
    its identity, stale-build cleaning, flock on the private build directory, atomic rename,
    library checksum); that function itself takes its flags from ``NAVSYM_CFLAGS``, and this
    code must be compiled with the IEEE-preserving flags above whatever that variable says.

    Raises
    ------
    BuildError
        No usable C compiler, or the compilation failed.
    """
    cc = _build._compiler()
    if shutil.which(cc) is None:
        raise BuildError(f"the C interval backend needs a C compiler: {cc!r} not found "
                         "(set NAVSYM_CC, or use Spec(backend='numpy'))")
    flags = list(flags)
    cc_id = _build._compiler_id(cc)
    key = hashlib.sha256(json.dumps({"kind": "navsym.certify.cinterval", "source": source,
                                     "flags": flags, "cc": cc_id}, sort_keys=True).encode()).hexdigest()
    root = _build.cache_dir(cache)
    root.mkdir(parents=True, exist_ok=True)
    entry = root / ("ci-" + key[:32])
    lib = entry / _build._LIB
    if entry.exists():
        if _build._entry_valid(entry):
            return lib, key, True
        _build._discard(entry)
    _build.clean_stale(root)
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=root))
    held = _build._try_lock(work)
    try:
        _build._compile(source, work, cc, flags)
        meta = {"key": key, "cc": cc_id, "flags": flags, "lib_sha256": _build._sha256_file(work / _build._LIB)}
        (work / _build._META).write_text(json.dumps(meta, indent=1))
        try:
            os.rename(work, entry)
        except OSError:  # another process installed the same content first
            if not _build._entry_valid(entry):
                _build._discard(entry)
                os.rename(work, entry)
    finally:
        _build._release(held)
        if work.exists():
            shutil.rmtree(work, ignore_errors=True)
    return lib, key, False


_P = ctypes.c_void_p


class CIntervalFunction:
    """An :class:`IntervalFunction` evaluated by generated C (same rules, same results).

    Parameters
    ----------
    F : IntervalFunction
        With its clamps already set: they are compiled in (``clamp`` on this object raises).
    cache : path, optional
        Compile cache root (default :func:`navsym.build.cache_dir`).

    Attributes
    ----------
    reused : bool
        True when the library came from the cache without compiling.
    seconds : float
        Generation + compilation (or lookup) + loading time.

    Example
    -------
    >>> import casadi as ca, numpy as np
    >>> x = ca.SX.sym("x", 2)
    >>> F = CIntervalFunction(IntervalFunction(ca.Function("f", [x], [ca.exp(x[0]) * x[1]])))
    >>> lo, hi = F([np.array([[0.0, 1.0]])], [np.array([[1.0, 2.0]])])[0]
    >>> bool(lo[0, 0] <= 1.0 <= 2 * np.e <= hi[0, 0])
    True
    """

    def __init__(self, F: IntervalFunction, cache: str | os.PathLike | None = None):
        if not isinstance(F, IntervalFunction):
            raise TypeError("CIntervalFunction needs an IntervalFunction")
        t0 = time.perf_counter()
        self.F = F
        self.name = F.name
        self.n_in, self.n_out = F.n_in, F.n_out
        self.sizes_in, self.sizes_out = list(F.sizes_in), list(F.sizes_out)
        self.ops_used = set(F.ops_used)
        self.chains = F.chains
        self.n_values = F.n_values
        self.clamps = types.MappingProxyType(dict(F.clamps))  # compiled in: read-only here
        self._cache = cache
        self.source = generate_c(F)
        self._load()
        self.seconds = time.perf_counter() - t0

    def _load(self) -> None:
        lib, self.key, self.reused = compile_c(self.source, self._cache)
        self.path = lib
        self._lib = ctypes.CDLL(str(lib))
        fn = getattr(self._lib, _ENTRY)
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_long, _P, _P, _P, _P, _P, _P, _P]
        self._fn = fn

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        for k in ("_lib", "_fn", "clamps"):
            d.pop(k, None)
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        self.clamps = types.MappingProxyType(dict(self.F.clamps))
        self._load()

    def quadratics(self):
        """:meth:`IntervalFunction.quadratics` of the wrapped function."""
        return self.F.quadratics()

    def clamp(self, value: int, lo: float, hi: float) -> None:
        """Not possible after compilation: clamp the IntervalFunction, then compile it."""
        raise TypeError("CIntervalFunction: the clamps are compiled in; clamp the IntervalFunction first")

    def __call__(self, lo: Sequence[np.ndarray], hi: Sequence[np.ndarray],
                 flags: dict | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Enclose every output over B boxes: as :meth:`IntervalFunction.__call__`."""
        if len(lo) != self.n_in or len(hi) != self.n_in:
            raise ValueError(f"{self.name}: {self.n_in} inputs expected, got {len(lo)} and {len(hi)}")
        ins_lo = [np.atleast_2d(np.asarray(a, dtype=float)) for a in lo]
        ins_hi = [np.atleast_2d(np.asarray(a, dtype=float)) for a in hi]
        B = max(a.shape[0] for a in ins_lo) if ins_lo else 1
        keep = []  # the arrays whose memory C reads: alive until the call returns
        strides = []
        for i, s in enumerate(self.sizes_in):
            pair = []
            for a in (ins_lo[i], ins_hi[i]):
                if a.ndim != 2 or a.shape[1] != s or a.shape[0] not in (1, B):
                    raise ValueError(f"{self.name}: input {i} has shape {a.shape}, expected ({B}, {s}) or ({s},)")
                pair.append(np.ascontiguousarray(a))
            if pair[0].shape[0] != pair[1].shape[0]:
                pair = [np.ascontiguousarray(np.broadcast_to(a, (B, s))) for a in pair]
            strides.append(0 if pair[0].shape[0] == 1 else s)
            keep.append(pair)
        out_lo = [np.empty((B, s)) for s in self.sizes_out]
        out_hi = [np.empty((B, s)) for s in self.sizes_out]
        clamped = np.zeros(B, np.uint8)
        empty = np.zeros(B, np.uint8)
        if B > 0:
            n = max(self.n_in, 1)
            m = max(self.n_out, 1)
            il = (_P * n)(*[p[0].ctypes.data for p in keep])
            ih = (_P * n)(*[p[1].ctypes.data for p in keep])
            st = (ctypes.c_long * n)(*strides)
            ol = (_P * m)(*[a.ctypes.data for a in out_lo])
            oh = (_P * m)(*[a.ctypes.data for a in out_hi])
            rc = self._fn(B, ctypes.addressof(il), ctypes.addressof(ih), ctypes.addressof(st),
                          ctypes.addressof(ol), ctypes.addressof(oh), clamped.ctypes.data, empty.ctypes.data)
            if rc == 1:
                raise ArithmeticError("interval evaluation needs round-to-nearest (fegetround() changed)")
            if rc == 2:
                raise ArithmeticError("interval evaluation needs gradual underflow (the SSE flush-to-zero "
                                      "or denormals-are-zero mode is on, e.g. a -ffast-math library was loaded)")
        if flags is not None:
            flags["clamped"] = clamped.view(bool)
            flags["empty"] = empty.view(bool)
        return list(zip(out_lo, out_hi))
