"""The arb re-check of safe-set certificates and of start membership (docs/certificate.md,
"What the re-check verifies for 'safe_set'").

Like :mod:`navsym.certify.arb`, this is the second implementation: every graph constant is
recomputed exactly in rationals (flint ``fmpq_mat``), every function from the definitions in arb
(:func:`navsym.certify.arb._evaluate`); nothing is taken from the CasADi model, the interval walk
or :mod:`navsym.certify.safeset`.
"""

from __future__ import annotations

import math
import time
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
from flint import arb, ctx, fmpq, fmpq_mat

from ..errors import ParameterError
from ..scenario import Scenario
from .arb import (
    DEFAULT_MAX_SUBDIVISION,
    PRECISION,
    RecheckResult,
    _evaluate,
    _laplacian_floor_holds,
    _lower_float,
    _mul,
    _NoRegionPoint,
    _parse_header,
    _pos_pow,
    _Reject,
    _replay,
    _sq,
    _sqrt,
    _t_ball,
)

__all__ = ["recheck_safe_set", "start_in_safe_set", "exact_constants"]

_MAX_FAILURE_LINES = 10


def _fr(x: Fraction) -> arb:
    return arb(fmpq(x.numerator, x.denominator))


def exact_constants(sc: Scenario) -> dict[str, Any]:
    """Shape p (p_1 = 0), R_ij, rho_i, g_ij and the degrees, exactly (rationals), from the
    definitions of docs/maths.md section 10; raises _Reject for inconsistent offsets or a
    disconnected graph."""
    N, n = sc.n_agents, sc.dim
    p: list[list[Fraction] | None] = [None] * N
    p[0] = [Fraction(0)] * n
    changed = True
    while changed:  # propagate q_i - q_j = c_ij (a fixed point: no search order to trust)
        changed = False
        for i, j, c in sc.edges:
            cc = [Fraction(float(x)) for x in c]
            if p[i] is not None:
                want = [a - b for a, b in zip(p[i], cc)]
                if p[j] is None:
                    p[j], changed = want, True
                elif p[j] != want:
                    raise _Reject("offsets: not exactly consistent (no shape p with p_i - p_j = c_ij)")
            if p[j] is not None and p[i] is None:
                p[i], changed = [a + b for a, b in zip(p[j], cc)], True
    if any(x is None for x in p):
        raise _Reject("formation graph: not connected")
    L = [[0] * N for _ in range(N)]
    for i, j, _ in sc.edges:
        L[i][i] += 1
        L[j][j] += 1
        L[i][j] -= 1
        L[j][i] -= 1
    Lg = fmpq_mat(N - 1, N - 1, [L[r][c] for r in range(1, N) for c in range(1, N)])

    def quad(a: list[Fraction]) -> Fraction:  # a^T L^+ a for a orthogonal to 1 (node 0 grounded)
        rhs = fmpq_mat(N - 1, 1, [fmpq(x.numerator, x.denominator) for x in a[1:]])
        z = Lg.solve(rhs)
        zs = [Fraction(0)] + [Fraction(int(z[r, 0].p), int(z[r, 0].q)) for r in range(N - 1)]
        return sum((x * y for x, y in zip(a, zs)), Fraction(0))

    R, g, d2 = {}, {}, {}
    for i in range(N):
        for j in range(i + 1, N):
            a = [Fraction(0)] * N
            a[i], a[j] = Fraction(1), Fraction(-1)
            R[(i, j)] = quad(a)
            d2[(i, j)] = sum(((x - y) ** 2 for x, y in zip(p[i], p[j])), Fraction(0))
            if d2[(i, j)] == 0:
                raise _Reject(f"shape: agents {i + 1} and {j + 1} share a formation point")
            g[(i, j)] = d2[(i, j)] / R[(i, j)]
    rho = []
    for i in range(N):
        a = [Fraction(-1, N)] * N
        a[i] += 1
        rho.append(quad(a))
    return {"p": p, "R": R, "g": g, "delta2": d2, "rho": rho, "max_degree": max(L[i][i] for i in range(N))}


def _num(h: dict, key: str, positive: bool = True) -> float:
    v = h.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise _Reject(f"header field {key!r}: expected a finite number {'>' if positive else '>='} 0, got {v!r}")
    return float(v)


def _context(h: dict[str, Any]) -> dict[str, Any]:
    """Checks 1-3 of the safe-set re-check; returns what the leaf checks need."""
    if h.get("format") != "navsym.certificate/1":
        raise _Reject(f"header field 'format': got {h.get('format')!r}")
    if h.get("statement") != "safe_set":
        raise _Reject(f"header field 'statement': expected 'safe_set', got {h.get('statement')!r}")
    try:
        sc = Scenario.from_dict(h.get("scenario"))
    except (ValueError, TypeError) as exc:
        raise _Reject(f"header field 'scenario': {exc}") from None
    if h.get("scenario_hash") != sc.content_hash():
        raise _Reject("header field 'scenario_hash': does not match the scenario")
    if h.get("coordinates") != "relative":
        raise _Reject("header field 'coordinates': the safe-set walk is in relative coordinates")
    kk = h.get("k") or {}
    if not isinstance(kk, dict) or kk.get("lo") != kk.get("hi"):
        raise _Reject("header field 'k': a single k (lo = hi) is expected")
    k = _num(kk, "lo")
    c = _num(h, "level")
    alpha = _num(h, "alpha")
    M = _num(h, "M", positive=False)
    eps = _num(h, "epsilon")
    lam = _num(h, "laplacian_floor")
    lam_bar = _num(h, "laplacian_max")
    D = _num(h, "drift", positive=False)
    tube = h.get("tube")
    N, n = sc.n_agents, sc.dim
    if not isinstance(tube, list) or len(tube) != N:
        raise _Reject(f"header field 'tube': a list of {N} numbers expected")
    if sc.lam > (1 + sc.d ** 4) / sc.d ** 4:
        raise _Reject("scenario: lambda > (1 + d^4)/d^4 (beta factors leave [0, 1])")
    ex = exact_constants(sc)
    # exact checks
    cl = h.get("contact_levels")
    if not isinstance(cl, dict):
        raise _Reject("header field 'contact_levels': missing")
    for (i, j), gv in ex["g"].items():
        key = f"{i + 1},{j + 1}"
        if cl.get(key) != float(gv):
            raise _Reject(f"header field 'contact_levels': g_{key} = {cl.get(key)!r}, but |p_i - p_j|^2 / R_ij "
                          f"= {gv} = {float(gv)!r} exactly")
    if not _laplacian_floor_holds(sc, Fraction(lam)):
        raise _Reject(f"header field 'laplacian_floor': L^2 - {lam!r} L is not positive semidefinite")
    if not Fraction(lam_bar) >= 2 * ex["max_degree"]:
        raise _Reject(f"header field 'laplacian_max': {lam_bar!r} < 2 max degree = {2 * ex['max_degree']}")
    # arb checks
    e = arb(1).exp()
    ec = e * arb(c)
    for (i, j), gv in ex["g"].items():
        if not ec < _fr(gv):
            raise _Reject(f"(C1): e c is not proved < g_{i + 1},{j + 1} = {float(gv):.6g} (level too high)")
        floor = _fr(ex["delta2"][(i, j)]).sqrt() - (ec * _fr(ex["R"][(i, j)])).sqrt()
        if not arb(eps) <= floor:
            raise _Reject(f"header field 'epsilon': {eps!r} is not proved <= |Delta_ij| - sqrt(e c R_ij) for "
                          f"agents {i + 1}, {j + 1}")
    dom = h.get("domain") or {}
    dlo, dhi = np.asarray(dom.get("lo", []), dtype=float), np.asarray(dom.get("hi", []), dtype=float)
    if dlo.shape != ((N - 1) * n,) or dhi.shape != dlo.shape:
        raise _Reject(f"header field 'domain': {(N - 1) * n} relative coordinates expected")
    p = ex["p"]
    for j in range(1, N):
        half = (ec * _fr(ex["R"][(0, j)])).sqrt()
        for m in range(n):
            centre = _fr(p[j][m] - p[0][m])
            col = (j - 1) * n + m
            if not (arb(dlo[col]) <= centre - half and arb(dhi[col]) >= centre + half):
                raise _Reject(f"header field 'domain': coordinate {col} does not contain p_j - p_1 +- "
                              f"sqrt(e c R_1j) (agent {j + 1})")
    if not arb(alpha) <= 4 * arb(lam) / (e * e):
        raise _Reject(f"header field 'alpha': {alpha!r} is not proved <= 4 lambda / e^2 (rule 2 would not hold)")
    if not arb(D) >= 2 * arb(M) * ec.sqrt() / arb(alpha):
        raise _Reject(f"header field 'drift': {D!r} is not proved >= 2 M sqrt(e c) / alpha")
    for i in range(N):
        if not arb(float(tube[i])) >= (ec * _fr(ex["rho"][i])).sqrt():
            raise _Reject(f"header field 'tube': tau_{i + 1} = {tube[i]!r} is not proved >= sqrt(e c rho_i)")
    return {"scenario": h["scenario"], "hash": h["scenario_hash"], "k": k, "level": c, "alpha": alpha, "M": M,
            "epsilon": eps, "lam": lam, "lam_bar": lam_bar, "scale": (dhi - dlo).tolist(), "D": (N - 1) * n}


class _SafeLeafChecker:
    """Rules 1, 2, 4, 5, 6 of the statement "safe_set" on one leaf, in arb (inner scenario, relative)."""

    def __init__(self, sc: Scenario, cx: dict[str, Any]):
        self.sc = sc.replace(obstacles=[])
        self.N, self.n = sc.n_agents, sc.dim
        self.cx = cx
        self.t = _t_ball(cx["k"], cx["k"])
        self.eps2 = _sq(arb(cx["epsilon"]))
        self.d2 = _sq(arb(sc.d))
        self.level = arb(cx["level"])
        self.alpha = arb(cx["alpha"])
        self.M = arb(cx["M"])
        self.lam = arb(cx["lam"])
        self.sNlb = (arb(self.N) * arb(cx["lam_bar"])).sqrt()
        self.scale = np.asarray(cx["scale"], dtype=float)
        self.max_depth = cx["max_subdivision"]
        self.subdivided = 0
        self.evaluations = 0

    def _q(self, lo, hi):
        from .arb import _positions

        return _positions(self.sc, "relative", lo, hi)

    def _r2(self, q, a, b):
        return sum((_sq(q[a][m] - q[b][m]) for m in range(self.n)), arb(0))

    def _eval(self, lo, hi, gradients=True):
        self.evaluations += 1
        return _evaluate(self.sc, "relative", lo, hi, self.t, need_gradients=gradients, form="square",
                         region=(self.eps2, None))

    def _bisect(self, check, lo, hi, depth):
        if depth >= self.max_depth:
            return f"not proved within {self.max_depth} bisection levels"
        c = int(np.argmax((hi - lo) / self.scale))
        m = np.float64(0.5) * (lo[c] + hi[c])
        if not lo[c] < m < hi[c]:
            return "the box cannot be bisected further"
        a_hi, b_lo = hi.copy(), lo.copy()
        a_hi[c] = m
        b_lo[c] = m
        if depth == 0:
            self.subdivided += 1
        return check(lo, a_hi, depth + 1) or check(b_lo, hi, depth + 1)

    def _drift_ok(self, v, lo, hi) -> bool:
        """M_box <= M (docs/maths.md section 10): the structured bound from the square form's beta_i^t
        and |sigma_i|^2, else the direct one |sum_i grad_i phi~_i| / (N sqrt(gamma_d)) with the
        gradients of (10) from the ratio form."""
        if self._drift_structured(v):
            return True
        g_lo = v.gamma_d.lower()
        if not g_lo > 0:
            return False
        try:
            vr = _evaluate(self.sc, "relative", lo, hi, self.t, form="ratio", region=(self.eps2, None))
        except _NoRegionPoint:
            return True
        if vr.grad_phi_i is None:
            return False
        V2 = arb(0)
        for m in range(self.n):
            V2 += _sq(sum((g[m] for g in vr.grad_phi_i), arb(0)))
        return bool(_sqrt(V2).upper() <= self.M * self.N * g_lo.sqrt())

    def _drift_structured(self, v) -> bool:
        if v.beta_i_t is None or v.sigma2 is None:
            return False
        w = [(-b).exp() for b in v.beta_i_t]
        r = [_mul(_mul(wi, bi), self.t) * _sqrt(s2) for wi, bi, s2 in zip(w, v.beta_i_t, v.sigma2)]
        w_hi, w_lo = w[0].upper(), w[0].lower()
        for x in w[1:]:  # arb max / min of the end points (exact), never an ordering through floats
            w_hi, w_lo = w_hi.max(x.upper()), w_lo.min(x.lower())
        spread = w_hi - w_lo
        rs = arb(0)
        for x in r:
            rs += x.upper()
        Mb = (spread * self.sNlb + _sqrt(v.gamma_d).upper() * rs) / self.N
        return bool(Mb <= self.M)

    def _above(self, lo, hi, depth):
        try:
            v = self._eval(lo, hi, gradients=False)
        except _NoRegionPoint:
            return None
        if v.phi is not None and v.phi >= self.level:
            return None
        # phi~ = gamma_d exp(-beta~^t) is increasing in gamma_d and decreasing in beta~ (t > 0), so
        # phi~ >= gamma_lo exp(-beta_hi^t) on the box: tighter than the ball product of two wide balls
        g_lo, b_hi = v.gamma_d.lower(), v.beta.upper()
        if g_lo >= 0 and b_hi >= 0:
            low = g_lo if b_hi == 0 else g_lo * (-(_pos_pow(b_hi, self.t))).exp()
            if low >= self.level:
                return None
        return self._bisect(self._above, lo, hi, depth)

    def _rate(self, lo, hi, depth):
        try:
            v = self._eval(lo, hi)
        except _NoRegionPoint:
            return None
        if v.S is not None and v.S >= _mul(self.alpha, v.gamma_d).upper() and self._drift_ok(v, lo, hi):
            return None
        if depth and self._rate_other(v):
            return None
        return self._bisect(self._rate, lo, hi, depth)

    def _rate_other(self, v) -> bool:
        """A sub-box may close by another of the leaf's valid reasons (above the level, far)."""
        return v.phi is not None and bool(v.phi >= self.level)

    def _formation(self, lo, hi, depth):
        try:
            v = self._eval(lo, hi)
        except _NoRegionPoint:
            return None
        if v.sigma2 is not None and v.beta_t is not None:
            E = [(-(v.beta_t + b)).exp() for b in v.beta_i_t]
            c2 = arb(0)
            for Ei, bi, s2 in zip(E, v.beta_i_t, v.sigma2):
                ci = _mul(_mul(Ei, v.beta_t + bi), self.t)
                c2 += _mul(_sq(ci), s2.max(arb(0)))
            emin = E[0]
            for Ei in E[1:]:
                emin = emin.min(Ei)
            val = 4 * self.lam * emin - 2 * _sqrt(self.lam * v.gamma_d) * _sqrt(c2)
            if val >= self.alpha and self._drift_ok(v, lo, hi):
                return None
        if depth and self._rate_other(v):
            return None
        return self._bisect(self._formation, lo, hi, depth)

    def check(self, lo, hi, rule: int, info) -> str | None:
        q = self._q(lo, hi)
        if rule == 1:
            a, b = int(info[1]), int(info[2])
            if int(info[0]) != 0 or not (0 <= a < self.N and 0 <= b < self.N and a != b):
                return f"info {tuple(int(x) for x in info)} does not name two agents (type 0)"
            return None if self._r2(q, a, b) < self.eps2 else f"agents {a}, {b} not proved closer than epsilon"
        if rule == 2:
            for a in range(self.N):
                for b in range(a + 1, self.N):
                    if not self._r2(q, a, b) >= self.d2:
                        return f"agents {a}, {b} not proved at least d apart"
            return None
        if rule == 4:
            msg = self._above(lo, hi, 0)
            return None if msg is None else f"phi~ >= level: {msg}"
        if rule == 5:
            msg = self._rate(lo, hi, 0)
            return None if msg is None else f"S~ >= alpha gamma_d and drift <= M: {msg}"
        if rule == 6:
            msg = self._formation(lo, hi, 0)
            return None if msg is None else f"formation with rate and drift <= M: {msg}"
        return f"rule code {rule} is not a safe-set rule (1, 2, 4, 5, 6)"


def _check_batch(task: tuple) -> dict[str, Any]:
    cx, start, LO, HI, rules, infos = task
    from ..executor import worker_cache

    sc = worker_cache(("navsym.certify.arb_safeset", cx["hash"]), lambda: Scenario.from_dict(cx["scenario"]))
    out = {"failures": [], "subdivided": 0, "evaluations": 0}
    with ctx.workprec(PRECISION):
        ch = _SafeLeafChecker(sc, cx)
        for r in range(len(LO)):
            msg = ch.check(LO[r], HI[r], int(rules[r]), infos[r])
            if msg is not None:
                out["failures"].append(f"leaf {start + r} (rule {int(rules[r])}): {msg}")
        out["subdivided"], out["evaluations"] = ch.subdivided, ch.evaluations
    return out


def recheck_safe_set(path: str | Path, executor: Any = None, max_subdivision: int = DEFAULT_MAX_SUBDIVISION,
                     batch_size: int | None = None) -> RecheckResult:
    """Re-verify a safe-set certificate (docs/certificate.md): header, exact graph constants, every
    arb condition, the tree, every leaf."""
    t0 = time.perf_counter()
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {key: z[key] for key in z.files}
    except (OSError, ValueError) as exc:
        raise ParameterError(f"certificate file {str(p)!r}: cannot read it as an npz archive ({exc})") from None

    def reject(msg: str, leaves: int = 0) -> RecheckResult:
        return RecheckResult(False, leaves, [msg], time.perf_counter() - t0, 1, max_subdivision=max_subdivision,
                             path=str(p))

    missing = [key for key in ("header", "split", "rule", "bound", "info") if key not in arrays]
    if missing:
        return reject(f"certificate: missing array(s) {', '.join(missing)}")
    try:
        h = _parse_header(arrays["header"])
        with ctx.workprec(PRECISION):
            cx = _context(h)
        dlo = np.asarray(h["domain"]["lo"], dtype=float)
        dhi = np.asarray(h["domain"]["hi"], dtype=float)
        split = arrays["split"]
        if split.dtype.kind not in "iu":
            raise _Reject(f"split: expected an integer array, got dtype {split.dtype}")
        LO, HI = _replay(split, dlo, dhi)
        L = len(LO)
        rule, info = arrays["rule"], arrays["info"]
        if rule.shape != (L,) or info.shape != (L, 3) or arrays["bound"].shape != (L,):
            raise _Reject(f"rule/bound/info: shapes do not match the {L} leaves of the tree")
    except _Reject as exc:
        return reject(str(exc))
    cx["max_subdivision"] = max_subdivision
    workers = 1 if executor is None else max(1, int(getattr(executor, "workers", 1)))
    if batch_size is None:
        batch_size = int(min(2048, max(16, math.ceil(L / (4 * workers)))))
    tasks = ((cx, s, LO[s:s + batch_size], HI[s:s + batch_size], rule[s:s + batch_size].astype(int),
              info[s:s + batch_size].astype(int)) for s in range(0, L, batch_size))
    results = map(_check_batch, tasks) if executor is None else executor.imap(_check_batch, tasks)
    failures: list[str] = []
    n_fail = subdivided = evaluations = 0
    for res in results:
        n_fail += len(res["failures"])
        subdivided += res["subdivided"]
        evaluations += res["evaluations"]
        failures.extend(res["failures"][:max(0, _MAX_FAILURE_LINES - len(failures))])
    counts = {int(r): int(c) for r, c in zip(*np.unique(rule, return_counts=True))}
    return RecheckResult(n_fail == 0, L, failures, time.perf_counter() - t0, n_fail, counts, subdivided,
                         evaluations, max_subdivision, str(p))


def _box(sc: Scenario, lo: Any, hi: Any | None) -> tuple[np.ndarray, np.ndarray]:
    N, n = sc.n_agents, sc.dim
    lo = np.asarray(lo, dtype=float)
    hi = lo if hi is None else np.asarray(hi, dtype=float)
    if lo.shape != (N, n) or hi.shape != (N, n) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ParameterError(f"start: expected {N} agents x {n} finite coordinates, got shapes {lo.shape}, {hi.shape}")
    if not np.all(lo <= hi):
        raise ParameterError("start: a box with lo > hi")
    return lo, hi


def _relative_box(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box of the relative coordinates q_j - q_1 containing every point of the start box."""
    return (np.nextafter(lo[1:] - hi[0], -np.inf).reshape(-1), np.nextafter(hi[1:] - lo[0], np.inf).reshape(-1))


def phi_inner_box(sc: Scenario, lo: Any, hi: Any | None, k: float) -> float:
    """An upper end (a double >= every value) of phi~ over a box of starts (N, n), in arb."""
    lo, hi = _box(sc, lo, hi)
    rlo, rhi = _relative_box(lo, hi)
    with ctx.workprec(PRECISION):
        v = _evaluate(sc.replace(obstacles=[]), "relative", rlo, rhi, _t_ball(float(k), float(k)),
                      need_gradients=False)
        if v.phi is None:
            return math.inf
        from .arb import _upper_float

        return _upper_float(v.phi)


def start_in_safe_set(header: dict[str, Any], lo: Any, hi: Any | None = None) -> dict[str, Any]:
    """Whether arb proves the start (a point lo (N, n), or every point of the box [lo, hi]) in
    Omega_c of the certificate ``header``.

    phi~ < c over the outward-rounded box of the relative coordinates, and for every agent i and
    obstacle t: ||m + p_i - p_bar|| + D + tau_i < R - d and ||m + p_i - p_bar - o_t|| > d + D + tau_i,
    with D = 2 M sqrt(e c) / alpha and tau_i = sqrt(e c rho_i) recomputed here (m the centroid,
    p the exact shape).  This decides membership only; the certificate itself is verified by
    :func:`recheck_safe_set`.
    """
    from .arb import _iv

    sc = Scenario.from_dict(header["scenario"])
    N, n = sc.n_agents, sc.dim
    lo, hi = _box(sc, lo, hi)
    out: dict[str, Any] = {"covered": False, "phi_upper": None, "margin": None, "reason": ""}
    with ctx.workprec(PRECISION):
        try:
            ex = exact_constants(sc)
        except _Reject as exc:
            out["reason"] = str(exc)
            return out
        c = arb(float(header["level"]))
        ec = arb(1).exp() * c
        D = 2 * arb(float(header["M"])) * ec.sqrt() / arb(float(header["alpha"]))
        rlo, rhi = _relative_box(lo, hi)
        k = float(header["k"]["lo"])
        v = _evaluate(sc.replace(obstacles=[]), "relative", rlo, rhi, _t_ball(k, k), need_gradients=False)
        out["phi_upper"] = phi_inner_box(sc, lo, hi, k)
        qa = [[_iv(lo[i, m], hi[i, m]) for m in range(n)] for i in range(N)]
        m = [sum((qa[i][mm] for i in range(N)), arb(0)) / N for mm in range(n)]
        pbar = [sum((ex["p"][i][mm] for i in range(N)), Fraction(0)) / N for mm in range(n)]
        margins = []
        for i in range(N):
            slot = [m[mm] + _fr(ex["p"][i][mm] - pbar[mm]) for mm in range(n)]
            tau = (ec * _fr(ex["rho"][i])).sqrt()
            norm = _sqrt(sum((_sq(x) for x in slot), arb(0)))
            margins.append(arb(sc.R) - arb(sc.d) - D - tau - norm)
            for o in sc.obstacles:
                dist = _sqrt(sum((_sq(x - arb(float(y))) for x, y in zip(slot, o)), arb(0)))
                margins.append(dist - arb(sc.d) - D - tau)
        low = min(_lower_float(x) for x in margins)
        out["margin"] = low
        if v.phi is None or not v.phi < c:
            out["reason"] = (f"not covered: phi at the start is not proved < the level {float(header['level']):.6g} "
                             f"(upper end {out['phi_upper']:.6g})")
            return out
        if not all(x > 0 for x in margins):
            out["reason"] = ("not covered: the centroid is not proved clear (a formation slot plus the tube and "
                             f"the drift D may come within d of an obstacle or the boundary; least margin {low:.4g})")
            return out
        out["covered"] = True
        out["reason"] = "certified: reaches the formation without contact (proof)"
    return out
