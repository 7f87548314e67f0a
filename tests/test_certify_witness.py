"""The optimised witness search of ``certify`` (navsym's worst-case search proposes, the interval
walk and arb prove): near the threshold k it refutes where sampling alone does not."""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify import certify
from navsym.errors import ParameterError
from navsym.model import symbolic_functions

REGION = Region(epsilon=0.02, boundary_clearance=0.2)


def test_optimised_witness_refutes_near_the_threshold_and_arb_confirms():
    tc = navsym.load_scenario("triangle_complete")
    k = 28.0
    sampled = certify(tc, REGION, k=k, max_boxes=1)
    assert sampled.verdict == "undecided"  # 4096 samples and one box do not find a violation
    r = certify(tc, REGION, k=k, max_boxes=1, witness_search="optimise")
    assert r.verdict == "refuted" and r.witness is not None
    q = np.asarray(r.witness["configuration"])
    # independent references: the model's S (CasADi point evaluation) and the arb evaluator
    S = float(symbolic_functions(tc)["S"](q.reshape(-1), [k, tc.K]))
    assert S < 0 and r.witness["S_upper"] < 0
    assert r.witness["arb"]["ok"] is True and r.witness["arb"]["S_upper"] < 0
    d = [np.linalg.norm(q[i] - q[j]) for i in range(3) for j in range(i)]
    assert min(d) >= 0.02 and np.linalg.norm(q, axis=1).max() <= tc.R - 0.2


def test_witness_search_option_is_checked():
    with pytest.raises(ParameterError, match="witness_search"):
        certify(navsym.load_scenario("triangle_complete"), REGION, k=50.0, witness_search="dense")


def test_a_dead_worker_is_one_line_not_a_traceback(monkeypatch, capsys):
    """A worker killed by the system (out of memory) ends the command with one line, exit 1."""
    from concurrent.futures.process import BrokenProcessPool

    from navsym import cli

    def boom(args):
        raise BrokenProcessPool("A process in the process pool was terminated abruptly")

    parser = cli.build_parser()
    args = parser.parse_args(["check", "triangle"])
    monkeypatch.setattr(args, "func", boom)
    assert cli._dispatch(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "worker process died" in err[0] and "--workers" in err[0]
