"""Generated C for :class:`~navsym.certify.interval.IntervalFunction`: the same interval rules, one
loop over boxes in C, several boxes per vector instruction.

:class:`CIntervalFunction` takes an :class:`IntervalFunction` (after its clamps are set), writes C
source that evaluates its SSA program (``F._prog``) with exactly the rules of
:mod:`navsym.certify.interval` (``i_add``, ``i_mul``, ... the fused ``if_else`` and ``x * x^e``,
the clamps with their ``clamped``/``empty`` flags and the replacement of an empty intersection by
[hi, hi], and the monotone univariate chains of ``_Chain.tighten``, one C function per piece,
evaluated on the piece's interval and at its two ends), compiles it once into navsym's compile
cache and calls it through ctypes (one call per batch; ctypes releases the GIL).  It is a drop-in
replacement: same call signature, same outputs, same ``flags``.  The boxes go through the program
W at a time (GCC vector extensions, one lane per box: W = 8 with AVX-512F, 4 with AVX2, else 2;
:func:`target`), every rule written branch-free with lane selects.

Soundness (the same argument as the numpy module)
-------------------------------------------------
* Every bound of ``+ - * / sqrt`` is the round-to-nearest IEEE 754 result moved outward by
  ``|x| 2^-51 + 2^-1074`` (at least one ulp; :func:`navsym.certify.interval.down`).  The C is compiled
  with ``-fno-fast-math -ffp-contract=off`` (no reassociation, no FMA contraction, NaN and infinity
  semantics kept) and the source refuses to compile under ``__FAST_MATH__`` or with
  ``FLT_EVAL_METHOD != 0`` (x87 double rounding).  Round-to-nearest is assumed as in numpy; every
  call checks it (``fegetround``) and, on x86, that the SSE flush-to-zero / denormals-are-zero
  modes are off (either would void the 2^-1074 absolute term); otherwise it raises.
* ``exp`` and ``log`` are glibc's libm (scalar, per lane): the glibc manual's table "Known Maximum
  Errors in Math Functions" lists errors of at most a few ulp for them (1 ulp for exp and log on
  x86_64); the relative widening ``LIB_REL = 2^-40`` (about 4000 ulp) covers that with a wide
  margin, exactly as it covers numpy's SIMD kernels.  The C bounds differ from numpy's only where
  the two libraries round exp/log differently in the last bits.
* NaN and infinity conventions are those of the numpy rules' general branches (numpy's batch-wide
  fast paths are optimisations with the same results, except the division fast path, which also
  clips a lower end at 0: the C applies that clip box by box, numpy only when the whole batch
  qualifies, so the two can differ there by a subnormal, both sound).  Interval values never hold
  NaN (the inputs are checked), so plain min/max are np.minimum/np.maximum there.

Compiler flags
--------------
``-O2 -fno-fast-math -ffp-contract=off -fno-math-errno`` (+ the vector unit's flag, + with gcc
``-fdisable-rtl-combine``).  Measured with gcc 12.2 on this machine class (2 shared cores, load
about 6, ``benchmarks/bench_cinterval.py --compile-times``, 2026-12-15) on triangle_complete's
``cert_box`` (390 instructions, 16 chains): -O1 compiles in 2.4 s and evaluates 106k boxes/s,
-O2 in 2.8 s and 318k boxes/s (-O1 keeps the vector values in memory), so -O2.  The program is cut into functions
of :data:`SEGMENT` instructions (one ~1000-instruction function took gcc 27 s) and gcc's RTL
combiner is disabled (half of the remaining compile time, no measurable run-time gain).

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
import threading
import time
import types
import warnings
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from .. import build as _build
from ..errors import BuildError
from .interval import _BINARY, _IF_ELSE, _POWMUL, _UNARY, LIB_ABS, LIB_REL, IntervalFunction, op_name

__all__ = ["CIntervalFunction", "generate_c", "CFLAGS", "compile_c", "compile_flags", "target"]

#: Flags of the generated interval code (see the module docstring for the choice of -O2), before the
#: vector-unit flag of :func:`target`.
CFLAGS = ["-O2", "-fno-fast-math", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared"]


def target() -> tuple[int, list[str]]:
    """(boxes per vector, compiler flags) for this machine's vector unit: 8 with AVX-512F, 4 with
    AVX2, else 2 (SSE2, the x86-64 baseline, or whatever the compiler makes of 16-byte vectors).

    Part of the cache key (through the flags): a worker on another CPU compiles its own library.
    """
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("flags"):
                    fl = set(line.split(":", 1)[1].split())
                    if "avx512f" in fl:
                        return 8, ["-mavx512f"]
                    if "avx2" in fl:
                        return 4, ["-mavx2"]
                    break
    except OSError:
        pass
    return 2, []

_ENTRY = "navsym_interval_eval"

_C_NAMES = {
    ca.OP_ADD: "i_add", ca.OP_SUB: "i_sub", ca.OP_MUL: "i_mul", ca.OP_DIV: "i_div", ca.OP_POW: "i_pow",
    ca.OP_LT: "i_lt", ca.OP_LE: "i_le", ca.OP_EQ: "i_eq", ca.OP_NE: "i_ne", ca.OP_AND: "i_and",
    ca.OP_OR: "i_or", ca.OP_IF_ELSE_ZERO: "i_if_else_zero", ca.OP_FMIN: "i_fmin", ca.OP_FMAX: "i_fmax",
    ca.OP_NEG: "i_neg", ca.OP_SQ: "i_sq", ca.OP_TWICE: "i_twice", ca.OP_SQRT: "i_sqrt", ca.OP_EXP: "i_exp",
    ca.OP_LOG: "i_log", ca.OP_INV: "i_inv", ca.OP_NOT: "i_not", ca.OP_FABS: "i_fabs",
}
assert set(_C_NAMES) == set(_BINARY) | set(_UNARY)

# The rules, W boxes at a time (GCC vector extensions: one lane per box).  Each mirrors the numpy
# function of the same name in navsym/certify/interval.py, its general branch, exactly.  Interval
# values never hold NaN (inputs are checked, and every rule maps NaN-free intervals to NaN-free
# intervals), so mn/mx are plain min/max there; fmn/fmx are np.fmin/np.fmax (NaN ignoring) for
# the products and quotients, which can be NaN (0 * inf, inf / inf).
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

#define W %(w)d
typedef double V __attribute__((vector_size(8 * W)));
typedef long long M __attribute__((vector_size(8 * W)));
#define RULE static inline __attribute__((always_inline))
#define splat(c) %(splat)s
RULE V sel(M m, V a, V b) { return (V)((m & (M)a) | (~m & (M)b)); }
RULE V vabs(V x) { return (V)((M)x & ~(M)splat(-0.0)); }
RULE V mn(V a, V b) { return sel(a < b, a, b); }
RULE V mx(V a, V b) { return sel(a > b, a, b); }
RULE V fmn(V a, V b) { return sel((a < b) | (b != b), a, b); }
RULE V fmx(V a, V b) { return sel((a > b) | (b != b), a, b); }
RULE int any(M m) { return (%(any)s) != 0; }
RULE V vsqrt(V x) { return (V){%(sqrt)s}; }
RULE V vexp(V x) { return (V){%(exp)s}; }
RULE V vlog(V x) { return (V){%(log)s}; }
#define ZERO splat(0.0)
#define ONE splat(1.0)
#define PINF splat(INFINITY)
#define NINF splat(-INFINITY)

/* interval.down / interval.up: x moved outward by |x| 2^-51 + 2^-1074; +inf -> DBL_MAX, NaN -> -inf */
RULE V dn(V x) {
    V r = x - (vabs(x) * splat(0x1p-51) + splat(0x1p-1074));
    return sel(r != r, sel(x == PINF, splat(DBL_MAX), NINF), r);
}
RULE V upr(V x) {
    V r = x + (vabs(x) * splat(0x1p-51) + splat(0x1p-1074));
    return sel(r != r, sel(x == NINF, splat(-DBL_MAX), PINF), r);
}
/* interval._lib_down / _lib_up: libm results, relative widening LIB_REL first */
RULE V lib_dn(V x) { V y = dn(x - (vabs(x) * splat(%(librel)s) + splat(%(libabs)s))); return sel(y != y, NINF, y); }
RULE V lib_up(V x) { V y = upr(x + (vabs(x) * splat(%(librel)s) + splat(%(libabs)s))); return sel(y != y, PINF, y); }

RULE void i_add(V al, V ah, V bl, V bh, V *l, V *h) {
    V lo = al + bl, hi = ah + bh;
    *l = sel(lo != lo, NINF, dn(lo));  /* -inf + inf: unbounded on that side */
    *h = sel(hi != hi, PINF, upr(hi));
}
RULE void i_neg(V al, V ah, V *l, V *h) { *l = -ah; *h = -al; }
RULE void i_sub(V al, V ah, V bl, V bh, V *l, V *h) { i_add(al, ah, -bh, -bl, l, h); }
/* _mul_general (numpy's sign fast path gives the same two products where it applies) */
RULE void i_mul(V al, V ah, V bl, V bh, V *l, V *h) {
    V p1 = al * bl, p2 = al * bh, p3 = ah * bl, p4 = ah * bh;
    V lo = fmn(fmn(p1, p2), fmn(p3, p4)), hi = fmx(fmx(p1, p2), fmx(p3, p4));
    *l = dn(sel(lo != lo, NINF, lo));  /* all four 0 * inf */
    *h = upr(sel(hi != hi, PINF, hi));
}
RULE void i_sq(V al, V ah, V *l, V *h) {
    V m = mx(mx(al, -ah), ZERO), M_ = mx(-al, ah);
    *l = mx(dn(m * m), ZERO); *h = upr(M_ * M_);
}
RULE void i_twice(V al, V ah, V *l, V *h) { *l = al * splat(2.0); *h = ah * splat(2.0); }
/* i_div: _div_general, and where numpy's fast path applies (a_lo >= 0, b_lo > 0, its two
   quotients a_lo / b_hi, a_hi / b_lo not NaN) the same bounds with the lower end clipped at 0 */
RULE void i_div(V al, V ah, V bl, V bh, V *l, V *h) {
    V q1 = al / bl, q2 = al / bh, q3 = ah / bl, q4 = ah / bh;
    V lo = fmn(fmn(q1, q2), fmn(q3, q4)), hi = fmx(fmx(q1, q2), fmx(q3, q4));
    M zin = (bl <= ZERO) & (bh >= ZERO);
    V L = sel(zin | (lo != lo), NINF, dn(lo));
    V H = sel(zin | (hi != hi), PINF, upr(hi));
    M fast = (bl > ZERO) & (al >= ZERO) & (q2 == q2) & (q3 == q3);
    *l = sel(fast, mx(L, ZERO), L); *h = H;
}
RULE void i_inv(V al, V ah, V *l, V *h) { i_div(ONE, ONE, al, ah, l, h); }
RULE void i_sqrt(V al, V ah, V *l, V *h) {
    *l = mx(dn(vsqrt(mx(al, ZERO))), ZERO); *h = upr(vsqrt(mx(ah, ZERO)));
}
RULE void i_exp(V al, V ah, V *l, V *h) { *l = mx(lib_dn(vexp(al)), ZERO); *h = lib_up(vexp(ah)); }
RULE void i_log(V al, V ah, V *l, V *h) { *l = lib_dn(vlog(mx(al, ZERO))); *h = lib_up(vlog(mx(ah, ZERO))); }
RULE void i_pow(V al, V ah, V bl, V bh, V *l, V *h) {
    V xl = mx(al, ZERO), xh = mx(ah, ZERO), gl, gh, ml, mh, lo, hi;
    M pos = xl > ZERO, at0 = ~pos;
    i_log(sel(pos, xl, splat(DBL_MIN)), mx(xh, splat(DBL_MIN)), &gl, &gh);
    i_mul(bl, bh, gl, gh, &ml, &mh);
    i_exp(ml, mh, &lo, &hi);
    /* 0 in the interval: the limits of x^y at 0 */
    lo = sel(at0 & (bh > ZERO), ZERO, lo);
    lo = sel(at0 & (bl <= ZERO) & (bh >= ZERO), mn(lo, ZERO), lo);
    hi = sel(at0 & (bl < ZERO), PINF, hi);
    hi = sel(at0 & (bl <= ZERO), mx(hi, ONE), hi);
    *l = lo; *h = hi;
}
RULE void i_powmul(V xl, V xh, V el, V eh, V *l, V *h) {
    V fl, fh;
    i_add(el, eh, ONE, ONE, &fl, &fh);
    i_pow(xl, xh, fl, fh, l, h);
}
RULE void i_fabs(V al, V ah, V *l, V *h) {
    M straddle = (al < ZERO) & (ah > ZERO);
    V la = vabs(al), ha = vabs(ah);
    *l = sel(straddle, ZERO, mn(la, ha)); *h = mx(la, ha);
}
RULE void i_fmin(V al, V ah, V bl, V bh, V *l, V *h) { *l = mn(al, bl); *h = mn(ah, bh); }
RULE void i_fmax(V al, V ah, V bl, V bh, V *l, V *h) { *l = mx(al, bl); *h = mx(ah, bh); }
RULE void cbool(M t, M f, V *l, V *h) { *l = sel(t, ONE, ZERO); *h = sel(f, ZERO, ONE); }
RULE void i_lt(V al, V ah, V bl, V bh, V *l, V *h) { cbool(ah < bl, al >= bh, l, h); }
RULE void i_le(V al, V ah, V bl, V bh, V *l, V *h) { cbool(ah <= bl, al > bh, l, h); }
RULE void i_eq(V al, V ah, V bl, V bh, V *l, V *h) {
    cbool((al == ah) & (bl == bh) & (al == bl), (ah < bl) | (al > bh), l, h);
}
RULE void i_ne(V al, V ah, V bl, V bh, V *l, V *h) {
    V el, eh;
    i_eq(al, ah, bl, bh, &el, &eh);
    *l = ONE - eh; *h = ONE - el;
}
/* truth values: "true on the whole box" only when 0 is excluded, "false" only for exactly {0} */
RULE M nz_all(V l, V h) { return (l > ZERO) | (h < ZERO); }
RULE M z_all(V l, V h) { return (l == ZERO) & (h == ZERO); }
RULE void i_not(V al, V ah, V *l, V *h) { cbool(z_all(al, ah), nz_all(al, ah), l, h); }
RULE void i_and(V al, V ah, V bl, V bh, V *l, V *h) {
    cbool(nz_all(al, ah) & nz_all(bl, bh), z_all(al, ah) | z_all(bl, bh), l, h);
}
RULE void i_or(V al, V ah, V bl, V bh, V *l, V *h) {
    cbool(nz_all(al, ah) | nz_all(bl, bh), z_all(al, ah) & z_all(bl, bh), l, h);
}
RULE void i_if_else_zero(V cl, V ch, V xl, V xh, V *l, V *h) {
    M t = nz_all(cl, ch), f = z_all(cl, ch);
    *l = sel(t, xl, sel(f, ZERO, mn(xl, ZERO)));
    *h = sel(t, xh, sel(f, ZERO, mx(xh, ZERO)));
}
RULE void i_if_else(V cl, V ch, V xl, V xh, V yl, V yh, V *l, V *h) {
    M t = nz_all(cl, ch), f = z_all(cl, ch);
    *l = sel(t, xl, sel(f, yl, mn(xl, yl)));
    *h = sel(t, xh, sel(f, yh, mx(xh, yh)));
}
/* a clamp of IntervalFunction.__call__: intersect, flag, replace an empty result by [hi, hi] */
RULE void clampv(V *l, V *h, double cl, double ch, M *clamped, M *empty) {
    V nl = mx(*l, splat(cl)), nh = mn(*h, splat(ch));
    M em = nl > nh;
    *clamped |= (nl > *l) | (nh < *h);
    *empty |= em;
    *l = sel(em, nh, nl); *h = nh;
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
    for (long b0 = 0; b0 < B; b0 += W) {
        V il[%(nin)d], ih[%(nin)d], ol[%(nout)d], oh[%(nout)d];
        long box[W];
        for (int q = 0; q < W; q++) box[q] = b0 + q < B ? b0 + q : B - 1;  /* pad with the last box */
%(gather)s
        M cl = {0}, em = {0};
        %(main)s(il, ih, ol, oh, &cl, &em);
        for (int q = 0; q < W && b0 + q < B; q++) {
            long b = b0 + q;
%(scatter)s
            clamped[b] = cl[q] != 0;
            empty[b] = em[q] != 0;
        }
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


def _offsets(sizes: Sequence[int]) -> list[int]:
    return [sum(sizes[:i]) for i in range(len(sizes))]


#: Instructions per generated C function (see :meth:`_Emitter.function`).
SEGMENT = 48


# _Chain._subdivided: where the derivative enclosure on the piece has no sign (finite, non-point
# root interval), the union over m equal parts [pts_q, pts_q+1] (shared endpoints, made monotone
# inside [sl, sh] as numpy does), each by its endpoint values where its own derivative has a sign
_SUBDIVIDE = """
            M rest = ok & ~(inc | dec) & (vabs(sl) < PINF) & (vabs(sh) < PINF) & (sl < sh);
            if (any(rest)) {{
                V pts[{m} + 1], el[{m} + 1], eh[{m} + 1], wd = sh - sl, ql = PINF, qh = NINF;
                for (int k = 0; k <= {m}; k++) pts[k] = sl + wd * splat((double)k / (double){m});
                pts[0] = sl; pts[{m}] = sh;
                for (int k = 0; k <= {m}; k++) pts[k] = mn(pts[k], sh);
                for (int k = 1; k <= {m}; k++) pts[k] = mx(pts[k], pts[k - 1]);
                for (int k = 0; k <= {m}; k++) {{
                    V o_l[2], o_h[2];
                    {piece}(&pts[k], &pts[k], o_l, o_h, &c0, &e0);
                    el[k] = o_l[0]; eh[k] = o_h[0];
                }}
                for (int q = 0; q < {m}; q++) {{
                    V o_l[2], o_h[2];
                    {piece}(&pts[q], &pts[q + 1], o_l, o_h, &c0, &e0);
                    M i2 = o_l[1] >= ZERO, d2 = o_h[1] <= ZERO;
                    ql = mn(ql, sel(i2, mx(o_l[0], el[q]), sel(d2, mx(o_l[0], el[q + 1]), o_l[0])));
                    qh = mx(qh, sel(i2, mn(o_h[0], eh[q + 1]), sel(d2, mn(o_h[0], eh[q]), o_h[0])));
                }}
                pl = sel(rest, mx(pl, ql), pl); ph = sel(rest, mn(ph, qh), ph);
            }}"""


class _Emitter:
    """Writes one C function per IntervalFunction (the main one and every chain piece), each on
    W boxes at once; inputs and outputs are flat arrays of vectors (input i, nonzero j at
    offset_i + j)."""

    def __init__(self) -> None:
        self.parts: list[str] = []
        self.count = 0

    def function(self, F: IntervalFunction) -> str:
        """Emit the function of F (and, first, the chain functions it calls); return its name.

        The values live in two arrays of vectors, L and H; the program is cut into segments of
        :data:`SEGMENT` instructions, each a function of its own: gcc's time on one function grows
        much faster than linearly with its size (tens of seconds for one ~1000-instruction body),
        and a segment's loads and stores are cheap next to its rules."""
        name = f"box_{self.count}"
        self.count += 1
        chain_fns = {v: self.chain(ch) for v, ch in F.chains.items()}
        oin, oout = _offsets(F.sizes_in), _offsets(F.sizes_out)
        body: list[str] = []
        for o, s in enumerate(F.sizes_out):  # a structurally zero output (nnz 0) is [0, 0]
            if s == 0:
                body.append(f"    ol[{oout[o]}] = oh[{oout[o]}] = ZERO;")
        for op, v, args, _dead in F._prog:
            line = ""
            if op == ca.OP_INPUT:
                k = oin[args[0]] + args[1]
                line = f"    L[{v}] = il[{k}]; H[{v}] = ih[{k}];"
            elif op == ca.OP_CONST:
                line = f"    L[{v}] = H[{v}] = splat({_lit(args[0])});"
            elif op == ca.OP_OUTPUT:
                a, o, j = args
                body.append(f"    ol[{oout[o] + j}] = L[{a}]; oh[{oout[o] + j}] = H[{a}];")
                continue
            elif op == _IF_ELSE:
                c, x, y = args
                line = f"    i_if_else(L[{c}], H[{c}], L[{x}], H[{x}], L[{y}], H[{y}], &L[{v}], &H[{v}]);"
            elif op == _POWMUL:
                x, e = args
                line = f"    i_powmul(L[{x}], H[{x}], L[{e}], H[{e}], &L[{v}], &H[{v}]);"
            elif op in _UNARY:
                a, = args
                line = f"    {_C_NAMES[op]}(L[{a}], H[{a}], &L[{v}], &H[{v}]);"
            elif op in _BINARY:
                a, b = args
                line = f"    {_C_NAMES[op]}(L[{a}], H[{a}], L[{b}], H[{b}], &L[{v}], &H[{v}]);"
            else:  # pragma: no cover - IntervalFunction refuses these already
                raise NotImplementedError(f"no C interval rule for {op_name(op)}")
            if v in F.clamps:
                cl, ch = F.clamps[v]
                line += f"\n    clampv(&L[{v}], &H[{v}], {_lit(float(cl))}, {_lit(float(ch))}, clamped, empty);"
            if v in chain_fns:
                r = F.chains[v].root
                line += f"\n    {chain_fns[v]}(L[{r}], H[{r}], &L[{v}], &H[{v}]);"
            body.append(line)
        args_decl = ("V *restrict L, V *restrict H, const V *restrict il, const V *restrict ih, "
                     "V *restrict ol, V *restrict oh, M *restrict clamped, M *restrict empty")
        segs = []
        for i in range(0, max(len(body), 1), SEGMENT):
            seg = f"{name}_s{i // SEGMENT}"
            segs.append(seg)
            self.parts.append("\n".join(
                [f"static __attribute__((noinline)) void {seg}({args_decl})", "{",
                 "    (void)L; (void)H; (void)il; (void)ih; (void)ol; (void)oh; (void)clamped; (void)empty;",
                 *body[i:i + SEGMENT], "}"]))
        calls = "\n".join(f"    {seg}(L, H, il, ih, ol, oh, clamped, empty);" for seg in segs)
        self.parts.append(
            f"static void {name}(const V *il, const V *ih, V *ol, V *oh, M *clamped, M *empty)\n{{\n"
            f"    V L[{max(F.n_values, 1)}], H[{max(F.n_values, 1)}];\n{calls}\n}}")
        return name

    def chain(self, ch) -> str:
        """Emit ``_Chain.tighten`` for one chain: the natural enclosure (in *l, *h) intersected with
        the union over the pieces of their monotone (or natural) enclosures."""
        for P in ch.pieces:
            if P.n_in != 1 or P.sizes_in != [1] or P.n_out != 2 or any(s > 1 for s in P.sizes_out):
                raise ValueError("a chain piece must map one scalar to (f, df/dr)")
        pieces = [self.function(P) for P in ch.pieces]
        name = f"chain_{self.count}"
        self.count += 1
        edges = [-math.inf, *ch.breaks, math.inf]
        L = [f"static void {name}(V a, V b, V *l, V *h)", "{", "    V lo = PINF, hi = NINF;"]
        m = int(getattr(ch, "subdivide", 1))
        for j, pname in enumerate(pieces):
            sub = "" if m <= 1 else _SUBDIVIDE.format(m=m, piece=pname)
            # lanes where the piece misses the root's interval compute garbage that is discarded
            L.append(f"""    {{
        V sl = mx(a, splat({_lit(edges[j])})), sh = mn(b, splat({_lit(edges[j + 1])}));
        M ok = sl <= sh;
        if (any(ok)) {{
            V xl[3] = {{sl, sl, sh}}, xh[3] = {{sh, sl, sh}}, fl[3][2], fh[3][2];
            M c0 = {{0}}, e0 = {{0}};
            for (int m = 0; m < 3; m++) {pname}(&xl[m], &xh[m], fl[m], fh[m], &c0, &e0);
            M inc = fl[0][1] >= ZERO, dec = fh[0][1] <= ZERO;
            V pl = sel(inc, mx(fl[0][0], fl[1][0]), sel(dec, mx(fl[0][0], fl[2][0]), fl[0][0]));
            V ph = sel(inc, mn(fh[0][0], fh[2][0]), sel(dec, mn(fh[0][0], fh[1][0]), fh[0][0]));{sub}
            lo = sel(ok, mn(lo, pl), lo); hi = sel(ok, mx(hi, ph), hi);
        }}
    }}""")
        L += ["    *l = mx(*l, lo); *h = mn(*h, hi);", "}"]
        self.parts.append("\n".join(L))
        return name


def generate_c(F: IntervalFunction, lanes: int | None = None) -> str:
    """C source evaluating ``F`` (its program, clamps and chains) over boxes, ``lanes`` at a time.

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
    oin, oout = _offsets(F.sizes_in), _offsets(F.sizes_out)
    gather = "\n".join(
        f"        for (int q = 0; q < W; q++) for (int j = 0; j < {s}; j++) {{\n"
        f"            il[{oin[i]} + j][q] = in_lo[{i}][box[q] * in_stride[{i}] + j];\n"
        f"            ih[{oin[i]} + j][q] = in_hi[{i}][box[q] * in_stride[{i}] + j];\n        }}"
        for i, s in enumerate(F.sizes_in) if s)
    scatter = "\n".join(
        f"            for (int j = 0; j < {s}; j++) {{\n"
        f"                out_lo[{o}][b * {s} + j] = ol[{oout[o]} + j][q];\n"
        f"                out_hi[{o}][b * {s} + j] = oh[{oout[o]} + j][q];\n            }}"
        for o, s in enumerate(F.sizes_out) if s)
    head = f"/* navsym interval evaluator of {F.name!r}: {len(F._prog)} instructions */\n"
    W = target()[0] if lanes is None else int(lanes)
    lane = {"splat": "((V){" + ", ".join(["(c)"] * W) + "})", "any": " | ".join(f"m[{j}]" for j in range(W)),
            **{fn: ", ".join(f"{fn}(x[{j}])" for j in range(W)) for fn in ("sqrt", "exp", "log")}}
    return (head + _PRELUDE % {"librel": _lit(LIB_REL), "libabs": _lit(LIB_ABS), "w": W, **lane} + "\n\n".join(em.parts)
            + _EPILOGUE % {"entry": _ENTRY, "nin": max(sum(F.sizes_in), 1), "nout": max(sum(F.sizes_out), 1),
                           "gather": gather, "scatter": scatter, "main": main})


def compile_flags() -> list[str]:
    """The flags :func:`compile_c` uses: :data:`CFLAGS`, the vector unit's (:func:`target`) and, with
    gcc, ``-fdisable-rtl-combine`` (gcc's RTL combiner spends half of the compile time on the vector
    selects of this code and gains nothing measurable at run time; a peephole pass, semantics
    unchanged)."""
    flags = CFLAGS + target()[1]
    if "clang" not in _build._compiler_id(_build._compiler()).lower():
        flags.append("-fdisable-rtl-combine")
    return flags


def compile_c(source: str, cache: str | os.PathLike | None = None, flags: Sequence[str] | None = None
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
    cc_id = _build._compiler_id(cc)
    flags = compile_flags() if flags is None else list(flags)
    key = hashlib.sha256(json.dumps({"kind": "navsym.certify.cinterval", "source": source,
                                     "flags": flags, "cc": cc_id}, sort_keys=True).encode()).hexdigest()
    root = _build.cache_dir(cache)
    root.mkdir(parents=True, exist_ok=True)
    entry = root / ("ci-" + key[:32])
    lib = entry / _build._LIB
    if entry.exists():
        if _build._entry_valid(entry, key, source):
            return lib, key, True
        _build._discard(entry)
    with _build.staged_entry(root) as work:
        _build._compile(source, work, cc, flags)
        _build.install_entry(work, entry, {"key": key, "cc": cc_id, "flags": flags,
                                           "lib_sha256": _build._sha256_file(work / _build._LIB)}, source)
    return lib, key, False


_P = ctypes.c_void_p
_WARNED: list[str] = []


def _warn_once(reason: str) -> None:
    if not _WARNED:
        _WARNED.append(reason)
        warnings.warn(f"the C interval backend is unavailable ({reason}); evaluating with numpy",
                      RuntimeWarning, stacklevel=4)


class CIntervalFunction:
    """An :class:`IntervalFunction` evaluated by generated C (same rules, same results).

    Parameters
    ----------
    F : IntervalFunction
        With its clamps already set: they are compiled in (``clamp`` on this object raises).
    cache : path, optional
        Compile cache root (default :func:`navsym.build.cache_dir`).
    lanes : int, optional
        Boxes per vector (default :func:`target`: the machine's vector width).
    lazy : bool
        Compile at the first call instead of now.
    fallback : bool
        If no C compiler works: warn once (``RuntimeWarning``) and evaluate with ``F`` (numpy)
        instead of raising :class:`~navsym.errors.BuildError`.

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

    def __init__(self, F: IntervalFunction, cache: str | os.PathLike | None = None, lanes: int | None = None,
                 lazy: bool = False, fallback: bool = False):
        if not isinstance(F, IntervalFunction):
            raise TypeError("CIntervalFunction needs an IntervalFunction")
        self.F = F
        self.name = F.name
        self.n_in, self.n_out = F.n_in, F.n_out
        self.sizes_in, self.sizes_out = list(F.sizes_in), list(F.sizes_out)
        self.ops_used = set(F.ops_used)
        self.chains = F.chains
        self.n_values = F.n_values
        self.clamps = types.MappingProxyType(dict(F.clamps))  # compiled in: read-only here
        self._cache = cache
        self.lanes = target()[0] if lanes is None else int(lanes)
        self.fallback = fallback
        self.numpy = False  # True after a failed build with fallback: F evaluates
        self._fn = None
        self._lock = threading.Lock()
        if not lazy:
            self._ensure()

    def _ensure(self) -> None:
        """Generate, compile (or find in the cache) and load the library, once."""
        with self._lock:
            if self._fn is not None or self.numpy:
                return
            t0 = time.perf_counter()
            self.source = generate_c(self.F, self.lanes)
            try:
                lib, self.key, self.reused = compile_c(self.source, self._cache)
            except BuildError as exc:
                if not self.fallback:
                    raise
                _warn_once(str(exc).splitlines()[0])
                self.numpy = True
                return
            self.path = lib
            self._lib = ctypes.CDLL(str(lib))
            fn = getattr(self._lib, _ENTRY)
            fn.restype = ctypes.c_int
            fn.argtypes = [ctypes.c_long, _P, _P, _P, _P, _P, _P, _P]
            self._fn = fn
            self.seconds = time.perf_counter() - t0

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        for k in ("_lib", "_fn", "clamps", "_lock"):
            d.pop(k, None)
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        self.clamps = types.MappingProxyType(dict(self.F.clamps))
        self._lock = threading.Lock()
        self._fn = None
        if not self.numpy:
            self._ensure()

    def quadratics(self):
        """:meth:`IntervalFunction.quadratics` of the wrapped function."""
        return self.F.quadratics()

    def clamp(self, value: int, lo: float, hi: float) -> None:
        """Not possible after compilation: clamp the IntervalFunction, then compile it."""
        raise TypeError("CIntervalFunction: the clamps are compiled in; clamp the IntervalFunction first")

    def __call__(self, lo: Sequence[np.ndarray], hi: Sequence[np.ndarray],
                 flags: dict | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
        """Enclose every output over B boxes: as :meth:`IntervalFunction.__call__`."""
        if self._fn is None:
            self._ensure()
            if self.numpy:
                return self.F(lo, hi, flags)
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
                if np.isnan(a).any():  # the C rules rely on NaN-free intervals
                    raise ValueError(f"{self.name}: input {i} holds NaN bounds")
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
