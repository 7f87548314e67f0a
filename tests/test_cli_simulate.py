"""``navsym simulate``: output files, the summary, refusing to clobber."""

from __future__ import annotations

import json

import pytest

from navsym import Trajectory
from navsym.cli import main


@pytest.fixture(scope="module")
def _own_cache(tmp_path_factory):
    # A private cache: tests/test_cli_show.py expects the shared cache not to hold the triangle
    # model yet ("compiled" in its output), and xdist may run this module at the same time.
    return str(tmp_path_factory.mktemp("cli-simulate-cache"))


@pytest.fixture(autouse=True)
def _cache(_own_cache, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", _own_cache)


def test_simulate_writes_outputs_and_refuses_to_clobber(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "triangle", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    for stem in ("trajectories", "distances", "phi", "S"):
        assert {f"{stem}.png", f"{stem}.svg"} <= names
    assert {"trajectory.npz", "trajectory.csv", "summary.txt", "summary.json"} <= names
    tr = Trajectory.load(out / "trajectory.npz")
    assert tr.stop_reason == "converged" and tr.scenario.name == "triangle"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stop_reason"] == "converged" and summary["phi_monotone"] is False
    assert "stop reason: converged" in (out / "summary.txt").read_text()
    assert "stop reason: converged" in capsys.readouterr().out
    before = (out / "summary.txt").read_bytes(), (out / "trajectory.npz").stat().st_mtime_ns
    assert main(["simulate", "triangle", "--out", str(out), "--k", "1.2"]) == 2
    assert "already holds" in capsys.readouterr().err
    assert ((out / "summary.txt").read_bytes(), (out / "trajectory.npz").stat().st_mtime_ns) == before
    assert main(["simulate", "triangle", "--out", str(out), "--k", "1.2", "--force"]) == 0
    assert Trajectory.load(out / "trajectory.npz").scenario.k == 1.2


def test_simulate_rk4_json(capsys):
    assert main(["simulate", "triangle", "--rk4", "--dt", "0.05", "--t-final", "1", "--json", "--no-stop"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["method"] == "rk4" and s["stop_reason"] == "time_limit" and s["n_steps"] == 20


def test_simulate_bad_input(capsys):
    assert main(["simulate", "triangle", "--dt", "0.1"]) == 2
    assert "--dt needs --rk4" in capsys.readouterr().err
    assert main(["simulate", "no_such_scenario"]) == 2


@pytest.mark.parametrize("argv, match", [
    (["--rk4", "--dt", "0"], "dt must be a positive"),
    (["--rk4", "--dt", "-0.01"], "dt must be a positive"),
    (["--rk4", "--dt", "100"], "zero RK4 steps"),
    (["--rtol", "0"], "rtol"), (["--rtol", "-1"], "rtol"),
    (["--contact-tol", "-1"], "contact_tol"), (["--t-final", "inf"], "--t-final"),
    (["--rk4", "--dt", "1e-9", "--t-final", "1e3"], "more than max_steps"),
    (["--max-steps", "0"], "--max-steps"), (["--max-steps", "1e12"], "--max-steps: 1e+12 needs ~"),
])
def test_out_of_range_options_exit_2_and_write_nothing(tmp_path, capsys, argv, match):
    out = tmp_path / "never"
    assert main(["simulate", "triangle", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert not out.exists()  # validated before the output directory is created


def test_failed_run_leaves_no_empty_out_dir(tmp_path, capsys):
    # The start is within contact_tol of a contact: only simulate() can tell; the dir it
    # created for the outputs is removed again.
    out = tmp_path / "never"
    assert main(["simulate", "triangle", "--out", str(out), "--contact-tol", "10"]) == 2
    assert "contact tolerance" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_animate_without_ffmpeg_says_so(tmp_path, capsys, monkeypatch):
    import navsym.commands.simulate as cmd

    monkeypatch.setattr(cmd.shutil, "which", lambda name: None)
    out = tmp_path / "run"
    assert main(["simulate", "triangle", "--out", str(out), "--animate", "--t-final", "2"]) == 0
    text = capsys.readouterr().out
    assert (out / "animation.gif").exists() and not (out / "animation.mp4").exists()
    assert "animation.mp4 not written: ffmpeg is not on PATH" in text
