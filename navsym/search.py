"""The one worst-case search of S(q) over a region, serving ``check``, ``kbound`` and ``verify``.

:class:`ConditionChecker` holds one region's samples and start families and runs, at any k
(a runtime parameter), the same search:

1. **sampling** -- scrambled Sobol (or random) configurations of the region, evaluated in
   batches (:class:`~navsym.evaluate.BatchEvaluator`);
2. **start families** (:func:`start_families`) -- configurations where violations live and
   uniform samples rarely go: clusters of every agent near each obstacle and near the workspace
   boundary inside its sensing band (one pair at the clearance), shrunken formations rotated
   and reflected, formations with a pair of agents swapped, and generic clusters.  Evaluated like
   samples but kept out of the sample statistics ("probes");
3. **local optimisation** -- IPOPT (exact derivatives, the region as constraints) from the worst
   samples, the worst members of every family and the caller's candidates (e.g. the worst cases
   of a previous k: continuation), minimising S scaled by its value at the start (so an
   objective of 1e-3 is not lost against IPOPT's barrier and tolerances) and each P_i;
4. **classification** -- every evaluated configuration is a candidate, re-evaluated by the
   compiled model and classified (:func:`~navsym.evaluate.classify`).

The result (:class:`~navsym.results.CheckResult`) is evidence: "no violation found by N samples
and M local searches" (``evidence = "optimised"``, or ``"sampling"`` without IPOPT), or a
violation with the configuration that shows it.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np

from . import interrupt
from .errors import ParameterError
from .evaluate import DEFAULT_CHUNK, BatchEvaluator, classify
from .model import NavModel
from .region import Region, SampleMethod, default_region
from .results import CheckResult, WorstCase
from .validate import check_int, check_number

__all__ = ["IPOPT_OPTIONS", "SEARCH_IPOPT_OPTIONS", "ConditionChecker", "LocalSolve", "WorstCaseSearch",
           "distinct_indices", "inner_bounds", "ipopt_solver", "start_families", "FAMILIES"]

Progress = Callable[[str, float], None]

_SOLVERS: dict[tuple, tuple[ca.Function, ca.Function]] = {}

#: IPOPT's settings for navsym's general NLPs (the lemma checks of ``proofs_check`` use them too).
IPOPT_OPTIONS = {
    "print_level": 0, "sb": "yes", "max_iter": 200, "tol": 1e-9, "constr_viol_tol": 1e-10,
    "acceptable_iter": 5,
}

#: The worst-case search's settings.  Its objective S / |S(start)| starts at +-1 but its
#: interesting minima are sign changes of values ~1e-3 of the start: a small initial barrier
#: parameter (the start is already interior: IPOPT need not be pushed away from the constraints
#: it is near, such as a pair at the clearance), an adaptive barrier update, a tight tolerance
#: and no bound relaxation (the end point must lie in the region, not within 1e-8 of it).
SEARCH_IPOPT_OPTIONS = {
    "print_level": 0, "sb": "yes", "max_iter": 300, "tol": 1e-12, "acceptable_tol": 1e-9,
    "acceptable_iter": 8, "constr_viol_tol": 1e-10, "mu_init": 1e-6, "mu_strategy": "adaptive",
    "bound_relax_factor": 0.0,
}


def ipopt_solver(name: str, nlp: dict[str, ca.SX], options: dict | None = None) -> ca.Function:
    """A quiet IPOPT ``casadi.nlpsol`` for ``nlp`` (keys x, f, g and optionally p), exact derivatives.

    The one place where navsym sets IPOPT up: :data:`IPOPT_OPTIONS` unless ``options`` are given
    (the worst-case search passes :data:`SEARCH_IPOPT_OPTIONS`).

    Example
    -------
    >>> x = ca.SX.sym("x")
    >>> s = ipopt_solver("demo", {"x": x, "f": (x - 1) ** 2, "g": x})
    >>> round(float(s(x0=0, lbg=-2, ubg=2)["x"]), 6)
    1.0
    """
    return ca.nlpsol(name, "ipopt", nlp, {
        "print_time": False, "show_eval_warnings": False, "calc_lam_p": False, "calc_lam_x": False,
        "ipopt": dict(IPOPT_OPTIONS if options is None else options)})



#: IPOPT solves against the region's constraint bounds moved inwards by this (in the constraints'
#: units: squared distances), ten times its ``constr_viol_tol``: a converged end point then lies
#: in the region itself, not just within IPOPT's tolerance of it.
INNER_MARGIN = 1e-9


def inner_bounds(lbg: np.ndarray, ubg: np.ndarray, margin: float = INNER_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """Constraint bounds moved inwards by ``margin`` (nonzero finite bounds only; 0 and inf stay)."""
    lo, hi = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
    lo[np.isfinite(lo) & (lo != 0)] += margin
    hi[np.isfinite(hi) & (hi != 0)] -= margin
    return lo, hi


def distinct_indices(order: Sequence[int] | np.ndarray, points: np.ndarray, n: int,
                     min_dist: float = 1e-3) -> list[int]:
    """The first ``n`` indices of ``order`` whose points are pairwise more than ``min_dist`` apart.

    Used to pick multi-start points that are not copies of each other.

    Parameters
    ----------
    order : sequence of int
        Candidate indices into ``points``, best first.
    points : ndarray, shape (M, ...)
    n : int
        How many to keep.
    min_dist : float
        Euclidean distance (over every coordinate) below which two points count as one.
    """
    out: list[int] = []
    if n <= 0:
        return out
    for j in order:
        if all(np.linalg.norm(points[j] - points[i]) > min_dist for i in out):
            out.append(int(j))
            if len(out) == n:
                break
    return out


@dataclasses.dataclass(frozen=True)
class LocalSolve:
    """The outcome of one :meth:`WorstCaseSearch.minimise`.

    Attributes
    ----------
    configuration : ndarray, shape (N, n)
        IPOPT's end point, or the start where the end point is no improvement.
    status : str
        IPOPT's return status.
    iterations : int
    start_value, end_value : float
        The objective at the start and at IPOPT's end point.
    kept_start : bool
        True when IPOPT's end point was infeasible, undefined or higher than the start:
        a local minimiser must never return a worse point than it was given.
    note : str
        Why the start was kept ("" otherwise).
    """

    configuration: np.ndarray
    status: str
    iterations: int
    start_value: float
    end_value: float
    kept_start: bool
    note: str = ""


def _no_better(start_value: float, end_value: float, feasible: bool) -> str:
    """Why an end point is no improvement on its start ("" when it is one)."""
    if not feasible:
        return "IPOPT end point outside the region; start kept"
    if not math.isfinite(end_value):
        return "objective undefined at the IPOPT end point; start kept"
    if math.isfinite(start_value) and end_value > start_value:
        return f"IPOPT end point above its start ({end_value:.6g} > {start_value:.6g}); start kept"
    return ""


class WorstCaseSearch:
    """Local minimisation of S (or of one P_i) over a region with IPOPT.

    The NLP is ``min_q f(q; k, K)`` subject to the region's constraints
    (:meth:`Region.constraints`, smooth squared distances) and simple bounds;
    f is the model's symbolic S or P_i, so IPOPT gets exact gradients and an
    exact Hessian from CasADi's AD.  k and K are NLP parameters: one solver
    serves every k.  IPOPT may end above its start (it is not a descent method
    on a nonconvex problem with constraints): :meth:`minimise` then returns the
    start, flagged.

    Parameters
    ----------
    model : NavModel
    region : Region
    objective : "S" or int
        ``"S"`` or the 0-based agent index i for P_i.
    """

    def __init__(self, model: NavModel, region: Region, objective: str | int = "S"):
        sc = model.scenario
        if objective != "S" and not (isinstance(objective, (int, np.integer))
                                     and 0 <= objective < sc.n_agents):
            raise ParameterError(f"objective must be 'S' or an agent index, got {objective!r}")
        self.model, self.region, self.objective = model, region, objective
        key = (model.scenario.replace(k=1.0, K=1.0).content_hash(), region, str(objective))
        x = ca.SX.sym("q", sc.n_agents * sc.dim)
        g, self.lbg, self.ubg = region.constraints(sc, x)
        self._lbg_in, self._ubg_in = inner_bounds(self.lbg, self.ubg)
        self.lbx, self.ubx = region.variable_bounds(sc)
        cached = _SOLVERS.get(key)
        if cached is None:
            # p = [k, K, s]: the objective is divided by s = |f(start)| (see SEARCH_IPOPT_OPTIONS).
            p = ca.SX.sym("p", 3)
            sym = model.symbolic
            f = sym["S"](x, p[:2]) if objective == "S" else sym["P"](x, p[:2])[int(objective)]
            cached = _SOLVERS[key] = (
                ipopt_solver(f"navsym_worst_{objective}", {"x": x, "p": p, "f": f / p[2], "g": g},
                             SEARCH_IPOPT_OPTIONS),
                ca.Function(f"navsym_objective_{objective}", [x, p], [f]))
        self.solver, self.objective_function = cached

    def value(self, q: np.ndarray, k: float) -> float:
        """The objective at q (N, n) for this k (NaN where undefined)."""
        return float(self.objective_function(np.asarray(q, dtype=float).ravel(),
                                             [float(k), self.model.scenario.K, 1.0]))

    def minimise(self, start: np.ndarray, k: float) -> LocalSolve:
        """One local solve from ``start`` (N, n); never returns a point worse than the start.

        The objective is scaled by its magnitude at the start.  Where IPOPT's end point leaves
        the region (beyond 1e-9), is undefined, or has a higher objective than the start, the
        start is returned with ``kept_start`` set.
        """
        sc = self.model.scenario
        x0 = np.clip(np.asarray(start, dtype=float).ravel(), self.lbx, self.ubx)
        f0 = self.value(x0, k)
        scale = abs(f0) if math.isfinite(f0) and f0 != 0 else 1.0
        r = self.solver(x0=x0, p=[float(k), sc.K, max(scale, 1e-300)], lbg=self._lbg_in, ubg=self._ubg_in,
                        lbx=self.lbx, ubx=self.ubx)
        interrupt.check()  # CasADi swallows a Ctrl-C inside IPOPT: raise it again (navsym.interrupt)
        st = self.solver.stats()
        q = np.array(r["x"], dtype=float).reshape(sc.n_agents, sc.dim)
        f1 = self.value(q, k)
        note = _no_better(f0, f1, bool(self.region.contains(sc, q, tol=1e-9)))
        return LocalSolve(configuration=x0.reshape(sc.n_agents, sc.dim) if note else q,
                          status=str(st.get("return_status", "")), iterations=int(st.get("iter_count", -1)),
                          start_value=f0, end_value=f1, kept_start=bool(note), note=note)


# ---------------------------------------------------------------------------------------------
# start families: where violations live
# ---------------------------------------------------------------------------------------------
#: The families :func:`start_families` draws, in order.
FAMILIES = ("cluster", "boundary", "obstacle", "formation", "swapped")


def _rotations(rng: np.random.Generator, m: int, n: int) -> np.ndarray:
    """m random orthogonal n x n matrices (rotations and reflections alike), shape (m, n, n)."""
    A = rng.normal(size=(m, n, n))
    Qm, Rm = np.linalg.qr(A)
    return Qm * np.sign(np.diagonal(Rm, axis1=1, axis2=2))[:, None, :]  # Haar-distributed


def _unit(rng: np.random.Generator, m: int, n: int) -> np.ndarray:
    u = rng.normal(size=(m, n))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _feature_centres(scenario, region: Region, rng: np.random.Generator, m: int, where: str) -> np.ndarray:
    """m cluster centres inside the sensing band of the boundary or of a random obstacle."""
    n, d, eps = scenario.dim, scenario.d, region.epsilon
    if where == "boundary":
        depth = eps + (d - eps) * rng.random(m)  # R - ||c|| in [eps, d]: inside the band
        return _unit(rng, m, n) * (scenario.R - depth)[:, None]
    obst = scenario.obstacles[rng.integers(0, scenario.n_obstacles, m)]
    return obst + _unit(rng, m, n) * (eps + (d - eps) * rng.random(m))[:, None]


def _clusters(scenario, region: Region, rng: np.random.Generator, centres: np.ndarray) -> np.ndarray:
    """Every agent near its centre, one random pair at (just above) the clearance epsilon."""
    m = len(centres)
    N, n, d = scenario.n_agents, scenario.dim, scenario.d
    lo = max(region.epsilon, d / 100)
    radius = lo * ((2.0 * d) / lo) ** rng.random(m)
    Q = centres[:, None, :] + radius[:, None, None] * _unit(rng, m * N, n).reshape(m, N, n) \
        * rng.random((m, N, 1)) ** (1.0 / n)
    if N > 1:
        i = rng.integers(0, N, m)
        j = (i + rng.integers(1, N, m)) % N
        gap = region.epsilon * (1.0 + 1e-3 + 0.5 * rng.random(m)) if region.epsilon > 0 else d / 100 * rng.random(m)
        Q[np.arange(m), j] = Q[np.arange(m), i] + gap[:, None] * _unit(rng, m, n)
    return Q


def _formations(scenario, region: Region, rng: np.random.Generator, m: int, swap: bool) -> np.ndarray:
    """The formation shape shrunk (scale log-uniform down to the clearance), rotated or reflected,
    placed anywhere (a third near the boundary band, a third near obstacles); with ``swap`` a
    random pair of agents exchanged."""
    N, n = scenario.n_agents, scenario.dim
    F = scenario.formation()
    F = F - F.mean(axis=0)
    size = max(float(np.max(np.linalg.norm(F, axis=1))), 1e-12)
    lo = max(region.epsilon, scenario.d / 100) / size
    scale = np.where(rng.random(m) < 0.2, 1.0, lo * (1.0 / lo) ** rng.random(m)) if lo < 1 else np.ones(m)
    shapes = np.einsum("mab,nb->mna", _rotations(rng, m, n), F) * scale[:, None, None]
    if swap and N > 1:
        i = rng.integers(0, N, m)
        j = (i + rng.integers(1, N, m)) % N
        rows = np.arange(m)
        a, b = shapes[rows, i].copy(), shapes[rows, j].copy()
        shapes[rows, i], shapes[rows, j] = b, a
    where = rng.integers(0, 3, m)
    centres = _unit(rng, m, n) * ((scenario.R - region.epsilon) * rng.random((m, 1)) ** (1.0 / n))
    band = where == 1
    if band.any():
        centres[band] = _feature_centres(scenario, region, rng, int(band.sum()), "boundary")
    near = (where == 2) & (scenario.n_obstacles > 0)
    if near.any():
        centres[near] = _feature_centres(scenario, region, rng, int(near.sum()), "obstacle")
    return centres[:, None, :] + shapes


def start_families(scenario, region: Region, n_each: int, seed: int | None = 0,
                   max_draws: int = 50) -> dict[str, np.ndarray]:
    """Configurations of the region where violations of S > 0 tend to live, by family.

    Families (each up to ``n_each`` configurations, every one inside the region):

    - ``cluster``: every agent in a small ball anywhere (:meth:`Region.sample_clustered`);
    - ``boundary``: every agent near a point inside the boundary's sensing band
      (R - d <= ||c|| <= R - epsilon), one pair at the clearance;
    - ``obstacle``: the same around a point within d of a random obstacle (none without obstacles);
    - ``formation``: the formation shape shrunk towards the clearance, rotated or reflected;
    - ``swapped``: the same with two agents exchanged (the head-on encounters of the paper's runs).

    Not a uniform sample: start points and probes, never sample statistics.

    Parameters
    ----------
    scenario : Scenario
    region : Region
    n_each : int
        Configurations per family (fewer when rejection keeps too few).
    seed : int

    Returns
    -------
    dict of family name -> ndarray (m, N, n)

    Example
    -------
    >>> from navsym import load_scenario
    >>> fam = start_families(load_scenario("triangle"), Region(epsilon=0.02), 16)
    >>> sorted(fam), fam["boundary"].shape[1:]
    (['boundary', 'cluster', 'formation', 'obstacle', 'swapped'], (3, 2))
    """
    n_each = check_int("n_each", n_each, minimum=1)
    N, n = scenario.n_agents, scenario.dim
    rng = np.random.default_rng(seed)
    out: dict[str, np.ndarray] = {}
    for family in FAMILIES:
        if family == "cluster":
            out[family] = region.sample_clustered(scenario, n_each, seed=seed)
            continue
        if family == "obstacle" and scenario.n_obstacles == 0:
            out[family] = np.zeros((0, N, n))
            continue
        kept, total = [], 0
        for _ in range(max_draws):
            m = max(64, 2 * n_each)
            if family in ("boundary", "obstacle"):
                Q = _clusters(scenario, region, rng, _feature_centres(scenario, region, rng, m, family))
            else:
                Q = _formations(scenario, region, rng, m, swap=family == "swapped")
            Q = Q[region.contains(scenario, Q)]
            kept.append(Q)
            total += len(Q)
            if total >= n_each:
                break
        out[family] = np.concatenate(kept)[:n_each]
    return out


# ---------------------------------------------------------------------------------------------
# the search
# ---------------------------------------------------------------------------------------------
class ConditionChecker:
    """Samples and start families of one region, searched at any k (k is a runtime parameter).

    :func:`navsym.check.check_condition` is ``ConditionChecker(...).run(k)`` with continuation;
    the k search (:mod:`navsym.kbound`) reuses one checker (the same samples, families, compiled
    map and IPOPT solvers) across many k, so ``check``, ``kbound`` and ``verify`` on the same
    region and budget search the same configurations.

    Parameters
    ----------
    model : NavModel
    region : Region, optional
        Default :func:`navsym.region.default_region` (clearance d / 10).
    samples : int
        Number of samples of the region.
    method : {"sobol", "random"}
    seed : int
    chunk : int
        Columns per compiled map call.
    rtol, grad_tol : float
        Round-off threshold of S (relative to sum_i ||grad_i phi|| ||grad_i phi_i||) and the
        ||grad phi|| below which a point counts as critical.
    family_size : int, optional
        Configurations per start family (default max(64, samples / 16)).

    Example
    -------
    >>> from navsym import load_scenario, build_model
    >>> m = build_model(load_scenario("triangle"), backend="interpreted")
    >>> ch = ConditionChecker(m, Region(epsilon=0.02), samples=64, chunk=64)
    >>> ch.run(2.0, optimise=False).evidence
    'sampling'
    """

    def __init__(self, model: NavModel, region: Region | None = None, samples: int = 4096,
                 method: SampleMethod = "sobol", seed: int = 0, chunk: int = DEFAULT_CHUNK,
                 rtol: float = 1e-9, grad_tol: float = 1e-7, progress: Progress | None = None,
                 family_size: int | None = None):
        samples = check_int("samples", samples, minimum=1)
        seed = check_int("seed", seed, minimum=0)
        chunk = check_int("chunk", chunk, minimum=1)
        rtol = check_number("rtol", rtol, minimum=0.0)
        grad_tol = check_number("grad_tol", grad_tol, minimum=0.0)
        if method not in ("sobol", "random"):
            raise ParameterError(f"method must be 'sobol' or 'random', got {method!r}")
        self.model = model
        self.region = default_region(model.scenario) if region is None else region
        self.method, self.seed, self.rtol, self.grad_tol = method, seed, rtol, grad_tol
        self.progress = progress
        self._report("sampling the region", 0.0)
        self.q = self.region.sample(model.scenario, samples, method=method, seed=seed)
        size = max(64, samples // 16) if family_size is None else check_int("family_size", family_size, minimum=1)
        fams = start_families(model.scenario, self.region, size, seed=seed)
        self.probes = np.concatenate([fams[f] for f in FAMILIES])
        self.probe_family = np.concatenate([np.full(len(fams[f]), f, dtype=object) for f in FAMILIES])
        self.family_sizes = {f: len(fams[f]) for f in FAMILIES}
        self.evaluator = BatchEvaluator(model, chunk=chunk)
        self._values = np.empty((len(self.q), self.evaluator.width))
        self._searches: dict[str, WorstCaseSearch] = {}

    def _report(self, what: str, fraction: float) -> None:
        if self.progress is not None:
            self.progress(what, fraction)

    def search(self, objective: str | int) -> WorstCaseSearch:
        """The IPOPT search of one objective ("S" or an agent index), built once."""
        key = str(objective)
        if key not in self._searches:
            self._searches[key] = WorstCaseSearch(self.model, self.region, objective)
        return self._searches[key]

    def evaluate(self, q: np.ndarray, k: float) -> dict[str, np.ndarray]:
        """The evaluated columns (P, S, grad_norm, gamma_d, scale, margin, ...) at q (M, N, n)."""
        return self.evaluator.evaluate(q, k)

    @staticmethod
    def _objective(vals: dict[str, np.ndarray], obj: str | int) -> np.ndarray:
        return vals["S"] if obj == "S" else vals["P"][:, int(obj)]

    def _solve(self, jobs, k: float, add, what: str, lo: float, hi: float) -> list[np.ndarray]:
        """Run IPOPT for each (objective, start, family); record every outcome as a candidate.

        The recorded configuration is never worse than its start: where IPOPT ends outside
        the region, at an undefined point or higher than it began (judged by the same compiled
        evaluator that judges every candidate), the start itself is recorded, flagged.
        """
        ends = []
        for n_done, (obj, start, family) in enumerate(jobs):
            self._report(what, lo + (hi - lo) * n_done / max(len(jobs), 1))
            sol = self.search(obj).minimise(start, k)
            start = np.asarray(start, dtype=float).reshape(sol.configuration.shape)
            v = self._objective(self.evaluate(np.stack([start, sol.configuration]), k), obj)
            note = sol.note or _no_better(float(v[0]), float(v[1]), True)
            q = start if note else sol.configuration
            add(q, "ipopt", float(v[0]), sol.status, "S" if obj == "S" else f"P{obj}", sol.iterations,
                sol.end_value, note, family)
            ends.append(q)
        return ends

    def run(self, k: float | None = None, optimise: bool = True, n_starts: int = 8,
            agents: bool = True, extra_starts: Sequence[np.ndarray] = (),
            keep_samples: bool = False) -> CheckResult:
        """Search for S < 0 at k (default the model's k); see :func:`navsym.check.check_condition`.

        Every configuration evaluated (samples, family probes, ``extra_starts`` in the region,
        IPOPT outcomes) is a candidate: the worst S over all of them is the reported worst case,
        and a violation at any of them defeats the condition.
        """
        t0 = time.perf_counter()
        sc = self.model.scenario
        k = check_number("k", sc.k if k is None else k, minimum=0.0, strict=True)
        n_starts = check_int("n_starts", n_starts, minimum=0)
        self._report(f"evaluating {len(self.q)} samples at k = {k:.4g}", 0.05)
        vals = self.evaluator.evaluate(self.q, k=k, out=self._values)
        S = vals["S"]
        kinds = classify(S, vals["grad_norm"], vals["scale"], self.rtol, self.grad_tol)
        n_viol = int(np.sum(kinds == "violation"))
        n_crit = int(np.sum(kinds == "critical"))
        n_undef = int(np.sum(kinds == "undefined"))
        pv = self.evaluate(self.probes, k)
        pkinds = classify(pv["S"], pv["grad_norm"], pv["scale"], self.rtol, self.grad_tol)
        n_probe_viol = int(np.sum(pkinds == "violation"))
        cand: list[dict] = []

        def add(q, src, start, status, obj, it, end=math.nan, note="", family=""):
            cand.append(dict(q=q, src=src, start=start, status=status, obj=obj, it=it, end=end, note=note,
                             family=family))

        def lowest(v: np.ndarray, idx: np.ndarray | None = None) -> int | None:
            w = np.where(np.isfinite(v), v, np.inf) if idx is None else np.where(np.isfinite(v[idx]), v[idx], np.inf)
            if not np.isfinite(w).any():
                return None
            j = int(np.argmin(w))
            return j if idx is None else int(idx[j])

        groups = [(self.q, vals, kinds, "sample", np.arange(len(self.q)), "")]
        groups += [(self.probes, pv, pkinds, "probe", np.flatnonzero(self.probe_family == f), f) for f in FAMILIES
                   if self.family_sizes[f]]
        for pts, v, kd, src, idx, fam in groups:
            # The lowest S, the lowest violating S, the lowest margin and the lowest P_i of each set.
            picks = {lowest(v["S"], idx), lowest(v["margin"], idx)}
            viol = idx[kd[idx] == "violation"]
            if len(viol):
                picks.add(lowest(v["S"], viol))
            for j in sorted(p for p in picks if p is not None):
                add(pts[j], src, float(v["S"][j]), "", "S", 0, family=fam)
            for i in range(sc.n_agents):
                j = lowest(v["P"][:, i], idx)
                if j is not None:
                    add(pts[j], src, float(v["P"][j, i]), "", f"P{i}", 0, family=fam)
        carried = [np.asarray(q, dtype=float).reshape(sc.n_agents, sc.dim) for q in extra_starts
                   if self.region.contains(sc, q, tol=1e-9)]
        for q in carried:  # configurations from elsewhere (e.g. another k) count too
            add(q, "carried", math.nan, "", "S", 0)
        n_local = 0
        if optimise and n_starts > 0:
            # P_i first: where some P_i is very negative is where S is most likely to fail.
            jobs: list[tuple[str | int, np.ndarray, str]] = []
            for i in range(sc.n_agents) if agents else ():
                col = vals["P"][:, i]
                o = np.argsort(np.where(np.isfinite(col), col / np.maximum(vals["P_scale"][:, i], 1e-300), np.inf))
                jobs += [(i, self.q[j], "") for j in distinct_indices(o, self.q, max(2, n_starts // 2))]
            p_ends = self._solve(jobs, k, add, f"IPOPT on P_i at k = {k:.4g}", 0.1, 0.4)
            n_local += len(jobs)
            # S: from the lowest S, the lowest S / scale (worst alignment whatever the size),
            # the caller's candidates, the P_i minimisers and the worst members of every family.
            order = np.argsort(np.where(np.isfinite(S), S, np.inf))
            norm = np.where(np.isfinite(S), S / np.maximum(vals["scale"], 1e-300), np.inf)
            picks = distinct_indices(order, self.q, (n_starts + 1) // 2)
            by_norm = distinct_indices(np.argsort(norm), self.q, n_starts)
            picks += [j for j in by_norm if j not in picks][: n_starts // 2]
            starts = [("S", self.q[j], "") for j in picks] + [("S", c, "") for c in carried]
            starts += [("S", q, "") for q in p_ends]
            pnorm = np.where(np.isfinite(pv["S"]), pv["S"] / np.maximum(pv["scale"], 1e-300), np.inf)
            per_family = max(1, n_starts // 4)
            for f in FAMILIES:
                idx = np.flatnonzero(self.probe_family == f)
                if len(idx):
                    best = distinct_indices(idx[np.argsort(pnorm[idx])], self.probes, per_family)
                    starts += [("S", self.probes[j], f) for j in best]
            self._solve(starts, k, add, f"IPOPT on S at k = {k:.4g}", 0.4, 1.0)
            n_local += len(starts)
        Cq = np.array([c["q"] for c in cand])
        cv = self.evaluate(Cq, k)
        ckind = classify(cv["S"], cv["grad_norm"], cv["scale"], self.rtol, self.grad_tol)
        names = sc.agent_names
        cases = []
        for c, info in enumerate(cand):
            obj = info["obj"]
            value = cv["S"][c] if obj == "S" else cv["P"][c, int(obj[1:])]
            start = float(value) if info["src"] == "carried" else float(info["start"])
            cases.append(WorstCase(
                objective="S" if obj == "S" else f"P_{names[int(obj[1:])]}", value=float(value),
                S=float(cv["S"][c]), grad_norm=float(cv["grad_norm"][c]),
                normalised=float(cv["S"][c] / cv["scale"][c]) if cv["scale"][c] > 0 else 0.0,
                kind=str(ckind[c]), configuration=Cq[c], source=info["src"], start_value=start,
                status=info["status"], iterations=info["it"], end_value=float(info["end"]), note=info["note"],
                gamma_d=float(cv["gamma_d"][c]), margin=float(cv["margin"][c]), family=info["family"]))
        # Every candidate is a configuration of the region: its S counts whatever it minimised.
        finite = [c for c in cases if math.isfinite(c.S)]
        worst = min(finite, key=lambda c: c.S) if finite else cases[0]
        off = [c for c in finite if math.isfinite(c.margin)]
        tightest = min(off, key=lambda c: c.margin) if off else None
        s_cases = sorted((c for c in cases if c.objective == "S" and c.source == "ipopt"), key=lambda c: c.S)
        agents_out = []
        for i in range(sc.n_agents):
            mine = [(c, case) for c, case in enumerate(cases) if case.objective == f"P_{names[i]}"]
            if not mine:
                continue
            idx, best = min(mine, key=lambda t: t[1].value if math.isfinite(t[1].value) else -np.inf)
            negative = bool(best.value < -self.rtol * cv["P_scale"][idx, i])
            agents_out.append({"agent": names[i], "min_P": best.value, "configuration": best.configuration,
                               "source": best.source, "P_negative": negative, "S_there": best.S,
                               "S_kind": best.kind})
        holds = not any(c.kind == "violation" for c in cases) and n_viol == 0 and n_probe_viol == 0
        settings = {
            "samples": len(self.q), "method": self.method, "seed": self.seed, "optimise": optimise,
            "n_starts": n_starts, "agents_optimised": agents, "extra_starts": len(extra_starts),
            "probes": len(self.probes), "families": dict(self.family_sizes),
            "chunk": self.evaluator.chunk, "rtol": self.rtol, "grad_tol": self.grad_tol,
            "backend": self.model.backend, "ipopt": dict(SEARCH_IPOPT_OPTIONS),
            "region_description": self.region.describe(sc),
        }
        kept = None
        if keep_samples:
            kept = {"q": self.q.copy(), **{key: np.array(v, copy=True) for key, v in vals.items()},
                    "probes": self.probes.copy(), "probe_S": pv["S"].copy(), "probe_family": self.probe_family.copy()}
        self._report("done", 1.0)
        return CheckResult(
            holds=holds, worst_value=worst.S, worst_configuration=worst.configuration, worst=worst,
            n_samples=len(self.q), n_violating=n_viol, violating_fraction=n_viol / len(self.q),
            n_critical=n_crit, sampled_min=float(np.nanmin(S)) if np.isfinite(S).any() else math.nan,
            worst_cases=_unique(s_cases), agents=agents_out, k=k, K=sc.K, region=self.region,
            scenario=sc.name, settings=settings, seconds=time.perf_counter() - t0, samples=kept,
            n_undefined=n_undef, n_probes=len(self.probes), n_probe_violating=n_probe_viol,
            n_climbed=sum(c.climbed for c in cases), evidence="optimised" if n_local else "sampling",
            n_local_searches=n_local, tightest=tightest,
        )


def _unique(cases: list[WorstCase], tol: float = 1e-6) -> list[WorstCase]:
    out: list[WorstCase] = []
    for c in cases:
        if all(np.linalg.norm(c.configuration - o.configuration) > tol for o in out):
            out.append(c)
    return out
