"""The executor: same ordered results serially, in local processes and on a Dask LocalCluster."""

from __future__ import annotations

import os

import numpy as np
import pytest

from navsym.errors import ParameterError
from navsym.executor import DaskExecutor, ProcessExecutor, SerialExecutor, get_executor, worker_cache


def _task(x: int) -> tuple[int, float, int]:
    # A deterministic function of the task plus the worker's pid (to see where it ran).
    rng = np.random.default_rng(x)
    return x, float(rng.standard_normal()), os.getpid()


def _cached(x: int) -> int:
    return worker_cache(("square-table",), lambda: {i: i * i for i in range(100)})[x]


def _results(ex) -> list[tuple[int, float]]:
    return [(a, b) for a, b, _ in ex.imap(_task, range(23))]


def test_serial_is_ordered_and_lazy():
    ex = get_executor(workers=1)
    assert isinstance(ex, SerialExecutor)
    want = [(x, float(np.random.default_rng(x).standard_normal())) for x in range(23)]
    assert _results(ex) == want
    assert ex.map(_cached, [3, 9]) == [9, 81]


@pytest.mark.slow
def test_process_pool_and_dask_match_serial():
    distributed = pytest.importorskip("distributed")
    want = _results(SerialExecutor())
    with get_executor(workers=2) as ex:
        assert isinstance(ex, ProcessExecutor) and ex.workers == 2
        got = list(ex.imap(_task, range(23)))
        assert [(a, b) for a, b, _ in got] == want
        assert {pid for *_, pid in got} - {os.getpid()}, "tasks ran in other processes"
        assert ex.map(_cached, [4, 5]) == [16, 25]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with get_executor(scheduler=cluster) as ex:
            assert isinstance(ex, DaskExecutor) and ex.workers == 2
            assert _results(ex) == want


def test_bad_options_are_parameter_errors():
    with pytest.raises(ParameterError, match="--workers"):
        get_executor(workers=-1)
    with pytest.raises(ParameterError, match="--workers"):
        get_executor(workers=True)
    with pytest.raises(ParameterError, match="not both"):
        get_executor(workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(ParameterError, match="--scheduler"):
        get_executor(scheduler="  ")
