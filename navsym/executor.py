"""One way to run many independent tasks: in this process, in local processes, or on Dask.

Every sweep in navsym that evaluates many independent pieces of work (boxes of the certifier,
runs of Monte Carlo and falsification) goes through an :class:`Executor`::

    with get_executor(workers=4) as ex:               # or scheduler="tcp://host:8786"
        for result in ex.imap(task_function, tasks):  # results in the order of ``tasks``
            ...

Results always come back in the order of the tasks, whatever finished first, so a caller that
folds them in that order gets the same answer on every executor (serial, local pool, Dask).
``task_function`` must be a module-level function (it is pickled by name) and each task a
picklable value; per-process state that is expensive to build (a compiled model) is kept with
:func:`worker_cache`, so each worker builds it once.

Executors
---------
``SerialExecutor``     the calling process (``workers=1``, or ``workers=0``).
``ProcessExecutor``    a ``concurrent.futures.ProcessPoolExecutor`` (``spawn`` start method: no
                       state of the parent, such as threads of a Dask client, is inherited).
``DaskExecutor``       an existing Dask distributed cluster through ``distributed.Client``:
                       start one with ``dask scheduler`` (prints its address, e.g.
                       ``tcp://10.0.0.5:8786``) and ``dask worker tcp://10.0.0.5:8786`` on each
                       machine (every worker needs navsym installed and a C compiler), then pass
                       ``scheduler="tcp://10.0.0.5:8786"`` (CLI ``--scheduler``).  A
                       ``distributed.LocalCluster`` object (or a ``Client``) is accepted too.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .errors import ParameterError

__all__ = ["Executor", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "get_executor",
           "worker_cache", "default_workers", "MAX_WORKERS"]

#: More worker processes than this is refused (each holds a compiled model and numpy).
MAX_WORKERS = 256

_WORKER_STATE: dict[Any, Any] = {}


def worker_cache(key: Any, factory: Callable[[], Any]) -> Any:
    """Per-process memo: ``factory()`` the first time ``key`` is seen in this process.

    Used by task functions to build a model once per worker instead of once per task.
    """
    try:
        return _WORKER_STATE[key]
    except KeyError:
        value = _WORKER_STATE[key] = factory()
        return value


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class Executor:
    """Runs ``fn(task)`` for many tasks; subclasses differ only in where.

    Attributes
    ----------
    workers : int
        How many tasks run at once (callers size their batches by it).
    kind : str
        "serial", "processes" or "dask".
    """

    workers: int = 1
    kind: str = "serial"

    def imap(self, fn: Callable[[Any], Any], tasks: Iterable[Any], prefetch: int | None = None) -> Iterator[Any]:
        """Yield ``fn(task)`` for each task, in the order of ``tasks``.

        At most ``prefetch`` tasks (default twice the workers) are in flight at once, so a
        generator of tasks is consumed lazily.
        """
        raise NotImplementedError

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> list[Any]:
        """``list(imap(fn, tasks))``."""
        return list(self.imap(fn, tasks))

    def describe(self) -> str:
        """A short phrase for progress lines and reports."""
        return "this process" if self.kind == "serial" else f"{self.workers} {self.kind} workers"

    def close(self) -> None:
        """Release workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs every task in the calling process."""

    def imap(self, fn, tasks, prefetch=None):
        for t in tasks:
            yield fn(t)


class _FutureExecutor(Executor):
    """Shared bounded, ordered submission loop for pools that return futures."""

    def _submit(self, fn, task):  # pragma: no cover - abstract
        raise NotImplementedError

    def _result(self, future):
        return future.result()

    def _cancel(self, futures) -> None:
        for f in futures:
            f.cancel()

    def imap(self, fn, tasks, prefetch=None):
        limit = max(1, prefetch or 2 * self.workers)
        pending: deque = deque()
        it = iter(tasks)
        try:
            for t in it:
                pending.append(self._submit(fn, t))
                if len(pending) >= limit:
                    yield self._result(pending.popleft())
            while pending:
                yield self._result(pending.popleft())
        finally:  # an exception or an abandoned generator (Ctrl-C) cancels what is queued
            self._cancel(pending)


class ProcessExecutor(_FutureExecutor):
    """A pool of local worker processes (``spawn``)."""

    kind = "processes"

    def __init__(self, workers: int):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.workers = int(workers)
        self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                         mp_context=multiprocessing.get_context("spawn"))

    def _submit(self, fn, task):
        return self._pool.submit(fn, task)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(_FutureExecutor):
    """Tasks on a Dask distributed cluster (address, ``LocalCluster`` or ``Client``)."""

    kind = "dask"

    def __init__(self, scheduler: Any):
        from .extras import require

        Client = require("distributed", "distributed", "--scheduler (a Dask cluster)").Client

        self._own = not isinstance(scheduler, Client)
        try:
            self._client = Client(scheduler, timeout=10) if self._own else scheduler
        except (OSError, TimeoutError) as exc:
            raise ParameterError(f"argument --scheduler: cannot reach Dask scheduler {scheduler!r}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"argument --scheduler: not a Dask scheduler address: {scheduler!r} ({exc})") from None
        n = sum(w.get("nthreads", 1) for w in self._client.scheduler_info().get("workers", {}).values())
        self.workers = max(1, n)
        self.address = str(self._client.scheduler_info().get("address", scheduler))

    def _submit(self, fn, task):
        return self._client.submit(fn, task, pure=False)

    def _cancel(self, futures) -> None:
        if futures:
            self._client.cancel(list(futures))

    def describe(self) -> str:
        return f"Dask cluster {self.address} ({self.workers} worker threads)"

    def close(self) -> None:
        if self._own and self._client is not None:
            self._client.close()
            self._client = None


def get_executor(workers: int | None = None, scheduler: Any = None) -> Executor:
    """The executor for ``--workers`` / ``--scheduler``.

    Parameters
    ----------
    workers : int or None
        Local processes; None means :func:`default_workers`; 0 or 1 runs in this process.
    scheduler : str, LocalCluster or Client, optional
        A Dask scheduler (takes precedence; ``workers`` must then be None).

    Raises
    ------
    ParameterError
        For a bad worker count, both options at once, or an unreachable scheduler.
    """
    if scheduler is not None:
        if workers is not None:
            raise ParameterError("arguments --workers and --scheduler: give one, not both")
        if isinstance(scheduler, str) and not scheduler.strip():
            raise ParameterError("argument --scheduler: empty address")
        return DaskExecutor(scheduler)
    if workers is None:
        workers = default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= MAX_WORKERS:
        raise ParameterError(f"argument --workers: an integer in 0..{MAX_WORKERS}, got {workers!r}")
    if workers <= 1:
        return SerialExecutor()
    return ProcessExecutor(workers)
