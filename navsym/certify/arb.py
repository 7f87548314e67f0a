"""Independent re-check of certificates and witnesses in arb ball arithmetic (python-flint).

This module is the deliberate *second* implementation of navsym's mathematics: it evaluates
the definitions of ``docs/maths.md`` (the paper's equations (2)-(12)) directly in arb ball
arithmetic and shares no code with the CasADi model, the potentials, the bounds or the
certifier (it imports none of them; scenario data come from :class:`navsym.scenario.Scenario`).

What is evaluated, for a box of configurations and an interval of k (as t = 1/k):

* edge labels gamma_ij = ||q_i - q_j - c_ij||^2, gamma_d (3), gamma_di (8) and their gradients
  grad_i gamma_d = grad_i gamma_di = sum over the edges at i of +-2 (q_i - q_j - c_ij);
* the proximity function in the paper's printed form beta(r) = 1 - lambda z^2 / (z^2 + 1),
  z = r^2 - d^2, for r < d, else 1, and its slope dbeta/dz = -2 lambda z / (z^2 + 1)^2; where a
  ball of r^2 straddles d^2 the enclosure is the union of both branches; for the workspace
  boundary r = R - ||q_i|| and beta_i0 = 0 on or beyond the boundary (r <= 0);
* beta (every unordered agent pair once, every agent-obstacle pair, every boundary term),
  beta_i (the factors involving i) and grad_i beta, grad_i beta_i by the product rule over
  the factors;
* grad_i phi   = e^{-beta^t}   [grad_i gamma_d  - gamma_d  t beta^{t-1}   grad_i beta]   (12)
  grad_i phi_i = e^{-beta_i^t} [grad_i gamma_di - gamma_di t beta_i^{t-1} grad_i beta_i] (10)
  P_i = <grad_i phi, grad_i phi_i>, S = sum_i P_i.

A box whose beta or beta_i ball is not bounded away from 0 (contact, where beta^{t-1} is
unbounded for k > 1) is reported as "cannot enclose": the enclosure is [-inf, inf].

Public API
----------
enclose(scenario, coordinates, lo, hi, k_lo, k_hi, statement="S")   rigorous float bounds
evaluate(scenario, coordinates, lo, hi, k_lo, k_hi)                 every quantity, as arb balls
verify_witness(scenario, region, q, k, statement="S")              -> WitnessCheck
recheck_certificate(path, executor=None, max_subdivision=10)        -> RecheckResult

Example
-------
>>> from navsym import load_scenario
>>> sc = load_scenario("triangle_complete")
>>> q = sc.positions.reshape(-1)
>>> lo, hi = enclose(sc, "absolute", q, q, 2.0, 2.0)
>>> bool(lo <= hi)
True
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
from flint import arb, ctx, fmpq, fmpq_mat

from ..errors import ParameterError
from ..scenario import Scenario
from . import statement as _statement

__all__ = ["enclose", "evaluate", "ArbValues", "verify_witness", "WitnessCheck",
           "recheck_certificate", "RecheckResult", "PRECISION", "DEFAULT_MAX_SUBDIVISION"]

#: Working precision of every arb evaluation, in bits (inputs are doubles, read exactly).
PRECISION = 128

#: Default bound on the depth of the bisection of a rule-0 leaf whose natural enclosure is
#: too wide (at most 2**depth sub-boxes per leaf).
DEFAULT_MAX_SUBDIVISION = 10

FORMAT = "navsym.certificate/1"

# At most this many failure lines are kept in a RecheckResult (all are counted).
_MAX_FAILURE_LINES = 10


#: Rule 3 leaves may be bisected this many levels beyond ``max_subdivision``: in absolute coordinates the
#: interval walk closes formation boxes that cross the workspace boundary, where arb's enclosure of the
#: boundary factor needs smaller sub-boxes (measured on two-agent certificates with an obstacle: at k = 100,
#: 38 rule-3 leaves unproved at depth 10, none at 14; at k = 600, 4 unproved at 14, none at 18; the
#: re-check time grew by 20 %).  Every 4 levels the inequality is tried at the centre, so a false leaf
#: is rejected early.
RULE3_EXTRA_DEPTH = 8


class _CannotEnclose(ArithmeticError):
    """beta or beta_i is not bounded away from 0 on the box (contact in reach)."""


# ---------------------------------------------------------------------------------------------
# ball helpers
# ---------------------------------------------------------------------------------------------

_ZERO = arb(0)
_ONE = arb(1)
_FLOAT_MAX = sys.float_info.max


def _iv(lo: float, hi: float) -> arb:
    """The ball hull of [lo, hi] (floats read exactly)."""
    a = arb(float(lo))
    return a if lo == hi else a.union(arb(float(hi)))


def _sq(x: arb) -> arb:
    """x^2 as a ball of non-negative numbers (x*x of a ball around 0 would go negative)."""
    lo, hi = x.abs_lower(), x.abs_upper()
    return (lo * lo).union(hi * hi)


def _mul(a: arb, b: arb) -> arb:
    """a * b as the hull of the four end products (interval multiplication).

    arb's midpoint-radius product overestimates wide balls, most where one touches 0
    ((m +- r)^2 with r = |m| gives [-3 m^2, 4 m^2] instead of [0, 4 m^2]); an exact factor
    keeps the native product, which is then tight.
    """
    if a.is_exact() or b.is_exact():
        return a * b
    al, ah, bl, bh = a.lower(), a.upper(), b.lower(), b.upper()
    return (al * bl).union(al * bh).union(ah * bl).union(ah * bh)


def _dot(a: Sequence[arb], b: Sequence[arb]) -> arb:
    """<a, b> by polarization, (|a + b|^2 - |a - b|^2) / 4, with tight squares.

    For the nearly parallel vectors of P_i (grad_i phi and grad_i phi_i differ only in their
    proximity terms) this is far tighter than the sum of ball products.
    """
    plus = sum((_sq(x + y) for x, y in zip(a, b)), _ZERO)
    minus = sum((_sq(x - y) for x, y in zip(a, b)), _ZERO)
    return (plus - minus) / 4


def _sqrt(x: arb) -> arb:
    """sqrt of the non-negative part of x, by monotonicity (arb's sqrt of [0, a] is nan)."""
    lo, hi = x.lower(), x.upper()
    if lo < 0:
        lo = _ZERO
    return lo.sqrt().union(hi.sqrt())


def _pos_pow(b: arb, e: arb) -> arb:
    """b^e for a ball b > 0 (exp(e log b), tight in each argument separately)."""
    if e == 0 and e.is_exact():
        return _ONE
    return (e * b.log()).exp()


def _lower_float(x: arb) -> float:
    """The largest double <= every point of x (-inf if x is not finite)."""
    if not x.is_finite():
        return -math.inf
    v = x.lower()
    f = float(v)
    if math.isinf(f):           # beyond the double range: the nearest finite double on the safe side
        return -math.inf if f < 0 else _FLOAT_MAX
    while arb(f) > v:
        f = math.nextafter(f, -math.inf)
    return f


def _upper_float(x: arb) -> float:
    """The smallest double >= every point of x (+inf if x is not finite)."""
    if not x.is_finite():
        return math.inf
    v = x.upper()
    f = float(v)
    if math.isinf(f):
        return math.inf if f > 0 else -_FLOAT_MAX
    while arb(f) < v:
        f = math.nextafter(f, math.inf)
    return f


# ---------------------------------------------------------------------------------------------
# the proximity function, printed form
# ---------------------------------------------------------------------------------------------

def _branch_value(zp: arb, lam: arb) -> arb:
    """1 - lambda z^2 / (z^2 + 1) at (a ball around) one point z."""
    w = zp * zp
    return _ONE - lam * w / (w + _ONE)


def _branch_slope(z: arb, lam: arb) -> arb:
    """d/dz of the branch: -2 lambda z / (z^2 + 1)^2 (natural extension)."""
    w1 = _sq(z) + _ONE
    return -2 * lam * z / (w1 * w1)


_THIRD = arb(1) / 3


def _proximity(z: arb, lam: arb) -> tuple[arb, arb, arb | None]:
    """(beta, dbeta/dz, (dbeta/dz)/beta) over the ball z = r^2 - d^2.

    The branch 1 - lambda z^2/(z^2 + 1) holds for z < 0, the constant 1 (slope 0) for z >= 0.
    On z <= 0 the value is increasing in z (z^2/(z^2 + 1) increases with z^2), so it is
    enclosed by its values at the two ends; the slope -2 lambda z / (z^2 + 1)^2 is >= 0 and
    decreasing in z where 3 z^2 < 1, so there it is enclosed by its end values too (elsewhere
    by the natural extension), and then so is the ratio slope/value (decreasing over
    increasing, both positive).  A ball straddling z = 0 takes the union with the constant
    branch; both branches meet at z = 0 with value 1 and slope 0.  The ratio is None where
    the value is not bounded away from 0.
    """
    zlo, zhi = z.lower(), z.upper()
    if zlo >= 0:
        return _ONE, _ZERO, _ZERO
    straddles = zhi > 0
    top = _ZERO if straddles else zhi
    f_lo, f_top = _branch_value(zlo, lam), _branch_value(top, lam)
    f = f_lo.union(f_top)
    if 3 * zlo * zlo < 1:
        g_lo, g_top = _branch_slope(zlo, lam), _branch_slope(top, lam)
        g = g_lo.union(g_top)
        h = (g_lo / f_lo).union(g_top / f_top) if f_lo > 0 else None
    else:
        g = _branch_slope(zlo.union(top), lam)
        h = g / f if f > 0 else None
    if straddles:
        f = f.union(_ONE)
        g = g.union(_ZERO)
        h = None if h is None else h.union(_ZERO)
    return f, g, h


def _h2s4(z: arb, d2: arb, lam: arb, parts: int = 16) -> arb | None:
    """h(z)^2 * 4 (z + d^2) over the ball z (h = (dbeta/dz)/beta): the union over ``parts`` equal
    sub-balls of the products of their enclosures (h and z + d^2 move in opposite directions, so
    the product of the two enclosures over the whole ball is loose).  The sub-balls cover the part
    z < 0 of the ball (h = 0 exactly for z >= 0, which joins as the value 0)."""
    a, b = z.lower(), z.upper()
    if a >= 0:
        return _ZERO
    out = None
    if b > 0:
        out, b = _ZERO, _ZERO
    for m in range(parts):
        lo_ = a + (b - a) * m / parts if m else a
        hi_ = a + (b - a) * (m + 1) / parts if m + 1 < parts else b
        part = lo_.lower().union(hi_.upper()) if m and m + 1 < parts else lo_.union(hi_)
        h = _proximity(part, lam)[2]
        if h is None:
            return None
        v = _mul(_sq(h), 4 * (part + d2))
        out = v if out is None else out.union(v)
    return out


def _lambda(sc: Scenario) -> arb:
    """lambda of (4): (1 + d^4)/d^4 (5) in arb from the double d, or the scenario's override."""
    if sc.lam_override is None or sc.lam_is_default:
        d4 = arb(sc.d) ** 4
        return (_ONE + d4) / d4
    return arb(sc.lam_override)


# ---------------------------------------------------------------------------------------------
# evaluation over a box
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass
class ArbValues:
    """Every quantity of the definitions over one box, as arb balls.

    ``grad_phi[i]`` and ``grad_phi_i[i]`` are lists of n balls (gradients with respect to
    q_i); ``P``, ``S``, the gradients are None when beta or some beta_i is not bounded away
    from 0 on the box (``reason`` says which).
    """

    gamma_d: arb
    gamma_di: list[arb]
    beta: arb
    beta_i: list[arb]
    phi: arb | None
    phi_i: list[arb | None]
    grad_phi: list[list[arb]] | None
    grad_phi_i: list[list[arb]] | None
    P: list[arb] | None
    S: arb | None
    reason: str = ""
    #: ratio form only: beta^t, every beta_i^t and sigma_i = grad_i log beta (rule 3's ingredients)
    beta_t: arb | None = None
    beta_i_t: list[arb] | None = None
    sigma: list[list[arb]] | None = None
    #: square form only: |sigma_i|^2 (the tighter of the expanded form, with every h_f^2 |grad z_f|^2
    #: enclosed by sub-balls, and the squared norm of the summed ratio vectors)
    sigma2: list[arb] | None = None


def _t_ball(k_lo: float, k_hi: float) -> arb:
    """t = 1/k over k in [k_lo, k_hi] (k_hi may be inf: t reaches 0)."""
    for name, v in (("k_lo", k_lo), ("k_hi", k_hi)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or math.isnan(v):
            raise ParameterError(f"argument {name}: expected a number, got {v!r}")
    k_lo, k_hi = float(k_lo), float(k_hi)
    if not (0 < k_lo <= k_hi) or math.isinf(k_lo):
        raise ParameterError(f"arguments k_lo, k_hi: need 0 < k_lo <= k_hi, k_lo finite; got [{k_lo!r}, {k_hi!r}]")
    t_hi = _ONE / arb(k_lo)
    t_lo = _ZERO if math.isinf(k_hi) else _ONE / arb(k_hi)
    return t_lo if k_lo == k_hi else t_lo.union(t_hi)


def _t_from_coordinate(t_lo: float, t_hi: float) -> arb:
    if not (0 <= t_lo <= t_hi) or not math.isfinite(t_hi):
        raise ParameterError(f"coordinate t = 1/k: need 0 <= t_lo <= t_hi finite, got [{t_lo!r}, {t_hi!r}]")
    if t_hi == 0:
        return _ZERO
    return _iv(t_lo, t_hi)


def _positions(sc: Scenario, coordinates: str, lo: np.ndarray, hi: np.ndarray) -> list[list[arb]]:
    """The q_i balls of the box (relative: q_1 = 0, q_a = x_a)."""
    N, n = sc.n_agents, sc.dim
    balls = [_iv(a, b) for a, b in zip(lo, hi)]
    if coordinates == "absolute":
        return [balls[i * n:(i + 1) * n] for i in range(N)]
    return [[_ZERO] * n] + [balls[(a - 1) * n:a * n] for a in range(1, N)]


def _check_box(sc: Scenario, coordinates: Any, lo: Any, hi: Any) -> tuple[np.ndarray, np.ndarray, int]:
    if coordinates not in ("absolute", "relative"):
        raise ParameterError(f"argument coordinates: 'absolute' or 'relative', got {coordinates!r}")
    if coordinates == "relative" and sc.n_obstacles:
        raise ParameterError("argument coordinates: 'relative' needs a scenario without obstacles "
                             f"(this one has {sc.n_obstacles})")
    D = (sc.n_agents - (coordinates == "relative")) * sc.dim
    lo_a = np.asarray(lo, dtype=float).reshape(-1)
    hi_a = np.asarray(hi, dtype=float).reshape(-1)
    if lo_a.shape != hi_a.shape or lo_a.size not in (D, D + 1):
        raise ParameterError(f"arguments lo, hi: expected {D} coordinates ({coordinates}), "
                             f"or {D + 1} with t = 1/k last; got shapes {lo_a.shape}, {hi_a.shape}")
    if not (np.all(np.isfinite(lo_a)) and np.all(np.isfinite(hi_a)) and np.all(lo_a <= hi_a)):
        raise ParameterError("arguments lo, hi: need finite lo <= hi in every coordinate")
    return lo_a, hi_a, D


class _NoRegionPoint(Exception):
    """A clamped squared distance is empty: no point of the box is in the region."""


def _clamp_r2(r2: arb, lo: arb | None = None, hi: arb | None = None) -> arb:
    """The ball r2 intersected with [lo, hi] (lo, hi exact points or None), as a hull.

    Raises _NoRegionPoint when the intersection is empty.
    """
    a, b = r2.lower(), r2.upper()
    if lo is not None:
        if b < lo:
            raise _NoRegionPoint
        a = a.max(lo)
    if hi is not None:
        if a > hi:
            raise _NoRegionPoint
        b = b.min(hi)
    return a.union(b)


def _evaluate(sc: Scenario, coordinates: str, lo: np.ndarray, hi: np.ndarray, t: arb,
              need_gradients: bool = True, form: str = "product",
              region: tuple[arb, arb | None] | None = None) -> ArbValues:
    """Everything over the box (already validated), at the current arb precision.

    ``region = (eps2, rb2)`` restricts the enclosure to box ∩ region (docs/certificate.md, rule 0):
    every agent-agent and agent-obstacle r^2 ball is intersected with [eps2, inf) and, with rb2
    not None (absolute coordinates), every ||q_i||^2 ball with [0, rb2], eps2 and rb2 read at
    their outer ends.  Each ball then still contains its quantity at every point of box ∩ region,
    so every result encloses its function there.  Raises _NoRegionPoint when an intersection is
    empty.
    """
    e2lo = None if region is None else region[0].lower()
    rb2hi = None if region is None or region[1] is None else region[1].upper()
    N, n = sc.n_agents, sc.dim
    q = _positions(sc, coordinates, lo, hi)
    lam = _lambda(sc)
    d = arb(sc.d)
    d2 = d * d

    # goal function: labels and their gradients
    gamma_d = _ZERO
    gamma_di = [_ZERO] * N
    grad_gamma = [[_ZERO] * n for _ in range(N)]
    labels: list[arb] = []
    for i, j, c in sc.edges:
        v = [q[i][m] - q[j][m] - arb(float(c[m])) for m in range(n)]
        lab = sum((_sq(x) for x in v), _ZERO)
        labels.append(lab)
        gamma_d += lab
        gamma_di[i] += lab
        gamma_di[j] += lab
        for m in range(n):
            grad_gamma[i][m] += 2 * v[m]
            grad_gamma[j][m] -= 2 * v[m]

    # proximity factors: (value, {agent: gradient w.r.t. that agent})
    # (value, {agent: gradient w.r.t. it}, {agent: gradient / value} or None)
    factors: list[tuple[arb, dict, dict | None]] = []
    # per factor, for the difference-of-squares form: h = (dbeta/dz)/beta, s4 = |grad z|^2 (the
    # same for every agent of the factor) and, for a pair or an obstacle, the difference vectors
    # (q_self - q_other) with grad_self z = 2 vec
    extra: list[dict] = []
    for i in range(N):
        for j in range(i + 1, N):
            e = [q[i][m] - q[j][m] for m in range(n)]
            r2 = sum((_sq(x) for x in e), _ZERO)
            r2c = r2 if e2lo is None else _clamp_r2(r2, e2lo)
            f, g, h = _proximity(r2c - d2, lam)
            gi = [2 * _mul(g, x) for x in e]
            ri = None if h is None else [2 * _mul(h, x) for x in e]
            factors.append((f, {i: gi, j: [-x for x in gi]},
                            None if ri is None else {i: ri, j: [-x for x in ri]}))
            extra.append({"h": h, "h2s4": None if h is None else _h2s4(r2c - d2, d2, lam),
                          "vec": {i: e, j: [-x for x in e]}, "pair": (i, j)})
        for p in sc.obstacles:
            e = [q[i][m] - arb(float(p[m])) for m in range(n)]
            r2 = sum((_sq(x) for x in e), _ZERO)
            r2c = r2 if e2lo is None else _clamp_r2(r2, e2lo)
            f, g, h = _proximity(r2c - d2, lam)
            factors.append((f, {i: [2 * _mul(g, x) for x in e]},
                            None if h is None else {i: [2 * _mul(h, x) for x in e]}))
            extra.append({"h": h, "h2s4": None if h is None else _h2s4(r2c - d2, d2, lam),
                          "vec": {i: e}, "pair": None})
        if coordinates == "absolute":
            F = _boundary_factor(q[i], arb(sc.R), d, d2, lam, n, i, rb2hi)
            factors.append(F)
            extra.append({"h": None, "h2s4": None, "vec": None, "pair": None})  # |ratio|^2 from the vector

    beta = _ONE
    for F in factors:
        beta = _mul(beta, F[0])
    mine = [[F for F in factors if i in F[1]] for i in range(N)]
    beta_i = []
    for i in range(N):
        b = _ONE
        for F in mine[i]:
            b = _mul(b, F[0])
        beta_i.append(b)

    def power(b: arb, e: arb) -> arb | None:
        if b > 0:
            return _pos_pow(b, e)
        if t > 0 and b >= 0:   # b^t with t > 0 is continuous and increasing at b = 0
            hi_ = b.upper()
            return _ZERO.union(_pos_pow(hi_, e)) if hi_ > 0 else _ZERO
        return None

    bt = power(beta, t)
    phi = None if bt is None else gamma_d * (-bt).exp()
    bti = [power(b, t) for b in beta_i]
    phi_i = [None if x is None else g * (-x).exp() for g, x in zip(gamma_di, bti)]
    out = ArbValues(gamma_d, gamma_di, beta, beta_i, phi, phi_i, None, None, None, None)
    if not need_gradients:
        return out
    if not beta > 0 or not all(b > 0 for b in beta_i):
        out.reason = "beta is not bounded away from 0 on the box (contact in reach)"
        return out

    if form == "product":
        return _finish_product(out, factors, mine, grad_gamma, t, N, n)
    if form == "square":
        return _finish_square(out, factors, extra, labels, sc, grad_gamma, t, N, n)
    return _finish_ratio(out, factors, grad_gamma, t, N, n)


def _finish_product(out: ArbValues, factors, mine, grad_gamma, t: arb, N: int, n: int) -> ArbValues:
    """grad_i beta, grad_i beta_i by the product rule over the factors, then (12), (10)."""
    def others(vals: Sequence[arb]) -> list[arb]:
        m = len(vals)
        pre = [_ONE] * (m + 1)
        for a in range(m):
            pre[a + 1] = _mul(pre[a], vals[a])
        suf = _ONE
        res = [_ONE] * m
        for a in range(m - 1, -1, -1):
            res[a] = _mul(pre[a], suf)
            suf = _mul(suf, vals[a])
        return res

    gamma_d, gamma_di, beta, beta_i = out.gamma_d, out.gamma_di, out.beta, out.beta_i
    all_others = others([F[0] for F in factors])
    grad_beta = [[_ZERO] * n for _ in range(N)]
    for F, o in zip(factors, all_others):
        for i, gv in F[1].items():
            for m in range(n):
                grad_beta[i][m] += _mul(o, gv[m])
    grad_beta_i = []
    for i in range(N):
        acc = [_ZERO] * n
        for F, o in zip(mine[i], others([F[0] for F in mine[i]])):
            for m in range(n):
                acc[m] += _mul(o, F[1][i][m])
        grad_beta_i.append(acc)

    tm1 = t - 1
    coef = _mul(_mul(gamma_d, t), _pos_pow(beta, tm1))
    E = (-_pos_pow(beta, t)).exp()
    grad_phi, grad_phi_i, P = [], [], []
    S = _ZERO
    for i in range(N):
        coef_i = _mul(_mul(gamma_di[i], t), _pos_pow(beta_i[i], tm1))
        E_i = (-_pos_pow(beta_i[i], t)).exp()
        a = [grad_gamma[i][m] - _mul(coef, grad_beta[i][m]) for m in range(n)]
        b = [grad_gamma[i][m] - _mul(coef_i, grad_beta_i[i][m]) for m in range(n)]
        grad_phi.append([E * x for x in a])
        grad_phi_i.append([E_i * x for x in b])
        # the positive scalars e^{-beta^t} e^{-beta_i^t} are factored out of the inner product
        p = _mul(E * E_i, _dot(a, b))
        P.append(p)
        S += p
    out.grad_phi, out.grad_phi_i, out.P, out.S = grad_phi, grad_phi_i, P, S
    return out


def _finish_ratio(out: ArbValues, factors, grad_gamma, t: arb, N: int, n: int) -> ArbValues:
    """The same quantities with the product rule divided through by beta (all factors > 0).

    beta^{t-1} grad_i beta = beta^t sigma_i and beta_i^{t-1} grad_i beta_i = beta_i^t sigma_i with
    the same sigma_i = sum over the factors F involving i of grad_i F / F (the factors without
    q_i have zero gradient), and grad_i F / F = (slope/value)(z_F) grad_i z_F with the ratio
    enclosed as one function of z.  With x_i = grad_i gamma_d (= grad_i gamma_di, (11)),
    a = gamma_d t beta^t and b = gamma_di t beta_i^t:

        P_i = e^{-beta^t} e^{-beta_i^t} <x_i - a sigma_i, x_i - b sigma_i>.

    Algebraically identical to (10), (12) and the paper's expansion of <grad_i phi, grad_i phi_i>.
    """
    if any(F[2] is None for F in factors):
        out.reason = "a proximity factor is not bounded away from 0 on the box"
        out.grad_phi = out.grad_phi_i = out.P = out.S = None
        return out
    gamma_d, gamma_di, beta, beta_i = out.gamma_d, out.gamma_di, out.beta, out.beta_i
    sigma = [[_ZERO] * n for _ in range(N)]
    for F in factors:
        for i, rv in F[2].items():
            for m in range(n):
                sigma[i][m] += rv[m]
    bt = _pos_pow(beta, t)
    a = _mul(_mul(gamma_d, t), bt)
    E = (-bt).exp()
    grad_phi, grad_phi_i, P = [], [], []
    S = _ZERO
    for i in range(N):
        bti = _pos_pow(beta_i[i], t)
        b = _mul(_mul(gamma_di[i], t), bti)
        E_i = (-bti).exp()
        x, sg = grad_gamma[i], sigma[i]
        ga = [u - _mul(a, v) for u, v in zip(x, sg)]
        gb = [u - _mul(b, v) for u, v in zip(x, sg)]
        p = _mul(E * E_i, _dot(ga, gb))
        grad_phi.append([E * u for u in ga])
        grad_phi_i.append([E_i * u for u in gb])
        P.append(p)
        S += p
    out.grad_phi, out.grad_phi_i, out.P, out.S = grad_phi, grad_phi_i, P, S
    out.beta_t, out.beta_i_t, out.sigma = bt, [_pos_pow(b, t) for b in beta_i], sigma
    return out


def _finish_square(out: ArbValues, factors, extra, labels, sc: Scenario, grad_gamma, t: arb,
                   N: int, n: int) -> ArbValues:
    """S as in :func:`_finish_ratio`, with each inner product written as a difference of squares.

    With u = x_i - a sigma_i, v = x_i - b_i sigma_i: <u, v> = |x_i - m_i sigma_i|^2 - delta_i^2
    |sigma_i|^2, m_i = (a + b_i)/2, delta_i = (a - b_i)/2.  With beta = beta_i C_i (C_i the product
    of the factors without i) and gamma_d = gamma_di + gamma_not (the edges without i):
    delta_i = t beta_i^t (gamma_not C_i^t - gamma_di (1 - C_i^t)) / 2 and
    m_i = t beta_i^t (gamma_not C_i^t + gamma_di (1 + C_i^t)) / 2.  The vector x_i - m_i sigma_i is
    summed by difference vector (q_i - q_j with coefficient 2 (edges i-j) - 2 m_i h_ij), and
    |sigma_i|^2 = sum_f h_f^2 |grad z_f|^2 + 2 sum_{f<g} <sigma_f, sigma_g>, |grad z_f|^2 = 4 r_f^2.
    All algebraically identical to (10), (12) where every factor is > 0.
    """
    if any(F[2] is None for F in factors):
        out.reason = "a proximity factor is not bounded away from 0 on the box"
        out.grad_phi = out.grad_phi_i = out.P = out.S = None
        return out
    gamma_di, beta_i = out.gamma_di, out.beta_i
    bt = _pos_pow(out.beta, t)
    E = (-bt).exp()
    P = []
    S = _ZERO
    bts, sig2 = [], []
    for i in range(N):
        mine = [(F, X) for F, X in zip(factors, extra) if i in F[1]]
        others = _ONE
        for F in factors:
            if i not in F[1]:
                others = _mul(others, F[0])
        C = _pos_pow(others, t)
        g_not = _ZERO
        for (a, b, _), lab in zip(sc.edges, labels):
            if i not in (a, b):
                g_not += lab
        bti = _pos_pow(beta_i[i], t)
        half_diff = _mul(_mul(bti, t), _mul(g_not, C) - _mul(gamma_di[i], _ONE - C)) / 2
        half_sum = _mul(_mul(bti, t), _mul(g_not, C) + _mul(gamma_di[i], _ONE + C)) / 2
        quad = _ZERO
        for f, (F, X) in enumerate(mine):
            rf = F[2][i]
            if X["h2s4"] is not None:
                quad += X["h2s4"]
            else:
                quad += sum((_sq(x) for x in rf), _ZERO)
            for G, _ in mine[f + 1:]:
                # products, not _dot's polarization: a zero ratio vector (a factor equal to 1) must
                # give exactly 0, not |other|^2 - |other|^2 as a ball
                quad += 2 * sum((_mul(x, y) for x, y in zip(rf, G[2][i])), _ZERO)
        # x_i - m_i sigma_i by difference vector; the edge constants
        vec = [_ZERO] * n
        for a, b, c in sc.edges:
            if a == i:
                vec = [v - 2 * arb(float(c[m])) for m, v in enumerate(vec)]
            elif b == i:
                vec = [v + 2 * arb(float(c[m])) for m, v in enumerate(vec)]
        for F, X in mine:
            if X["vec"] is None:  # the boundary factor: its ratio vector as it is
                vec = [v - _mul(half_sum, r) for v, r in zip(vec, F[2][i])]
                continue
            coef = -2 * _mul(half_sum, X["h"])
            if X["pair"] is not None:
                j = X["pair"][1] if X["pair"][0] == i else X["pair"][0]
                coef += 2 * sum(1 for a, b, _ in sc.edges if {a, b} == {i, j})
            vec = [v + _mul(coef, x) for v, x in zip(vec, X["vec"][i])]
        Ei = (-bti).exp()
        p = _mul(E * Ei, sum((_sq(x) for x in vec), _ZERO) - _mul(_sq(half_diff), quad))
        P.append(p)
        S += p
        bts.append(bti)
        # |sigma_i|^2 also as the squared norm of the summed ratio vectors: keep the tighter top
        direct = sum((_sq(sum((F[2][i][m] for F, _ in mine), _ZERO)) for m in range(n)), _ZERO)
        sig2.append(quad if quad.upper() < direct.upper() else direct)
    out.P, out.S = P, S
    out.beta_t, out.beta_i_t, out.sigma2 = bt, bts, sig2
    return out


def _laplacian_floor_holds(sc: Scenario, lam: Fraction) -> bool:
    """Whether L^2 - lam L is positive semidefinite (L the stored-edge Laplacian), decided exactly.

    Then ||grad gamma_d||^2 = 4 (q - q*)^T (L^2 (x) I) (q - q*) >= 4 lam (q - q*)^T (L (x) I) (q - q*)
    = 4 lam gamma_d for any formation point q* (consistent offsets).  Symmetric elimination in
    rationals: a negative pivot refutes, a zero pivot needs a zero remaining row.
    """
    N = sc.n_agents
    L = [[Fraction(0)] * N for _ in range(N)]
    for i, j, _ in sc.edges:
        L[i][i] += 1
        L[j][j] += 1
        L[i][j] -= 1
        L[j][i] -= 1
    A = [[sum(L[i][m] * L[m][j] for m in range(N)) - lam * L[i][j] for j in range(N)] for i in range(N)]
    for p in range(N):
        if A[p][p] < 0:
            return False
        if A[p][p] == 0:
            if any(A[p][j] != 0 for j in range(p + 1, N)):
                return False
            continue
        for r in range(p + 1, N):
            f = A[r][p] / A[p][p]
            if f:
                for j in range(p, N):
                    A[r][j] -= f * A[p][j]
    return True


def _boundary_factor(qi: list[arb], R: arb, d: arb, d2: arb, lam: arb, n: int, i: int,
                     rb2hi: arb | None = None):
    """beta_i0 with r = R - ||q_i||: 0 for r <= 0, the branch for 0 < r < d, 1 for r >= d.

    rb2hi: an upper bound of ||q_i||^2 on the region (the clamp of :func:`_evaluate`), or None."""
    rho2 = sum((_sq(x) for x in qi), _ZERO)
    rho = _sqrt(rho2 if rb2hi is None else _clamp_r2(rho2, None, rb2hi))
    r = R - rho
    rlo, rhi = r.lower(), r.upper()
    if rhi <= 0:
        return _ZERO, {i: [_ZERO] * n}, None
    if rlo >= d:
        return _ONE, {i: [_ZERO] * n}, {i: [_ZERO] * n}
    # the branch on the part of the ball with 0 < r < d
    a = rlo if rlo > 0 else _ZERO
    b = rhi if rhi < d else d
    r_b = a.union(b)
    f, g, h = _proximity(_sq(r_b) - d2, lam)
    rho_b = R - r_b              # ||q_i|| on that part, >= R - d > 0 when R > d
    if rho_b > 0:
        u = [x / rho_b for x in qi]
        u = [x.intersection(_ONE.union(-_ONE)) if x.overlaps(_ONE.union(-_ONE)) else x for x in u]
    else:
        u = [_ONE.union(-_ONE)] * n
    grad = [-_mul(2 * _mul(g, r_b), x) for x in u]      # dz/dq_i = 2 r dr/dq_i, dr/dq_i = -q_i/||q_i||
    ratio = None if h is None else [-_mul(2 * _mul(h, r_b), x) for x in u]
    if rlo <= 0:                 # on or beyond the boundary: beta_i0 = 0, constant
        f = f.union(_ZERO)
        grad = [x.union(_ZERO) for x in grad]
        ratio = None
    if rhi >= d:
        f = f.union(_ONE)
        grad = [x.union(_ZERO) for x in grad]
        ratio = None if ratio is None else [x.union(_ZERO) for x in ratio]
    return f, {i: grad}, None if ratio is None else {i: ratio}


def _prepare_t(lo: np.ndarray, hi: np.ndarray, D: int, k_lo: Any, k_hi: Any):
    if lo.size == D + 1:
        if k_lo is not None or k_hi is not None:
            raise ParameterError("arguments k_lo, k_hi: must be None when the box carries t = 1/k as "
                                 "its last coordinate")
        return lo[:D], hi[:D], _t_from_coordinate(float(lo[D]), float(hi[D]))
    if k_lo is None or k_hi is None:
        raise ParameterError("arguments k_lo, k_hi: required (or give t = 1/k as a last coordinate)")
    return lo, hi, _t_ball(k_lo, k_hi)


def evaluate(scenario: Scenario, coordinates: str, lo: Any, hi: Any, k_lo: float | None,
             k_hi: float | None, prec: int = PRECISION, form: str = "product") -> ArbValues:
    """Every quantity of the definitions over a box, as arb balls (see :class:`ArbValues`).

    Same arguments as :func:`enclose`.  The balls are valid at ``prec`` bits and can be read
    after return (arb balls carry their own precision).  ``form`` chooses how the gradients
    are assembled: "product" (the default, used by :func:`enclose` and the re-check) is (10)
    and (12) with grad_i beta, grad_i beta_i by the product rule over the factors, literally;
    "ratio" divides the product rule through by beta (algebraically identical, see
    ``_finish_ratio``).  Over boxes neither is tighter in general (measured on 300 random
    boxes of triangle_complete: the same median width); the tests check both against the model.

    Example
    -------
    >>> from navsym import load_scenario
    >>> sc = load_scenario("triangle")
    >>> q = sc.positions.reshape(-1)
    >>> v = evaluate(sc, "absolute", q, q, 2.0, 2.0)
    >>> bool(v.beta > 0)
    True
    """
    if form not in ("ratio", "product", "square"):
        raise ParameterError(f"argument form: 'ratio', 'product' or 'square', got {form!r}")
    lo_a, hi_a, D = _check_box(scenario, coordinates, lo, hi)
    with ctx.workprec(prec):
        lo_a, hi_a, t = _prepare_t(lo_a, hi_a, D, k_lo, k_hi)
        return _evaluate(scenario, coordinates, lo_a, hi_a, t, form=form)


def enclose(scenario: Scenario, coordinates: str, lo: Any, hi: Any, k_lo: float | None,
            k_hi: float | None, statement: str = "S") -> np.ndarray:
    """Rigorous bounds of S, or of every P_i, over a box of configurations and an interval of k.

    Parameters
    ----------
    scenario : Scenario
    coordinates : {"absolute", "relative"}
        absolute: x = q.reshape(-1) (N*n numbers); relative: x = (q_2 - q_1, ..., q_N - q_1)
        flattened, q_1 = 0, and S is evaluated without the boundary term (docs/certificate.md;
        only meaningful when every agent is at least d inside the workspace).
    lo, hi : array_like
        The box lo <= x <= hi.  With one more coordinate than the configuration has, the last
        is t = 1/k (then k_lo and k_hi must be None).
    k_lo, k_hi : float or None
        k in [k_lo, k_hi], 0 < k_lo <= k_hi; k_hi = inf means every k >= k_lo (t in [0, 1/k_lo]).
    statement : {"S", "P"}

    Returns
    -------
    numpy.ndarray
        Shape (2,) [lower, upper] of S, or (N, 2) for every P_i: doubles rounded outward from the
        arb enclosure, so the true range lies inside.  [-inf, inf] where the box cannot be
        enclosed (beta or beta_i not bounded away from 0: a contact in reach).

    Raises
    ------
    ParameterError
        On a bad coordinates name, box shape, k interval or statement.

    Example
    -------
    >>> from navsym import load_scenario
    >>> sc = load_scenario("triangle_complete")
    >>> x = (sc.positions[1:] - sc.positions[0]).reshape(-1)
    >>> b = enclose(sc, "relative", x - 1e-3, x + 1e-3, 5.0, 5.0)
    >>> bool(b[0] <= b[1])
    True
    """
    if statement not in ("S", "P"):
        raise ParameterError(f"argument statement: 'S' or 'P', got {statement!r}")
    v = evaluate(scenario, coordinates, lo, hi, k_lo, k_hi)
    return _bounds(v, statement, scenario.n_agents)


def _bounds(v: ArbValues, statement: str, N: int) -> np.ndarray:
    if statement == "S":
        if v.S is None:
            return np.array([-math.inf, math.inf])
        return np.array([_lower_float(v.S), _upper_float(v.S)])
    if v.P is None:
        return np.tile([-math.inf, math.inf], (N, 1))
    return np.array([[_lower_float(p), _upper_float(p)] for p in v.P])


# ---------------------------------------------------------------------------------------------
# regions and witnesses
# ---------------------------------------------------------------------------------------------

def _region_dict(region: Any) -> dict[str, Any]:
    if hasattr(region, "to_dict"):
        region = region.to_dict()
    if not isinstance(region, dict):
        raise ParameterError(f"argument region: a Region or its to_dict(), got {type(region).__name__}")
    if "epsilon" not in region:
        raise ParameterError("argument region: field 'epsilon' missing")
    return region


def _number(v: Any, name: str, allow_none: bool = True) -> float | None:
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ParameterError(f"region field '{name}': expected a finite number >= 0, got {v!r}")
    return float(v)


def _boundary_clearance(region: dict[str, Any]) -> float:
    b = region.get("boundary_clearance")
    return _number(region["epsilon"], "epsilon", False) if b is None else _number(b, "boundary_clearance")


@dataclasses.dataclass(frozen=True)
class WitnessCheck:
    """The arb verdict on one configuration offered as a refutation.

    Attributes
    ----------
    ok : bool
        The configuration is inside the region (proved in arb) and the arb upper end of S (or of
        some P_i) is < 0: a proved refutation.
    S_upper : float
        The arb upper end of S (statement "S") or the smallest upper end among the P_i ("P"),
        rounded up; nan if it could not be enclosed.
    in_region : bool
        Every constraint of the region holds, proved in arb.
    message : str
        One line: what was proved, or which check failed.
    """

    ok: bool
    S_upper: float
    in_region: bool
    message: str


def _region_violation(sc: Scenario, region: dict[str, Any], q: list[list[arb]]) -> str | None:
    """None if q is proved to satisfy every constraint of the region, else the first that is not."""
    N, n = sc.n_agents, sc.dim
    names = sc.agent_names
    eps = arb(_number(region["epsilon"], "epsilon", False))
    eps2 = eps * eps
    b = arb(_boundary_clearance(region))
    Rb = arb(sc.R) - b
    if not Rb >= 0:
        return f"boundary clearance {float(b)} >= R: the region is empty"
    for i in range(N):
        if not sum((_sq(x) for x in q[i]), _ZERO) <= Rb * Rb:
            return f"agent {names[i]} not proved within R - boundary clearance of the centre"
        for j in range(i + 1, N):
            if not sum((_sq(q[i][m] - q[j][m]) for m in range(n)), _ZERO) >= eps2:
                return f"agents {names[i]} and {names[j]} not proved at least epsilon apart"
        for t, p in enumerate(sc.obstacles):
            if not sum((_sq(q[i][m] - arb(float(p[m]))) for m in range(n)), _ZERO) >= eps2:
                return f"agent {names[i]} and obstacle p{t + 1} not proved at least epsilon apart"
    labels = []
    grads = [[_ZERO] * n for _ in range(N)]
    for i, j, c in sc.edges:
        v = [q[i][m] - q[j][m] - arb(float(c[m])) for m in range(n)]
        labels.append(sum((_sq(x) for x in v), _ZERO))
        for m in range(n):
            grads[i][m] += 2 * v[m]
            grads[j][m] -= 2 * v[m]
    delta = _number(region.get("delta"), "delta")
    if delta is not None:
        for e, lab in enumerate(labels):
            if not lab >= arb(delta) ** 2:
                return f"edge label {e} not proved >= delta^2"
    gfloor = _number(region.get("gamma_floor"), "gamma_floor")
    if gfloor is not None and not sum(labels, _ZERO) >= arb(gfloor):
        return "gamma_d not proved >= gamma_floor"
    grad_floor = _number(region.get("grad_floor"), "grad_floor")
    if grad_floor is not None:
        for i in range(N):
            if sc.degrees[i] and not sum((_sq(x) for x in grads[i]), _ZERO) >= arb(grad_floor) ** 2:
                return f"||grad gamma_d{names[i]}|| not proved >= grad_floor"
    box = region.get("box")
    if box is not None:
        blo, bhi = (float(x) for x in box)
        for i in range(N):
            for m in range(n):
                if not (arb(blo) <= q[i][m] <= arb(bhi)):
                    return f"agent {names[i]} coordinate {m} not proved inside the region box"
    return None


def verify_witness(scenario: Scenario, region: Any, q: Any, k: float, statement: str = "S") -> WitnessCheck:
    """Check a refutation: q inside the region and S(q) < 0 (or some P_i(q) < 0), both in arb.

    Parameters
    ----------
    scenario : Scenario
    region : Region or dict
        ``Region.to_dict()`` keys: epsilon, delta, gamma_floor, box, grad_floor,
        boundary_clearance (None or missing means epsilon).
    q : array_like, shape (N, n)
        The configuration (absolute positions; the boundary term is evaluated).
    k : float
    statement : {"S", "P"}

    Returns
    -------
    WitnessCheck

    Example
    -------
    >>> from navsym import load_scenario
    >>> sc = load_scenario("triangle")
    >>> w = verify_witness(sc, {"epsilon": 0.02}, sc.positions, 2.0)
    >>> w.in_region, w.ok
    (True, False)
    """
    if statement not in ("S", "P"):
        raise ParameterError(f"argument statement: 'S' or 'P', got {statement!r}")
    reg = _region_dict(region)
    Q = np.asarray(q, dtype=float)
    if Q.shape != (scenario.n_agents, scenario.dim) or not np.all(np.isfinite(Q)):
        raise ParameterError(f"argument q: expected finite numbers of shape ({scenario.n_agents}, "
                             f"{scenario.dim}), got {Q.shape}")
    x = Q.reshape(-1)
    with ctx.workprec(PRECISION):
        t = _t_ball(k, k)
        inside = _region_violation(scenario, reg, _positions(scenario, "absolute", x, x))
        v = _evaluate(scenario, "absolute", x, x, t)
    bounds = _bounds(v, statement, scenario.n_agents)
    if statement == "S":
        upper, what = float(bounds[1]), "S"
    else:
        i = int(np.argmin(bounds[:, 1]))
        upper, what = float(bounds[i, 1]), f"P_{scenario.agent_names[i]}"
    if not math.isfinite(upper):
        upper = math.nan
    if inside is not None:
        return WitnessCheck(False, upper, False, f"not a witness: {inside}")
    if math.isnan(upper):
        return WitnessCheck(False, upper, True, f"not a witness: {what} cannot be enclosed ({v.reason})")
    if upper < 0:
        return WitnessCheck(True, upper, True, f"refutation proved: the configuration is in the region and "
                            f"{what} <= {upper:.6g} < 0 (arb, {PRECISION} bits)")
    return WitnessCheck(False, upper, True, f"not a witness: the arb upper end of {what} is {upper:.6g} >= 0")


# ---------------------------------------------------------------------------------------------
# certificate re-check
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass
class RecheckResult:
    """The outcome of :func:`recheck_certificate`.

    Attributes
    ----------
    ok : bool
        Every check of "What the re-check verifies" (docs/certificate.md) passed.
    leaves : int
        Number of leaves of the certificate (0 if the header or the tree was rejected).
    failures : list of str
        The first few failures, one line each.
    seconds : float
        Wall time of the re-check.
    n_failures : int
        Number of failures in all (leaves and header).
    rule_counts : dict
        Leaves per rule code.
    subdivided : int
        Rule-0 leaves whose natural enclosure was too wide and that were bisected further.
    evaluations : int
        Box enclosures evaluated (leaves, sub-boxes and centre points).
    max_subdivision : int
        The bisection depth bound used for rule-0 leaves.
    """

    ok: bool
    leaves: int
    failures: list[str]
    seconds: float
    n_failures: int = 0
    rule_counts: dict[int, int] = dataclasses.field(default_factory=dict)
    subdivided: int = 0
    evaluations: int = 0
    max_subdivision: int = DEFAULT_MAX_SUBDIVISION
    path: str = ""
    statement: Any = None  # the navsym.certify.statement.Statement verified (None if the header was refused)

    def summary(self) -> str:
        """One line for the CLI."""
        rules = ", ".join(f"rule {r}: {c}" for r, c in sorted(self.rule_counts.items()))
        if self.ok:
            return (f"re-check passed: {self.leaves} leaves ({rules}) verified in arb, "
                    f"{self.subdivided} subdivided (depth <= {self.max_subdivision}), {self.seconds:.1f} s")
        first = self.failures[0] if self.failures else "unknown failure"
        return f"re-check FAILED: {self.n_failures} failure(s) in {self.leaves} leaves; first: {first}"


class _Reject(Exception):
    """The header or the tree is not acceptable (message: one line)."""


def _exact(v: float) -> Fraction:
    return Fraction(float(v))


def _min_gamma_d(sc: Scenario) -> Fraction:
    """min over q of gamma_d, exactly (the offsets read as rationals).

    gamma_d = ||A q - C||^2 (A the signed incidence matrix): the minimum is attained at a
    solution of the normal equations L q = A^T C (L = A^T A, the graph Laplacian), solved in
    rationals with one agent per connected component pinned at 0.
    """
    N, n = sc.n_agents, sc.dim
    if not sc.edges:
        return Fraction(0)
    parent = list(range(N))

    def find(a: int) -> int:
        while parent[a] != a:
            a = parent[a]
        return a

    for i, j, _ in sc.edges:
        parent[find(i)] = find(j)
    free = [a for a in range(N) if find(a) != a]      # the roots are pinned
    idx = {a: r for r, a in enumerate(free)}
    m = len(free)
    Q = [[Fraction(0)] * n for _ in range(N)]
    if m:
        L = [[Fraction(0)] * m for _ in range(m)]
        rhs = [[Fraction(0)] * n for _ in range(m)]
        for i, j, c in sc.edges:
            cc = [_exact(x) for x in c]
            for a, s in ((i, 1), (j, -1)):
                if a in idx:
                    for b, s2 in ((i, 1), (j, -1)):
                        if b in idx:
                            L[idx[a]][idx[b]] += s * s2
                    for mm in range(n):
                        rhs[idx[a]][mm] += s * cc[mm]
        Lm = fmpq_mat(m, m, [fmpq(x.numerator, x.denominator) for row in L for x in row])
        Bm = fmpq_mat(m, n, [fmpq(x.numerator, x.denominator) for row in rhs for x in row])
        X = Lm.solve(Bm)
        for a, r in idx.items():
            for mm in range(n):
                v = X[r, mm]
                Q[a][mm] = Fraction(int(v.p), int(v.q))
    total = Fraction(0)
    for i, j, c in sc.edges:
        for mm in range(n):
            e = Q[i][mm] - Q[j][mm] - _exact(c[mm])
            total += e * e
    return total


def _parse_header(raw: Any) -> dict[str, Any]:
    try:
        text = str(raw[()]) if isinstance(raw, np.ndarray) else str(raw)
        h = json.loads(text)
    except (ValueError, TypeError) as exc:
        raise _Reject(f"header: not one JSON object ({exc})") from None
    if not isinstance(h, dict):
        raise _Reject("header: not a JSON object")
    return h


def _context(h: dict[str, Any]) -> dict[str, Any]:
    """Validate the header (check 1) and return what the leaf checks need."""
    if h.get("format") != FORMAT:
        raise _Reject(f"header field 'format': expected {FORMAT!r}, got {h.get('format')!r}")
    statement = h.get("statement")
    if statement not in ("S", "P"):
        raise _Reject(f"header field 'statement': 'S' or 'P', got {statement!r}")
    try:
        sc = Scenario.from_dict(h.get("scenario"))
    except ValueError as exc:
        raise _Reject(f"header field 'scenario': {exc}") from None
    if h.get("scenario_hash") != sc.content_hash():
        raise _Reject("header field 'scenario_hash': does not match the scenario "
                      f"({h.get('scenario_hash')!r} != {sc.content_hash()!r})")
    region = h.get("region")
    try:
        region = _region_dict(region)
        eps = _number(region["epsilon"], "epsilon", False)
        b = _boundary_clearance(region)
        for key in ("delta", "gamma_floor", "grad_floor"):
            _number(region.get(key), key)
    except ParameterError as exc:
        raise _Reject(f"header field 'region': {exc}") from None
    if not b < sc.R:
        raise _Reject(f"header field 'region': boundary clearance {b} >= R = {sc.R}: empty region")
    coords = h.get("coordinates")
    if coords not in ("absolute", "relative"):
        raise _Reject(f"header field 'coordinates': 'absolute' or 'relative', got {coords!r}")
    if coords == "relative":
        if sc.n_obstacles:
            raise _Reject(f"header field 'coordinates': 'relative' is not allowed with obstacles "
                          f"(the scenario has {sc.n_obstacles})")
        if not b >= sc.d:
            raise _Reject(f"header field 'coordinates': 'relative' needs boundary clearance >= d, "
                          f"got {b} < d = {sc.d}")
    k = h.get("k")
    if not isinstance(k, dict) or "lo" not in k:
        raise _Reject(f"header field 'k': expected {{'lo': float, 'hi': float or null}}, got {k!r}")
    k_lo, k_hi = k.get("lo"), k.get("hi")
    if not isinstance(k_lo, (int, float)) or isinstance(k_lo, bool) or not (0 < k_lo < math.inf):
        raise _Reject(f"header field 'k.lo': a finite number > 0, got {k_lo!r}")
    if k_hi is not None and (not isinstance(k_hi, (int, float)) or isinstance(k_hi, bool)
                             or not (k_lo <= k_hi < math.inf)):
        raise _Reject(f"header field 'k.hi': null or a finite number >= k.lo, got {k_hi!r}")
    k_coord = h.get("k_coordinate")
    if k_coord not in (None, "t"):
        raise _Reject(f"header field 'k_coordinate': null or 't', got {k_coord!r}")
    D = (sc.n_agents - (coords == "relative")) * sc.dim
    Dt = D + (k_coord == "t")
    dom = h.get("domain")
    try:
        dlo = np.asarray(dom["lo"], dtype=float)
        dhi = np.asarray(dom["hi"], dtype=float)
    except (TypeError, KeyError, ValueError):
        raise _Reject("header field 'domain': expected {'lo': [floats], 'hi': [floats]}") from None
    if dlo.shape != (Dt,) or dhi.shape != (Dt,):
        raise _Reject(f"header field 'domain': expected {Dt} coordinates, got {dlo.shape}, {dhi.shape}")
    if not (np.all(np.isfinite(dlo)) and np.all(np.isfinite(dhi)) and np.all(dlo < dhi)):
        raise _Reject("header field 'domain': need finite lo < hi in every coordinate")
    # the domain must contain the image of the region (exact rational comparisons)
    half = (_exact(sc.R) - _exact(b)) * (2 if coords == "relative" else 1)
    need_lo, need_hi = -half, half
    box = region.get("box")
    if box is not None:     # a region box (every coordinate of every agent) shrinks the image
        try:
            blo, bhi = (_exact(float(v)) for v in box)
        except (TypeError, ValueError):
            raise _Reject(f"header field 'region': box must be [lo, hi], got {box!r}") from None
        if coords == "absolute":
            need_lo, need_hi = max(need_lo, blo), min(need_hi, bhi)
        else:
            need_lo, need_hi = max(need_lo, blo - bhi), min(need_hi, bhi - blo)
    for c in range(D):
        if not (_exact(dlo[c]) <= need_lo and _exact(dhi[c]) >= need_hi):
            raise _Reject(f"header field 'domain': coordinate {c} is [{dlo[c]!r}, {dhi[c]!r}], which does "
                          f"not contain [{float(need_lo)!r}, {float(need_hi)!r}] (the image of the region)")
    if k_coord == "t":
        t_need_lo = Fraction(0) if k_hi is None else 1 / _exact(k_hi)
        t_need_hi = 1 / _exact(k_lo)
        if not (0 <= _exact(dlo[D]) <= t_need_lo and _exact(dhi[D]) >= t_need_hi):
            raise _Reject(f"header field 'domain': the t range [{dlo[D]!r}, {dhi[D]!r}] must lie in t >= 0 "
                          f"and contain [1/k.hi, 1/k.lo] = [{float(t_need_lo)!r}, {float(t_need_hi)!r}]")
    gmin = h.get("gamma_min")
    if not isinstance(gmin, (int, float)) or isinstance(gmin, bool) or not math.isfinite(gmin):
        raise _Reject(f"header field 'gamma_min': a finite number, got {gmin!r}")
    true_min = _min_gamma_d(sc)
    scale = 1 + sum(_exact(x) ** 2 for _, _, c in sc.edges for x in c)
    if _exact(gmin) < true_min:
        raise _Reject(f"header field 'gamma_min': {gmin!r} is below min gamma_d = {float(true_min)!r} "
                      "(the statement would include the minimiser, where S = 0)")
    if _exact(gmin) > true_min + Fraction(1, 10**12) * scale:
        raise _Reject(f"header field 'gamma_min': {gmin!r} exceeds min gamma_d = {float(true_min)!r} "
                      "(the statement would silently exclude configurations)")
    lam = h.get("laplacian_floor")
    if lam is not None:
        if not isinstance(lam, (int, float)) or isinstance(lam, bool) or not (0 < lam < math.inf):
            raise _Reject(f"header field 'laplacian_floor': null or a finite number > 0, got {lam!r}")
        if not _laplacian_floor_holds(sc, _exact(lam)):
            raise _Reject(f"header field 'laplacian_floor': L^2 - {lam!r} L is not positive semidefinite "
                          "(not a floor of the Laplacian's nonzero eigenvalues)")
    return {"scenario": sc.to_dict(), "hash": sc.content_hash(), "statement": statement,
            "laplacian_floor": lam, "offsets_consistent": true_min == 0,
            "coordinates": coords, "epsilon": eps, "boundary_clearance": b,
            "k_lo": float(k_lo), "k_hi": math.inf if k_hi is None else float(k_hi),
            "t_coordinate": k_coord == "t", "D": D,
            "scale": (dhi - dlo).tolist()}


def _replay(split: np.ndarray, dlo: np.ndarray, dhi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check 2: parse the preorder tree and return the leaf boxes (L, D) in preorder."""
    Dt = dlo.size
    if split.ndim != 1:
        raise _Reject(f"split: expected a 1-d array, got shape {split.shape}")
    s = split.astype(np.int64)
    los, his = [], []
    stack = [(dlo.copy(), dhi.copy())]
    pos = 0
    n_nodes = s.size
    while stack:
        if pos >= n_nodes:
            raise _Reject(f"split: the tree is incomplete ({len(stack)} node(s) missing after {n_nodes} entries)")
        lo, hi = stack.pop()
        c = int(s[pos])
        pos += 1
        if c == -1:
            los.append(lo)
            his.append(hi)
            continue
        if not 0 <= c < Dt:
            raise _Reject(f"split[{pos - 1}] = {c}: not -1 and not a coordinate index in 0..{Dt - 1}")
        m = np.float64(0.5) * (lo[c] + hi[c])
        first_hi, second_lo = hi.copy(), lo.copy()
        first_hi[c] = m
        second_lo[c] = m
        stack.append((second_lo, hi))   # popped after the whole first subtree: preorder
        stack.append((lo, first_hi))
    if pos != n_nodes:
        raise _Reject(f"split: {n_nodes - pos} entries left over after the tree is complete")
    if not los:
        return np.zeros((0, Dt)), np.zeros((0, Dt))
    return np.array(los), np.array(his)


def recheck_certificate(path: str | Path, executor: Any = None,
                        max_subdivision: int = DEFAULT_MAX_SUBDIVISION,
                        batch_size: int | None = None) -> RecheckResult:
    """Re-verify a certificate file with arb: everything of docs/certificate.md, "What the re-check verifies".

    1. The header is well formed, ``scenario_hash`` matches, the coordinates choice is allowed
       (relative: no obstacles and boundary clearance >= d), the domain contains the region's
       image (and the t range), ``gamma_min`` is min gamma_d (computed exactly in rationals).
    2. The tree parses and its leaves, replayed from the domain with the float64 midpoint rule,
       number L = len(rule) = len(bound) = len(info).
    3. Every leaf: rule 0, arb proves the statement's function > 0 on the box (subdividing it
       by bisection of the widest coordinate, relative to the domain, up to ``max_subdivision``
       levels, where sub-boxes proved outside the region need nothing more) and ``bound`` is not
       above arb's upper enclosure at the box centre (at k.lo and k.hi, or at the centre t);
       rule 1, the named constraint is violated on the whole box; rule 2 (statement "S"),
       every distance is >= d on the box.  Any other code is a failure.

    Parameters
    ----------
    path : str or Path
        The ``certificate.npz``.
    executor : navsym.executor.Executor, optional
        Leaves are checked in batches through ``executor.imap``; serial when None.
    max_subdivision : int
        Bisection depth bound for rule-0 leaves (at most 2**max_subdivision sub-boxes each).
    batch_size : int, optional
        Leaves per task (default: about 4 tasks per worker, between 16 and 2048 leaves).

    Returns
    -------
    RecheckResult
        ``ok`` only if every check passed; a leaf that could not be verified is a failure.

    Raises
    ------
    ParameterError
        If the file cannot be read as an npz archive, or for a bad ``max_subdivision``.

    Example
    -------
    >>> r = recheck_certificate("certificate.npz")     # doctest: +SKIP
    >>> print(r.summary())                              # doctest: +SKIP
    """
    if isinstance(max_subdivision, bool) or not isinstance(max_subdivision, int) or not 0 <= max_subdivision <= 30:
        raise ParameterError(f"argument max_subdivision: an integer in 0..30, got {max_subdivision!r}")
    t0 = time.perf_counter()
    p = Path(path)
    # untrusted file: limits before reading, only the format's members (navsym.certify.statement)
    arrays = _statement.read_certificate(p)
    res = _recheck_arrays(arrays, p, executor, max_subdivision, batch_size, t0)
    return _with_payload_check(res, arrays)


def _with_payload_check(res: RecheckResult, arrays: dict[str, np.ndarray]) -> RecheckResult:
    """The re-check's result with the payload hash verified (navsym.certify.statement.payload_problem):
    a mismatch is one more failure, whatever the leaves said."""
    msg = _statement.payload_problem(arrays)
    if msg is None:
        return res
    return dataclasses.replace(res, ok=False, failures=[*res.failures, msg], n_failures=res.n_failures + 1)


def _recheck_arrays(arrays: dict[str, np.ndarray], p: Path, executor: Any, max_subdivision: int,
                    batch_size: int | None, t0: float) -> RecheckResult:
    """The checks of :func:`recheck_certificate` on the arrays of one certificate (and, for rule 4,
    of the embedded interior certificate, re-checked whole first)."""
    stated = None

    def reject(msg: str, leaves: int = 0) -> RecheckResult:
        return RecheckResult(False, leaves, [msg], time.perf_counter() - t0, 1,
                             max_subdivision=max_subdivision, path=str(p), statement=stated)

    if "links" in arrays and "header" in arrays:  # the aggregate-bound certificate (navsym.certify.aggcert)
        from .aggcert import KIND, recheck_aggregate

        try:
            h = _parse_header(arrays["header"])
        except _Reject as exc:
            return reject(str(exc))
        if h.get("kind") == KIND:
            fails = recheck_aggregate(h, arrays)
            return RecheckResult(not fails, len(arrays["links"]), fails[:_MAX_FAILURE_LINES],
                                 time.perf_counter() - t0, len(fails), path=str(p))
    missing = [key for key in ("header", "split", "rule", "bound", "info") if key not in arrays]
    if missing:
        return reject(f"certificate: missing array(s) {', '.join(missing)}")
    interior_ok = False
    if "interior_header" in arrays:
        sub = {key[len("interior_"):]: v for key, v in arrays.items() if key.startswith("interior_")}
        sub_res = _recheck_arrays(sub, p, executor, max_subdivision, batch_size, t0)
        if not sub_res.ok:
            return reject("interior certificate (rule 4): " + (sub_res.failures[0] if sub_res.failures
                                                                else "rejected"))
        interior_ok = True
    try:
        h = _statement.parse_header(arrays["header"])
        if h.get("statement") == "safe_set":  # its own header and rules (docs/certificate.md, "safe_set")
            from .arb_safeset import recheck_safe_set
            return recheck_safe_set(p, executor=executor, max_subdivision=max_subdivision, batch_size=batch_size)
        stated = _statement.validate_statement(h)  # what is claimed; vacuous statements refused
        cx = _context(h)
        cx["interior_ok"] = False
        if interior_ok:
            _interior_matches(h, _parse_header(arrays["interior_header"]))
            cx["interior_ok"] = True
        dom = h["domain"]
        dlo, dhi = np.asarray(dom["lo"], dtype=float), np.asarray(dom["hi"], dtype=float)
        split = arrays["split"]
        if split.dtype.kind not in "iu":
            raise _Reject(f"split: expected an integer array, got dtype {split.dtype}")
        LO, HI = _replay(split, dlo, dhi)
    except (_Reject, _statement.StatementError) as exc:
        return reject(str(exc))
    L = len(LO)
    rule, bound, info = arrays["rule"], arrays["bound"], arrays["info"]
    try:
        if rule.shape != (L,) or bound.shape != (L,) or info.shape != (L, 3):
            raise _Reject(f"rule/bound/info: shapes {rule.shape}, {bound.shape}, {info.shape} do not match "
                          f"the {L} leaves of the tree (expected ({L},), ({L},), ({L}, 3))")
        if rule.dtype.kind not in "iu" or info.dtype.kind not in "iu" or bound.dtype.kind != "f":
            raise _Reject(f"rule/bound/info: dtypes {rule.dtype}, {bound.dtype}, {info.dtype} (expected "
                          "integers, float64, integers)")
    except _Reject as exc:
        return reject(str(exc), L)
    cx["max_subdivision"] = max_subdivision
    workers = 1 if executor is None else max(1, int(getattr(executor, "workers", 1)))
    if batch_size is None:
        batch_size = int(min(2048, max(16, math.ceil(L / (4 * workers)))))
    tasks = ((cx, s, LO[s:s + batch_size], HI[s:s + batch_size], rule[s:s + batch_size].astype(int),
              bound[s:s + batch_size].astype(float), info[s:s + batch_size].astype(int))
             for s in range(0, L, batch_size))
    if executor is None:
        results = map(_check_batch, tasks)
    else:
        results = executor.imap(_check_batch, tasks)
    failures: list[str] = []
    n_fail = subdivided = evaluations = 0
    for res in results:
        n_fail += len(res["failures"])
        subdivided += res["subdivided"]
        evaluations += res["evaluations"]
        for line in res["failures"]:
            if len(failures) < _MAX_FAILURE_LINES:
                failures.append(line)
    counts = {int(r): int(c) for r, c in zip(*np.unique(rule, return_counts=True))}
    return RecheckResult(n_fail == 0, L, failures, time.perf_counter() - t0, n_fail, counts,
                         subdivided, evaluations, max_subdivision, str(p), stated)


def _interior_matches(h: dict[str, Any], sub: dict[str, Any]) -> None:
    """Rule 4: the embedded certificate states S° > 0 for this scenario without obstacles, in
    relative coordinates with boundary clearance d, epsilon <= this one, a k range containing this one."""
    sc = Scenario.from_dict(h["scenario"])
    want = sc.replace(obstacles=[]).to_dict()
    if sub.get("scenario") != want:
        raise _Reject("interior certificate (rule 4): its scenario is not this scenario without obstacles")
    if sub.get("statement") != "S" or h.get("statement") != "S":
        raise _Reject("interior certificate (rule 4): statement 'S' needed in both certificates")
    if sub.get("coordinates") != "relative" or h.get("coordinates") != "absolute":
        raise _Reject("interior certificate (rule 4): relative coordinates inside an absolute certificate needed")
    sreg, reg = _region_dict(sub.get("region")), _region_dict(h.get("region"))
    if _exact(_boundary_clearance(sreg)) != _exact(sc.d):
        raise _Reject(f"interior certificate (rule 4): boundary clearance {_boundary_clearance(sreg)!r} is not "
                      f"d = {sc.d!r}")
    if not _exact(float(sreg["epsilon"])) <= _exact(float(reg["epsilon"])):
        raise _Reject("interior certificate (rule 4): its epsilon is larger than this certificate's")
    if sreg.get("box") is not None:
        raise _Reject("interior certificate (rule 4): a region box is not allowed there")
    k, sk = h["k"], sub.get("k") or {}
    lo_ok = isinstance(sk.get("lo"), (int, float)) and _exact(float(sk["lo"])) <= _exact(float(k["lo"]))
    hi_ok = sk.get("hi") is None or (k.get("hi") is not None and _exact(float(sk["hi"])) >= _exact(float(k["hi"])))
    if not (lo_ok and hi_ok):
        raise _Reject(f"interior certificate (rule 4): its k range {sk!r} does not contain this one's {k!r}")


def _scenario_of(cx: dict[str, Any]) -> Scenario:
    from ..executor import worker_cache

    return worker_cache(("navsym.certify.arb", cx["hash"]), lambda: Scenario.from_dict(cx["scenario"]))


def _check_batch(task: tuple) -> dict[str, Any]:
    """Task function (module level, for the executor): check a batch of leaves."""
    cx, start, LO, HI, rules, bounds, infos = task
    sc = _scenario_of(cx)
    out = {"failures": [], "subdivided": 0, "evaluations": 0}
    with ctx.workprec(PRECISION):
        checker = _LeafChecker(sc, cx)
        for r in range(len(LO)):
            msg = checker.check(LO[r], HI[r], int(rules[r]), float(bounds[r]), infos[r])
            if msg is not None:
                out["failures"].append(f"leaf {start + r} (rule {int(rules[r])}): {msg}")
        out["subdivided"] = checker.subdivided
        out["evaluations"] = checker.evaluations
    return out


class _LeafChecker:
    """Check 3 for one leaf at a time, at the current arb precision."""

    #: the algebraic forms tried for rule 0, in order (see :meth:`_lower`)
    FORMS = ("square", "ratio", "product")

    def __init__(self, sc: Scenario, cx: dict[str, Any]):
        self.sc = sc
        self.cx = cx
        self.D = cx["D"]
        self.coords = cx["coordinates"]
        self.statement = cx["statement"]
        self.eps2 = arb(cx["epsilon"]) ** 2
        b = arb(cx["boundary_clearance"])
        Rb = arb(sc.R) - b
        self.Rb2 = Rb * Rb
        self.R2b2 = 4 * Rb * Rb                     # relative: ||q_a - q_1|| <= 2 (R - b)
        self.d2 = arb(sc.d) ** 2
        self.Rd = arb(sc.R) - arb(sc.d)
        self.scale = np.asarray(cx["scale"], dtype=float)
        self.max_depth = cx["max_subdivision"]
        self.subdivided = 0
        self.evaluations = 0

    # -- pieces --------------------------------------------------------------------------------
    def _t(self, lo: np.ndarray, hi: np.ndarray) -> arb:
        if self.cx["t_coordinate"]:
            return _t_from_coordinate(float(lo[self.D]), float(hi[self.D]))
        return _t_ball(self.cx["k_lo"], self.cx["k_hi"])

    def _q(self, lo: np.ndarray, hi: np.ndarray) -> list[list[arb]]:
        return _positions(self.sc, self.coords, lo[:self.D], hi[:self.D])

    def _lower(self, lo: np.ndarray, hi: np.ndarray, t: arb, clamp: bool = True) -> arb | None:
        """The arb enclosure whose lower end must be > 0 (S, or min over i of P_i) over
        box ∩ region (the r^2 balls clamped to the region, see :func:`_evaluate`); the constant
        +1 when no point of the box is in the region (nothing to prove there)."""
        self.evaluations += 1
        region = (self.eps2, self.Rb2 if self.coords == "absolute" else None) if clamp else None
        # algebraic forms of the same definitions ("square": the inner products as differences of
        # squares, the tightest over boxes; "ratio": the product rule divided through by beta;
        # "product": (10), (12) literally); all are enclosures.  The others are tried only where
        # "square" has no enclosure (a factor not bounded away from 0): on a box where it is not
        # positive they are not either (measured), and bisecting is cheaper than trying them
        best = None
        for form in self.FORMS:
            if best is not None:
                break
            try:
                low = self._function(_evaluate(self.sc, self.coords, lo[:self.D], hi[:self.D], t,
                                               form=form, region=region))
            except _NoRegionPoint:
                return _ONE
            if low is not None and low > 0:
                return low
            if low is not None and (best is None or low.lower() > best.lower()):
                best = low
        return best

    def _function(self, v: ArbValues) -> arb | None:
        """S, or the min over i of P_i, of an evaluation (None where not enclosed)."""
        if v.S is None:
            return None
        if self.statement == "S":
            return v.S
        low = v.P[0]
        for p in v.P[1:]:
            low = low.min(p)
        return low

    def _r2(self, q, a: int, b: int) -> arb:
        return sum((_sq(q[a][m] - q[b][m]) for m in range(self.sc.dim)), _ZERO)

    def _r2_obstacle(self, q, a: int, t: int) -> arb:
        p = self.sc.obstacles[t]
        return sum((_sq(q[a][m] - arb(float(p[m]))) for m in range(self.sc.dim)), _ZERO)

    def _outside(self, q, typ: int, a: int, b: int) -> str | None:
        """None if constraint (typ, a, b) of rule 1 is proved violated on the whole box."""
        N, s = self.sc.n_agents, self.sc.n_obstacles
        if typ == 0:
            if not (0 <= a < N and 0 <= b < N and a != b):
                return f"info (0, {a}, {b}) does not name two distinct agents"
            return None if self._r2(q, a, b) < self.eps2 else f"agents {a}, {b} not proved closer than epsilon"
        if typ == 1:
            if not (0 <= a < N and 0 <= b < s):
                return f"info (1, {a}, {b}) does not name an agent and an obstacle"
            return None if self._r2_obstacle(q, a, b) < self.eps2 else \
                f"agent {a} and obstacle {b} not proved closer than epsilon"
        if typ == 2:
            if not 0 <= a < N:
                return f"info (2, {a}, {b}) does not name an agent"
            rho2 = sum((_sq(x) for x in q[a]), _ZERO)
            if self.coords == "absolute":
                return None if rho2 > self.Rb2 else \
                    f"agent {a} not proved farther than R - boundary clearance from the centre"
            # relative: q_a - q_1 longer than 2 (R - b) means no placement in the region
            if a == 0:
                return "info (2, 0, .) in relative coordinates: agent 1 is the origin"
            return None if rho2 > self.R2b2 else \
                f"agent {a} not proved farther than 2 (R - boundary clearance) from agent 1 (relative)"
        return f"info type {typ} is not 0, 1 or 2"

    def _any_outside(self, q) -> bool:
        N = self.sc.n_agents
        for a in range(N):
            if self._outside(q, 2, a, 0) is None and (self.coords == "absolute" or a > 0):
                return True
            for b in range(a + 1, N):
                if self._r2(q, a, b) < self.eps2:
                    return True
            for t in range(self.sc.n_obstacles):
                if self._r2_obstacle(q, a, t) < self.eps2:
                    return True
        return False

    def _far(self, q) -> str | None:
        N = self.sc.n_agents
        for a in range(N):
            for b in range(a + 1, N):
                if not self._r2(q, a, b) >= self.d2:
                    return f"agents {a}, {b} not proved at least d apart"
            for t in range(self.sc.n_obstacles):
                if not self._r2_obstacle(q, a, t) >= self.d2:
                    return f"agent {a} and obstacle {t} not proved at least d apart"
            if self.coords == "absolute":
                if not (self.Rd >= 0 and sum((_sq(x) for x in q[a]), _ZERO) <= self.Rd * self.Rd):
                    return f"agent {a} not proved at least d from the boundary"
        return None

    def _prove(self, lo: np.ndarray, hi: np.ndarray, depth: int) -> str | None:
        """None if the function is proved > 0 on the box part that meets the region."""
        t = self._t(lo, hi)
        low = self._lower(lo, hi, t)
        if low is not None and low > 0:
            return None
        if depth and self._any_outside(self._q(lo, hi)):
            return None          # a sub-box with no point of the region needs no proof
        if depth >= self.max_depth:
            return (f"not proved > 0 within {self.max_depth} bisection levels "
                    f"(a sub-box at depth {depth} has enclosure lower end "
                    f"{'-inf' if low is None else repr(_lower_float(low))})")
        mid = 0.5 * (lo + hi)
        if depth and depth % 4 == 0:  # now and then: a false leaf is reported without 2^10 boxes
            cv = self._lower(mid, mid, self._t(mid, mid))
            if cv is not None and cv.upper() <= 0:
                return f"the function is <= {_upper_float(cv):.6g} at a point of the box"
        return self._bisect(self._prove, lo, hi, depth)

    def _bisect(self, check, lo: np.ndarray, hi: np.ndarray, depth: int) -> str | None:
        """``check`` on both halves of the box, split at the midpoint of its widest scaled coordinate."""
        c = int(np.argmax((hi - lo) / self.scale))
        m = np.float64(0.5) * (lo[c] + hi[c])
        if not lo[c] < m < hi[c]:
            return "the box cannot be bisected further"
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[c] = m
        b_lo[c] = m
        return check(lo, a_hi, depth + 1) or check(b_lo, hi, depth + 1)

    def _bound_at_centre(self, lo: np.ndarray, hi: np.ndarray, bound: float) -> str | None:
        mid = np.float64(0.5) * (lo + hi)
        if self.cx["t_coordinate"]:
            ts = [_t_from_coordinate(float(mid[self.D]), float(mid[self.D]))]
        else:
            ks = {self.cx["k_lo"], self.cx["k_hi"]} - {math.inf}
            ts = [_t_ball(k, k) for k in sorted(ks)]
        for t in ts:
            where = "at the box centre"
            if not self._in_region(mid):
                # the centre is not in the region: the bound holds on box ∩ region only, so it is
                # compared with the upper end of the enclosure over box ∩ region
                where = "over the box's part in the region (its centre is not in the region)"
                v = self._lower(lo, hi, self._t(lo, hi) if self.cx["t_coordinate"] else t)
                if v is _ONE:
                    continue  # no point of the region in the box: every bound holds vacuously
            else:
                v = self._lower(mid, mid, t)
            if v is None:
                return f"the claimed bound cannot be checked: no enclosure {where}"
            up = v.upper()
            if arb(bound) > up:
                return (f"claimed bound {bound!r} is above the arb upper enclosure {_upper_float(up)!r} "
                        f"{where} (a false claim)")
        return None

    def _in_region(self, x: np.ndarray) -> bool:
        """The point x (coordinates) is proved to lie in the region's clearance constraints."""
        q = self._q(x, x)
        N = self.sc.n_agents
        for a in range(N):
            for b in range(a + 1, N):
                if not self._r2(q, a, b) >= self.eps2:
                    return False
            for t in range(self.sc.n_obstacles):
                if not self._r2_obstacle(q, a, t) >= self.eps2:
                    return False
            if self.coords == "absolute" and not sum((_sq(v) for v in q[a]), _ZERO) <= self.Rb2:
                return False
        return True

    # -- one leaf --------------------------------------------------------------------------------
    def check(self, lo: np.ndarray, hi: np.ndarray, rule: int, bound: float, info: np.ndarray) -> str | None:
        if rule == 0:
            if not (math.isfinite(bound) and bound > 0):
                return f"bound {bound!r} is not a finite number > 0"
            msg = self._bound_at_centre(lo, hi, bound)
            if msg:
                return msg
            before = self.evaluations
            msg = self._prove(lo, hi, 0)
            if self.evaluations > before + 1:
                self.subdivided += 1
            return msg
        if rule == 1:
            return self._outside(self._q(lo, hi), int(info[0]), int(info[1]), int(info[2]))
        if rule == 2:
            if self.statement != "S":
                return "rule 2 (far) is valid for statement 'S' only"
            return self._far(self._q(lo, hi))
        if rule == 3:
            if self.statement != "S":
                return "rule 3 (formation) is valid for statement 'S' only"
            if not self.cx["offsets_consistent"]:
                return "rule 3 (formation) needs exactly consistent offsets (min gamma_d = 0)"
            if self.cx["laplacian_floor"] is None:
                return "rule 3 (formation) needs the header field 'laplacian_floor'"
            return self._formation(lo, hi, 0)
        if rule == 4:
            if self.statement != "S" or self.coords != "absolute":
                return "rule 4 (interior) is valid for statement 'S' in absolute coordinates only"
            if not self.cx.get("interior_ok"):
                return "rule 4 (interior) needs an embedded interior certificate that re-checks"
            return self._interior(self._q(lo, hi))
        return f"rule code {rule} is not known to this re-check (codes 0 to 4)"

    def _interior(self, q) -> str | None:
        """Rule 4: every agent at least d from the boundary and from every obstacle on the box."""
        for a in range(self.sc.n_agents):
            if not (self.Rd >= 0 and sum((_sq(x) for x in q[a]), _ZERO) <= self.Rd * self.Rd):
                return f"agent {a} not proved at least d from the boundary"
            for t in range(self.sc.n_obstacles):
                if not self._r2_obstacle(q, a, t) >= self.d2:
                    return f"agent {a} and obstacle {t} not proved at least d apart"
        return None

    def _formation_sides(self, lo: np.ndarray, hi: np.ndarray) -> tuple[arb | None, arb] | None:
        """(4 lambda E_min^2, gamma_d |c|^2) on box ∩ region (first None where |sigma_i|^2 has no
        enclosure); None when the box has no point of the region."""
        self.evaluations += 1
        region = (self.eps2, self.Rb2 if self.coords == "absolute" else None)
        try:
            v = _evaluate(self.sc, self.coords, lo[:self.D], hi[:self.D], self._t(lo, hi), form="square",
                          region=region)
        except _NoRegionPoint:
            return None
        if v.sigma2 is None:
            return None, _ZERO
        t = self._t(lo, hi)
        E = [(-(v.beta_t + b)).exp() for b in v.beta_i_t]
        c2 = _ZERO
        for Ei, bi, s2 in zip(E, v.beta_i_t, v.sigma2):
            ci = _mul(_mul(Ei, v.beta_t + bi), t)
            c2 += _mul(_sq(ci), s2.max(_ZERO))  # |sigma_i|^2 >= 0: its enclosure's lower end may not be
        emin = E[0]
        for Ei in E[1:]:
            emin = emin.min(Ei)
        return 4 * arb(self.cx["laplacian_floor"]) * _sq(emin), _mul(v.gamma_d, c2)

    def _formation(self, lo: np.ndarray, hi: np.ndarray, depth: int) -> str | None:
        """Rule 3 on box ∩ region: gamma_d |c|^2 < 4 lambda min_i E_i^2, with E_i = e^{-beta^t - beta_i^t}
        and c_i = E_i (beta^t + beta_i^t) t |sigma_i| (docs/certificate.md), |sigma_i|^2 from the square
        form, bisecting if needed."""
        sides = self._formation_sides(lo, hi)
        if sides is None:
            return None
        if sides[0] is not None and sides[0] > sides[1]:
            return None
        if depth and depth % 4 == 0:  # a false leaf is reported without 2^depth sub-boxes
            mid = np.float64(0.5) * (lo + hi)
            if self._in_region(mid):
                pt = self._formation_sides(mid, mid)
                if pt is not None and pt[0] is not None and pt[0] <= pt[1]:
                    return "the inequality of rule 3 fails at a point of the box"
        if depth >= self.max_depth + RULE3_EXTRA_DEPTH:
            return f"rule 3 (formation) not proved within {self.max_depth + RULE3_EXTRA_DEPTH} bisection levels"
        return self._bisect(self._formation, lo, hi, depth)
