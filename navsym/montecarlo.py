"""Monte Carlo over random collision-free starts: how often the closed loop converges, collides, stalls.

Starts are drawn in the calling process from one seeded generator (uniform on the workspace's
bounding box cut to the starts that keep a clearance from every agent, obstacle and the boundary:
:class:`navsym.falsify.SearchSpace`), then simulated in chunks on an executor; the results come
back in task order, so the same seed gives the same numbers serially, on local processes and on
Dask.  Each run ends in one outcome:

* ``converged``: the simulator's convergence stop (edge errors and speeds below their tolerances);
* ``contact``: an agent-agent or agent-obstacle contact, confirmed by a tight re-integration
  (:func:`navsym.contact.confirm`); a nominal contact that the tight run does not confirm is a
  *near miss*: counted in ``near_misses`` and given the tight run's outcome;
* ``left_workspace``: an agent reached the boundary (confirmed the same way);
* ``stalled``: none of these by ``t_final`` (stuck near an equilibrium or too slow);
* ``failed``: the integration gave up (never seen on the built-ins).

Shares come with Wilson score 95% intervals (evidence: sampling).  Per run it also records the
time to converge, the smallest agent-agent / agent-obstacle distance (the smallest recorded
distances refined exactly on the adjacent steps' dense output,
:func:`navsym.properties.recorded_min_distance`; on the step into a contact, the distance below
the tolerance) and the largest rise of phi over the recorded states (a lower bound of the rise
along the dense output, which ``navsym falsify --property monotone`` measures in full).

Example
-------
>>> import navsym
>>> m = navsym.build_model(navsym.load_scenario("diamond"))
>>> res = navsym.montecarlo(m, runs=20, seed=0, workers=1)      # doctest: +SKIP
>>> sum(res.counts.values())                                    # doctest: +SKIP
20
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from .errors import ParameterError
from .executor import get_executor, worker_cache
from .falsify import SearchSpace
from .model import NavModel, build_model
from .properties import recorded_min_distance
from .scenario import Scenario
from .simulate import simulate

__all__ = ["OUTCOMES", "MonteCarloResult", "montecarlo", "wilson_interval"]

OUTCOMES = ("converged", "contact", "stalled", "left_workspace", "failed")
_REASON = {"converged": "converged", "contact": "contact", "left_workspace": "left_workspace",
           "time_limit": "stalled", "integration_failed": "failed"}
Z95 = 1.959963984540054
"""The 97.5% quantile of the standard normal distribution."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial share successes / n (default 95%).

    Example
    -------
    >>> lo, hi = wilson_interval(0, 10)
    >>> round(lo, 6), round(hi, 4)
    (0.0, 0.2775)
    """
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def _model_for(spec: dict) -> NavModel:
    return worker_cache(("navsym.montecarlo", spec["scenario_toml"], spec["backend"], spec["cache"]),
                        lambda: build_model(Scenario.from_toml(spec["scenario_toml"]), backend=spec["backend"],
                                            cache=spec["cache"]))


def _run_task(task: tuple[dict, list[list[float]]]) -> list[tuple[str, float, float, float, bool]]:
    """Module-level task: (spec, [flat start, ...]) -> [(outcome, t_converged, min distance, phi rise,
    near miss), ...]."""
    spec, starts = task
    m = _model_for(spec)
    out = []
    for q0 in starts:
        tr = simulate(m, np.asarray(q0).reshape(m.n_agents, m.dim), t_final=spec["t_final"],
                      contact_tol=spec["contact_tol"], **spec["simulate"])
        outcome = _REASON.get(tr.stop_reason, "failed")
        near = False
        if outcome in ("contact", "left_workspace") and tr.contact is not None and spec.get("confirm", True):
            # honest contact: a tight re-integration confirms it, or the run is a near miss and
            # takes the outcome of the tight run (docs/maths.md, "Confirming a contact")
            from .contact import confirm

            kinds = ("agent-boundary",) if outcome == "left_workspace" else ("agent-agent", "agent-obstacle")
            chk = confirm(m, np.asarray(q0).reshape(m.n_agents, m.dim), t_final=spec["t_final"], kinds=kinds,
                          nominal_tol=spec["contact_tol"], keep_trajectory=True)
            if not chk.confirmed:
                near = True
                tr = chk.trajectory
                outcome = _REASON.get(tr.stop_reason, "failed")
                if outcome in ("contact", "left_workspace"):  # another event of the tight run
                    outcome = "failed"
        t_conv = tr.t_end if outcome == "converged" else math.nan
        # The cheap measurements (see the module docstring): recorded states refined on the dense output.
        dmin = recorded_min_distance(tr)
        if tr.contact is not None and tr.contact["kind"] in ("agent-agent", "agent-obstacle"):
            dmin = min(dmin, 0.0 if tr.contact.get("u_undefined") else tr.contact["distance"])
        phi = tr.phi[np.isfinite(tr.phi)]
        rise = float(np.max(phi - np.minimum.accumulate(phi))) if spec["phi_rise"] and phi.size else math.nan
        out.append((outcome, float(t_conv), float(dmin), float(rise), near))
    return out


@dataclasses.dataclass
class MonteCarloResult:
    """Outcome counts and per-run measurements of :func:`montecarlo`.

    Attributes
    ----------
    runs : int
    counts : dict outcome -> int
        For every name in :data:`OUTCOMES`.
    starts : ndarray, shape (runs, N, n)
    outcomes : list of str
    t_converged, min_distance, phi_rise : ndarray (runs,)
        Time to converge (NaN if not converged); smallest agent-agent / agent-obstacle distance
        along the run; largest rise of phi (0 for a monotone run).
    worst : list of int
        Indices of the runs closest to contact (smallest min_distance first).
    """

    scenario: Scenario
    runs: int
    counts: dict[str, int]
    starts: np.ndarray
    outcomes: list[str]
    t_converged: np.ndarray
    min_distance: np.ndarray
    phi_rise: np.ndarray
    worst: list[int]
    seed: int
    t_final: float
    seconds: float
    executor: str
    clearance: float
    #: Nominal contacts (or departures) that the tight re-integration did not confirm.
    near_misses: int = 0

    def share(self, outcome: str) -> tuple[float, float, float]:
        """(share, Wilson 95% low, high) of ``outcome``."""
        c = self.counts[outcome]
        lo, hi = wilson_interval(c, self.runs)
        return c / self.runs, lo, hi

    def worst_scenario(self, rank: int) -> Scenario:
        """The scenario with the start of the rank-th worst run (0 = closest to contact)."""
        i = self.worst[rank]
        return self.scenario.replace(
            positions=self.starts[i], name=f"{self.scenario.name}_mc_worst{rank + 1}",
            notes=f"navsym montecarlo run {i} of {self.runs} (seed {self.seed}) from scenario {self.scenario.name}: "
                  f"outcome {self.outcomes[i]}, smallest distance {self.min_distance[i]:.6g}.")

    def to_dict(self) -> dict[str, Any]:
        shares = {o: dict(zip(("share", "low", "high"), self.share(o))) for o in OUTCOMES}
        tc = self.t_converged[np.isfinite(self.t_converged)]
        return {
            "scenario": self.scenario.name, "k": self.scenario.k, "runs": self.runs, **self.counts,
            "shares": shares, "interval": "Wilson score, 95%", "evidence": "sampling",
            "t_converged": _stats(tc), "min_distance": _stats(self.min_distance),
            "phi_rise": _stats(self.phi_rise[np.isfinite(self.phi_rise)]),
            "phi_rose_in": int(np.sum(self.phi_rise > 1e-8)),
            "worst": [{"run": int(i), "outcome": self.outcomes[i], "min_distance": float(self.min_distance[i]),
                       "start": self.starts[i].tolist()} for i in self.worst],
            "near_misses": int(self.near_misses),
            "seed": self.seed, "t_final": self.t_final, "clearance": self.clearance, "seconds": self.seconds,
            "executor": self.executor,
        }

    def summary_text(self) -> str:
        lines = [f"Monte Carlo on {self.scenario.name} (k = {self.scenario.k:g}): {self.runs} random starts "
                 f"(clearance {self.clearance:g}, seed {self.seed}), t_final {self.t_final:g}, "
                 f"{self.seconds:.3g} s on {self.executor}"]
        for o in OUTCOMES:
            s, lo, hi = self.share(o)
            lines.append(f"  {o:15s} {self.counts[o]:7d}  {100 * s:6.2f}%  [{100 * lo:.2f}%, {100 * hi:.2f}%]")
        lines.append(f"  ({self.runs} runs in all; Wilson 95% intervals; evidence from sampling, not a proof)")
        if self.near_misses:
            lines.append(f"{self.near_misses} nominal contacts were near misses (a tight re-integration passes; "
                         "counted by the tight run's outcome)")
        md = self.min_distance
        lines.append(f"smallest distance over all runs {np.min(md):.4g} (median of per-run minima {np.median(md):.4g})")
        pr = self.phi_rise[np.isfinite(self.phi_rise)]
        if pr.size:
            lines.append(f"phi rose (> 1e-8) in {int(np.sum(pr > 1e-8))} runs; largest rise {np.max(pr):.4g}")
        return "\n".join(lines) + "\n"


def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"count": 0, "min": None, "median": None, "max": None}
    return {"count": int(x.size), "min": float(x.min()), "median": float(np.median(x)), "max": float(x.max())}


def montecarlo(
    model: NavModel,
    runs: int,
    *,
    seed: int = 0,
    t_final: float = 20.0,
    clearance: float | None = None,
    contact_tol: float = 1e-3,
    keep_worst: int = 5,
    phi_rise: bool = True,
    chunk: int | None = None,
    workers: int | None = 1,
    scheduler: Any = None,
    simulate_options: dict[str, Any] | None = None,
    cache: str | None = None,
    starts: np.ndarray | None = None,
) -> MonteCarloResult:
    """Simulate ``runs`` random collision-free starts and count the outcomes.

    Parameters
    ----------
    model : NavModel
    runs : int
    seed : int
        Seeds the starts; the same seed gives the same counts on every executor.
    t_final : float
        Horizon of each run (runs stop early at convergence, contact or leaving).
    clearance : float, optional
        Starts keep this distance from agents, obstacles and the boundary (default d / 4).
    contact_tol : float
        A run whose closest pair comes within this distance counts as a contact.
    keep_worst : int
        How many runs closest to contact to keep (as scenarios: :meth:`MonteCarloResult.worst_scenario`).
    phi_rise : bool
        Measure the largest rise of phi per run (costs one batched phi evaluation per run).
    chunk : int, optional
        Runs per task (default: about 8 tasks per worker, at most 200 runs).
    workers, scheduler
        The executor (:func:`navsym.executor.get_executor`).
    simulate_options : dict, optional
        Extra keyword arguments of :func:`navsym.simulate` (rtol, atol, ...).
    cache : str, optional
        The compiled-model cache directory the workers use (default: the model's own).
    starts : array_like (runs, N, n), optional
        The starts to run instead of random ones (e.g. drawn inside a certified safe set).

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    ParameterError
        For a bad count, seed, horizon or clearance.
    """
    t0 = time.perf_counter()
    from .sparse import SparseModel

    if not isinstance(model, (NavModel, SparseModel)):
        raise ParameterError(f"montecarlo needs a NavModel or a SparseModel, got {type(model).__name__}")
    for flag, v in (("--runs", runs), ("keep_worst", keep_worst + 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ParameterError(f"argument {flag}: a positive integer, got {v!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"argument --seed: a non-negative integer, got {seed!r}")
    if not (isinstance(t_final, (int, float)) and math.isfinite(t_final) and t_final > 0):
        raise ParameterError(f"argument --t-final: a positive number, got {t_final!r}")
    sc = model.scenario
    space = SearchSpace(sc, clearance=clearance)
    rng = np.random.default_rng(seed)
    N, n = sc.n_agents, sc.dim
    if starts is None:
        starts = space.sample(rng, int(runs)).reshape(int(runs), N, n)
    else:  # given starts (e.g. drawn inside a certified safe set)
        starts = np.asarray(starts, dtype=float).reshape(int(runs), N, n)
    spec = {"scenario_toml": sc.to_toml(), "backend": model.backend,
            "cache": cache if cache is not None else (str(model.build_info.path.parent.parent)
                                                      if model.build_info is not None else None),
            "t_final": float(t_final), "contact_tol": float(contact_tol), "phi_rise": bool(phi_rise),
            "simulate": dict(simulate_options or {})}
    flat = starts.reshape(int(runs), -1).tolist()
    with get_executor(workers, scheduler) as ex:
        size = chunk or max(1, min(200, math.ceil(len(flat) / (8 * ex.workers))))
        tasks = [(spec, flat[i:i + size]) for i in range(0, len(flat), size)]
        results = [r for chunk_res in ex.imap(_run_task, tasks) for r in chunk_res]
        desc = ex.describe()
    outcomes = [r[0] for r in results]
    counts = {o: outcomes.count(o) for o in OUTCOMES}
    md = np.array([r[2] for r in results])
    worst = [int(i) for i in np.argsort(md, kind="stable")[:keep_worst]]
    return MonteCarloResult(
        scenario=sc, runs=int(runs), counts=counts, starts=starts, outcomes=outcomes,
        t_converged=np.array([r[1] for r in results]), min_distance=md, phi_rise=np.array([r[3] for r in results]),
        worst=worst, seed=int(seed), t_final=float(t_final), seconds=time.perf_counter() - t0, executor=desc,
        clearance=space.clearance, near_misses=int(sum(r[4] for r in results)))
