"""k for a scenario: the paper's bound (23), the corrected bound, and the empirical k.

Three answers to "how large must k be for phi to decrease?", side by side:

(a) **paper** -- (23) evaluated exactly as printed for the scenario's N, R, s,
    d, n_i and delta (:func:`navsym.bounds.paper_k_bound`);
(b) **corrected** -- the corrected sufficient bound of the derivations
    (:func:`navsym.bounds.corrected_k_bound`) under the region's assumptions:
    clearance epsilon and either a gradient floor (``region.grad_floor``) or
    the edge-label floor delta (which certifies only agents of degree 1);
    ``None`` where no k can be certified;
(c) **empirical** -- the smallest k on a grid, refined by bisection, for which
    neither sampling nor IPOPT finds a configuration of the region with S < 0
    (:class:`~navsym.check.ConditionChecker`, one sample set for every k).  It is
    evidence, not proof: a lower estimate of the k the region needs (a larger
    search tends to raise it), while (b) is a proven sufficient value.

The empirical k comes with the defeating configuration at the largest
failing k, a warning where the verdict is not monotone in k, and, where
violations persist up to the largest k tried, ``empirical_k = None`` and the
trail of violating configurations as k grows.  :func:`k_bounds` also tabulates
the empirical and corrected k against the clearance epsilon.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import bounds
from .check import _contains, make_checker
from .errors import ParameterError
from .model import NavModel
from .region import Region, default_region
from .region import tightest_clearance as _dense_clearance
from .results import CheckResult, fmt
from .results import jsonable as _jsonable
from .search import ConditionChecker, Progress
from .validate import LIMITS, check_count, check_int, check_number

__all__ = ["DEFAULT_K_GRID", "KBoundResult", "KValue", "EmpiricalK", "EmpiricalKSearch", "check_k_grid",
           "empirical_k", "k_bounds", "default_delta"]

#: The search budget shared with ``check`` and ``verify`` (same region and budget, same number).
DEFAULT_SAMPLES = 4096
DEFAULT_STARTS = 8

#: The grid of k tried by default (then refined by bisection).
DEFAULT_K_GRID = (0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 64.0, 128.0, 256.0)

#: The default label floor delta is the sensing radius d divided by this.
DEFAULT_DELTA_DIVISOR = 4


def default_delta(scenario) -> float:
    """delta = d / 4 unless given."""
    return scenario.d / DEFAULT_DELTA_DIVISOR


@dataclasses.dataclass
class EmpiricalK:
    """The empirical k of one region (see :func:`empirical_k`).

    Attributes
    ----------
    k : float or None
        The smallest k found for which no violation of S > 0 is found; None
        when violations persist up to the largest k tried.
    grid : list of dict
        Per grid k: holds, worst S, its kind and source, violating samples,
        the smallest P_i, the clearance of the worst configuration and what attains it
        (``clearance_between``, e.g. "agent 2 and obstacle p1").
    bisection : list of dict
        The same for every bisection step.
    largest_failing_k : float or None
    defeating : dict or None
        The worst configuration at the largest failing k: k, S, configuration, kind.
    monotone : bool
        False if some k holds below a k that fails.
    warnings : list of str
    trail : list of dict
        The worst configuration at each failing k (k, S, clearance, configuration).
    region : Region
    settings : dict
    seconds : float
    at_k : dict or None
        The worst configuration found at the empirical k itself (k, S, configuration, kind,
        clearance): how close the search came to defeating it.  None when ``k`` is None.
    rows : list of dict
        Every k searched (grid, bisection, recheck, confirmation), increasing.
    confirmed : bool
        The final larger-budget search at ``k`` found no violation either.
    evidence : str
        Always "optimised": an empirical k is evidence, not proof.
    """

    k: float | None
    grid: list[dict[str, Any]]
    bisection: list[dict[str, Any]]
    largest_failing_k: float | None
    defeating: dict[str, Any] | None
    monotone: bool
    warnings: list[str]
    trail: list[dict[str, Any]]
    region: Region
    settings: dict[str, Any]
    seconds: float
    at_k: dict[str, Any] | None = None
    rows: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    confirmed: bool = False
    evidence: str = "optimised"

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["region"] = self.region.to_dict()
        return _jsonable(d)

    def __str__(self) -> str:
        if self.k is None:
            return (f"empirical k: none (violations persist up to k = {fmt(self.largest_failing_k)}; "
                    f"{self.evidence} evidence)")
        conf = "confirmed by a larger search" if self.confirmed else "not confirmed by a larger search"
        fail = f"largest failing k {fmt(self.largest_failing_k)}" if self.largest_failing_k else "no failing k"
        return f"empirical k = {fmt(self.k)} ({fail}; {conf}; {self.evidence} evidence, not proof)"

    __repr__ = __str__


@dataclasses.dataclass(frozen=True)
class KValue:
    """One answer to "how large must k be?", with what kind of statement it is.

    Attributes
    ----------
    name : str
        "paper (23) as printed", "corrected bound", "empirical", "certified".
    value : float or None
    kind : str
        "proof" (a proven sufficient k, or a certificate), "refutation" (a k shown too small by a
        witness), "evidence" (sampling / local optimisation), "formula" (a printed formula whose
        derivation the audit refutes), "undecided".
    note : str
    """

    name: str
    value: float | None
    kind: str
    note: str = ""

    def __str__(self) -> str:
        return f"{self.name}: {fmt(self.value)} ({self.kind}{'; ' + self.note if self.note else ''})"


@dataclasses.dataclass
class KBoundResult:
    """The three k values of one scenario side by side (see the module docstring).

    Attributes
    ----------
    paper_bound : float
        (23) as printed, with ``delta``.
    corrected_bound : float or None
        The corrected sufficient bound under the region's assumptions; None where none.
    corrected_details : dict
        Its ingredients (per agent k, gradient floors, gamma_max, terms) and which floor was used.
    empirical_k : float or None
    empirical : EmpiricalK
    ratios : dict
        paper / empirical, corrected / empirical, paper / corrected (None where undefined).
    epsilon_table : list of dict
        Per clearance epsilon: empirical k, corrected bound, largest failing k.
    delta : float
    region : Region
    scenario : str
    """

    scenario: str
    delta: float
    region: Region
    paper_bound: float
    corrected_bound: float | None
    corrected_details: dict[str, Any]
    empirical_k: float | None
    empirical: EmpiricalK
    ratios: dict[str, float | None]
    epsilon_table: list[dict[str, Any]]
    seconds: float
    #: The aggregate sound bound (:func:`navsym.bounds.aggregate_k_bound`: finite for every connected
    #: formation with consistent offsets, needs only the clearance epsilon; every step proved).
    aggregate_bound: float | None = None
    aggregate_details: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: The certified k from :func:`navsym.certify.certified_k` (``CertifiedK.to_dict()`` plus its
    #: ``summary``), when the caller gave a certification time budget.
    certified: dict[str, Any] | None = None
    #: Why the certifier was not attempted (large N, sparse model), or None.
    certify_skipped: str | None = None
    #: What was left out by default, in words.
    notes: list[str] = dataclasses.field(default_factory=list)

    def values(self) -> list[KValue]:
        """Every k with its kind, in the order a report shows them."""
        agg_ok = self.aggregate_bound is not None
        out = [KValue("paper (23) as printed", self.paper_bound, "formula",
                      f"delta = {fmt(self.delta)}; the audit refutes its derivation"),
               KValue("corrected bound (aggregate, sound)", self.aggregate_bound, "proof" if agg_ok else "undecided",
                      "sufficient on the clearance-epsilon region (graph Laplacian; no floors)" if agg_ok
                      else str(self.aggregate_details.get("reason", "not computed"))),
               KValue("per-agent corrected bound", self.corrected_bound, "proof" if self.corrected_bound is not None
                      else "undecided", self.corrected_details.get("reason", "sufficient under the region's floors")),
               KValue("empirical", self.empirical_k, "evidence",
                      "smallest k at which the search found no violation"
                      + ("; confirmed by a larger search" if self.empirical.confirmed else ""))]
        c = self.certified
        if self.certify_skipped:
            out.append(KValue("certifier", None, "not attempted", self.certify_skipped))
        if c is not None:
            where = "on " + Region.from_dict(c["region"]).describe() if c.get("region") else ""
            if c.get("k_refuted") is not None:
                out.append(KValue("certifier: refuted", c["k_refuted"], "refutation",
                                  f"a configuration with S < 0 proved (outward-rounded enclosure) {where}"))
            if c.get("k_certified") is not None:
                out.append(KValue("certifier: certified", c["k_certified"], "proof",
                                  f"S > 0 proved by branch and bound {where}"))
            if c.get("k_refuted") is None and c.get("k_certified") is None:
                u = c.get("undecided") or {}
                out.append(KValue("certifier", None, "undecided",
                                  f"budget ran out at k = {fmt(u.get('k'))} with {fmt(u.get('fraction'))} of the "
                                  f"domain left {where}"))
        return out

    @property
    def warnings(self) -> list[str]:
        """Contradictions between the kinds of k: a refutation above the empirical k, a sound bound below it."""
        out = []
        c = self.certified or {}
        if c.get("k_refuted") is not None and self.empirical_k is not None and c["k_refuted"] >= self.empirical_k:
            out.append(f"the certifier refutes k = {fmt(c['k_refuted'])} (a proved witness with S < 0), at or above "
                       f"the empirical k = {fmt(self.empirical_k)} that the search called safe: the empirical k is "
                       "too small")
        for name, v in (("aggregate sound bound", self.aggregate_bound), ("per-agent corrected bound",
                                                                            self.corrected_bound)):
            if v is not None and self.empirical.largest_failing_k is not None and v <= self.empirical.largest_failing_k:
                out.append(f"the {name} {fmt(v)} is at or below a k the search found violated "
                           f"({fmt(self.empirical.largest_failing_k)}): a bound is wrong")
        return out

    def __str__(self) -> str:
        return f"{self.scenario}: " + "; ".join(str(v) for v in self.values())

    __repr__ = __str__

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: paper_bound, corrected_bound, empirical_k, region, ratios, ..."""
        return _jsonable({
            "scenario": self.scenario, "values": [dataclasses.asdict(v) for v in self.values()],
            "certified": self.certified, "certify_skipped": self.certify_skipped, "notes": self.notes,
            "aggregate_bound": self.aggregate_bound,
            "aggregate_details": self.aggregate_details, "warnings": self.warnings, "paper_bound": self.paper_bound,
            "corrected_bound": self.corrected_bound, "empirical_k": self.empirical_k,
            "ratios": self.ratios, "delta": self.delta, "region": self.region.to_dict(),
            "region_description": self.empirical.settings.get("region_description"),
            "corrected_details": self.corrected_details, "empirical": self.empirical.to_dict(),
            "epsilon_table": self.epsilon_table, "seconds": self.seconds,
        })


def tightest_clearance(sc, q):
    """The tightest clearance; in O(N log N) for large N (the pairwise list is N^2)."""
    if sc.n_agents <= 64:
        return _dense_clearance(sc, q)
    from .sparse_check import sparse_tightest_clearance

    return sparse_tightest_clearance(sc, q)


def _row(res: CheckResult, sc) -> dict[str, Any]:
    min_p = min(a["min_P"] for a in res.agents) if res.agents else math.nan
    gap, between = tightest_clearance(sc, res.worst_configuration)
    return {
        "tightest_configuration": None if res.tightest is None else np.asarray(res.tightest.configuration).tolist(),
        "tightest_S": None if res.tightest is None else res.tightest.S,
        "k": res.k, "holds": res.holds, "verdict": res.verdict, "worst_S": res.worst_value,
        # On the formation set S = 0 trivially: say so instead of showing a rounding-level "positive" S.
        "worst_kind": "on formation set" if res.worst.on_formation else res.worst.kind,
        "margin": None if res.tightest is None else res.tightest.margin,
        "worst_source": res.worst.source, "worst_normalised": res.worst.normalised,
        "n_violating": res.n_violating, "violating_fraction": res.violating_fraction,
        "min_P": min_p, "P_negative": any(a["P_negative"] for a in res.agents),
        "clearance": gap, "clearance_between": between,
        "configuration": np.asarray(res.worst_configuration).tolist(),
    }


class EmpiricalKSearch:
    """The empirical k as three steps on one :class:`~navsym.search.ConditionChecker`.

    1. :meth:`grid` -- the search at every k of the grid (one sample set and start families for
       every k; the worst configurations found so far join the IPOPT starts at the next k);
    2. :meth:`bisect` -- geometric bisection between the largest failing k and the next k that
       holds, then :meth:`recheck` of every violating configuration found at any k against every
       k that holds (repeated while it moves the answer);
    3. :meth:`confirm` -- a final search at the candidate k with a larger budget (``confirm_factor``
       times the samples and starts, another seed); a violation found there moves the answer up
       (bisection again above it) before anything is printed.

    :meth:`run` does all three and returns the :class:`EmpiricalK`.

    Example
    -------
    >>> from navsym import load_scenario, build_model
    >>> m = build_model(load_scenario("triangle"), backend="interpreted")
    >>> s = EmpiricalKSearch(m, Region(epsilon=0.2), k_grid=(0.5, 2.0), samples=64, n_starts=1)
    >>> s.run().k
    0.5
    """

    def __init__(self, model: NavModel, region: Region | None = None, k_grid: Sequence[float] = DEFAULT_K_GRID,
                 samples: int = DEFAULT_SAMPLES, method: str = "sobol", seed: int = 0, n_starts: int = DEFAULT_STARTS,
                 bisection_steps: int = 6, agents: bool = False, progress: Progress | None = None,
                 checker: ConditionChecker | None = None, extra_starts: Sequence[np.ndarray] = (),
                 confirm_factor: int = 2):
        self.t0 = time.perf_counter()
        self.model, self.sc = model, model.scenario
        self.k_grid = check_k_grid(k_grid)
        self.samples = check_count("samples", samples, LIMITS["samples"], minimum=1)
        self.n_starts = check_count("n_starts", n_starts, LIMITS["starts"])
        self.bisection_steps = check_count("bisection_steps", bisection_steps, LIMITS["bisection"])
        self.confirm_factor = check_int("confirm_factor", confirm_factor, minimum=1, maximum=16)
        self.agents, self.progress, self.method, self.seed = agents, progress, method, seed
        self.checker = checker if checker is not None else make_checker(model, region, samples=samples,
                                                                        method=method, seed=seed)
        self.region = self.checker.region
        #: Every violating configuration found so far, at any k (and the caller's candidates).
        self.pool: list[np.ndarray] = [np.asarray(q, dtype=float) for q in extra_starts
                                       if _contains(self.checker, q)]
        self.tested: dict[float, dict[str, Any]] = {}
        self.results: list[CheckResult] = []
        self.bisected: list[float] = []
        self.confirmation: dict[str, Any] | None = None
        self._steps = len(self.k_grid) + bisection_steps + 2

    # -- bookkeeping ------------------------------------------------------------------------------
    def _record(self, res: CheckResult, how: str) -> dict[str, Any]:
        self.results.append(res)
        row = {**_row(res, self.sc), "how": how}
        if res.violated and not any(np.allclose(row["configuration"], p) for p in self.pool):
            self.pool.append(np.asarray(row["configuration"]))
        self.tested[res.k] = row
        return row

    def _run(self, k: float, how: str, checker: ConditionChecker | None = None, n_starts: int | None = None
             ) -> dict[str, Any]:
        if self.progress:
            self.progress(f"k = {k:.4g} ({how})", min(len(self.tested) / self._steps, 0.99))
        ch = self.checker if checker is None else checker
        res = ch.run(k, n_starts=self.n_starts if n_starts is None else n_starts, agents=self.agents,
                     extra_starts=self._best_of_pool(k))
        return self._record(res, how)

    def _best_of_pool(self, k: float, n: int = 6) -> list[np.ndarray]:
        """The n known violators that come closest to violating at this k (lowest S / scale)."""
        if len(self.pool) <= n:
            return list(self.pool)
        v = self.checker.evaluate(np.array(self.pool), k)
        score = np.where(np.isfinite(v["S"]), v["S"] / np.maximum(v["scale"], 1e-300), np.inf)
        return [self.pool[j] for j in np.argsort(score)[:n]]

    def failing(self) -> list[float]:
        return sorted(k for k, r in self.tested.items() if not r["holds"])

    def holding(self) -> list[float]:
        return sorted(k for k, r in self.tested.items() if r["holds"])

    def candidate(self) -> float | None:
        """The smallest k that holds above every failing k (None if the largest k tried fails)."""
        fail = self.failing()
        if not fail:
            return min(self.tested)
        above = [k for k in self.holding() if k > fail[-1]]
        return min(above) if above else None

    # -- the three steps --------------------------------------------------------------------------
    def grid(self) -> None:
        """Search at every k of the grid."""
        for k in self.k_grid:
            self._run(k, "grid")

    def recheck(self) -> bool:
        """Evaluate every known violator at every k that holds; True if a verdict changed."""
        changed = False
        for k in self.holding():
            if self.pool:
                res = self.checker.run(k, optimise=False, agents=False, extra_starts=self.pool)
                if res.violated:
                    self._record(res, "recheck")
                    changed = True
        return changed

    def bisect(self) -> None:
        """Bisection between the largest failing k and the next holding k, with rechecks."""
        for _ in range(4):
            self.recheck()
            fail = self.failing()
            if not fail or self.candidate() is None:
                return
            k_fail, k_hold = fail[-1], self.candidate()
            for _step in range(self.bisection_steps):
                mid = math.sqrt(k_fail * k_hold)
                row = self._run(mid, "bisection")
                self.bisected.append(mid)
                if row["holds"]:
                    k_hold = mid
                else:
                    k_fail = mid
            if not self.recheck():
                return

    def confirm(self, rounds: int = 3) -> None:
        """Re-check the candidate k with a larger budget; a violation there moves it up."""
        if self.confirm_factor <= 1:
            return
        big = make_checker(self.model, self.region, samples=min(self.samples * self.confirm_factor,
                                                                 LIMITS["samples"].maximum),
                           method=self.method, seed=self.seed + 1)
        for _ in range(rounds):
            k = self.candidate()
            if k is None:
                return
            row = self._run(k, "confirmation", checker=big, n_starts=self.n_starts * self.confirm_factor)
            self.confirmation = {"k": k, "holds": row["holds"], "samples": len(big.q),
                                 "n_starts": self.n_starts * self.confirm_factor, "seed": self.seed + 1}
            if row["holds"]:
                return
            self.bisect()

    def run(self) -> EmpiricalK:
        """Grid, bisection, confirmation; the result."""
        self.grid()
        self.bisect()
        self.confirm()
        return self.result()

    def result(self) -> EmpiricalK:
        tested, grid = self.tested, self.k_grid
        failing, holding = self.failing(), self.holding()
        warnings: list[str] = []
        monotone = True
        k_fail = failing[-1] if failing else None
        if k_fail is not None:
            below_ok = [k for k in holding if k < k_fail]
            if below_ok:
                monotone = False
                warnings.append(
                    f"not monotone in k: no violation found at k = {', '.join(f'{k:.4g}' for k in below_ok)} "
                    f"but one at the larger k = {k_fail:.4g}")
        k_emp = self.candidate()
        if k_fail is None:
            warnings.append(f"no violation at any k tried; the smallest grid value k = {grid[0]:g} is the answer")
            defeating = None
        elif k_emp is None:
            warnings.append(f"violations persist up to the largest k tried ({max(tested):.4g})")
            defeating = tested[k_fail]
        else:
            defeating = tested[k_fail]
        rows_all = sorted(tested.values(), key=lambda r: r["k"])
        trail = [{key: r[key] for key in ("k", "worst_S", "clearance", "clearance_between", "configuration",
                                          "worst_kind")} for r in rows_all if not r["holds"]]
        settings = {**self.results[0].settings, "k_grid": grid, "bisection_steps": self.bisection_steps,
                    "n_starts": self.n_starts, "agents_optimised": self.agents,
                    "confirm_factor": self.confirm_factor, "confirmation": self.confirmation}

        def summary(row: dict[str, Any] | None) -> dict[str, Any] | None:
            if row is None:
                return None
            if row["holds"] and row.get("tightest_configuration") is not None:
                # No violation: the closest approach off the formation set, not a point on it.
                q = np.array(row["tightest_configuration"])
                gap, between = tightest_clearance(self.sc, q)
                return {"k": row["k"], "S": row["tightest_S"], "configuration": row["tightest_configuration"],
                        "kind": "closest approach", "clearance": gap, "clearance_between": between,
                        "margin": row.get("margin")}
            return {"k": row["k"], "S": row["worst_S"], "configuration": row["configuration"],
                    "kind": row["worst_kind"], "clearance": row["clearance"],
                    "clearance_between": row["clearance_between"], "margin": row.get("margin")}

        return EmpiricalK(
            k=k_emp, grid=[tested[k] for k in grid], bisection=[tested[k] for k in self.bisected],
            largest_failing_k=k_fail, defeating=summary(defeating), monotone=monotone, warnings=warnings,
            trail=trail, region=self.region, settings=settings, seconds=time.perf_counter() - self.t0,
            at_k=None if k_emp is None else summary(tested[k_emp]), rows=rows_all,
            confirmed=bool(self.confirmation and self.confirmation["holds"]),
        )


def empirical_k(
    model: NavModel,
    region: Region | None = None,
    k_grid: Sequence[float] = DEFAULT_K_GRID,
    samples: int = DEFAULT_SAMPLES,
    method: str = "sobol",
    seed: int = 0,
    n_starts: int = DEFAULT_STARTS,
    bisection_steps: int = 6,
    agents: bool = False,
    progress: Progress | None = None,
    checker: ConditionChecker | None = None,
    extra_starts: Sequence[np.ndarray] = (),
    confirm_factor: int = 2,
) -> EmpiricalK:
    """The smallest k for which the search finds no S < 0 on the region (:class:`EmpiricalKSearch`).

    Parameters
    ----------
    model : NavModel
    region : Region, optional
        Default :func:`navsym.region.default_region`.
    k_grid : sequence of float
        Increasing k values (> 0).
    samples, method, seed, n_starts
        As in :func:`navsym.check.check_condition`.
    bisection_steps : int
    agents : bool
        Also minimise each P_i at every k (slower; reports the smallest P_i).
    progress : callable(str, float), optional
    checker : ConditionChecker, optional
        Reuse a checker (its region and samples).
    extra_starts : sequence of (N, n) arrays
        Known configurations; those in the region join the pool re-evaluated at every k.
    confirm_factor : int
        The final confirmation at the candidate k uses this many times the samples and starts
        (1 skips it).

    Returns
    -------
    EmpiricalK

    Raises
    ------
    ParameterError
        For an empty or non-positive ``k_grid``, out-of-range counts, ``seed < 0``.
    """
    return EmpiricalKSearch(model, region, k_grid=k_grid, samples=samples, method=method, seed=seed,
                            n_starts=n_starts, bisection_steps=bisection_steps, agents=agents, progress=progress,
                            checker=checker, extra_starts=extra_starts, confirm_factor=confirm_factor).run()


def check_k_grid(k_grid: Sequence[float]) -> list[float]:
    """The grid sorted, duplicates removed; ParameterError unless non-empty, finite and > 0."""
    try:
        values = [float(k) for k in k_grid]
    except (TypeError, ValueError):
        raise ParameterError(f"k_grid must be a sequence of numbers, got {k_grid!r}") from None
    if not values or not all(math.isfinite(k) and k > 0 for k in values):
        raise ParameterError(f"k_grid needs finite positive values, got {values!r}")
    return sorted(set(values))


def corrected_bound_for(scenario, region: Region, delta: float) -> tuple[float | None, dict[str, Any]]:
    """The corrected bound under the region's assumptions; (None, details) where none exists.

    The clearance it uses is min(epsilon, boundary clearance): the bound covers every proximity
    term, the workspace boundary's included.
    """
    eps = min(region.epsilon, region.boundary_margin)
    if eps <= 0:
        return None, {"reason": "the corrected bound needs a clearance epsilon > 0 (and a boundary clearance > 0)"}
    if region.grad_floor is not None:
        floor, value = "gradient", region.grad_floor
    else:
        floor, value = "edge", delta
    det = bounds.corrected_k_details(scenario, eps, value, floor=floor)
    info = {**det.to_dict(), "floor": floor, "floor_value": value}
    if not math.isfinite(det.k):
        bad = [scenario.agent_names[i] for i, v in enumerate(det.per_agent) if v == math.inf]
        who = f"agent {bad[0]} has" if len(bad) == 1 else f"agents {', '.join(bad)} have"
        info["reason"] = (
            f"no k can be certified: {who} degree >= 2, where an edge-label floor "
            "gives no floor on |grad_i gamma_di| (Lemma IV.1 fails); give a gradient floor")
        return None, info
    return float(det.k), info


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return a / b


def k_bounds(
    model: NavModel,
    region: Region | None = None,
    delta: float | None = None,
    epsilons: Sequence[float] | None = None,
    k_grid: Sequence[float] = DEFAULT_K_GRID,
    samples: int = DEFAULT_SAMPLES,
    seed: int = 0,
    n_starts: int = DEFAULT_STARTS,
    bisection_steps: int = 6,
    progress: Callable[[str, float], None] | None = None,
    extra_starts: Sequence[np.ndarray] = (),
    confirm_factor: int = 2,
    certify_time: float | None = None,
    certify_region: Region | None = None,
) -> KBoundResult:
    """The paper's (23), the sound bounds, the empirical k and (optionally) the certified k, with ratios.

    Parameters
    ----------
    model : NavModel or SparseModel
        For a SparseModel the empirical k uses :class:`~navsym.sparse_check.SparseConditionChecker`,
        the certifier is not attempted (``certify_skipped`` says why) and the epsilon table is
        skipped unless ``epsilons`` are given (``notes`` says so).
    region : Region, optional
        Default :func:`navsym.region.default_region` (clearance d / 10, no floors), the region
        ``check`` searches by default: the same region and budget give the same number.
    delta : float, optional
        The label floor delta at which (23) is evaluated (default the region's, else d / 4).
        It is a floor of the region only if the region says so.
    epsilons : sequence of float, optional
        Clearances for the epsilon table (default d x (0.05, 0.1, 0.25, 0.5)).
        Each row recomputes the empirical and the corrected k on the region
        with that epsilon.  Pass ``()`` to skip.
    k_grid, samples, seed, n_starts, bisection_steps, confirm_factor
        As in :func:`empirical_k` (the epsilon table's rows skip the confirmation).
    progress : callable(str, float), optional
    extra_starts : sequence of (N, n) arrays
        Known candidate configurations for the main region (see :func:`empirical_k`).
    certify_time : float, optional
        Seconds for :func:`navsym.certify.certified_k` (a bracket of proved / refuted k); None or 0
        skips it.  Its witnesses are also offered to the empirical search as starts.
    certify_region : Region, optional
        The region the certifier works on (default ``region``; only its clearances are used, e.g.
        ``Region(epsilon, boundary_clearance=d)`` for the translation-invariant relative form).

    Returns
    -------
    KBoundResult

    Raises
    ------
    ParameterError
        For an out-of-range argument (see :func:`empirical_k`; delta <= 0; an epsilon
        outside [0, R)), before any computation.

    Example
    -------
    >>> from navsym import load_scenario, build_model
    >>> m = build_model(load_scenario("triangle"), backend="interpreted")
    >>> r = k_bounds(m, epsilons=(), k_grid=(1.0, 4.0), samples=128, n_starts=1, bisection_steps=1)
    >>> r.paper_bound > 1e6
    True
    """
    t0 = time.perf_counter()
    sc = model.scenario
    k_grid = check_k_grid(k_grid)
    check_count("samples", samples, LIMITS["samples"], minimum=1)
    check_int("seed", seed, minimum=0)
    check_count("n_starts", n_starts, LIMITS["starts"])
    check_count("bisection_steps", bisection_steps, LIMITS["bisection"])
    if delta is not None:
        delta = check_number("delta", delta, minimum=0.0, strict=True)
    if epsilons is not None:
        epsilons = [check_number("epsilon (epsilon table)", e, minimum=0.0) for e in epsilons]
        too_big = [e for e in epsilons if e >= sc.R]
        if too_big:
            raise ParameterError(f"epsilons must be < R = {sc.R:g}, got {too_big}")
    if region is None:
        region = default_region(sc)
    if delta is None:
        delta = region.delta if region.delta is not None else default_delta(sc)
    paper = float(bounds.paper_k_bound(sc, delta))
    if certify_time is not None:
        certify_time = check_number("certify_time", certify_time, minimum=0.0)
    agg = bounds.aggregate_k_bound(sc, region)
    aggregate = float(agg.k) if math.isfinite(agg.k) else None
    agg_details = agg.to_dict()
    certified = None
    certify_skipped = None
    notes: list[str] = []
    if certify_time and _is_sparse(model):
        certify_skipped = (f"certifier not attempted: exact branch and bound in {sc.n_agents * sc.dim} coordinates "
                           f"is out of reach at N = {sc.n_agents} (and needs the dense model)")
    elif certify_time:
        from .certify import certified_k

        if progress:
            progress("certifying (branch and bound)", 0.0)
        ck = certified_k(model, certify_region or region, time_limit=certify_time)
        certified = {**ck.to_dict(), "summary": ck.summary()}
        if ck.witness is not None:  # a proved violation is a start the empirical search must see
            extra_starts = [*extra_starts, np.asarray(ck.witness["configuration"], dtype=float)]
    if region.delta is None and region.grad_floor is None:
        corrected, details = None, {"reason": "the corrected bound needs a floor on the edge labels (delta) "
                                              "or on the goal gradients (grad floor); the region has neither"}
    else:
        corrected, details = corrected_bound_for(sc, region, region.delta if region.delta is not None else delta)

    def sub(lo: float, hi: float):
        if progress is None:
            return None
        return lambda msg, f: progress(msg, lo + (hi - lo) * f)

    if epsilons is None and _is_sparse(model):
        # Each row repeats the whole empirical search: at large N pass the clearances explicitly.
        epsilons = []
        notes.append("epsilon table skipped by default for the sparse model (each row repeats the empirical "
                     "search; pass epsilons / --epsilons to get it)")
    eps_list = [sc.d / 20, sc.d / 10, sc.d / 4, sc.d / 2] if epsilons is None else list(epsilons)
    share = 1.0 / (1 + len(eps_list))
    emp = empirical_k(model, region, k_grid=k_grid, samples=samples, seed=seed, n_starts=n_starts,
                      bisection_steps=bisection_steps, progress=sub(0.0, share), extra_starts=extra_starts,
                      confirm_factor=confirm_factor)
    table = []
    for j, eps in enumerate(eps_list):
        if math.isclose(eps, region.epsilon):
            e_emp = emp
        else:
            e_emp = empirical_k(model, region.replace(epsilon=float(eps)), k_grid=k_grid, samples=samples,
                                seed=seed, n_starts=n_starts, bisection_steps=bisection_steps,
                                progress=sub(share * (j + 1), share * (j + 2)), confirm_factor=1)
        e_corr, _ = corrected_bound_for(sc, region.replace(epsilon=float(eps)), delta)
        e_agg = bounds.aggregate_k_bound(sc, region.replace(epsilon=float(eps))).k
        table.append({"epsilon": float(eps), "empirical_k": e_emp.k, "corrected_bound": e_corr,
                      "aggregate_bound": e_agg if math.isfinite(e_agg) else None,
                      "largest_failing_k": e_emp.largest_failing_k, "monotone": e_emp.monotone,
                      "worst_S_at_largest_grid_k": e_emp.grid[-1]["worst_S"]})
    k_cert = None if certified is None else certified.get("k_certified")
    ratios = {"paper_over_empirical": _ratio(paper, emp.k),
              "corrected_over_empirical": _ratio(corrected, emp.k),
              "paper_over_corrected": _ratio(paper, corrected),
              "aggregate_over_empirical": _ratio(aggregate, emp.k),
              "aggregate_over_certified": _ratio(aggregate, k_cert)}
    if progress:
        progress("done", 1.0)
    return KBoundResult(
        scenario=sc.name, delta=float(delta), region=region, paper_bound=paper, corrected_bound=corrected,
        corrected_details=details, empirical_k=emp.k, empirical=emp, ratios=ratios, epsilon_table=table,
        seconds=time.perf_counter() - t0, aggregate_bound=aggregate, aggregate_details=agg_details,
        certified=certified, certify_skipped=certify_skipped, notes=notes,
    )


def _is_sparse(model) -> bool:
    from .sparse import SparseModel

    return isinstance(model, SparseModel)
