"""Falsification: a constructed computable contact is found and reproduced; a holding case is not falsified."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import navsym
from navsym.errors import ParameterError
from navsym.falsify import SearchSpace, falsify


def headon(k: float = 1.2, dy: float = 0.05) -> navsym.Scenario:
    """Two agents on a line that must swap sides (offset 0.1 < d).

    Exactly head-on (dy = 0) the mirror symmetry y -> -y keeps both on the x axis, so they must
    meet; near contact the repulsion ~ r^(2/k - 1) vanishes for k < 2 while the attraction stays
    ~ 2 ||e|| > 0, so they touch.  The start has a lateral offset dy and passes.
    """
    return navsym.Scenario(positions=[[-0.3, dy], [0.3, 0.0]], edges=[(0, 1, (0.1, 0.0))], R=1.0, d=0.2, k=k,
                           name="headon")


@pytest.mark.slow
def test_exact_headon_start_makes_contact(get_model):
    m = get_model(headon())
    tr = navsym.simulate(m, [[-0.3, 0.0], [0.3, 0.0]])
    assert tr.stop_reason == "contact"
    assert np.abs(tr.positions[:, :, 1]).max() == 0.0  # the symmetry keeps both on the line
    # ... while the scenario's own start passes without contact
    assert navsym.simulate(m).stop_reason == "converged"


def test_headon_contact_is_falsified_and_reproduced(get_model):
    sc = headon()
    m = get_model(sc)
    res = falsify(m, "collision", SearchSpace(sc, around=0.06), budget=60, seed=3)
    assert res.falsified and res.robustness < 0
    assert res.runs <= 60
    assert res.trajectory.stop_reason == "contact"
    # The written scenario reproduces the contact with a fresh simulation.
    again = navsym.Scenario.from_toml(res.scenario.to_toml())
    assert np.array_equal(again.positions, res.start)
    tr = navsym.simulate(navsym.build_model(again, backend="interpreted"))
    assert tr.stop_reason == "contact"
    # Thin finding: nearby starts are reported (how many still violate, how close they come).
    assert res.neighbourhood and all(nb["samples"] > 0 for nb in res.neighbourhood)
    d = res.to_dict()
    assert d["falsified"] is True and len(d["start"]) == 2 and len(d["start"][0]) == 2


def test_holding_property_is_not_falsified(get_model):
    # Starts near the triangle's start, clearance 0.05: every run tried keeps far from the boundary.
    sc = navsym.load_scenario("triangle")
    m = get_model(sc)
    res = falsify(m, "workspace", SearchSpace(sc, around=0.02), budget=15, seed=0, local_starts=1)
    assert not res.falsified
    assert res.robustness > 0.3
    assert res.verdict == "not falsified within the budget"
    assert "verified" not in res.summary_text().lower()
    assert 1 <= res.runs <= 15


def test_k_range_is_searched(get_model):
    sc = headon(k=1.5, dy=0.0)
    m = get_model(sc)
    space = SearchSpace(sc, around=0.01, k_range=(1.0, 1.5))
    res = falsify(m, "collision", space, budget=20, seed=0, neighbourhood=())
    assert res.falsified and 1.0 <= res.k <= 1.5
    assert res.scenario.k == res.k


def test_bad_arguments():
    sc = headon()
    m = navsym.build_model(sc, backend="interpreted")
    with pytest.raises(ParameterError, match="budget"):
        falsify(m, "collision", budget=0)
    with pytest.raises(ParameterError, match="unknown property"):
        falsify(m, "nothing")
    with pytest.raises(ParameterError, match="k-range"):
        SearchSpace(sc, k_range=(2.0, 1.0))
    with pytest.raises(ParameterError, match="around"):
        SearchSpace(sc, around=-1.0)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "navsym.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_cli_falsify_writes_a_reproducible_start(tmp_path, cache_dir, monkeypatch):
    f = tmp_path / "headon.toml"
    f.write_text(headon().to_toml())
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    r = _cli("falsify", str(f), "--property", "collision", "--around", "0.06", "--budget", "60", "--seed", "3",
             "--workers", "1", "--out", str(tmp_path / "out"), "--no-animation", "--json", cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    d = json.loads(r.stdout)
    for key in ("falsified", "robustness", "start", "k", "runs", "seconds", "scenario_file"):
        assert key in d
    assert d["falsified"] is True
    r2 = _cli("simulate", d["scenario_file"], "--json", cwd=tmp_path)
    assert json.loads(r2.stdout)["stop_reason"] == "contact"
    assert (tmp_path / "out" / "run_trajectories.png").exists()


def test_cli_bad_budget_is_one_line(tmp_path):
    r = _cli("falsify", "triangle", "--property", "collision", "--budget", "0", "--out", str(tmp_path / "o"),
             cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--budget" in r.stderr
    assert not (tmp_path / "o").exists()
