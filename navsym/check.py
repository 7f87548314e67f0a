"""The decrease condition S(q) > 0 against sampled and optimised worst cases.

Along the closed loop phi' = -K S(q) with S = sum_i P_i and
P_i = <grad_i phi, grad_i phi_i>; the paper claims S > 0 (and argues P_i > 0)
for k large enough.  :func:`check_condition` puts that to the test on a
:class:`~navsym.region.Region`:

1. **sampling** -- quasi-random (scrambled Sobol) or random configurations of
   the region, evaluated through one compiled CasADi ``map`` over fixed-size
   chunks (:class:`BatchEvaluator`): P_i for every agent, S, |grad phi|, the
   formation error gamma_d;
2. **optimisation** -- from the worst samples (lowest S and lowest S / scale),
   from clustered probes (every agent close together) and from any candidates
   the caller passes (e.g. found at another k), IPOPT (``casadi.nlpsol``, exact
   first and second derivatives, the region as constraints, k a parameter)
   minimises S and each P_i, multi-start;
3. **verdict** -- every evaluated configuration is a candidate (the worst
   samples and clustered probes, carried configurations, every IPOPT outcome;
   an IPOPT run that ends outside the region or above its start contributes
   its start, flagged), re-evaluated by the compiled model and classified:
   ``violation`` (S < 0 beyond round-off while grad phi is not small: phi
   increases there), ``critical`` (S < 0 beyond round-off at a
   near-critical point of phi, |grad phi| < grad_tol), or ``positive``.
   The condition *holds* when no violation is found.

"Beyond round-off" means S < -rtol * sum_i |grad_i phi| |grad_i phi_i|: the
normalised value S / scale lies in [-1, 1] and is reported with every case.
A violated condition is a result, never an exception.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np

from . import potentials as pot
from .build import compile_functions
from .errors import NavsymError, ParameterError
from .model import NavModel
from .region import Region, SampleMethod, default_region

__all__ = [
    "BatchEvaluator", "CheckResult", "ConditionChecker", "LocalSolve", "WorstCase", "WorstCaseSearch",
    "check_condition", "classify", "distinct_indices", "inner_bounds", "ipopt_solver",
]

#: Default chunk (columns of one compiled map call).
DEFAULT_CHUNK = 1 << 14
Kind = Literal["violation", "critical", "positive", "undefined"]
Progress = Callable[[str, float], None]

_EVALUATORS: dict[tuple, ca.Function] = {}
_SOLVERS: dict[tuple, ca.Function] = {}


# ---------------------------------------------------------------------------------------------
# batches through one compiled map
# ---------------------------------------------------------------------------------------------
def _model_key(model: NavModel) -> tuple:
    # The symbolic functions do not depend on k or K (runtime parameters).
    return (model.scenario.replace(k=1.0, K=1.0).content_hash(), model.backend)


def _cache_root(model: NavModel) -> Path | None:
    info = model.build_info
    return None if info is None else Path(info.path).parent.parent


class BatchEvaluator:
    """Evaluate the model on many configurations through one compiled, mapped function.

    The per-sample function returns, stacked, for ``outputs="all"``::

        [P_1..P_N, scale_1..scale_N, S, |grad phi|, gamma_d, scale]    (2N + 4 values)

    with ``scale_i = |grad_i phi| |grad_i phi_i|`` (the round-off yardstick of
    P_i) and ``scale = sum_i scale_i``; for ``outputs="S"``
    only S.  It is mapped over ``chunk`` columns (``Function.map``, serial),
    compiled once through :func:`navsym.build.compile_functions` (content-hash
    cached) and called through ``Function.buffer()`` on zero-copy views of
    the caller's arrays: no per-sample Python call, no numpy-to-DM conversion.

    P, S and gamma_d are the model's symbolic functions; the scales and |grad phi|
    come from the blocks grad_i phi, grad_i phi_i of
    :func:`navsym.potentials.local_gradients`, the builder of the model's P, so
    CasADi's CSE shares every operation with P (for ``diamond`` 1724 SX
    instructions per sample for ``"all"``, 1667 for ``"S"``).

    Parameters
    ----------
    model : NavModel
        Its backend decides: compiled C, or the SX virtual machine.
    chunk : int
        Columns per call (2^14 by default).
    outputs : {"all", "S"}

    Example
    -------
    >>> from navsym import load_scenario, build_model
    >>> m = build_model(load_scenario("triangle"), backend="interpreted")
    >>> ev = BatchEvaluator(m, chunk=64)
    >>> ev(m.scenario.positions[None]).shape
    (1, 10)
    """

    def __init__(self, model: NavModel, chunk: int = DEFAULT_CHUNK, outputs: Literal["all", "S"] = "all"):
        if outputs not in ("all", "S"):
            raise ParameterError(f"outputs must be 'all' or 'S', got {outputs!r}")
        if int(chunk) != chunk or chunk < 1:
            raise ParameterError(f"chunk must be a positive integer, got {chunk!r}")
        self.model = model
        self.chunk = int(chunk)
        self.outputs = outputs
        sc = model.scenario
        self.n_in = sc.n_agents * sc.dim
        self.width = 2 * sc.n_agents + 4 if outputs == "all" else 1
        key = (*_model_key(model), self.chunk, outputs)
        fn = _EVALUATORS.get(key)
        if fn is None:
            fn = _EVALUATORS[key] = self._build(model, outputs)
        self.function = fn
        self._buf, self._trigger = fn.buffer()
        self._p = np.array(model.params, dtype=float)
        self._buf.set_arg(1, memoryview(self._p))
        self._qpad = np.zeros((self.chunk, self.n_in))
        self._opad = np.zeros((self.chunk, self.width))

    def _build(self, model: NavModel, outputs: str) -> ca.Function:
        sc = model.scenario
        N, n = sc.n_agents, sc.dim
        q = ca.SX.sym("q", N * n)
        p = ca.SX.sym("p", 2)
        sym = model.symbolic
        if outputs == "S":
            out = sym["S"](q, p)
        else:
            gphi, gphii = pot.local_gradients(pot.agent_columns(q, N, n), sc, p[0])
            scales = ca.vertcat(*[ca.norm_2(a) * ca.norm_2(b) for a, b in zip(gphi, gphii)])
            out = ca.vertcat(sym["P"](q, p), scales, sym["S"](q, p), ca.norm_2(ca.vertcat(*gphi)),
                             sym["gamma_d"](q, p), ca.sum1(scales))
        base = ca.Function(f"navsym_point_{outputs}", [q, p], [out], ["q", "p"], ["v"], {"cse": True})
        name = f"navsym_batch_{outputs}_{self.chunk}"
        mapped = base.map(name, "serial", self.chunk, [1], [])
        if model.backend != "compiled":
            return mapped
        funcs, _ = compile_functions([mapped], cache=_cache_root(model), name=name)
        return funcs[name]

    def __call__(self, q: np.ndarray, k: float | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """Evaluate at every configuration of q, shape (M, N, n) or (M, N*n) -> (M, width).

        ``k`` overrides the model's k (K stays).  Rows where the model is
        undefined (exact contact) are NaN; nothing is raised.
        """
        Q = np.ascontiguousarray(np.asarray(q, dtype=float).reshape(-1, self.n_in))
        M = len(Q)
        res = np.empty((M, self.width)) if out is None else out
        if res.shape != (M, self.width) or not res.flags.c_contiguous:
            raise ParameterError(f"out must be a C-contiguous array of shape {(M, self.width)}")
        self._p[0] = self.model.params[0] if k is None else float(k)
        buf, trig, C = self._buf, self._trigger, self.chunk
        full = M - M % C
        for a in range(0, full, C):  # zero-copy: column-major (n_in x C) == row-major (C, n_in)
            buf.set_arg(0, memoryview(Q[a:a + C]))
            buf.set_res(0, memoryview(res[a:a + C]))
            trig()
        if full < M:
            rest = M - full
            self._qpad[:rest] = Q[full:]
            self._qpad[rest:] = Q[full]  # a valid point: no NaN in the padding
            buf.set_arg(0, memoryview(self._qpad))
            buf.set_res(0, memoryview(self._opad))
            trig()
            res[full:] = self._opad[:rest]
        return res

    def fields(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """Name the columns of an ``outputs="all"`` result."""
        N = self.model.scenario.n_agents
        return {"P": values[:, :N], "P_scale": values[:, N:2 * N], "S": values[:, 2 * N],
                "grad_norm": values[:, 2 * N + 1], "gamma_d": values[:, 2 * N + 2],
                "scale": values[:, 2 * N + 3]}


# ---------------------------------------------------------------------------------------------
# optimised worst cases
# ---------------------------------------------------------------------------------------------
IPOPT_OPTIONS = {
    "print_level": 0, "sb": "yes", "max_iter": 200, "tol": 1e-9, "constr_viol_tol": 1e-10,
    "acceptable_iter": 5,
}


def ipopt_solver(name: str, nlp: dict[str, ca.SX]) -> ca.Function:
    """A quiet IPOPT ``casadi.nlpsol`` for ``nlp`` (keys x, f, g and optionally p), exact derivatives.

    The one place where navsym sets IPOPT up (:data:`IPOPT_OPTIONS`); the worst-case searches
    here and the lemma checks of ``proofs_check`` both use it.
    """
    return ca.nlpsol(name, "ipopt", nlp, {
        "print_time": False, "show_eval_warnings": False, "calc_lam_p": False, "calc_lam_x": False,
        "ipopt": dict(IPOPT_OPTIONS)})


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
        key = (*_model_key(model)[:1], region, str(objective))
        x = ca.SX.sym("q", sc.n_agents * sc.dim)
        g, self.lbg, self.ubg = region.constraints(sc, x)
        self._lbg_in, self._ubg_in = inner_bounds(self.lbg, self.ubg)
        self.lbx, self.ubx = region.variable_bounds(sc)
        cached = _SOLVERS.get(key)
        if cached is None:
            p = ca.SX.sym("p", 2)
            sym = model.symbolic
            f = sym["S"](x, p) if objective == "S" else sym["P"](x, p)[int(objective)]
            cached = _SOLVERS[key] = (ipopt_solver(f"navsym_worst_{objective}", {"x": x, "p": p, "f": f, "g": g}),
                                      ca.Function(f"navsym_objective_{objective}", [x, p], [f]))
        self.solver, self.objective_function = cached

    def value(self, q: np.ndarray, k: float) -> float:
        """The objective at q (N, n) for this k (NaN where undefined)."""
        return float(self.objective_function(np.asarray(q, dtype=float).ravel(), [float(k), self.model.scenario.K]))

    def minimise(self, start: np.ndarray, k: float) -> LocalSolve:
        """One local solve from ``start`` (N, n); never returns a point worse than the start.

        Where IPOPT's end point leaves the region (beyond 1e-9), is undefined, or has a
        higher objective than the start, the start is returned with ``kept_start`` set.
        """
        sc = self.model.scenario
        x0 = np.clip(np.asarray(start, dtype=float).ravel(), self.lbx, self.ubx)
        r = self.solver(x0=x0, p=[float(k), sc.K], lbg=self._lbg_in, ubg=self._ubg_in,
                        lbx=self.lbx, ubx=self.ubx)
        st = self.solver.stats()
        q = np.array(r["x"], dtype=float).reshape(sc.n_agents, sc.dim)
        f0, f1 = self.value(x0, k), self.value(q, k)
        note = _no_better(f0, f1, bool(self.region.contains(sc, q, tol=1e-9)))
        return LocalSolve(configuration=x0.reshape(sc.n_agents, sc.dim) if note else q,
                          status=str(st.get("return_status", "")), iterations=int(st.get("iter_count", -1)),
                          start_value=f0, end_value=f1, kept_start=bool(note), note=note)


# ---------------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class WorstCase:
    """One candidate worst configuration, re-evaluated by the compiled model.

    Attributes
    ----------
    objective : str
        ``"S"`` or ``"P_<agent name>"``.
    value : float
        The objective at ``configuration``.
    S, grad_norm, normalised : float
        S there, |grad phi| there, S / sum_i |grad_i phi||grad_i phi_i|.
    kind : {"violation", "critical", "positive", "undefined"}
        Classification of S (see the module docstring; "undefined": NaN at exact contact).
    configuration : ndarray, shape (N, n)
    source : {"sample", "probe", "ipopt", "carried"}
        "probe": a clustered probe of the region (not part of the sample statistics);
        "carried": a configuration passed in ``extra_starts`` (found at another k).
    start_value : float
        The objective at the start point (= value for samples, probes, carried points).
    status : str
        IPOPT's return status ("" for samples).
    iterations : int
        IPOPT iterations.
    end_value : float
        The objective at IPOPT's end point (NaN for non-IPOPT cases); above ``value``
        where IPOPT climbed and the start was kept.
    note : str
        Why IPOPT's end point was discarded in favour of its start ("" otherwise).
    """

    objective: str
    value: float
    S: float
    grad_norm: float
    normalised: float
    kind: Kind
    configuration: np.ndarray
    source: str
    start_value: float
    status: str = ""
    iterations: int = 0
    end_value: float = math.nan
    note: str = ""

    @property
    def climbed(self) -> bool:
        """IPOPT ended worse than (or outside the region from) its start, which was kept."""
        return bool(self.note)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["configuration"] = np.asarray(self.configuration).tolist()
        return d


@dataclasses.dataclass
class CheckResult:
    """The outcome of :func:`check_condition`: a verdict earned by computation.

    Attributes
    ----------
    holds : bool
        No configuration with S < 0 (beyond round-off, away from critical
        points) was found by sampling or optimisation.
    worst_value : float
        The smallest S found: the minimum over every evaluated configuration (samples,
        clustered probes, carried candidates and IPOPT end points).
    worst_configuration : ndarray, shape (N, n)
    worst : WorstCase
        The case attaining ``worst_value``.
    n_samples, n_violating : int
        Samples evaluated; samples that violate (kind "violation").
    violating_fraction : float
        n_violating / n_samples.
    n_critical : int
        Samples with S < 0 beyond round-off but |grad phi| < grad_tol.
    sampled_min : float
        The smallest sampled S.
    worst_cases : list of WorstCase
        Distinct optimised cases for S, best (lowest) first.
    agents : list of dict
        Per agent i: name, min_P (the smallest P_i found), its configuration and
        source, P_negative (min_P < 0 beyond round-off), S there and its kind.
    k, K : float
    region : Region
    scenario : str
    settings : dict
        Everything the run used (samples, method, seed, starts, tolerances, ...).
    seconds : float
    samples : dict or None
        With ``keep_samples=True``: q (M, N, n) and the evaluated columns.
    n_undefined : int
        Samples where S is NaN (exact contact, possible only with epsilon = 0).
    n_probes, n_probe_violating : int
        Clustered probes evaluated (every agent close together; not in the sample
        statistics) and those that violate.  A violating probe defeats the condition too.
    n_climbed : int
        IPOPT runs whose end point was no better than their start (the start was kept).
    """

    holds: bool
    worst_value: float
    worst_configuration: np.ndarray
    worst: WorstCase
    n_samples: int
    n_violating: int
    violating_fraction: float
    n_critical: int
    sampled_min: float
    worst_cases: list[WorstCase]
    agents: list[dict[str, Any]]
    k: float
    K: float
    region: Region
    scenario: str
    settings: dict[str, Any]
    seconds: float
    samples: dict[str, np.ndarray] | None = None
    n_undefined: int = 0
    n_probes: int = 0
    n_probe_violating: int = 0
    n_climbed: int = 0

    @property
    def verdict(self) -> str:
        return "holds" if self.holds else "violated"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: holds, worst_value, worst_configuration (N lists of n), k, region, ..."""
        return jsonable({
            "scenario": self.scenario, "holds": self.holds, "verdict": self.verdict,
            "condition": "S(q) = sum_i <grad_i phi, grad_i phi_i> > 0",
            "worst_value": self.worst_value,
            "worst_configuration": np.asarray(self.worst_configuration).tolist(),
            "worst_kind": self.worst.kind, "worst_source": self.worst.source,
            "worst_grad_norm": self.worst.grad_norm, "worst_normalised": self.worst.normalised,
            "k": self.k, "K": self.K, "region": self.region.to_dict(),
            "n_samples": self.n_samples, "n_violating": self.n_violating,
            "violating_fraction": self.violating_fraction, "n_critical": self.n_critical,
            "n_undefined": self.n_undefined, "n_probes": self.n_probes,
            "n_probe_violating": self.n_probe_violating, "n_climbed": self.n_climbed,
            "sampled_min": self.sampled_min,
            "worst_cases": [w.to_dict() for w in self.worst_cases],
            "agents": [{**a, "configuration": np.asarray(a["configuration"]).tolist()} for a in self.agents],
            "settings": self.settings, "seconds": self.seconds,
        })

    def summary(self) -> str:
        w = self.worst
        return (f"{self.scenario}, k = {self.k:g}: S > 0 {self.verdict} on the region; worst S = "
                f"{self.worst_value:.6g} ({w.kind}, from {w.source}, |grad phi| = {w.grad_norm:.3g}, "
                f"S/scale = {w.normalised:.3g}); {self.n_violating} of {self.n_samples} samples violate "
                f"({100 * self.violating_fraction:.3g} %)")

    def plot(self, model: NavModel | None = None, ax=None):
        """Draw the worst configuration (see :func:`plot_configuration`); returns the Axes."""
        if model is None:
            from .model import build_model
            from .scenario import load_scenario

            model = build_model(load_scenario(self.scenario), backend="interpreted")
        title = f"worst S = {self.worst_value:.4g} ({self.worst.kind}), k = {self.k:g}"
        return plot_configuration(model.with_k(self.k), self.worst_configuration, ax=ax, title=title)


def classify(S: np.ndarray, grad_norm: np.ndarray, scale: np.ndarray, rtol: float,
             grad_tol: float) -> np.ndarray:
    """Kinds of S values: 'violation', 'critical', 'positive' or 'undefined' (NaN: exact contact)."""
    S, g, sc = (np.asarray(a, dtype=float) for a in (S, grad_norm, scale))
    negative = S < -rtol * sc
    out = np.full(S.shape, "positive", dtype=object)
    out[negative & (g < grad_tol)] = "critical"
    out[negative & ~(g < grad_tol)] = "violation"
    out[~np.isfinite(S)] = "undefined"  # exact contact: a singularity, not a verdict
    return out


# ---------------------------------------------------------------------------------------------
# the checker
# ---------------------------------------------------------------------------------------------
class ConditionChecker:
    """Samples of one region, evaluated and optimised at any k (k is a runtime parameter).

    :func:`check_condition` is ``ConditionChecker(...).run(k)``; the k-bound
    search reuses one checker (the same samples, the same compiled map and
    IPOPT solvers) across many k.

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
        Round-off threshold of S (relative to sum_i |grad_i phi||grad_i phi_i|)
        and the |grad phi| below which a point counts as critical.
    """

    def __init__(self, model: NavModel, region: Region | None = None, samples: int = 4096,
                 method: SampleMethod = "sobol", seed: int = 0, chunk: int = DEFAULT_CHUNK,
                 rtol: float = 1e-9, grad_tol: float = 1e-7, progress: Progress | None = None):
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
        # Probes: configurations with every agent close together, where several agents'
        # proximity terms interact.  Not in the sample statistics, but every probe is an
        # evaluated configuration of the region: the worst ones are candidates and IPOPT starts.
        self.probes = self.region.sample_clustered(model.scenario, max(64, samples // 8), seed=seed)
        self.evaluator = BatchEvaluator(model, chunk=chunk)
        self._values = np.empty((len(self.q), self.evaluator.width))
        self._searches: dict[str, WorstCaseSearch] = {}

    def _report(self, what: str, fraction: float) -> None:
        if self.progress is not None:
            self.progress(what, fraction)

    def search(self, objective: str | int) -> WorstCaseSearch:
        key = str(objective)
        if key not in self._searches:
            self._searches[key] = WorstCaseSearch(self.model, self.region, objective)
        return self._searches[key]

    def evaluate(self, q: np.ndarray, k: float) -> dict[str, np.ndarray]:
        """The evaluated columns (P, S, grad_norm, gamma_d, scale) at q (M, N, n)."""
        return self.evaluator.fields(self.evaluator(q, k=k))

    def _objective(self, vals: dict[str, np.ndarray], obj: str | int) -> np.ndarray:
        return vals["S"] if obj == "S" else vals["P"][:, int(obj)]

    def _solve(self, jobs, k: float, add, what: str, lo: float, hi: float) -> list[np.ndarray]:
        """Run IPOPT for each (objective, start); record every outcome as a candidate; return them.

        The recorded configuration is never worse than its start: where IPOPT ends outside
        the region, at an undefined point or higher than it began (judged by the same compiled
        evaluator that judges every candidate), the start itself is recorded, flagged.
        """
        ends = []
        for n_done, (obj, start) in enumerate(jobs):
            self._report(what, lo + (hi - lo) * n_done / max(len(jobs), 1))
            sol = self.search(obj).minimise(start, k)
            start = np.asarray(start, dtype=float).reshape(sol.configuration.shape)
            v = self._objective(self.evaluate(np.stack([start, sol.configuration]), k), obj)
            note = sol.note or _no_better(float(v[0]), float(v[1]), True)
            q = start if note else sol.configuration
            add(q, "ipopt", float(v[0]), sol.status, "S" if obj == "S" else f"P{obj}", sol.iterations,
                sol.end_value, note)
            ends.append(q)
        return ends

    def run(self, k: float | None = None, optimise: bool = True, n_starts: int = 8,
            agents: bool = True, extra_starts: Sequence[np.ndarray] = (),
            keep_samples: bool = False) -> CheckResult:
        """Check S > 0 at k (default the model's k); see :func:`check_condition`.

        Every configuration evaluated (samples, probes, ``extra_starts`` in the region, IPOPT
        outcomes) is a candidate: the worst S over all of them is the reported worst case,
        and a violation at any of them defeats the condition.
        """
        t0 = time.perf_counter()
        sc = self.model.scenario
        k = check_number("k", sc.k if k is None else k, minimum=0.0, strict=True)
        n_starts = check_int("n_starts", n_starts, minimum=0)
        self._report(f"evaluating {len(self.q)} samples at k = {k:g}", 0.1)
        vals = self.evaluator.fields(self.evaluator(self.q, k=k, out=self._values))
        S = vals["S"]
        kinds = classify(S, vals["grad_norm"], vals["scale"], self.rtol, self.grad_tol)
        n_viol = int(np.sum(kinds == "violation"))
        n_crit = int(np.sum(kinds == "critical"))
        n_undef = int(np.sum(kinds == "undefined"))
        pv = self.evaluate(self.probes, k)
        pkinds = classify(pv["S"], pv["grad_norm"], pv["scale"], self.rtol, self.grad_tol)
        n_probe_viol = int(np.sum(pkinds == "violation"))
        cand_q: list[np.ndarray] = []
        cand_src: list[str] = []
        cand_start: list[float] = []
        cand_status: list[str] = []
        cand_obj: list[str] = []
        cand_it: list[int] = []
        cand_end: list[float] = []
        cand_note: list[str] = []

        def add(q, src, start, status, obj, it, end=math.nan, note=""):
            cand_q.append(q)
            cand_src.append(src)
            cand_start.append(start)
            cand_status.append(status)
            cand_obj.append(obj)
            cand_it.append(it)
            cand_end.append(end)
            cand_note.append(note)

        for pts, v, kd, src in ((self.q, vals, kinds, "sample"), (self.probes, pv, pkinds, "probe")):
            # The lowest S of the set and, if it is not itself a violation, the lowest violating S.
            finite_S = np.where(np.isfinite(v["S"]), v["S"], np.inf)
            picks = [int(np.argmin(finite_S))]
            viol = np.flatnonzero(kd == "violation")
            if len(viol) and kd[picks[0]] != "violation":
                picks.append(int(viol[np.argmin(v["S"][viol])]))
            for j in picks:
                add(pts[j], src, float(v["S"][j]), "", "S", 0)
            for i in range(sc.n_agents):  # the lowest P_i of the set
                col = v["P"][:, i]
                if np.isfinite(col).any():
                    j = int(np.nanargmin(col))
                    add(pts[j], src, float(col[j]), "", f"P{i}", 0)
        for q_extra in extra_starts:  # configurations from elsewhere (e.g. another k) count too
            if self.region.contains(sc, q_extra, tol=1e-9):
                add(np.asarray(q_extra, dtype=float).reshape(sc.n_agents, sc.dim), "carried", math.nan, "", "S", 0)
        if optimise and n_starts > 0:
            # P_i first: where some P_i is very negative is where S is most likely to fail.
            jobs: list[tuple[str | int, np.ndarray]] = []
            for i in range(sc.n_agents) if agents else ():
                col = vals["P"][:, i]
                o = np.argsort(np.where(np.isfinite(col), col / np.maximum(vals["P_scale"][:, i], 1e-300),
                                        -np.inf))
                jobs += [(i, self.q[j]) for j in distinct_indices(o, self.q, max(2, n_starts // 2))]
            p_ends = self._solve(jobs, k, add, f"IPOPT on P_i at k = {k:g}", 0.1, 0.5)
            # S: from the lowest S, the lowest S / scale (worst alignment whatever the size),
            # the caller's extra starts, the P_i minimisers and the worst probes.
            order = np.argsort(np.where(np.isfinite(S), S, -np.inf))
            norm = np.where(np.isfinite(S), S / np.maximum(vals["scale"], 1e-300), -np.inf)
            by_norm = np.argsort(norm)
            picks = distinct_indices(order, self.q, (n_starts + 1) // 2)
            picks += [j for j in distinct_indices(by_norm, self.q, n_starts) if j not in picks][: n_starts // 2]
            starts = [self.q[j] for j in picks] + [c for c, src in zip(cand_q, cand_src) if src == "carried"]
            starts += p_ends
            pnorm = np.where(np.isfinite(pv["S"]), pv["S"] / np.maximum(pv["scale"], 1e-300), np.inf)
            starts += [self.probes[j] for j in distinct_indices(np.argsort(pnorm), self.probes,
                                                                max(1, n_starts // 4))]
            self._solve([("S", s) for s in starts], k, add, f"IPOPT on S at k = {k:g}", 0.5, 1.0)
        Cq = np.array(cand_q)
        cv = self.evaluate(Cq, k)
        ckind = classify(cv["S"], cv["grad_norm"], cv["scale"], self.rtol, self.grad_tol)
        names = sc.agent_names
        cases = []
        for c in range(len(Cq)):
            obj = cand_obj[c]
            value = cv["S"][c] if obj == "S" else cv["P"][c, int(obj[1:])]
            start = float(value) if cand_src[c] == "carried" else float(cand_start[c])
            cases.append(WorstCase(
                objective="S" if obj == "S" else f"P_{names[int(obj[1:])]}", value=float(value),
                S=float(cv["S"][c]), grad_norm=float(cv["grad_norm"][c]),
                normalised=float(cv["S"][c] / cv["scale"][c]) if cv["scale"][c] > 0 else 0.0,
                kind=ckind[c], configuration=Cq[c], source=cand_src[c], start_value=start,
                status=cand_status[c], iterations=cand_it[c], end_value=float(cand_end[c]), note=cand_note[c]))
        # Every candidate is a configuration of the region: its S counts whatever it minimised.
        finite = [c for c in cases if math.isfinite(c.S)]
        worst = min(finite, key=lambda c: c.S) if finite else cases[0]
        s_cases = sorted((c for c in cases if c.objective == "S" and c.source == "ipopt"), key=lambda c: c.S)
        agents_out = []
        for i in range(sc.n_agents):
            mine = [c for c in cases if c.objective == f"P_{names[i]}"]
            best = min(mine, key=lambda c: c.value if math.isfinite(c.value) else -np.inf)
            idx = next(c for c, case in enumerate(cases) if case is best)
            negative = bool(best.value < -self.rtol * cv["P_scale"][idx, i])
            agents_out.append({"agent": names[i], "min_P": best.value, "configuration": best.configuration,
                               "source": best.source, "P_negative": negative, "S_there": best.S,
                               "S_kind": best.kind})
        holds = not any(c.kind == "violation" for c in cases) and n_viol == 0 and n_probe_viol == 0
        settings = {
            "samples": len(self.q), "method": self.method, "seed": self.seed, "optimise": optimise,
            "n_starts": n_starts, "agents_optimised": agents, "extra_starts": len(extra_starts),
            "probes": len(self.probes),
            "chunk": self.evaluator.chunk, "rtol": self.rtol, "grad_tol": self.grad_tol,
            "backend": self.model.backend, "ipopt": dict(IPOPT_OPTIONS),
            "region_description": self.region.describe(sc),
        }
        kept = None
        if keep_samples:
            kept = {"q": self.q.copy(), **{key: v.copy() for key, v in vals.items()},
                    "probes": self.probes.copy(), "probe_S": pv["S"].copy()}
        self._report("done", 1.0)
        return CheckResult(
            holds=holds, worst_value=worst.S, worst_configuration=worst.configuration, worst=worst,
            n_samples=len(self.q), n_violating=n_viol, violating_fraction=n_viol / len(self.q),
            n_critical=n_crit, sampled_min=float(np.nanmin(S)) if np.isfinite(S).any() else math.nan,
            worst_cases=_unique(s_cases), agents=agents_out, k=k, K=sc.K, region=self.region,
            scenario=sc.name, settings=settings, seconds=time.perf_counter() - t0, samples=kept,
            n_undefined=n_undef, n_probes=len(self.probes), n_probe_violating=n_probe_viol,
            n_climbed=sum(c.climbed for c in cases),
        )


def check_int(name: str, value: Any, minimum: int | None = None) -> int:
    """``value`` as an int (bools and non-integral numbers refused), at least ``minimum``.

    Raises
    ------
    ParameterError
        Naming the parameter and the bad value.
    """
    ok = not isinstance(value, bool) and isinstance(value, (int, np.integer, float, np.floating))
    if ok and isinstance(value, (float, np.floating)):
        ok = math.isfinite(value) and float(value).is_integer()
    if not ok:
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ParameterError(f"{name} must be >= {minimum}, got {v}")
    return v


def check_number(name: str, value: Any, minimum: float | None = None, strict: bool = False) -> float:
    """``value`` as a finite float, >= ``minimum`` (> with ``strict``).

    Raises
    ------
    ParameterError
        Naming the parameter and the bad value.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite, got {v!r}")
    if minimum is not None and (v < minimum or (strict and v == minimum)):
        raise ParameterError(f"{name} must be {'>' if strict else '>='} {minimum:g}, got {v:g}")
    return v


def _unique(cases: list[WorstCase], tol: float = 1e-6) -> list[WorstCase]:
    out: list[WorstCase] = []
    for c in cases:
        if all(np.linalg.norm(c.configuration - o.configuration) > tol for o in out):
            out.append(c)
    return out


def check_condition(
    model: NavModel,
    region: Region | None = None,
    k: float | None = None,
    samples: int = 4096,
    method: SampleMethod = "sobol",
    seed: int = 0,
    optimise: bool = True,
    n_starts: int = 8,
    agents: bool = True,
    keep_samples: bool = False,
    progress: Progress | None = None,
    continuation: Sequence[float] = (0.25, 0.5),
    extra_starts: Sequence[np.ndarray] = (),
    **options: Any,
) -> CheckResult:
    """Check S(q) > 0 on a region by sampling and by IPOPT worst cases.

    Parameters
    ----------
    model : NavModel
        The scenario's model (compiled for speed; interpreted works too).
    region : Region, optional
        Default :func:`~navsym.region.default_region`: clearance epsilon = d / 10,
        no label floor.  Always stated in the result.
    k : float, optional
        Tuning parameter (default the scenario's).
    samples : int
        Configurations sampled from the region.
    method : {"sobol", "random"}
    seed : int
        Same seed, same samples, same result.
    optimise : bool
        Run IPOPT from the worst samples.
    n_starts : int
        IPOPT starts for S (half as many, at least 2, for each P_i).
    agents : bool
        Also minimise each P_i.
    keep_samples : bool
        Keep the sampled configurations and values in ``result.samples``.
    progress : callable(str, float), optional
        Called with a message and the fraction done.
    continuation : sequence of float
        Continuation in k: first search at these multiples of k (violations are stronger
        at smaller k and easier to find), then start IPOPT at k from the violating
        configurations found there.  ``()`` disables it.
    extra_starts : sequence of (N, n) arrays
        Configurations to evaluate and start IPOPT from as well (e.g. states of a
        simulated trajectory); those outside the region are ignored.
    **options
        ``chunk``, ``rtol``, ``grad_tol`` for :class:`ConditionChecker`.

    Returns
    -------
    CheckResult
        A violated condition is a result (``holds`` False with the worst case).

    Raises
    ------
    ParameterError
        For an out-of-range argument (k <= 0, samples < 1, seed < 0, n_starts < 0, ...);
        a :class:`~navsym.region.RegionError` (also a ParameterError) for a region that
        cannot be sampled.

    Example
    -------
    >>> from navsym import load_scenario, build_model
    >>> from navsym.region import Region
    >>> m = build_model(load_scenario("triangle"), backend="interpreted")
    >>> r = check_condition(m, Region(epsilon=0.02, delta=0.05), samples=256, n_starts=2, agents=False)
    >>> r.holds, r.worst_value >= 0
    (True, True)
    """
    t0 = time.perf_counter()
    k = check_number("k", model.scenario.k if k is None else k, minimum=0.0, strict=True)
    n_starts = check_int("n_starts", n_starts, minimum=0)
    continuation = [check_number("continuation factor", f, minimum=0.0, strict=True) for f in continuation]
    checker = ConditionChecker(model, region, samples=samples, method=method, seed=seed,
                               progress=progress, **options)
    extra = [np.asarray(q, dtype=float) for q in extra_starts
             if checker.region.contains(model.scenario, q, tol=1e-9)]
    if optimise and n_starts > 0:
        for factor in continuation:
            r = checker.run(k * factor, n_starts=max(2, n_starts // 2), agents=False, extra_starts=extra)
            extra += [c.configuration for c in r.worst_cases if c.kind == "violation"][:3]
    res = checker.run(k, optimise=optimise, n_starts=n_starts, agents=agents, keep_samples=keep_samples,
                      extra_starts=extra)
    res.settings["continuation"] = [k * f for f in continuation] if optimise else []
    res.seconds = time.perf_counter() - t0
    return res


# ---------------------------------------------------------------------------------------------
# the picture of a configuration
# ---------------------------------------------------------------------------------------------
def plot_configuration(model: NavModel, q: np.ndarray, ax=None, title: str | None = None):
    """Draw a configuration: agents (named "1".."N"), formation edges, obstacles ("p1".."ps")
    with their sensing discs, the workspace, and per agent the arrows -grad_i phi (centralized descent) and
    -grad_i phi_i (the controller's direction), each scaled to a common length.

    Planar scenarios are drawn as they are; 3-D ones are projected onto (x, y).

    Returns
    -------
    matplotlib.axes.Axes
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 5.5))
    sc = model.scenario
    Q = np.asarray(q, dtype=float).reshape(sc.n_agents, sc.dim)
    ax.add_patch(Circle((0, 0), sc.R, fill=False, color="0.3", lw=1))
    for name, p in zip(sc.obstacle_names, sc.obstacles):
        ax.add_patch(Circle((p[0], p[1]), sc.d, color="tab:red", alpha=0.08, lw=0))
        ax.plot(p[0], p[1], "x", color="tab:red", ms=7, mew=2)
        ax.annotate(name, (p[0], p[1]), textcoords="offset points", xytext=(5, -11), fontsize=9,
                    color="tab:red")
    for i, j, _ in sc.edges:
        ax.plot([Q[i, 0], Q[j, 0]], [Q[i, 1], Q[j, 1]], "-", color="0.5", lw=1.2)
    try:
        g = model.grad_phi(Q)
        gi = np.array([model.grad_phi_i(Q, i) for i in range(sc.n_agents)])
    except NavsymError:
        g = gi = np.zeros_like(Q)
    span = max(np.ptp(Q[:, 0]), np.ptp(Q[:, 1]), 4 * sc.d)
    for vec, color, label in ((-g, "tab:blue", r"$-\nabla_i\varphi$"), (-gi, "tab:green", r"$-\nabla_i\varphi_i$")):
        norms = np.linalg.norm(vec[:, :2], axis=1)
        L = 0.25 * span / max(norms.max(), 1e-300)
        ax.quiver(Q[:, 0], Q[:, 1], vec[:, 0] * L, vec[:, 1] * L, angles="xy", scale_units="xy", scale=1,
                  color=color, width=0.006, label=label)
    ax.plot(Q[:, 0], Q[:, 1], "o", color="k", ms=6)
    for i, name in enumerate(sc.agent_names):
        ax.annotate(name, Q[i, :2], textcoords="offset points", xytext=(5, 5), fontsize=10)
    pad = 0.2 * span + sc.d
    ax.set_xlim(Q[:, 0].min() - pad, Q[:, 0].max() + pad)
    ax.set_ylim(Q[:, 1].min() - pad, Q[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return ax


def jsonable(o: Any) -> Any:
    """Plain JSON values: arrays to lists, numpy scalars to Python, non-finite floats to None."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, Region):
        return o.to_dict()
    return o
