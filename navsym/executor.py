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
           "worker_cache", "default_workers", "MAX_WORKERS", "parse_scheduler_address", "probe_scheduler"]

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
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_worker_init, initargs=(os.getpid(),))

    def _submit(self, fn, task):
        return self._pool.submit(fn, task)

    def close(self) -> None:
        if self._pool is not None:
            from . import interrupt

            if interrupt.pending() is not None:  # Ctrl-C / SIGTERM: do not wait for running tasks
                import threading

                previous = threading.excepthook

                def quiet(args, previous=previous):
                    # the pool's manager thread, seeing its killed workers, fails to mark the futures
                    # cancelled here as broken (InvalidStateError, CPython gh-94777): not the user's business
                    if args.exc_type is not None and args.exc_type.__name__ == "InvalidStateError":
                        return
                    previous(args)

                threading.excepthook = quiet
                for proc in list(getattr(self._pool, "_processes", {}).values()):
                    try:
                        proc.kill()
                    except (OSError, AttributeError):  # pragma: no cover - already gone
                        pass
                self._pool.shutdown(wait=False, cancel_futures=True)
            else:
                self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


#: Seconds between a worker's checks that its parent is alive (the watchdog beside PR_SET_PDEATHSIG).
WATCHDOG_SECONDS = 0.5


def _worker_init(parent: int) -> None:
    """In each pool worker: exit when the parent dies, leave Ctrl-C to the parent.

    On Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` makes the kernel kill the worker when its parent
    thread exits (also by SIGKILL, when no handler of the parent runs); a daemon thread that
    polls ``os.getppid()`` covers other systems and the case of a parent that died before the
    prctl took effect.  SIGINT is ignored: a Ctrl-C reaches the whole process group, and only the
    parent decides what an interruption means (it kills the workers, see ``close``).
    """
    import signal
    import sys
    import threading
    import time

    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # pragma: no cover - not the main thread
        pass
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the watchdog alone
            pass
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_SECONDS)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="navsym-parent-watchdog", daemon=True).start()


class DaskExecutor(_FutureExecutor):
    """Tasks on a Dask distributed cluster (address, ``LocalCluster`` or ``Client``)."""

    kind = "dask"

    def __init__(self, scheduler: Any):
        from .extras import require

        Client = require("distributed", "distributed", "--scheduler (a Dask cluster)").Client

        self._own = not isinstance(scheduler, Client)
        if self._own and isinstance(scheduler, str):
            scheme = scheduler.strip().partition("://")[0] if "://" in scheduler else ""
            if scheme in ("", "tcp", "tls"):
                probe_scheduler(scheduler)  # refused / invalid address / no answer, each in bounded time
            elif scheme not in ("inproc", "ucx", "ws", "wss"):
                raise ParameterError(f"argument --scheduler: invalid address {scheduler!r}: unknown scheme "
                                     f"{scheme}:// (Dask speaks tcp://, tls://, ws://, wss://, ucx://)")
        try:
            self._client = Client(scheduler, timeout=CONNECT_SECONDS) if self._own else scheduler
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


#: Seconds to open the TCP connection to a Dask scheduler, and to wait for its first message.
CONNECT_SECONDS = 5.0
ANSWER_SECONDS = 5.0


def parse_scheduler_address(address: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` (or ``HOST:PORT``) as (host, port); ParameterError for anything else."""
    text = address.strip()
    if "://" in text:
        proto, _, text = text.partition("://")
        if proto not in ("tcp", "tls"):
            raise ParameterError(f"argument --scheduler: invalid address {address!r}: navsym reaches a Dask "
                                 f"scheduler by tcp:// or tls://, not {proto}://")
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ParameterError(f"argument --scheduler: invalid address {address!r}: expected tcp://HOST:PORT "
                             "with a port in 1..65535")
    return host, int(port)


def probe_scheduler(address: str, connect: float | None = None, answer: float | None = None) -> None:
    """Check that ``address`` is a Dask scheduler before handing it to ``distributed.Client``.

    A scheduler speaks first: on accepting a connection it sends its handshake, a message whose
    first 8 bytes are the frame count (a small little-endian integer).  So, with bounded waits:
    no TCP connection (refused, unknown host, no route: ``connect`` seconds), no first message
    (``answer`` seconds: a server that accepts and never answers, an HTTP server waiting for a
    request), or a first message that is not a Dask frame header (a garbage server) are each one
    ParameterError (exit 2) naming what happened.
    """
    import socket

    connect = CONNECT_SECONDS if connect is None else connect
    answer = ANSWER_SECONDS if answer is None else answer
    host, port = parse_scheduler_address(address)
    try:
        sock = socket.create_connection((host, port), timeout=connect)
    except ConnectionRefusedError:
        raise ParameterError(f"argument --scheduler: connection to {address!r} refused (no Dask scheduler "
                             "listens there)") from None
    except socket.gaierror as exc:
        raise ParameterError(f"argument --scheduler: invalid address {address!r}: unknown host "
                             f"({exc.strerror or exc})") from None
    except TimeoutError:
        raise ParameterError(f"argument --scheduler: no answer from {address!r} within {connect:g} s "
                             "(connection not accepted)") from None
    except OSError as exc:
        raise ParameterError(f"argument --scheduler: cannot reach {address!r}: {exc.strerror or exc}") from None
    if address.strip().startswith("tls://"):  # the client speaks first in TLS: the handshake is Client's
        sock.close()
        return
    try:
        sock.settimeout(answer)
        head = b""
        try:
            while len(head) < 8:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
        except TimeoutError:
            raise ParameterError(f"argument --scheduler: no answer from {address!r} within {answer:g} s (it "
                                 "accepted the connection but sent nothing: not a Dask scheduler?)") from None
        except OSError as exc:
            raise ParameterError(f"argument --scheduler: {address!r} dropped the connection "
                                 f"({exc.strerror or exc})") from None
        if len(head) < 8:
            raise ParameterError(f"argument --scheduler: {address!r} closed the connection without a Dask "
                                 "handshake (not a Dask scheduler)")
        frames = int.from_bytes(head, "little")
        if not 1 <= frames <= 64:
            raise ParameterError(f"argument --scheduler: {address!r} answered {head!r}, which is not a Dask "
                                 "message (not a Dask scheduler)")
    finally:
        sock.close()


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
    cores = default_workers()
    if workers > cores:
        import sys

        print(f"navsym: note: --workers {workers} capped at {cores}, the cores this process may use "
              "(more processes only compete for them)", file=sys.stderr)
        workers = cores
    if workers <= 1:
        return SerialExecutor()
    return ProcessExecutor(workers)
