"""The decrease condition S(q) > 0 on a region: :func:`check_condition`.

Along the closed loop phi' = -K S(q) with S = sum_i P_i and P_i = <grad_i phi, grad_i phi_i>;
the paper claims S > 0 (and argues P_i > 0) for k large enough.  :func:`check_condition` puts
that to the test on a :class:`~navsym.region.Region` with the one worst-case search of
:mod:`navsym.search` (samples, start families, IPOPT from the worst of them, continuation in k).

"Beyond round-off" means S < -rtol * sum_i ||grad_i phi|| ||grad_i phi_i||: the normalised
value S / scale lies in [-1, 1] and is reported with every case.  A violated condition is a
result, never an exception; a condition not found violated is evidence, not proof
(``CheckResult.evidence``).

The pieces live in their own modules and are re-exported here for compatibility:
:mod:`navsym.evaluate` (batches), :mod:`navsym.search` (the search), :mod:`navsym.results`
(result types), :mod:`navsym.validate` (argument checks), :func:`navsym.plot.plot_configuration`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .evaluate import DEFAULT_CHUNK, BatchEvaluator, classify
from .model import NavModel
from .region import Region, SampleMethod
from .results import CheckResult, WorstCase, jsonable
from .search import (
    IPOPT_OPTIONS,
    ConditionChecker,
    LocalSolve,
    WorstCaseSearch,
    distinct_indices,
    inner_bounds,
    ipopt_solver,
)
from .validate import check_int, check_number

__all__ = [
    "BatchEvaluator", "CheckResult", "ConditionChecker", "LocalSolve", "WorstCase", "WorstCaseSearch",
    "check_condition", "classify", "distinct_indices", "inner_bounds", "ipopt_solver", "jsonable",
    "plot_configuration", "make_checker", "DEFAULT_CHUNK", "IPOPT_OPTIONS", "check_int", "check_number",
]

Progress = Callable[[str, float], None]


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
    model : NavModel or SparseModel
        The scenario's model (compiled for speed; interpreted works too).  A
        :class:`~navsym.sparse.SparseModel` is searched by
        :class:`~navsym.sparse_check.SparseConditionChecker` (no dense model is built; P_i
        objectives are not minimised there, ``agents`` is ignored).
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
    >>> r = check_condition(m, Region(epsilon=0.02, delta=0.05), k=1.0, samples=256, n_starts=2, agents=False)
    >>> r.verdict, r.evidence
    ('violated', 'optimised')
    """
    t0 = time.perf_counter()
    k = check_number("k", model.scenario.k if k is None else k, minimum=0.0, strict=True)
    n_starts = check_int("n_starts", n_starts, minimum=0)
    continuation = [check_number("continuation factor", f, minimum=0.0, strict=True) for f in continuation]
    checker = make_checker(model, region, samples=samples, method=method, seed=seed, progress=progress,
                           **options)
    extra = [np.asarray(q, dtype=float) for q in extra_starts if _contains(checker, q)]
    if optimise and n_starts > 0:
        for factor in continuation:
            r = checker.run(k * factor, n_starts=max(2, n_starts // 2), agents=False, extra_starts=extra)
            # Continuation: the worst cases of the smaller k (violations are stronger there).
            extra += [c.configuration for c in r.worst_cases if c.kind == "violation"][:3]
            if r.tightest is not None:
                extra.append(r.tightest.configuration)
    res = checker.run(k, optimise=optimise, n_starts=n_starts, agents=agents, keep_samples=keep_samples,
                      extra_starts=extra)
    res.settings["continuation"] = [k * f for f in continuation] if optimise else []
    res.seconds = time.perf_counter() - t0
    return res



def make_checker(model, region: Region | None = None, **kwargs: Any):
    """The search of ``model``'s form: :class:`ConditionChecker` (dense) or, for a
    :class:`~navsym.sparse.SparseModel`, :class:`~navsym.sparse_check.SparseConditionChecker`
    (no dense model is built)."""
    from .sparse import SparseModel

    if isinstance(model, SparseModel):
        from .sparse_check import SparseConditionChecker

        return SparseConditionChecker(model, region, **kwargs)
    return ConditionChecker(model, region, **kwargs)


def _contains(checker, q: np.ndarray, tol: float = 1e-9) -> bool:
    """Region membership of one configuration, in O(N log N) for the sparse checker."""
    from .sparse_check import SparseConditionChecker, sparse_contains

    if isinstance(checker, SparseConditionChecker):
        return sparse_contains(checker.model.scenario, checker.region, q, tol=tol)
    return bool(checker.region.contains(checker.model.scenario, q, tol=tol))


def plot_configuration(model: NavModel, q: np.ndarray, ax=None, title: str | None = None):
    """Moved to :func:`navsym.plot.plot_configuration` (kept here for existing imports)."""
    from .plot import plot_configuration as _plot

    return _plot(model, q, ax=ax, title=title)
