"""Monte Carlo: Wilson intervals by hand, same seed same counts, serial = local processes = Dask."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from navsym.errors import ParameterError
from navsym.montecarlo import OUTCOMES, montecarlo, wilson_interval


@pytest.mark.parametrize("x, n", [(0, 10), (3, 10), (10, 10), (886, 1000), (1, 1000)])
def test_wilson_interval_matches_a_hand_computation(x, n):
    # The closed form (2x + z^2 -+ z sqrt(z^2 + 4 x (n - x) / n)) / (2 (n + z^2)), z = 1.96 (two-sided 95%).
    z = 1.959963984540054
    root = z * math.sqrt(z * z + 4.0 * x * (n - x) / n)
    lo = (2 * x + z * z - root) / (2 * (n + z * z))
    hi = (2 * x + z * z + root) / (2 * (n + z * z))
    got = wilson_interval(x, n)
    assert got[0] == pytest.approx(max(0.0, lo), abs=1e-14)
    assert got[1] == pytest.approx(min(1.0, hi), abs=1e-14)


def test_wilson_interval_published_value():
    # 0 successes in 10: the Wilson 95% upper limit is 0.2775 (z = 1.96).
    assert wilson_interval(0, 10)[1] == pytest.approx(0.27753, abs=1e-5)


def _fingerprint(res):
    return (res.counts, res.outcomes, np.round(res.min_distance, 12).tolist(),
            np.round(np.nan_to_num(res.t_converged), 12).tolist())


def test_same_seed_same_counts(get_model):
    m = get_model("diamond")
    a = montecarlo(m, 12, seed=5, workers=1)
    b = montecarlo(m, 12, seed=5, workers=1, chunk=5)  # another chunking: same numbers
    c = montecarlo(m, 12, seed=6, workers=1)
    assert _fingerprint(a) == _fingerprint(b)
    assert not np.array_equal(a.starts, c.starts)
    assert sum(a.counts.values()) == 12 and set(a.counts) == set(OUTCOMES)
    for i in a.worst:
        assert a.min_distance[i] <= np.sort(a.min_distance)[len(a.worst) - 1]
    sc = a.worst_scenario(0)
    assert np.array_equal(sc.positions, a.starts[a.worst[0]])


def test_starts_keep_the_clearance(get_model):
    m = get_model("diamond")
    res = montecarlo(m, 5, seed=0, workers=1, clearance=0.08)
    sc = m.scenario
    for q in res.starts:
        assert np.all(np.linalg.norm(q, axis=1) <= sc.R - 0.08)
        iu, ju = np.triu_indices(sc.n_agents, 1)
        assert np.linalg.norm(q[iu] - q[ju], axis=1).min() >= 0.08
        assert np.linalg.norm(q[:, None] - sc.obstacles[None], axis=2).min() >= 0.08


@pytest.mark.slow
def test_serial_local_pool_and_dask_agree(get_model, cache_dir):
    from distributed import LocalCluster

    m = get_model("diamond")
    serial = montecarlo(m, 8, seed=2, workers=1, cache=cache_dir)
    pool = montecarlo(m, 8, seed=2, workers=2, cache=cache_dir)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = montecarlo(m, 8, seed=2, workers=None, scheduler=cluster, cache=cache_dir)
    assert _fingerprint(serial) == _fingerprint(pool) == _fingerprint(dask)
    assert "dask" in dask.executor.lower()


def test_bad_arguments(get_model):
    m = get_model("diamond")
    with pytest.raises(ParameterError, match="--runs"):
        montecarlo(m, 0)
    with pytest.raises(ParameterError, match="--seed"):
        montecarlo(m, 3, seed=-1)


@pytest.mark.slow
def test_cli_montecarlo_json(tmp_path, cache_dir):
    import os

    r = subprocess.run([sys.executable, "-m", "navsym.cli", "montecarlo", "diamond", "--runs", "6", "--workers", "1",
                        "--json", "--out", str(tmp_path / "mc")], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "NAVSYM_CACHE_DIR": cache_dir})
    d = json.loads(r.stdout)
    assert r.returncode == (0 if d["converged"] == 6 else 1), r.stderr
    assert d["runs"] == 6
    assert sum(d[k] for k in ("converged", "contact", "stalled", "left_workspace", "failed")) == 6
    assert (tmp_path / "mc" / "hist_min_distance.png").exists()
    assert (tmp_path / "mc" / "worst_1.toml").exists()


@pytest.mark.slow
def test_montecarlo_runs_on_the_sparse_model_like_on_the_dense_one():
    """Above 12 agents build_model returns the sparse model; Monte Carlo accepts it and, for the same
    seed (same starts), reaches the outcomes the dense model reaches."""
    import navsym
    from navsym.sparse import SparseModel

    sc = navsym.formations.ring(14, perturbation=0.05, seed=3)
    sparse = navsym.build_model(sc, backend="interpreted")
    assert isinstance(sparse, SparseModel)
    dense = navsym.build_model(sc, form="dense")
    a = navsym.montecarlo(sparse, 3, seed=5, t_final=5.0, workers=1)
    b = navsym.montecarlo(dense, 3, seed=5, t_final=5.0, workers=1)
    assert np.array_equal(a.starts, b.starts)
    assert a.outcomes == b.outcomes
    assert np.allclose(a.min_distance, b.min_distance, rtol=1e-3, atol=1e-6)
