"""Serial, a local process pool and a Dask LocalCluster give the same verdict and witness."""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify import certify
from navsym.executor import ProcessExecutor, SerialExecutor, get_executor

REGION = Region(epsilon=0.02, boundary_clearance=0.2)
PAIR = {
    "name": "pair", "dim": 2, "R": 1.0, "d": 0.2, "k": 600.0, "K": 1.0, "obstacles": [], "notes": "",
    "agents": [{"name": "1", "position": [0.0, 0.0]}, {"name": "2", "position": [0.5, 0.0]}],
    "edges": [{"from": "1", "to": "2", "offset": [0.3, 0.0]}],
}


def _runs(ex):
    tri = certify(navsym.load_scenario("triangle"), REGION, k=2, witness_samples=0, executor=ex,
                  max_boxes=400000)
    pair = certify(navsym.Scenario.from_dict(PAIR), REGION, k=600, executor=ex)
    return tri, pair


@pytest.mark.slow
def test_same_verdict_and_witness_on_every_executor():
    distributed = pytest.importorskip("distributed")
    results = {}
    results["serial"] = _runs(SerialExecutor())
    with ProcessExecutor(2) as ex:
        results["processes"] = _runs(ex)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with get_executor(scheduler=cluster) as ex:
            assert ex.kind == "dask"
            results["dask"] = _runs(ex)
    ref_tri, ref_pair = results["serial"]
    assert ref_tri.verdict == "refuted" and ref_pair.verdict == "certified"
    for name, (tri, pair) in results.items():
        assert tri.verdict == ref_tri.verdict, name
        assert tri.boxes == ref_tri.boxes, name
        assert np.array_equal(np.asarray(tri.witness["configuration"]),
                              np.asarray(ref_tri.witness["configuration"])), name
        assert tri.witness["S_upper"] == ref_tri.witness["S_upper"], name
        assert pair.verdict == "certified" and pair.leaves == ref_pair.leaves, name
        assert pair.rule_counts == ref_pair.rule_counts, name
