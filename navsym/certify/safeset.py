"""Certified safe sets: runs that start here reach the formation without any contact (proof).

The statement and its proof are docs/maths.md section 10; the certificate (statement "safe_set",
rules 1, 2, 4, 5, 6) is docs/certificate.md.  In short: for a level c with e c < min g_ij
(g_ij = |p_i - p_j|^2 / R_ij, the least gamma_d at a contact of i and j), the branch and bound
proves on Z_c = {phi~ < c} (phi~, S~: the scenario's functions without obstacles and workspace
term, translation invariant, in relative coordinates)

* S~ >= alpha gamma_d (decrease at a rate), and
* |centroid velocity| <= K M sqrt(gamma_d) (bounded drift),

so that every run starting in Omega_c = {phi~ < c, centroid at least D + tau_i + d clear of every
obstacle and of the boundary for every agent} (D = 2 M sqrt(e c) / alpha the total drift,
tau_i = sqrt(e c rho_i) the shape tube) stays in it, never touches anything and converges to a
formation point.

:func:`certify_safe_set` certifies one level or searches the largest (bisection, each step a
complete proof or not); :func:`safe_set_summary` is the small dict the audit can cite;
:func:`check_starts` decides in arb whether starts are covered (navsym.certify.arb_safeset).
The re-check is :func:`navsym.certify.arb_safeset.recheck_safe_set`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from fractions import Fraction
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..executor import Executor, get_executor, worker_cache
from ..region import Region
from ..scenario import Scenario
from .interval import IntervalFunction, down, up

__all__ = ["SafeSetResult", "certify_safe_set", "safe_set_summary", "graph_constants", "GraphConstants",
           "SAFE_RULES", "inner_scenario", "load_safe_set_certificate", "check_starts"]

#: Rule codes of the statement "safe_set" (docs/certificate.md).
SAFE_RULES = {1: "outside", 2: "far", 4: "above level", 5: "enclosure with rate", 6: "formation with rate"}
BATCH = 4096
CHUNK = 4 * BATCH
MIN_WIDTH = 2.0 ** -30
E = math.e
_LAST_STUCK: list = []  # the undecided boxes of the last level stopped by a box too small to split


# ---------------------------------------------------------------------------------------------
# exact graph constants (docs/maths.md section 10, Lemma A)
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class GraphConstants:
    """Shape p (p_1 = 0, exact), effective resistances R_ij, centroid resistances rho_i, contact
    levels g_ij = |p_i - p_j|^2 / R_ij, all exact rationals; degrees."""

    p: tuple[tuple[Fraction, ...], ...]
    R: dict[tuple[int, int], Fraction]
    rho: tuple[Fraction, ...]
    g: dict[tuple[int, int], Fraction]
    max_degree: int

    @property
    def g_min(self) -> Fraction:
        return min(self.g.values())

    def pbar(self) -> tuple[Fraction, ...]:
        N = len(self.p)
        return tuple(sum((pi[m] for pi in self.p), Fraction(0)) / N for m in range(len(self.p[0])))


def _shape(sc: Scenario) -> list[list[Fraction]]:
    """The shape p with p_1 = 0 from the offsets read as rationals; ParameterError if the offsets
    are inconsistent or the graph is not connected."""
    N, n = sc.n_agents, sc.dim
    pos: list[list[Fraction] | None] = [None] * N
    adj: dict[int, list] = {i: [] for i in range(N)}
    for i, j, c in sc.edges:  # q_i - q_j = c_ij at the formation
        cf = [Fraction(float(x)) for x in c]
        adj[i].append((j, cf, -1))
        adj[j].append((i, cf, +1))
    pos[0] = [Fraction(0)] * n
    stack = [0]
    while stack:
        a = stack.pop()
        for b, cf, sgn in adj[a]:
            want = [pa + sgn * x for pa, x in zip(pos[a], cf)]
            if pos[b] is None:
                pos[b] = want
                stack.append(b)
            elif pos[b] != want:
                raise ParameterError(f"safe set: scenario {sc.name!r}: the offsets are not exactly consistent "
                                     "(the statement needs a shape p with p_i - p_j = c_ij)")
    if any(x is None for x in pos):
        raise ParameterError(f"safe set: scenario {sc.name!r}: the formation graph is not connected "
                             "(agents of different components may meet at gamma_d = 0)")
    return pos  # type: ignore[return-value]


def _laplacian_exact(sc: Scenario) -> list[list[Fraction]]:
    N = sc.n_agents
    L = [[Fraction(0)] * N for _ in range(N)]
    for i, j, _ in sc.edges:
        L[i][i] += 1
        L[j][j] += 1
        L[i][j] -= 1
        L[j][i] -= 1
    return L


def _solve_grounded(L: list[list[Fraction]], a: list[Fraction]) -> list[Fraction]:
    """A solution z of L z = a (a orthogonal to 1, L a connected Laplacian) with z_0 = 0, exactly."""
    N = len(L)
    A = [[L[r][c] for c in range(1, N)] + [a[r]] for r in range(1, N)]
    n = N - 1
    for col in range(n):
        piv = next(r for r in range(col, n) if A[r][col] != 0)
        A[col], A[piv] = A[piv], A[col]
        for r in range(n):
            if r != col and A[r][col] != 0:
                f = A[r][col] / A[col][col]
                A[r] = [x - f * y for x, y in zip(A[r], A[col])]
    return [Fraction(0)] + [A[r][n] / A[r][r] for r in range(n)]


def graph_constants(sc: Scenario) -> GraphConstants:
    """The exact constants of docs/maths.md section 10 (Lemma A and A1).

    >>> from navsym import load_scenario
    >>> gc = graph_constants(load_scenario("triangle"))
    >>> gc.R[(1, 2)], round(float(gc.g[(1, 2)]), 12)   # |p_2 - p_3|^2 / R_23 = 0.16 / 2
    (Fraction(2, 1), 0.08)
    """
    N = sc.n_agents
    if N < 2:
        raise ParameterError("safe set: needs at least two agents")
    p = _shape(sc)
    L = _laplacian_exact(sc)
    R: dict[tuple[int, int], Fraction] = {}
    g: dict[tuple[int, int], Fraction] = {}
    for i in range(N):
        for j in range(i + 1, N):
            a = [Fraction(0)] * N
            a[i], a[j] = Fraction(1), Fraction(-1)
            z = _solve_grounded(L, a)
            R[(i, j)] = z[i] - z[j]
            delta2 = sum(((x - y) ** 2 for x, y in zip(p[i], p[j])), Fraction(0))
            if delta2 == 0:
                raise ParameterError(f"safe set: agents {i + 1} and {j + 1} share a formation point "
                                     "(they meet at the formation)")
            g[(i, j)] = delta2 / R[(i, j)]
    rho = []
    for i in range(N):
        a = [Fraction(-1, N)] * N
        a[i] += 1
        z = _solve_grounded(L, a)
        rho.append(sum((x * y for x, y in zip(a, z)), Fraction(0)))
    deg = [int(L[i][i]) for i in range(N)]
    return GraphConstants(tuple(tuple(x) for x in p), R, tuple(rho), g, max(deg))


def inner_scenario(sc: Scenario) -> Scenario:
    """The scenario without obstacles: its relative-coordinate functions are phi~, S~ (the workspace
    term is left out in relative coordinates, docs/certificate.md)."""
    return sc.replace(obstacles=[])


# ---------------------------------------------------------------------------------------------
# geometry of the level: epsilon, tube, centroid room
# ---------------------------------------------------------------------------------------------

def level_geometry(sc: Scenario, gc: GraphConstants, c: float) -> dict[str, Any]:
    """epsilon(c), the tubes tau_i, the domain half-widths (floats rounded outward: estimates for the
    search; the re-check recomputes every one in arb)."""
    ec = E * c * (1 + 1e-12)
    eps = min(math.sqrt(float(d2)) - math.sqrt(ec * float(R)) for (i, j), R in gc.R.items()
              for d2 in [sum((x - y) ** 2 for x, y in zip(gc.p[i], gc.p[j]))])
    eps *= 1 - 1e-9
    if eps > 0:  # rounded down to 4 significant bits: nearby levels share one compiled walk (a smaller
        e2 = 2.0 ** math.floor(math.log2(eps))  # clamp is still valid, only weaker)
        eps = e2 * math.floor(eps / e2 * 16) / 16
    tau = [math.sqrt(ec * float(r)) * (1 + 1e-12) for r in gc.rho]
    half = [math.sqrt(ec * float(gc.R[(0, j)])) * (1 + 1e-9) for j in range(1, sc.n_agents)]
    return {"epsilon": eps, "tube": tau, "half": half}


def centroid_room(sc: Scenario, gc: GraphConstants, tau: list[float], grid: int = 81) -> tuple[np.ndarray, float]:
    """The centroid m (grid search over the workspace) maximising the margin
    min_i,t (R - d - |m + p_i - p_bar| - tau_i, |m + p_i - p_bar - o_t| - d - tau_i); (m, margin).
    Floating point: it only chooses the drift budget; membership of starts is proved in arb."""
    n = sc.dim
    P = np.array([[float(x) for x in pi] for pi in gc.p])
    P = P - P.mean(0)
    t = np.asarray(tau)
    axes = [np.linspace(-sc.R, sc.R, grid if n == 2 else max(21, grid // 3))] * n
    M = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
    slots = M[:, None, :] + P[None]                      # (G, N, n)
    marg = (sc.R - sc.d - np.linalg.norm(slots, axis=2) - t).min(1)
    for o in np.asarray(sc.obstacles, dtype=float).reshape(-1, n):
        marg = np.minimum(marg, (np.linalg.norm(slots - o, axis=2) - sc.d - t).min(1))
    b = int(np.argmax(marg))
    return M[b], float(marg[b])


# ---------------------------------------------------------------------------------------------
# the per-batch evaluator
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _SSpec:
    inner_json: str
    region_json: str
    k: float
    level: float
    alpha: float
    M: float
    lam: float
    lam_bar: float
    backend: str = "c"

    @property
    def key(self) -> tuple:
        return ("navsym.certify.safeset", self.inner_json, self.region_json, self.backend)


class _Evaluator:
    """Enclosures of (S~, gamma_d, phi~, E_i, c_i, w_i, r_i) over boxes of the relative coordinates,
    with the region's squared-distance clamps (problem.log_derivative_P: the certifier's model)."""

    def __init__(self, spec: _SSpec):
        from .problem import Problem, Spec, log_derivative_P

        inner = Scenario.from_dict(json.loads(spec.inner_json))
        self.N, self.n = inner.n_agents, inner.dim
        self.pb = Problem(Spec(spec.inner_json, spec.region_json, "S", "relative", False, mean_value=False,
                               expanded_form=False, formation_rule=False, backend="numpy"))
        Dq = (self.N - 1) * self.n
        x = ca.SX.sym("x", Dq)
        kk = ca.SX.sym("k")
        q = ca.vertcat(ca.DM.zeros(self.n), x)
        parts: dict = {}
        P = log_derivative_P(inner, q, kk, boundary=False, expanded="square3", parts=parts)
        V = parts["u"][0]
        for u in parts["u"][1:]:
            V = V + u
        out2 = ca.vertcat(parts["gamma"], parts["phi"], *parts["E"], *parts["c"], *parts["w"], *parts["r"], V)
        F = IntervalFunction(ca.Function("safeset", [x, kk], [ca.sum1(P), out2], {"cse": True}),
                             monotone=True, subdivide=4)
        self.pb._clamp_distances(F)
        if spec.backend == "c":
            from .cinterval import CIntervalFunction

            F = CIntervalFunction(F, lazy=True, fallback=True)
        self.F = F

    def __call__(self, lo: np.ndarray, hi: np.ndarray, k: float):
        B = len(lo)
        kk = np.full((B, 1), k)
        flags: dict = {}
        (slo, _), (plo, phi_) = self.F([lo, kk], [hi, kk], flags)
        return slo[:, 0], plo, phi_, flags["empty"]


def _evaluator(spec: _SSpec) -> _Evaluator:
    return worker_cache(spec.key, lambda: _Evaluator(spec))


def drift_bound(N: int, lam_bar: float, g_hi: np.ndarray, w_lo: np.ndarray, w_hi: np.ndarray,
                r_hi: np.ndarray) -> np.ndarray:
    """M_box = [(W_hi - W_lo) sqrt(N lambda_bar) + sqrt(gamma_hi) sum_i r_i] / N, rounded up
    (docs/maths.md section 10), per box."""
    spread = up(w_hi.max(1) - w_lo.min(1))
    s = up(np.sqrt(np.float64(N * lam_bar)))
    rs = np.maximum(r_hi[:, 0], 0.0)
    for i in range(1, N):
        rs = up(rs + np.maximum(r_hi[:, i], 0.0))
    with np.errstate(invalid="ignore", over="ignore"):
        tot = up(up(np.maximum(spread, 0.0) * s) + up(up(np.sqrt(np.maximum(g_hi, 0.0))) * rs))
        out = up(tot / N)
    return np.where(np.isnan(out), np.inf, out)


def direct_drift_bound(N: int, g_lo: np.ndarray, V_lo: np.ndarray, V_hi: np.ndarray) -> np.ndarray:
    """|V|_hi / (N sqrt(gamma_lo)) with V = sum_i grad_i phi~_i enclosed over the box, rounded up;
    +inf where gamma_d's lower end is not > 0."""
    a = np.maximum(np.abs(V_lo), np.abs(V_hi))
    v2 = np.zeros(len(a))
    for m in range(a.shape[1]):
        v2 = up(v2 + up(a[:, m] * a[:, m]))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        den = down(N * down(np.sqrt(np.maximum(g_lo, 0.0))))
        out = up(up(np.sqrt(v2)) / den)
    return np.where((g_lo > 0) & np.isfinite(out), out, np.inf)


def _classify(task: tuple) -> dict[str, Any]:
    """Rules 1, 2, 4, 6, 5 of docs/certificate.md ("safe_set") on a batch of boxes."""
    spec, lo, hi, dom_w = task
    ev = _evaluator(spec)
    pb, N = ev.pb, ev.N
    B = len(lo)
    rule = np.full(B, -1, np.int8)
    bound = np.full(B, np.nan)
    mbox = np.full(B, np.nan)
    abox = np.full(B, np.nan)
    outside, info, far = pb.geometry(lo, hi)
    rule[outside] = 1
    far &= ~outside
    rule[far] = 2
    info[rule != 1] = 0
    todo = np.flatnonzero(rule < 0)
    if len(todo):
        slo, plo, phi_, empty = ev(lo[todo], hi[todo], spec.k)
        g_hi = phi_[:, 0]
        f_lo = plo[:, 1]
        E_lo = plo[:, 2:2 + N]
        c_hi = phi_[:, 2 + N:2 + 2 * N]
        w_lo, w_hi = plo[:, 2 + 2 * N:2 + 3 * N], phi_[:, 2 + 2 * N:2 + 3 * N]
        r_hi = phi_[:, 2 + 3 * N:2 + 4 * N]
        above = (f_lo >= spec.level) & ~empty
        M_b = drift_bound(N, spec.lam_bar, g_hi, w_lo, w_hi, r_hi)
        # the direct bound: |sum_i grad_i phi~_i| enclosed, divided by N sqrt(gamma_d lower end)
        V_lo, V_hi = plo[:, 2 + 4 * N:], phi_[:, 2 + 4 * N:]
        M_b = np.minimum(M_b, direct_drift_bound(N, plo[:, 0], V_lo, V_hi))
        # rule 6: 4 lam E_min - 2 sqrt(lam gamma_hi) |c| >= alpha
        e_min = np.maximum(E_lo.min(1), 0.0)
        csq = np.zeros(len(todo))
        for i in range(N):
            ci = np.maximum(c_hi[:, i], 0.0)
            csq = up(csq + up(ci * ci))
        with np.errstate(invalid="ignore", over="ignore"):
            a6 = down(down(4.0 * spec.lam * e_min)
                      - up(up(2.0 * up(np.sqrt(up(spec.lam * np.maximum(g_hi, 0.0))))) * up(np.sqrt(csq))))
            a5 = np.where(g_hi > 0, down(slo / up(np.maximum(g_hi, 0.0))), np.where(slo >= 0, np.inf, -np.inf))
        a6 = np.where(np.isnan(a6), -np.inf, a6)
        a5 = np.where(np.isnan(a5), -np.inf, a5)
        drift_ok = M_b <= spec.M
        r6 = ~above & ~empty & (a6 >= spec.alpha) & drift_ok
        r5 = ~above & ~empty & ~r6 & (slo > 0) & (a5 >= spec.alpha) & drift_ok
        sub = rule[todo]
        sub[above] = 4
        sub[r6] = 6
        sub[r5] = 5
        rule[todo] = sub
        bound[todo[r5]] = slo[r5]
        mbox[todo] = np.where(r5 | r6, M_b, np.nan)
        abox[todo] = np.where(r6, a6, np.where(r5, a5, np.nan))
    split = np.full(B, -1, np.int16)
    rest = rule < 0
    if rest.any():
        split[rest] = np.argmax((hi[rest] - lo[rest]) / dom_w, axis=1)
    return {"rule": rule, "bound": bound, "info": info, "split": split, "M": mbox, "alpha": abox}


# ---------------------------------------------------------------------------------------------
# one level
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass
class _LevelRun:
    verdict: str            # "certified" / "undecided" / "empty"
    level: float
    seconds: float
    boxes: int
    leaves: int = 0
    rule_counts: dict = dataclasses.field(default_factory=dict)
    tree: tuple | None = None
    M_obs: float = 0.0
    alpha_obs: float = math.inf
    reason: str = ""
    undecided_fraction: float = 0.0


def _run_level(sc: Scenario, gc: GraphConstants, k: float, c: float, alpha: float, M: float, lam: float,
               lam_bar: float, ex: Executor, time_limit: float | None, max_boxes: int | None,
               backend: str, geo: dict[str, Any]) -> tuple[_LevelRun, np.ndarray, np.ndarray, _SSpec]:
    t0 = time.monotonic()
    inner = inner_scenario(sc)
    region = Region(epsilon=geo["epsilon"], boundary_clearance=sc.d)
    spec = _SSpec(json.dumps(inner.to_dict(), sort_keys=True), json.dumps(region.to_dict(), sort_keys=True),
                  float(k), float(c), float(alpha), float(M), float(lam), float(lam_bar), backend)
    n = sc.dim
    centre = np.array([[float(x) - float(y) for x, y in zip(gc.p[j], gc.p[0])] for j in range(1, sc.n_agents)])
    half = np.repeat(np.asarray(geo["half"]), n).reshape(-1, n)
    dom_lo = down(centre - half).reshape(-1)
    dom_hi = up(centre + half).reshape(-1)
    dom_w = dom_hi - dom_lo
    node_of, split_of, child_of, leaf_ids, leaf_rule, leaf_bound, leaf_info = [], [], [], [], [], [], []
    counts = {name: 0 for name in SAFE_RULES.values()}
    stack = [(dom_lo[None].copy(), dom_hi[None].copy(), np.zeros(1, np.int64))]
    next_id, boxes, decided = 1, 0, 0.0
    M_obs, a_obs = 0.0, math.inf
    reason = ""
    while stack:
        if time_limit is not None and time.monotonic() - t0 > time_limit:
            reason = f"time limit {time_limit:g} s"
            break
        if max_boxes is not None and boxes >= max_boxes:
            reason = f"box limit {max_boxes}"
            break
        lo, hi, ids = stack.pop()
        if len(lo) > CHUNK:
            stack.append((lo[:-CHUNK], hi[:-CHUNK], ids[:-CHUNK]))
            lo, hi, ids = lo[-CHUNK:], hi[-CHUNK:], ids[-CHUNK:]
        tasks = [(spec, lo[s:s + BATCH], hi[s:s + BATCH], dom_w) for s in range(0, len(lo), BATCH)]
        res = list(ex.imap(_classify, tasks))
        rule = np.concatenate([r["rule"] for r in res])
        bound = np.concatenate([r["bound"] for r in res])
        info = np.concatenate([r["info"] for r in res])
        split = np.concatenate([r["split"] for r in res])
        mb = np.concatenate([r["M"] for r in res])
        ab = np.concatenate([r["alpha"] for r in res])
        boxes += len(lo)
        leaf = rule >= 0
        if np.isfinite(mb).any():
            M_obs = max(M_obs, float(np.nanmax(np.where(np.isfinite(mb), mb, np.nan))))
        if (leaf & np.isfinite(ab)).any():
            a_obs = min(a_obs, float(ab[leaf & np.isfinite(ab)].min()))
        decided += float(np.prod((hi[leaf] - lo[leaf]) / dom_w, axis=1).sum())
        for code, name in SAFE_RULES.items():
            counts[name] += int(np.count_nonzero(rule == code))
        node_of.append(ids)
        split_of.append(np.where(leaf, -1, split).astype(np.int16))
        leaf_ids.append(ids[leaf])
        leaf_rule.append(rule[leaf])
        leaf_bound.append(bound[leaf])
        leaf_info.append(info[leaf])
        sp = np.flatnonzero(~leaf)
        if len(sp) and (((hi[sp] - lo[sp]) / dom_w).max(axis=1) < MIN_WIDTH).any():
            reason = f"a box narrower than {MIN_WIDTH:g} of the domain is not decided"
            _LAST_STUCK[:] = [(lo[sp], hi[sp], spec)]  # for diagnostics (which boxes stopped the level)
            stack.append((lo[sp], hi[sp], ids[sp]))
            child_of.append(np.full(len(ids), -1, np.int64))
            break
        m = len(sp)
        first = next_id + 2 * np.arange(m, dtype=np.int64)
        ch = np.full(len(ids), -1, np.int64)
        ch[sp] = first
        child_of.append(ch)
        next_id += 2 * m
        if m:
            j = split[sp].astype(np.intp)
            l, h = lo[sp], hi[sp]
            r_ = np.arange(m)
            mid = 0.5 * (l[r_, j] + h[r_, j])
            l2, h1 = l.copy(), h.copy()
            h1[r_, j] = mid
            l2[r_, j] = mid
            stack.append((np.concatenate([l2, l]), np.concatenate([h, h1]), np.concatenate([first + 1, first])))
    secs = time.monotonic() - t0
    if stack:
        vol = sum(float(np.prod((b[1] - b[0]) / dom_w, axis=1).sum()) for b in stack)
        return (_LevelRun("undecided", c, secs, boxes, rule_counts=counts, reason=reason,
                          undecided_fraction=vol), dom_lo, dom_hi, spec)
    from .engine import _preorder

    nodes = np.concatenate(node_of)
    split_arr = np.full(next_id, -2, np.int16)
    split_arr[nodes] = np.concatenate(split_of)
    child_arr = np.full(next_id, -1, np.int64)
    child_arr[nodes] = np.concatenate(child_of)
    lid = np.concatenate(leaf_ids)
    rule_arr = np.zeros(next_id, np.int8)
    bound_arr = np.full(next_id, np.nan)
    info_arr = np.zeros((next_id, 3), np.int32)
    rule_arr[lid] = np.concatenate(leaf_rule)
    bound_arr[lid] = np.concatenate(leaf_bound)
    info_arr[lid] = np.concatenate(leaf_info)
    order = _preorder(split_arr, child_arr)
    pre = split_arr[order]
    leaves = order[pre == -1]
    tree = (pre, rule_arr[leaves], bound_arr[leaves], info_arr[leaves])
    return (_LevelRun("certified", c, secs, boxes, leaves=int(len(leaves)), rule_counts=counts, tree=tree,
                      M_obs=M_obs, alpha_obs=a_obs), dom_lo, dom_hi, spec)


# ---------------------------------------------------------------------------------------------
# the API
# ---------------------------------------------------------------------------------------------

@dataclasses.dataclass
class SafeSetResult:
    """The outcome of :func:`certify_safe_set` (see docs/maths.md section 10 for what is proved).

    ``verdict`` is "certified" (proof: the safe set of ``level`` with ``alpha``, ``M``, ``drift``,
    ``tube``; ``certificate`` the file) or "undecided" (no level could be proved in the budget).
    The statement cannot be refuted by a witness (a level that fails only means that a smaller
    set is needed), so there is no "refuted".
    """

    verdict: str
    scenario: Scenario
    k: float
    level: float | None
    alpha: float | None = None
    M: float | None = None
    drift: float | None = None
    tube: list[float] | None = None
    epsilon: float | None = None
    contact_levels: dict[str, float] = dataclasses.field(default_factory=dict)
    level_max: float = 0.0
    centroid: list[float] | None = None
    centroid_margin: float | None = None
    certificate: str | None = None
    header: dict[str, Any] | None = None
    seconds: float = 0.0
    boxes: int = 0
    leaves: int = 0
    rule_counts: dict[str, int] = dataclasses.field(default_factory=dict)
    tried: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    reason: str = ""

    @property
    def excludes(self) -> dict[str, str]:
        return excludes_text(self.epsilon, self.drift, self.scenario)

    def to_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict, "statement": "safe_set", "scenario": self.scenario.name,
            "level": self.level, "k": self.k, "alpha": self.alpha, "M": self.M, "drift": self.drift,
            "tube": self.tube, "epsilon": self.epsilon, "contact_levels": self.contact_levels,
            "level_max": self.level_max, "centroid": self.centroid, "centroid_margin": self.centroid_margin,
            "excludes": self.excludes if self.verdict == "certified" else {},
            "certificate": self.certificate, "seconds": round(self.seconds, 3), "boxes": self.boxes,
            "leaves": self.leaves, "rule_counts": self.rule_counts, "tried": self.tried, "reason": self.reason,
            "kind": "proof" if self.verdict == "certified" else "undecided",
        }

    def summary(self) -> str:
        if self.verdict != "certified":
            return (f"undecided: no safe-set level certified at k = {self.k:g} ({self.reason}); levels tried: "
                    + ", ".join(f"{t['level']:.4g} {t['verdict']}" for t in self.tried))
        return (f"certified (proof): every run starting with phi < {self.level:.6g} and its centroid clear of the "
                f"obstacles and the boundary by d + tau_i + D (D = {self.drift:.3g}) reaches the formation "
                f"without contact, k = {self.k:g}; S >= {self.alpha:.3g} gamma_d, drift rate M = {self.M:.3g}; "
                f"{self.leaves} leaves, {self.boxes} boxes, {self.seconds:.1f} s (largest possible level "
                f"min g_ij / e = {self.level_max:.6g})")


def excludes_text(epsilon: float | None, drift: float | None, sc: Scenario) -> dict[str, str]:
    """Which contacts the safe-set statement excludes, and by which argument."""
    out = {"agent-agent": (f"level c with e c < min g_ij (g_ij = |p_i - p_j|^2 / R_ij, exact): every pair stays "
                           f">= {epsilon:.4g} apart (tube lemma A2, docs/maths.md section 10)"),
           "agent-boundary": (f"centroid condition with the drift bound D = {drift:.4g} (S >= alpha gamma_d, "
                              "|centroid velocity| <= K M sqrt(gamma_d)): every agent stays >= d from the boundary")}
    if sc.n_obstacles:
        out["agent-obstacle"] = ("the same centroid condition: every agent stays >= d from every obstacle")
    return out


def certify_safe_set(scenario: Scenario, k: float | None = None, level: float | None = None, *,
                     alpha: float | None = None, time_limit: float | None = 600.0,
                     level_time: float | None = None, max_boxes: int | None = None, steps: int = 6,
                     executor: Executor | None = None, workers: int | None = 1, out: str | Path | None = None,
                     backend: str = "c", progress: bool = False) -> SafeSetResult:
    """Certify the safe set of ``level`` (or, with ``level=None``, the largest level found by
    bisection on (0, min g_ij / e), each step a complete proof or not) at ``k``.

    Parameters
    ----------
    alpha : float, optional
        The decrease rate required of S~ / gamma_d (default 3 lambda / e^2, three quarters of the far
        value 4 lambda / e^2).
    time_limit : float, optional
        Wall seconds for the whole search; ``level_time`` per level (default time_limit / steps).
    out : path, optional
        Write the certificate of the level found (a directory, or a path ending .npz).
    """
    import sys

    t0 = time.monotonic()
    k = float(scenario.k if k is None else k)
    if not (math.isfinite(k) and k > 0):
        raise ParameterError(f"argument --k: a finite number > 0, got {k!r}")
    gc = graph_constants(scenario)
    if scenario.lam > (1 + scenario.d ** 4) / scenario.d ** 4:
        raise ParameterError("safe set: needs lambda <= (1 + d^4)/d^4 (every beta factor in [0, 1])")
    from ..bounds import laplacian_floor

    lam = laplacian_floor(scenario)[0]
    if not lam > 0:
        raise ParameterError("safe set: no positive Laplacian floor (the graph must be connected)")
    lam_bar = float(2 * gc.max_degree)
    alpha = float(3 * lam / E ** 2) if alpha is None else float(alpha)
    if not (0 < alpha <= 4 * lam / E ** 2 * (1 - 1e-12)):
        raise ParameterError(f"argument --alpha: must be in (0, 4 lambda / e^2 = {4 * lam / E ** 2:.6g}), "
                             f"got {alpha!r}")
    c_max = float(gc.g_min) / E * (1 - 1e-9)
    if level is not None and not (0 < level < c_max):
        raise ParameterError(f"argument --level: must be in (0, min g_ij / e = {c_max:.6g}) (e c < min g_ij), "
                             f"got {level!r}")
    own = executor is None
    ex = get_executor(workers) if own else executor
    contact = {f"{i + 1},{j + 1}": float(v) for (i, j), v in gc.g.items()}
    levels = [float(level)] if level is not None else None
    per = level_time if level_time is not None else (None if time_limit is None else time_limit / max(steps, 1))
    best: tuple | None = None
    tried: list[dict[str, Any]] = []
    lo_c, hi_c = 0.0, c_max
    if levels is None:
        # the centroid room shrinks with the level (tau_i grows): no level above c_room leaves a
        # centroid clear of the obstacles and the boundary (floating point: it only narrows the search)
        a_, b_ = 0.0, c_max
        if centroid_room(scenario, gc, level_geometry(scenario, gc, c_max)["tube"])[1] <= 0:
            for _ in range(40):
                mid = 0.5 * (a_ + b_)
                if centroid_room(scenario, gc, level_geometry(scenario, gc, mid)["tube"])[1] > 0:
                    a_ = mid
                else:
                    b_ = mid
            hi_c = b_
    total_boxes = 0
    try:
        for step in range(len(levels) if levels else steps):
            c = levels[step] if levels else 0.5 * (lo_c + hi_c)
            if time_limit is not None and time.monotonic() - t0 > time_limit:
                break
            geo = level_geometry(scenario, gc, c)
            m_star, room = centroid_room(scenario, gc, geo["tube"])
            ec = E * c
            if room <= 0:
                run = _LevelRun("empty", c, 0.0, 0, reason="no centroid clears the obstacles and the boundary")
                tried.append({"level": c, "verdict": "empty", "seconds": 0.0, "boxes": 0})
                hi_c = c
                continue
            M_target = 0.75 * alpha * room / (2.0 * math.sqrt(ec))  # drift D at most 3/4 of the room
            left = None if time_limit is None else max(1.0, time_limit - (time.monotonic() - t0))
            budget = left if per is None else (per if left is None else min(per, left))
            run, dlo, dhi, spec = _run_level(scenario, gc, k, c, alpha, M_target, lam, lam_bar, ex, budget,
                                             max_boxes, backend, geo)
            total_boxes += run.boxes
            tried.append({"level": c, "verdict": run.verdict, "seconds": round(run.seconds, 2), "boxes": run.boxes})
            if progress:
                sys.stderr.write(f"safe set {scenario.name} k={k:g}: level {c:.6g} {run.verdict} "
                                 f"({run.boxes} boxes, {run.seconds:.1f} s)\n")
            if run.verdict == "certified":
                best = (run, dlo, dhi, spec, geo, m_star, room, M_target)
                lo_c = c
            else:
                hi_c = c
    finally:
        if own:
            ex.close()
    secs = time.monotonic() - t0
    if best is None:
        return SafeSetResult("undecided", scenario, k, None, contact_levels=contact, level_max=c_max,
                             seconds=secs, boxes=total_boxes, tried=tried,
                             reason="no level certified within the budget")
    run, dlo, dhi, spec, geo, m_star, room, M_target = best
    c = run.level
    M_hdr = float(min(M_target, up(np.float64(run.M_obs * (1 + 1e-6) + 1e-300))))
    a_hdr = alpha
    drift = float(up(np.float64(2.0 * M_hdr * math.sqrt(E * c) / a_hdr * (1 + 1e-12))))
    header = {
        "format": "navsym.certificate/1", "statement": "safe_set",
        "scenario": scenario.to_dict(), "scenario_hash": scenario.content_hash(),
        "region": json.loads(spec.region_json), "coordinates": "relative",
        "k": {"lo": k, "hi": k}, "k_coordinate": None,
        "domain": {"lo": dlo.tolist(), "hi": dhi.tolist()},
        "gamma_min": 0.0, "level": c, "epsilon": geo["epsilon"], "alpha": a_hdr, "M": M_hdr,
        "laplacian_floor": lam, "laplacian_max": lam_bar,
        "contact_levels": contact, "drift": drift, "tube": geo["tube"],
        "excludes": excludes_text(geo["epsilon"], drift, scenario),
        # informational (a proposal centre for sampling starts; membership is always proved in arb)
        "centroid": [float(x) for x in m_star], "centroid_margin": room - drift,
        "verdict": "certified", "seconds": run.seconds, "boxes": run.boxes,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "navsym_version": _version(), "rules": {str(a): b for a, b in SAFE_RULES.items()},
    }
    res = SafeSetResult("certified", scenario, k, c, alpha=a_hdr, M=M_hdr, drift=drift, tube=list(geo["tube"]),
                        epsilon=geo["epsilon"], contact_levels=contact, level_max=c_max,
                        centroid=[float(x) for x in m_star], centroid_margin=room - drift, header=header,
                        seconds=secs, boxes=total_boxes, leaves=run.leaves, rule_counts=run.rule_counts,
                        tried=tried)
    if out is not None:
        from .engine import write_certificate

        path = Path(out)
        if path.suffix != ".npz":
            path = path / "certificate.npz"
        write_certificate(path, header, *run.tree)
        res.certificate = str(path)
    return res


def _version() -> str:
    from .. import __version__

    return __version__


def load_safe_set_certificate(path: str | Path) -> dict[str, Any]:
    """The header of a safe-set certificate (ParameterError naming the file if it is not one)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"][()]))
    except (OSError, ValueError, KeyError) as exc:
        raise ParameterError(f"argument --certificate: {str(path)!r} is not a navsym certificate ({exc})") from None
    if header.get("statement") != "safe_set":
        raise ParameterError(f"argument --certificate: {str(path)!r} states {header.get('statement')!r}, "
                             "not a safe set (make one with navsym certify --safe-set)")
    return header


def check_starts(header: dict[str, Any], starts: Any) -> list[dict[str, Any]]:
    """For each start (array (N, n), or a stack (S, N, n)): whether arb proves it in the safe set.

    Each entry: ``covered`` (bool: proved inside; False means not proved, never "unsafe"),
    ``phi_upper`` (arb upper end of phi~), ``margin`` (the least centroid margin, lower end),
    ``reason``.
    """
    from .arb_safeset import start_in_safe_set

    Q = np.asarray(starts, dtype=float)
    if Q.ndim == 2:
        Q = Q[None]
    return [start_in_safe_set(header, q, q) for q in Q]


def safe_set_summary(scenario: Scenario, k: float | None = None, *, level: float | None = None,
                     time_limit: float = 300.0, workers: int | None = 1) -> dict[str, Any]:
    """A small dict for the audit's collision-avoidance and convergence rows: what is certified.

    ``{"k", "verdict", "kind", "level", "level_max", "drift", "excludes", "start_covered",
    "statement"}``: the largest safe-set level certified at k (default the scenario's), what it
    excludes, and whether the scenario's own start lies in it (proved in arb, else False).
    """
    res = certify_safe_set(scenario, k=k, level=level, time_limit=time_limit, workers=workers)
    out = {"statement": "safe_set", "k": res.k, "verdict": res.verdict,
           "kind": "proof" if res.verdict == "certified" else "undecided",
           "level": res.level, "level_max": res.level_max, "drift": res.drift,
           "excludes": res.excludes if res.verdict == "certified" else {}, "start_covered": False,
           "start_phi": None}
    if res.verdict == "certified":
        chk = check_starts(res.header, scenario.positions)[0]
        out["start_covered"] = chk["covered"]
        out["start_phi"] = chk["phi_upper"]
    return out
