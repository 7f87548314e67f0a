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
from .errors import ParameterError
from .model import NavModel
from .region import Region, default_region, tightest_clearance
from .results import CheckResult
from .results import jsonable as _jsonable
from .search import ConditionChecker, Progress
from .validate import check_int, check_number

__all__ = ["DEFAULT_K_GRID", "KBoundResult", "EmpiricalK", "check_k_grid", "empirical_k", "k_bounds",
           "default_delta"]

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

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["region"] = self.region.to_dict()
        return _jsonable(d)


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

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: paper_bound, corrected_bound, empirical_k, region, ratios, ..."""
        return _jsonable({
            "scenario": self.scenario, "paper_bound": self.paper_bound,
            "corrected_bound": self.corrected_bound, "empirical_k": self.empirical_k,
            "ratios": self.ratios, "delta": self.delta, "region": self.region.to_dict(),
            "region_description": self.empirical.settings.get("region_description"),
            "corrected_details": self.corrected_details, "empirical": self.empirical.to_dict(),
            "epsilon_table": self.epsilon_table, "seconds": self.seconds,
        })


def _row(res: CheckResult, sc) -> dict[str, Any]:
    min_p = min(a["min_P"] for a in res.agents) if res.agents else math.nan
    gap, between = tightest_clearance(sc, res.worst_configuration)
    return {
        "k": res.k, "holds": res.holds, "worst_S": res.worst_value, "worst_kind": res.worst.kind,
        "worst_source": res.worst.source, "worst_normalised": res.worst.normalised,
        "n_violating": res.n_violating, "violating_fraction": res.violating_fraction,
        "min_P": min_p, "P_negative": any(a["P_negative"] for a in res.agents),
        "clearance": gap, "clearance_between": between,
        "configuration": np.asarray(res.worst_configuration).tolist(),
    }


def empirical_k(
    model: NavModel,
    region: Region | None = None,
    k_grid: Sequence[float] = DEFAULT_K_GRID,
    samples: int = 2048,
    method: str = "sobol",
    seed: int = 0,
    n_starts: int = 6,
    bisection_steps: int = 6,
    agents: bool = False,
    progress: Progress | None = None,
    checker: ConditionChecker | None = None,
    extra_starts: Sequence[np.ndarray] = (),
) -> EmpiricalK:
    """The smallest k for which neither sampling nor IPOPT finds S < 0 on the region.

    Every k of ``k_grid`` is checked on one sample set (k is a runtime
    parameter: nothing is rebuilt); the worst configurations found at the
    previous k join the IPOPT starts of the next.  Between the largest failing
    grid k and the next grid k, geometric bisection refines the answer.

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
        Known configurations (e.g. violators found on a subset of the region); those in
        the region join the pool of candidates re-evaluated at every k.

    Returns
    -------
    EmpiricalK

    Raises
    ------
    ParameterError
        For an empty or non-positive ``k_grid``, negative ``n_starts`` or ``bisection_steps``,
        and (from the checker) ``samples < 1`` or ``seed < 0``.
    """
    t0 = time.perf_counter()
    sc = model.scenario
    grid = check_k_grid(k_grid)
    n_starts = check_int("n_starts", n_starts, minimum=0)
    bisection_steps = check_int("bisection_steps", bisection_steps, minimum=0)
    if checker is None:
        checker = ConditionChecker(model, region, samples=samples, method=method, seed=seed)
    region = checker.region
    # Every violating configuration found so far, at any k (and the caller's candidates).
    pool: list[np.ndarray] = [np.asarray(q, dtype=float) for q in extra_starts
                              if region.contains(sc, q, tol=1e-9)]
    tested: dict[float, dict[str, Any]] = {}
    results: list[CheckResult] = []
    n_total = len(grid) + bisection_steps

    def record(res: CheckResult, how: str) -> dict[str, Any]:
        results.append(res)
        row = {**_row(res, sc), "how": how}
        if not res.holds and not any(np.allclose(row["configuration"], p) for p in pool):
            pool.append(np.asarray(row["configuration"]))
        tested[res.k] = row
        return row

    def run(k: float, how: str) -> dict[str, Any]:
        if progress:
            progress(f"k = {k:.4g} ({how})", min(len(tested) / n_total, 0.99))
        return record(checker.run(k, n_starts=n_starts, agents=agents, extra_starts=best_of_pool(k)), how)

    def best_of_pool(k: float, n: int = 6) -> list[np.ndarray]:
        """The n known violators that come closest to violating at this k (lowest S / scale)."""
        if len(pool) <= n:
            return list(pool)
        v = checker.evaluate(np.array(pool), k)
        score = np.where(np.isfinite(v["S"]), v["S"] / np.maximum(v["scale"], 1e-300), np.inf)
        return [pool[j] for j in np.argsort(score)[:n]]

    def recheck() -> bool:
        """Evaluate every known violator at every k that holds; True if a verdict changed."""
        changed = False
        for k, row in sorted(tested.items()):
            if row["holds"] and pool:
                res = checker.run(k, optimise=False, agents=False, extra_starts=pool)
                if not res.holds:
                    record(res, "recheck")
                    changed = True
        return changed

    for k in grid:
        run(k, "grid")
    bis: list[dict[str, Any]] = []
    for _ in range(4):  # bisection, then recheck with every violator found; repeat if it moved
        recheck()
        failing = [k for k, r in tested.items() if not r["holds"]]
        if not failing or max(failing) >= grid[-1]:
            break
        k_fail = max(failing)
        above = [k for k in tested if k > k_fail]
        k_hold = min(above)
        for _step in range(bisection_steps):
            mid = math.sqrt(k_fail * k_hold)
            row = run(mid, "bisection")
            bis.append(row)
            if row["holds"]:
                k_hold = mid
            else:
                k_fail = mid
        if not recheck():
            break
    rows = [tested[k] for k in grid]
    failing = sorted(k for k, r in tested.items() if not r["holds"])
    holding = sorted(k for k, r in tested.items() if r["holds"])
    warnings: list[str] = []
    monotone = True
    k_fail = max(failing) if failing else None
    if k_fail is not None:
        below_ok = [k for k in holding if k < k_fail]
        if below_ok:
            monotone = False
            warnings.append(
                f"not monotone in k: S > 0 held at k = {', '.join(f'{k:.4g}' for k in below_ok)} "
                f"but failed at the larger k = {k_fail:.4g}")
    if k_fail is None:
        k_emp: float | None = grid[0]
        warnings.append(f"no violation at any k tried; the smallest grid value k = {grid[0]:g} holds")
        defeating = None
    elif k_fail >= grid[-1]:
        k_emp = None
        warnings.append(f"violations persist up to the largest k tried ({grid[-1]:g})")
        defeating = tested[k_fail]
    else:
        k_emp = min(k for k in holding if k > k_fail)
        defeating = tested[k_fail]
    rows_all = list(tested.values())
    trail = [{key: r[key] for key in ("k", "worst_S", "clearance", "clearance_between", "configuration",
                                      "worst_kind")}
             for r in sorted(rows_all, key=lambda r: r["k"]) if not r["holds"]]
    settings = {**results[0].settings, "k_grid": grid, "bisection_steps": bisection_steps,
                "n_starts": n_starts, "agents_optimised": agents}

    def summary(row: dict[str, Any] | None) -> dict[str, Any] | None:
        if row is None:
            return None
        return {"k": row["k"], "S": row["worst_S"], "configuration": row["configuration"],
                "kind": row["worst_kind"], "clearance": row["clearance"],
                "clearance_between": row["clearance_between"]}

    return EmpiricalK(
        k=k_emp, grid=rows, bisection=[tested[r["k"]] for r in bis], largest_failing_k=k_fail,
        defeating=summary(defeating),
        monotone=monotone, warnings=warnings, trail=trail, region=region, settings=settings,
        seconds=time.perf_counter() - t0, at_k=None if k_emp is None else summary(tested[k_emp]),
    )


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
    """The corrected bound under the region's assumptions; (None, details) where none exists."""
    if region.epsilon <= 0:
        return None, {"reason": "the corrected bound needs a clearance epsilon > 0"}
    if region.grad_floor is not None:
        floor, value = "gradient", region.grad_floor
    else:
        floor, value = "edge", delta
    det = bounds.corrected_k_details(scenario, region.epsilon, value, floor=floor)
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
    samples: int = 2048,
    seed: int = 0,
    n_starts: int = 6,
    bisection_steps: int = 6,
    progress: Callable[[str, float], None] | None = None,
    extra_starts: Sequence[np.ndarray] = (),
) -> KBoundResult:
    """The paper's (23), the corrected bound and the empirical k, with their ratios.

    Parameters
    ----------
    model : NavModel
    region : Region, optional
        Default: clearance d / 10 and every edge label >= delta^2.
    delta : float, optional
        The label floor of (23) (default the region's, else d / 4).
    epsilons : sequence of float, optional
        Clearances for the epsilon table (default d x (0.05, 0.1, 0.25, 0.5)).
        Each row recomputes the empirical and the corrected k on the region
        with that epsilon.  Pass ``()`` to skip.
    k_grid, samples, seed, n_starts, bisection_steps
        As in :func:`empirical_k`.
    progress : callable(str, float), optional
    extra_starts : sequence of (N, n) arrays
        Known candidate configurations for the main region (see :func:`empirical_k`).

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
    check_int("samples", samples, minimum=1)
    check_int("seed", seed, minimum=0)
    check_int("n_starts", n_starts, minimum=0)
    check_int("bisection_steps", bisection_steps, minimum=0)
    if delta is not None:
        delta = check_number("delta", delta, minimum=0.0, strict=True)
    if epsilons is not None:
        epsilons = [check_number("epsilon (epsilon table)", e, minimum=0.0) for e in epsilons]
        too_big = [e for e in epsilons if e >= sc.R]
        if too_big:
            raise ParameterError(f"epsilons must be < R = {sc.R:g}, got {too_big}")
    if region is None:
        delta = default_delta(sc) if delta is None else delta
        region = default_region(sc, delta=delta)
    elif delta is None:
        delta = region.delta if region.delta is not None else default_delta(sc)
    paper = float(bounds.paper_k_bound(sc, delta))
    corrected, details = corrected_bound_for(sc, region, delta)

    def sub(lo: float, hi: float):
        if progress is None:
            return None
        return lambda msg, f: progress(msg, lo + (hi - lo) * f)

    eps_list = [sc.d / 20, sc.d / 10, sc.d / 4, sc.d / 2] if epsilons is None else list(epsilons)
    share = 1.0 / (1 + len(eps_list))
    emp = empirical_k(model, region, k_grid=k_grid, samples=samples, seed=seed, n_starts=n_starts,
                      bisection_steps=bisection_steps, progress=sub(0.0, share), extra_starts=extra_starts)
    table = []
    for j, eps in enumerate(eps_list):
        if math.isclose(eps, region.epsilon):
            e_emp = emp
        else:
            e_emp = empirical_k(model, region.replace(epsilon=float(eps)), k_grid=k_grid, samples=samples,
                                seed=seed, n_starts=n_starts, bisection_steps=bisection_steps,
                                progress=sub(share * (j + 1), share * (j + 2)))
        e_corr, _ = corrected_bound_for(sc, region.replace(epsilon=float(eps)), delta)
        table.append({"epsilon": float(eps), "empirical_k": e_emp.k, "corrected_bound": e_corr,
                      "largest_failing_k": e_emp.largest_failing_k, "monotone": e_emp.monotone,
                      "worst_S_at_largest_grid_k": e_emp.grid[-1]["worst_S"]})
    ratios = {"paper_over_empirical": _ratio(paper, emp.k),
              "corrected_over_empirical": _ratio(corrected, emp.k),
              "paper_over_corrected": _ratio(paper, corrected)}
    if progress:
        progress("done", 1.0)
    return KBoundResult(
        scenario=sc.name, delta=float(delta), region=region, paper_bound=paper, corrected_bound=corrected,
        corrected_details=details, empirical_k=emp.k, empirical=emp, ratios=ratios, epsilon_table=table,
        seconds=time.perf_counter() - t0,
    )
