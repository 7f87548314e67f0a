"""Falsification: search the starts (and optionally k) for a run that violates a closed-loop property.

The robustness of :mod:`navsym.properties` (negative exactly when a run violates the property) is
minimised over a search space of collision-free starts:

* a **global stage**: scipy's ``differential_evolution`` (default; the population is evaluated as
  one batch on the executor, so serial, local processes and Dask give the same numbers for one
  seed) or ``dual_annealing`` (one run at a time); alone it finds none of the known-violating
  cases of ``benchmarks/bench_falsify.py`` (thin sets near symmetric configurations);
* a **local stage** from the best global points: for ``collision`` and ``workspace``
  near-miss shooting (:mod:`navsym.shooting`: Gauss-Newton on the closest approach with the
  sensitivities of the variational equation and the model's AD Jacobian, restarts around
  stalled near misses; 75 % of the budget); for the other properties L-BFGS-B on the robustness
  of a fixed-step RK4 discretisation with exact sensitivities (reverse-mode AD through the
  scheme, :func:`navsym.properties.fixed_step_robustness`).

The scenario's own start is simulated first as one candidate among the others (reported as
such).  For ``collision`` and ``workspace`` a nominal contact (a run below ``contact_tol``) is
only a candidate: ``falsified`` needs a contact confirmed by a tight re-integration
(:func:`navsym.contact.confirm`); an unconfirmed one is a near miss, reported with its true
distance.  Evidence, not proof: integration errors are estimated, not bounded rigorously.  A
search that finds none reports "not falsified within the budget": evidence about the starts
tried, never a proof that the property holds.

Thin findings (contacts on measure-zero sets such as exactly symmetric starts) are real
counterexamples; :func:`falsify` reports how close random nearby starts come
(``neighbourhood``: at each radius, how many of the perturbed starts still violate, and their
smallest and median robustness).

Example
-------
>>> import navsym
>>> m = navsym.build_model(navsym.load_scenario("triangle_k1.2"))
>>> res = navsym.falsify(m, "collision", budget=60, seed=0, workers=1)
>>> res.falsified, res.runs <= 60
(False, True)
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution, dual_annealing, minimize

from .errors import ParameterError, SingularityError
from .executor import get_executor, worker_cache
from .model import NavModel, build_model
from .properties import Monotone, Property, fixed_step_robustness, make_property
from .scenario import Scenario
from .simulate import simulate
from .trajectory import Trajectory

__all__ = ["SearchSpace", "FalsificationResult", "falsify", "GLOBAL_METHODS"]

GLOBAL_METHODS = ("de", "annealing")


# -- the search space -----------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """Starts (and optionally k) to search: a box of coordinates cut to the collision-free set.

    Parameters
    ----------
    scenario : Scenario
    clearance : float
        Every start keeps each pairwise and agent-obstacle distance >= clearance and each agent
        within ``R - clearance`` of the centre (default d / 4).
    boxes : array_like, shape (N, n, 2), optional
        A [low, high] interval per agent and coordinate (default: the workspace's bounding box).
    around : float, optional
        Instead of ``boxes``: the scenario's start +- ``around`` in every coordinate.
    k_range : (float, float), optional
        Also search k in [a, b] (0 < a <= b).

    Example
    -------
    >>> import navsym
    >>> sp = SearchSpace(navsym.load_scenario("triangle"), around=0.05)
    >>> sp.dim
    6
    """

    scenario: Scenario
    clearance: float | None = None
    boxes: Any = None
    around: float | None = None
    k_range: tuple[float, float] | None = None

    def __post_init__(self):
        sc = self.scenario
        if not isinstance(sc, Scenario):
            raise ParameterError(f"SearchSpace needs a Scenario, got {type(sc).__name__}")
        clear = sc.d / 4 if self.clearance is None else self.clearance
        if not _positive_finite(clear) or clear >= sc.R:
            raise ParameterError(f"argument --clearance: must be a positive number below R = {sc.R:g}, got {clear!r}")
        object.__setattr__(self, "clearance", float(clear))
        N, n = sc.n_agents, sc.dim
        if self.boxes is not None and self.around is not None:
            raise ParameterError("give boxes or --around, not both")
        if self.around is not None:
            if not _positive_finite(self.around):
                raise ParameterError(f"argument --around: must be a positive number, got {self.around!r}")
            lo = sc.positions - self.around
            hi = sc.positions + self.around
        elif self.boxes is not None:
            b = np.asarray(self.boxes, dtype=float)
            if b.shape != (N, n, 2) or not np.all(np.isfinite(b)) or np.any(b[..., 0] > b[..., 1]):
                raise ParameterError(f"boxes must have shape ({N}, {n}, 2) with finite low <= high, got "
                                     f"shape {b.shape}")
            lo, hi = b[..., 0], b[..., 1]
        else:
            r = sc.R - clear
            lo, hi = np.full((N, n), -r), np.full((N, n), r)
        r = sc.R - clear
        lo, hi = np.clip(lo, -r, r), np.clip(hi, -r, r)
        bounds = [(float(a), float(b)) for a, b in zip(lo.ravel(), hi.ravel())]
        if self.k_range is not None:
            a, b = self.k_range
            if not (_positive_finite(a) and _positive_finite(b)) or a > b:
                raise ParameterError(f"argument --k-range: needs 0 < A <= B, got {a!r} {b!r}")
            bounds.append((float(a), float(b)))
        object.__setattr__(self, "_bounds", bounds)

    @property
    def bounds(self) -> list[tuple[float, float]]:
        """[(low, high)] per searched coordinate: the N n positions (row-major), then k if searched."""
        return list(self._bounds)

    @property
    def dim(self) -> int:
        return len(self._bounds)

    def decode(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(positions (N, n), k) of a point of the space."""
        sc = self.scenario
        nx = sc.n_agents * sc.dim
        q = np.asarray(x[:nx], dtype=float).reshape(sc.n_agents, sc.dim)
        k = float(x[nx]) if self.k_range is not None else sc.k
        return q, k

    def encode(self, q: np.ndarray, k: float | None = None) -> np.ndarray:
        x = np.asarray(q, dtype=float).ravel()
        if self.k_range is not None:
            x = np.append(x, self.scenario.k if k is None else k)
        return x

    def violation(self, q: np.ndarray) -> float:
        """Total clearance deficit of positions q (shape (N, n)); 0 exactly when q is an admissible start."""
        return float(_violation(self.scenario, q, self.clearance)[0])

    def sample(self, rng: np.random.Generator, m: int, max_tries: int = 1000) -> np.ndarray:
        """m admissible points, uniform on the box cut to the collision-free set (rejection), shape (m, dim).

        Draws come in batches from ``rng``; the accepted points are the admissible draws in draw order,
        so the result depends only on the generator's state.

        Raises
        ------
        ParameterError
            If fewer than one in ``max_tries`` draws is admissible (the set is empty or tiny).
        """
        lo = np.array([b[0] for b in self._bounds])
        hi = np.array([b[1] for b in self._bounds])
        sc = self.scenario
        nx = sc.n_agents * sc.dim
        if sc.n_agents > _LARGE:
            return self._sample_per_agent(rng, m, lo, hi, max_tries)
        out: list[np.ndarray] = []
        drawn = 0
        while len(out) < m:
            batch = max(16, 2 * (m - len(out)))
            X = rng.uniform(lo, hi, size=(batch, lo.size))
            ok = _admissible(sc, X[:, :nx].reshape(batch, sc.n_agents, sc.dim), self.clearance)
            out.extend(X[ok][:m - len(out)])
            drawn += batch
            if not out and drawn >= max_tries:
                raise ParameterError(f"no collision-free start with clearance {self.clearance:g} found in "
                                     f"{drawn} draws from the search box")
        return np.array(out).reshape(m, self.dim)

    def _sample_per_agent(self, rng: np.random.Generator, m: int, lo: np.ndarray, hi: np.ndarray,
                          max_tries: int) -> np.ndarray:
        """Large N: each agent uniform on its box cut to its own constraints (boundary, obstacles), by
        rejection per agent, then whole configurations rejected for pair clearance.  The product of
        uniform distributions on the per-agent sets, conditioned on the pair constraints, is the
        uniform distribution on the admissible set (the same law as the whole-draw rejection, which
        at large N almost never accepts a draw: every agent must fall in the disk at once)."""
        sc = self.scenario
        N, n = sc.n_agents, sc.dim
        nx = N * n
        L, H = lo[:nx].reshape(N, n), hi[:nx].reshape(N, n)
        out: list[np.ndarray] = []
        drawn = 0
        while len(out) < m:
            Q = np.empty((N, n))
            todo = np.arange(N)
            for _ in range(max_tries):
                Q[todo] = rng.uniform(L[todo], H[todo])
                bad = np.linalg.norm(Q[todo], axis=1) > sc.R - self.clearance
                if sc.n_obstacles:
                    bad |= np.min(np.linalg.norm(Q[todo, None] - sc.obstacles[None], axis=2), axis=1) < self.clearance
                todo = todo[bad]
                if not len(todo):
                    break
            drawn += 1
            if len(todo) == 0 and _admissible(sc, Q[None], self.clearance)[0]:
                x = Q.ravel()
                if self.k_range is not None:
                    x = np.append(x, rng.uniform(lo[nx], hi[nx]))
                out.append(x)
            elif not out and drawn >= max_tries:
                raise ParameterError(f"no collision-free start with clearance {self.clearance:g} found in "
                                     f"{drawn} draws from the search box")
        return np.array(out).reshape(m, self.dim)

    def to_dict(self) -> dict[str, Any]:
        return {"clearance": self.clearance, "around": self.around,
                "boxes": None if self.boxes is None else np.asarray(self.boxes).tolist(),
                "k_range": None if self.k_range is None else list(self.k_range), "bounds": self.bounds}


def _positive_finite(v) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool) and \
        math.isfinite(v) and v > 0


def _admissible(sc: Scenario, Q: np.ndarray, clear: float) -> np.ndarray:
    """Which of the configurations Q (M, N, n) keep the clearance (vectorised :func:`_violation` == 0)."""
    N = sc.n_agents
    ok = np.all(np.linalg.norm(Q, axis=2) <= sc.R - clear, axis=1)
    if N > _LARGE:  # a k-d tree per configuration instead of the N^2 pair list
        return ok & np.array([_violation(sc, q, clear)[0] == 0.0 for q in Q], dtype=bool)
    iu, ju = np.triu_indices(N, 1)
    if iu.size:
        ok &= np.all(np.linalg.norm(Q[:, iu] - Q[:, ju], axis=2) >= clear, axis=1)
    if sc.n_obstacles:
        ok &= np.all(np.linalg.norm(Q[:, :, None, :] - sc.obstacles[None, None], axis=3) >= clear, axis=(1, 2))
    return ok


def _violation(sc: Scenario, q: np.ndarray, clear: float) -> tuple[float, np.ndarray]:
    """(sum of clearance deficits, its gradient w.r.t. q (N, n)); deficits: pairs, obstacles, boundary."""
    q = np.asarray(q, dtype=float).reshape(sc.n_agents, sc.dim)
    g = np.zeros_like(q)
    total = 0.0
    N = sc.n_agents
    if N > _LARGE:
        return _violation_tree(sc, q, clear)
    for i in range(N):
        for j in range(i + 1, N):
            e = q[i] - q[j]
            r = float(np.linalg.norm(e))
            if r < clear:
                total += clear - r
                if r > 0:
                    g[i] -= e / r
                    g[j] += e / r
        for p in sc.obstacles:
            e = q[i] - p
            r = float(np.linalg.norm(e))
            if r < clear:
                total += clear - r
                if r > 0:
                    g[i] -= e / r
        r = float(np.linalg.norm(q[i]))
        if r > sc.R - clear:
            total += r - (sc.R - clear)
            g[i] += q[i] / r
    return total, g


_LARGE = 30
"""Above this many agents the admissibility tests use a k-d tree (the same deficits, O(N log N))."""


def _violation_tree(sc: Scenario, q: np.ndarray, clear: float) -> tuple[float, np.ndarray]:
    """:func:`_violation` with the close pairs and obstacles found by a k-d tree (large N)."""
    from scipy.spatial import cKDTree

    g = np.zeros_like(q)
    total = 0.0
    pairs = cKDTree(q).query_pairs(clear, output_type="ndarray")
    for i, j in pairs.tolist():
        e = q[i] - q[j]
        r = float(np.linalg.norm(e))
        if r < clear:
            total += clear - r
            if r > 0:
                g[i] -= e / r
                g[j] += e / r
    if sc.n_obstacles:
        for i, lst in enumerate(cKDTree(sc.obstacles).query_ball_point(q, clear)):
            for t in lst:
                e = q[i] - sc.obstacles[t]
                r = float(np.linalg.norm(e))
                if r < clear:
                    total += clear - r
                    if r > 0:
                        g[i] -= e / r
    r = np.linalg.norm(q, axis=1)
    out = r > sc.R - clear
    total += float(np.sum(r[out] - (sc.R - clear)))
    g[out] += q[out] / r[out, None]
    return total, g


# -- evaluating many starts on an executor ------------------------------------------------------------------

def _model_for(spec: dict) -> NavModel:
    return worker_cache(("navsym.falsify", spec["scenario_toml"], spec["backend"], spec["cache"], spec.get("form")),
                        lambda: build_model(Scenario.from_toml(spec["scenario_toml"]), backend=spec["backend"],
                                            cache=spec["cache"], form=spec.get("form", "auto")))


def _robustness_task(task: tuple[dict, list[tuple[list[float], float]]]) -> list[tuple[float, str]]:
    """Module-level task: (spec, [(flat q0, k), ...]) -> [(robustness, stop_reason), ...]."""
    spec, runs = task
    base = _model_for(spec)
    prop = make_property(spec["property"], **spec["property_options"])
    out = []
    for q0, k in runs:
        m = base if k == base.scenario.k else base.with_k(k)
        tr = simulate(m, np.asarray(q0).reshape(m.n_agents, m.dim), **prop.simulate_options(), **spec["simulate"])
        rho = prop.robustness(tr, m) if isinstance(prop, Monotone) else prop.robustness(tr)
        out.append((float(rho), tr.stop_reason))
    return out


class _Evaluator:
    """Counts runs, keeps the history, batches starts onto the executor, applies the budget and stop rule."""

    def __init__(self, space: SearchSpace, spec: dict, ex, budget: int, confirmer=None):
        self.space, self.spec, self.ex, self.budget = space, spec, ex, budget
        self.confirmer = confirmer
        self.runs = 0
        self.history: list[tuple[np.ndarray, float, str]] = []
        self.best: tuple[float, np.ndarray | None, str] = (math.inf, None, "")
        self.stage = self.best_stage = "start"
        self.penalty = 4.0 * space.scenario.R + 1.0

    @property
    def done(self) -> bool:
        if self.confirmer is not None:
            return self.runs >= self.budget or self.confirmer.confirmed is not None
        return self.runs >= self.budget or self.best[0] < 0.0

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Robustness of each point (rows of X); infeasible points get penalty + deficit (no simulation)."""
        X = np.atleast_2d(X)
        vals = np.empty(X.shape[0])
        todo = []
        for r, x in enumerate(X):
            q, k = self.space.decode(x)
            v = self.space.violation(q)
            if v > 0.0:
                vals[r] = self.penalty + v
            elif self.runs + len(todo) >= self.budget or self.done:
                vals[r] = self.penalty  # out of budget (or already falsified): not simulated
            else:
                todo.append(r)
        if todo:
            runs = [(X[r, :self.space.scenario.n_agents * self.space.scenario.dim].tolist(),
                     self.space.decode(X[r])[1]) for r in todo]
            n_chunks = max(1, min(len(runs), 2 * self.ex.workers))
            chunks = [runs[i::n_chunks] for i in range(n_chunks)]
            results: list = [None] * len(runs)
            for c, res in enumerate(self.ex.imap(_robustness_task, [(self.spec, ch) for ch in chunks])):
                for j, value in enumerate(res):
                    results[c + j * n_chunks] = value
            for r, (rho, reason) in zip(todo, results):
                self.runs += 1
                vals[r] = rho
                self.history.append((X[r].copy(), rho, reason))
                if rho < self.best[0]:
                    self.best = (rho, X[r].copy(), reason)
                    self.best_stage = self.stage
            if self.confirmer is not None:
                # nominal contacts, most violating first: confirmed by a tight re-integration (2 runs each)
                for r in sorted((r for r in todo if vals[r] < 0.0), key=lambda r: vals[r])[:3]:
                    if self.runs + 2 > self.budget or self.confirmer.confirmed is not None:
                        break
                    self.confirmer.offer(X[r].copy(), self.stage)
                    self.runs += 2
        return vals


# -- the result ---------------------------------------------------------------------------------------------

@dataclasses.dataclass
class FalsificationResult:
    """The outcome of :func:`falsify`.

    Attributes
    ----------
    falsified : bool
        A run violates the property.  For ``collision`` and ``workspace`` only a *confirmed*
        contact counts (:func:`navsym.contact.confirm`: a tight re-integration reaches the
        contact); a nominal run below ``contact_tol`` that the tight run does not confirm is a
        near miss (``near_miss``).  False means "not falsified within the budget", never "verified".
    robustness : float
        The robustness of the reported run: for collision / workspace, the confirmed run's true
        minimum distance minus the confirmation tolerance (< 0 exactly for a confirmed contact);
        for the other properties the adaptive run's robustness.
    search_robustness : float
        The smallest robustness of a nominal run during the search (contact_tol 1e-3).
    start : ndarray, shape (N, n)
        The start of that run; ``k`` its k.
    scenario : Scenario
        The same scenario with that start (and k): ``scenario.to_toml()`` reproduces the run
        with ``navsym simulate``.
    trajectory : Trajectory
        That run (nominal tolerances), simulated again in the calling process.
    contact : dict or None
        :meth:`navsym.contact.ContactCheck.to_dict` of the reported run (collision / workspace).
    runs : int
        Adaptive simulations of the search (every stage and the confirmations; not the
        neighbourhood).
    local_evaluations : int
        Sensitivity evaluations (variational equation along a run) of the local stage.
    stage : str
        Which stage found the reported start: "scenario start" (the scenario's own start, one
        candidate among the others), "global", "local" or "near-miss restart".
    start_robustness : float or None
        The nominal robustness of the scenario's own start (None if it was not a candidate).
    neighbourhood : list of dict
        For each radius: ``radius``, ``samples``, ``violated``, ``min_robustness``,
        ``median_robustness`` of random admissible starts at that distance from ``start``.
    """

    falsified: bool
    robustness: float
    start: np.ndarray
    k: float
    scenario: Scenario
    trajectory: Trajectory
    property: Property
    space: SearchSpace
    runs: int
    local_evaluations: int
    stage: str
    global_method: str
    global_best: float
    local_best: float | None
    neighbourhood: list[dict[str, Any]]
    seconds: float
    budget: int
    seed: int
    executor: str
    #: Why the local stage did not run, when it was asked for ("" otherwise).
    local_note: str = ""
    search_robustness: float = math.nan
    contact: dict[str, Any] | None = None
    start_robustness: float | None = None
    near_misses: int = 0
    confirmations: int = 0

    @property
    def near_miss(self) -> bool:
        return bool(self.contact is not None and self.contact["verdict"] == "near miss")

    @property
    def verdict(self) -> str:
        if self.falsified:
            return "falsified"
        return "not falsified within the budget"

    def to_dict(self) -> dict[str, Any]:
        return {
            "falsified": bool(self.falsified), "verdict": self.verdict,
            "evidence": "simulation (a numerical counterexample confirmed by a tight re-integration; integration "
                        "error estimated, not bounded rigorously)"
            if self.falsified else "search (no confirmed violation among the runs tried; not a proof)",
            "property": self.property.to_dict(), "robustness": float(self.robustness),
            "search_robustness": float(self.search_robustness),
            "start": self.start.tolist(), "k": float(self.k), "runs": int(self.runs),
            "local_evaluations": int(self.local_evaluations), "budget": int(self.budget),
            "stage": self.stage, "global_method": self.global_method, "global_best": float(self.global_best),
            "local_best": None if self.local_best is None else float(self.local_best),
            "scenario_start_robustness": self.start_robustness,
            "stop_reason": self.trajectory.stop_reason, "nominal_contact": self.trajectory.contact,
            "contact": self.contact, "near_miss": self.near_miss, "near_misses_seen": int(self.near_misses),
            "confirmations": int(self.confirmations),
            "neighbourhood": self.neighbourhood, "seconds": float(self.seconds), "seed": int(self.seed),
            "search_space": self.space.to_dict(), "scenario": self.scenario.name, "executor": self.executor,
            "local_note": self.local_note,
        }

    def summary_text(self) -> str:
        p = self.property
        lines = [f"property {p.name} ({p.description}) on {self.scenario.name}, horizon {p.t_final:g}",
                 f"verdict: {self.verdict.upper()} after {self.runs} simulations (budget {self.budget}) "
                 f"+ {self.local_evaluations} sensitivity evaluations in {self.seconds:.3g} s ({self.executor})",
                 f"reported start found by the {self.stage} stage; robustness {self.robustness:.6g} "
                 f"(best nominal robustness of the search {self.search_robustness:.6g}; global {self.global_method} "
                 f"best {self.global_best:.6g}"
                 + (f", local best {self.local_best:.6g}" if self.local_best is not None else "") + ")"]
        if self.start_robustness is not None:
            lines.append(f"the scenario's own start was one candidate: nominal robustness {self.start_robustness:.6g}")
        if self.contact is not None:
            from .contact import ContactCheck

            lines.append(ContactCheck(**{**{k: None for k in ContactCheck.__dataclass_fields__},
                                         **_check_fields(self.contact)}).text())
        lines.append(f"its nominal run: stop reason {self.trajectory.stop_reason} at t = {self.trajectory.t_end:.6g}, "
                     f"k = {self.k:g}" + (f" ({self.trajectory.contact['label']})" if self.trajectory.contact else ""))
        if self.near_misses:
            lines.append(f"{self.near_misses} nominal contacts were near misses (not confirmed by the tight run)")
        if self.local_note:
            lines.append(self.local_note)
        if not self.falsified:
            lines.append("not falsified within the budget: this is evidence about the starts tried, not a proof")
        word = "nominal contacts (not confirmed)" if self.contact is not None else "violate"
        for nb in self.neighbourhood:
            lines.append(f"  starts at distance {nb['radius']:g}: {nb['violated']}/{nb['samples']} {word}, "
                         f"min robustness {nb['min_robustness']:.4g}, median {nb['median_robustness']:.4g}")
        return "\n".join(lines) + "\n"


def _check_fields(d: dict) -> dict:
    return {"verdict": d["verdict"], "distance": d["distance"], "error": d["error_estimate"], "time": d["time"],
            "kind": d["kind"], "label": d["label"], "agents": d["agents"], "obstacle": d["obstacle"],
            "confirm_tol": d["confirm_tol"], "nominal_tol": d["nominal_contact_tol"], "tight_stop": d["tight_run_stop"],
            "tight_t_end": d["tight_run_t_end"], "rtol": d["rtol"], "atol": d["atol"]}


# -- the search -----------------------------------------------------------------------------------------

DEFAULT_BUDGET = 400
"""Default simulations of a search, by measurement (benchmarks/bench_falsify.py, 4 seeds x 3
known-violating cases, confirmed contacts only, measured under load): DE alone found 0/12 at
budgets 100, 200 and 400; DE (25 %) + near-miss shooting found 9/12 at 100, 9/12 at 200 and 12/12
at 400 (mean 179 runs when found); a 50 % global share found 7/12, 8/12 and 10/12."""
DEFAULT_GLOBAL_SHARE = 0.25
"""Share of the budget for the global stage when the local stage shoots at near misses."""
DEFAULT_LOCAL_STARTS = 6
_CONTACT_KINDS = {"collision": ("agent-agent", "agent-obstacle"), "workspace": ("agent-boundary",)}


def falsify(
    model: NavModel,
    prop: Property | str = "collision",
    space: SearchSpace | None = None,
    budget: int = DEFAULT_BUDGET,
    *,
    seed: int = 0,
    method: str = "de",
    local: bool = True,
    local_starts: int = DEFAULT_LOCAL_STARTS,
    local_steps: int = 400,
    global_share: float = DEFAULT_GLOBAL_SHARE,
    local_iterations: int = 12,
    include_start: bool = True,
    neighbourhood: tuple[float, ...] = (1e-2, 1e-3, 1e-4),
    neighbourhood_samples: int = 8,
    workers: int | None = 1,
    scheduler: Any = None,
    simulate_options: dict[str, Any] | None = None,
    cache: str | None = None,
) -> FalsificationResult:
    """Search ``space`` for a start whose closed-loop run violates ``prop``.

    Parameters
    ----------
    model : NavModel
        Its scenario and backend define the runs (workers rebuild it from the scenario, once each).
    prop : Property or str
        A property of :mod:`navsym.properties` or its name.
    space : SearchSpace, optional
        Default: the whole workspace with clearance d / 4.
    budget : int
        Adaptive simulations of the search (every stage and the confirmations).
    seed : int
        Seeds the initial population and the optimiser: the same seed gives the same result on
        every executor.
    method : {"de", "annealing"}
        The global stage.
    local : bool
        Run the local stage from the ``local_starts`` best global points: for ``collision`` and
        ``workspace`` near-miss shooting (:mod:`navsym.shooting`: Gauss-Newton on the closest
        approach with AD sensitivities, restarts around stalled near misses); for the other
        properties L-BFGS-B on a fixed-step RK4 robustness with AD gradients (``local_steps``).
    local_starts : int
        How many of the best global points start a local search.
    local_steps : int
        RK4 steps of the fixed-step scheme of the L-BFGS-B stage.
    global_share : float
        Share of the budget of the global stage when the local stage shoots (default 0.25,
        chosen by ``benchmarks/bench_falsify.py``).
    local_iterations : int
        Shooting runs per local start before it is abandoned.
    include_start : bool
        Simulate the scenario's own start as one candidate (reported as such).
    neighbourhood : tuple of float
        Radii at which random perturbations of the best start are simulated (extra runs, not
        counted in the budget); empty to skip.
    neighbourhood_samples : int
        Perturbed starts simulated at each radius of ``neighbourhood``.
    workers, scheduler
        The executor (see :func:`navsym.executor.get_executor`).
    simulate_options : dict, optional
        Extra keyword arguments of :func:`navsym.simulate` (rtol, atol, ...).
    cache : str, optional
        The compiled-model cache directory the workers use (default: the model's own).

    Returns
    -------
    FalsificationResult

    Raises
    ------
    ParameterError
        For a bad budget, method, search space or option.
    """
    t_start = time.perf_counter()
    from .sparse import SparseModel

    sparse = isinstance(model, SparseModel)
    if not isinstance(model, NavModel) and not sparse:
        raise ParameterError(f"falsify needs a NavModel or a SparseModel, got {type(model).__name__}")
    prop = make_property(prop) if isinstance(prop, str) else prop
    if not isinstance(prop, Property):
        raise ParameterError(f"prop must be a Property or a property name, got {type(prop).__name__}")
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ParameterError(f"argument --budget: must be a positive integer, got {budget!r}")
    if method not in GLOBAL_METHODS:
        raise ParameterError(f"method must be one of {', '.join(GLOBAL_METHODS)}, got {method!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"argument --seed: must be a non-negative integer, got {seed!r}")
    if not (isinstance(global_share, (int, float)) and 0.0 < global_share <= 1.0):
        raise ParameterError(f"global_share must be in (0, 1], got {global_share!r}")
    sc = model.scenario
    space = SearchSpace(sc) if space is None else space
    if space.scenario.content_hash() != sc.content_hash():
        raise ParameterError("the search space belongs to another scenario than the model")
    sim_opts = dict(simulate_options or {})
    spec = {"scenario_toml": sc.to_toml(), "backend": model.backend,
            "cache": cache if cache is not None else (str(model.build_info.path.parent.parent)
                                                      if model.build_info is not None else None),
            "property": prop.name,
            "property_options": {k: v for k, v in dataclasses.asdict(prop).items()}, "simulate": sim_opts,
            "form": "sparse" if sparse else "dense"}
    kinds = _CONTACT_KINDS.get(prop.name)
    shoot = local and kinds is not None and not sparse
    local_note = ""
    if local and sparse:
        # The local stage differentiates the whole-model CasADi function (jac_u or a fixed-step RK4
        # run); the sparse model has none.  The global stage needs no gradients.
        local, shoot, local_note = False, False, (
            "local stage not run: its sensitivities need AD through the whole-model CasADi function, which the "
            "sparse model does not build")
    rng = np.random.default_rng(seed)
    D = space.dim
    confirmer = _Confirmer(model, space, prop, kinds, sim_opts) if kinds is not None else None
    with get_executor(workers, scheduler) as ex:
        ev = _Evaluator(space, spec, ex, int(budget), confirmer)
        start_rho = None
        ev.stage = "scenario start"
        if include_start and space.violation(sc.positions) == 0.0:
            start_x = space.encode(sc.positions)
            start_rho = float(ev(start_x[None, :])[0])
        ev.stage = "global"
        if shoot:
            global_budget = max(1, int(math.ceil(global_share * int(budget))))
        else:
            global_budget = max(1, int(budget) - (local_starts if local else 0) - ev.runs)
        pop = max(5, min(15 * D, global_budget // 4)) if method == "de" else 0
        ev.budget = min(int(budget), ev.runs + global_budget)
        if not ev.done:
            _global_stage(ev, space, rng, method, pop, global_budget)
        global_best = ev.best[0]
        ev.budget = int(budget)
        local_best = None
        n_local = 0
        ev.stage = "local"
        if shoot and not ev.done and ev.history:
            local_best, n_local = _shooting_stage(model, ev, space, prop, rng, local_starts, local_iterations,
                                                  confirmer)
        elif local and not ev.best[0] < 0.0 and ev.history:
            local_best, n_local = _lbfgs_stage(model, ev, space, prop, local_starts, local_steps)
        if ev.best[1] is None:
            raise ParameterError("no admissible start was simulated (is the budget too small?)")
        chosen = confirmer.confirmed if confirmer is not None and confirmer.confirmed is not None else None
        if chosen is not None:
            best_x, check, stage = chosen
        else:
            best_x, stage = ev.best[1], ev.best_stage
            check = None
        q_best, k_best = space.decode(best_x)
        if confirmer is not None and check is None:
            check = confirmer.check(best_x, count=False)
        if check is not None:
            falsified = check.confirmed
            rho = float(check.distance - check.confirm_tol) if not check.confirmed else -check.confirm_tol
        else:
            falsified = bool(ev.best[0] < 0.0)
            rho = float(ev.best[0])
        nb = _neighbourhood(space, spec, ex, best_x, neighbourhood, neighbourhood_samples, rng) \
            if falsified else []
    m_best = model if k_best == sc.k else model.with_k(k_best)
    tr = simulate(m_best, q_best, **prop.simulate_options(), **sim_opts)
    witness = sc.replace(positions=q_best, k=k_best, name=f"{sc.name}_falsify_{prop.name}",
                         notes=_witness_notes(sc, prop, rho, seed, check))
    return FalsificationResult(
        falsified=bool(falsified), robustness=float(rho), start=q_best, k=float(k_best),
        scenario=witness, trajectory=tr, property=prop, space=space, runs=ev.runs, local_evaluations=n_local,
        stage=stage, global_method=method, global_best=float(global_best), local_best=local_best,
        neighbourhood=nb, seconds=time.perf_counter() - t_start, budget=int(budget), seed=int(seed),
        executor=ex.describe(), local_note=local_note, search_robustness=float(ev.best[0]),
        contact=None if check is None else check.to_dict(), start_robustness=start_rho,
        near_misses=0 if confirmer is None else confirmer.near_misses,
        confirmations=0 if confirmer is None else confirmer.count)


class _Confirmer:
    """Confirms nominal contacts by a tight re-integration (each confirmation costs 2 runs of the budget)."""

    def __init__(self, model, space, prop, kinds, sim_opts):
        self.model, self.space, self.prop, self.kinds = model, space, prop, kinds
        self.confirmed: tuple[np.ndarray, Any, str] | None = None
        self.near_misses = 0
        self.count = 0
        self.runs = 0

    def check(self, x: np.ndarray, count: bool = True):
        from .contact import confirm

        q, k = self.space.decode(x)
        m = self.model if k == self.model.scenario.k else self.model.with_k(k)
        c = confirm(m, q, t_final=self.prop.t_final, kinds=self.kinds, nominal_tol=self.prop.contact_tol)
        if count:
            self.count += 1
            self.runs += 2
            if not c.confirmed:
                self.near_misses += 1
        return c

    def offer(self, x: np.ndarray, stage: str) -> bool:
        """Confirm a nominal violation at x; True if it is a confirmed contact."""
        if self.confirmed is not None:
            return True
        c = self.check(x)
        if c.confirmed:
            self.confirmed = (x.copy(), c, stage)
        return c.confirmed


def _global_stage(ev, space, rng, method, pop, global_budget) -> None:
    if method == "de":
        init = space.sample(rng, min(pop, global_budget))
        # Generations until the budget is spent (admissibility-penalised points cost no run, so
        # the count is not known in advance: the evaluator's budget stops DE through the callback).
        maxiter = max(1, 4 * global_budget // init.shape[0])
        if init.shape[0] < 5:  # too small for DE: the random starts only
            ev(init)
        else:
            differential_evolution(
                lambda X: ev(np.asarray(X).T), space.bounds, init=init, maxiter=maxiter,
                seed=int(rng.integers(2 ** 31)), polish=False, tol=0.0, atol=0.0,
                vectorized=True, updating="deferred", callback=lambda *a, **kw: ev.done)
    else:
        x0 = space.sample(rng, 1)[0]
        dual_annealing(lambda x: float(ev(x[None, :])[0]), space.bounds, x0=x0,
                       maxfun=global_budget * 4, seed=int(rng.integers(2 ** 31)),
                       no_local_search=True, callback=lambda *a, **kw: ev.done)


def _distinct_best(ev, count: int) -> list[np.ndarray]:
    order = sorted(range(len(ev.history)), key=lambda i: ev.history[i][1])
    picked: list[np.ndarray] = []
    for i in order:
        x = ev.history[i][0]
        if all(np.linalg.norm(x - y) > 1e-3 for y in picked):
            picked.append(x)
        if len(picked) >= count:
            break
    return picked


def _shooting_stage(model, ev, space, prop, rng, local_starts, iterations, confirmer) -> tuple[float | None, int]:
    """Near-miss shooting from the best global points, with restarts around stalled near misses."""
    from .contact import TIGHT_ATOL, closest_approach
    from .shooting import newton_step

    sc = space.scenario
    nx = sc.n_agents * sc.dim
    step_cap = sc.d / 2
    confirm_tol = 1e-9 * sc.R
    local_best = None
    n_sens = 0
    queue = [(x, "local") for x in _distinct_best(ev, local_starts)]
    used = [x for x, _ in queue]
    restarts = 0
    while not ev.done:
        if not queue:
            # budget left: the next best distinct points of the whole history (global and shooting runs)
            fresh = [x for x in _distinct_best(ev, len(used) + local_starts)
                     if all(np.linalg.norm(x - y) > 1e-3 for y in used)][:local_starts]
            if not fresh:
                fresh = list(space.sample(rng, local_starts))
            queue = [(x, "local") for x in fresh]
            used += fresh
        x, stage = queue.pop(0)
        prev = math.inf
        best_here = (math.inf, x)
        stalls = 0
        for _ in range(iterations):
            if ev.done:
                break
            q, k = space.decode(x)
            m = model if k == sc.k else model.with_k(k)
            try:
                tr = simulate(m, q, t_final=prop.t_final, rtol=1e-8, atol=TIGHT_ATOL * 100, contact_tol=confirm_tol,
                              stop_when_converged=True)
            except (ParameterError, SingularityError):
                break
            ev.runs += 1
            ap = closest_approach(tr, confirmer.kinds, passing=True)
            dist = ap["distance"]
            rho = dist - prop.contact_tol
            ev.history.append((x.copy(), rho, tr.stop_reason))
            if rho < ev.best[0]:
                ev.best = (rho, x.copy(), tr.stop_reason)
                ev.best_stage = stage
            local_best = rho if local_best is None else min(local_best, rho)
            if dist < best_here[0]:
                best_here = (dist, x.copy())
            if tr.contact is not None and tr.contact.get("kind") in confirmer.kinds:
                if confirmer.offer(x, stage):
                    ev.runs += 2
                    return local_best, n_sens
                ev.runs += 2
            stalls = stalls + 1 if dist > 0.7 * prev else 0
            if stalls >= 2:
                break
            prev = min(prev, dist)
            dq = newton_step(m, tr, ap)
            n_sens += 1
            if dq is None or not np.all(np.isfinite(dq)):
                break
            nrm = float(np.linalg.norm(dq))
            if nrm > step_cap:
                dq *= step_cap / nrm
            moved = False
            for a in (1.0, 0.5, 0.25, 0.125):
                xn = x.copy()
                xn[:nx] = x[:nx] + a * dq
                if space.violation(space.decode(xn)[0]) == 0.0 and _in_bounds(space, xn):
                    x, moved = xn, True
                    break
            if not moved:
                break
        # restart around a stalled near miss: random starts at the scale of its miss distance
        if best_here[0] < 0.05 * sc.d and restarts < 2 * local_starts and not ev.done:
            restarts += 1
            r = max(best_here[0], 1e-4)
            v = rng.normal(size=nx)
            xr = best_here[1].copy()
            xr[:nx] += r * v / np.linalg.norm(v)
            if space.violation(space.decode(xr)[0]) == 0.0:
                queue.insert(0, (xr, "near-miss restart"))
    return local_best, n_sens


def _in_bounds(space, x) -> bool:
    return all(lo - 1e-12 <= v <= hi + 1e-12 for v, (lo, hi) in zip(x, space.bounds))


def _lbfgs_stage(model, ev, space, prop, local_starts, local_steps) -> tuple[float | None, int]:
    """L-BFGS-B on the fixed-step RK4 robustness (AD gradients) from the best global points."""
    f_fs = fixed_step_robustness(model, prop, local_steps)
    local_best = None
    n_local = 0
    for x0 in _distinct_best(ev, local_starts):
        if ev.runs >= ev.budget:
            break
        x_loc, n = _local_search(f_fs, space, x0, prop)
        n_local += n
        if np.array_equal(x_loc, x0):  # no admissible improvement: its run is already known
            rho_loc = next(r for x, r, _ in ev.history if np.array_equal(x, x0))
        else:
            rho_loc = float(ev(x_loc[None, :])[0])
        local_best = rho_loc if local_best is None else min(local_best, rho_loc)
        if ev.best[0] < 0.0:
            break
    return local_best, n_local


def _witness_notes(sc: Scenario, prop: Property, rho: float, seed: int, check=None) -> str:
    verdict = "violates" if rho < 0 else "is the closest to violating (not a violation)"
    if check is not None:
        verdict += f" ({check.text()})"
    return (f"Written by navsym falsify from scenario {sc.name} (seed {seed}): this start {verdict} the "
            f"{prop.name} property over [0, {prop.t_final:g}], robustness {rho:.6g} "
            f"(contact_tol {prop.contact_tol:g}). Reproduce with `navsym simulate` on this file.")


def _local_search(f_fs, space: SearchSpace, x0: np.ndarray, prop: Property, maxiter: int = 15
                  ) -> tuple[np.ndarray, int]:
    """L-BFGS-B on the fixed-step robustness + 10 x clearance deficit, with exact gradients."""
    sc = space.scenario
    nx = sc.n_agents * sc.dim
    count = [0]

    def fun(x):
        q, k = space.decode(x)
        count[0] += 1
        rho, gq, gk = f_fs(q.ravel(), k)
        rho = float(rho)
        g = np.zeros_like(x)
        if not math.isfinite(rho):
            # The scheme reached an exact contact (u undefined): a violation, flat there.
            rho = -prop.contact_tol
        else:
            g[:nx] = np.asarray(gq).ravel()
            if space.k_range is not None:
                g[nx] = float(gk)
        v, gv = _violation(sc, q, space.clearance)
        g[:nx] += 10.0 * gv.ravel()
        g[~np.isfinite(g)] = 0.0
        return rho + 10.0 * v, g

    res = minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=space.bounds,
                   options={"maxiter": maxiter, "maxfun": 2 * maxiter})
    x = np.asarray(res.x, dtype=float)
    if space.violation(space.decode(x)[0]) > 0:
        x = x0.copy()
    return x, count[0]


def _neighbourhood(space: SearchSpace, spec: dict, ex, x_best: np.ndarray,
                   radii: tuple[float, ...], samples: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    """How close random starts at distance r from the best start come to violating (extra runs)."""
    sc = space.scenario
    nx = sc.n_agents * sc.dim
    q_best, k_best = space.decode(x_best)
    out = []
    for r in radii:
        runs = []
        for _ in range(samples * 20):
            if len(runs) >= samples:
                break
            v = rng.normal(size=nx)
            q = q_best.ravel() + r * v / np.linalg.norm(v)
            if space.violation(q.reshape(sc.n_agents, sc.dim)) == 0.0:
                runs.append((q.tolist(), k_best))
        if not runs:
            continue
        res = [x for chunk in ex.imap(_robustness_task, [(spec, [run]) for run in runs]) for x in chunk]
        rhos = np.array([rho for rho, _ in res])
        out.append({"radius": float(r), "samples": len(runs), "violated": int(np.sum(rhos < 0)),
                    "min_robustness": float(rhos.min()), "median_robustness": float(np.median(rhos))})
    return out
