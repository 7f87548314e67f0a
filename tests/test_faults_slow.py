"""Fault suite (issue 23), the expensive part (marked slow; CI runs it): real processes stopped by
SIGINT / SIGTERM at random points, killed parents, races of real writers, full disks under the long
commands.  The random points come from fixed seeds (the same points on every run); NAVSYM_FAULT_REPEAT
(default 2) sets how many points per command and signal."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.test_faults import PAIR_CERTIFY, PAIR_TOML, ROOT, run_on_small_disk

pytestmark = pytest.mark.slow

REPEAT = int(os.environ.get("NAVSYM_FAULT_REPEAT", "2"))
#: Seconds a stopped command may take to exit after the signal (about a second on an idle machine;
#: generous here because the machine is shared and loaded).
STOP_SECONDS = 15.0

COMMANDS = {
    # name: (argv (OUT = the output directory), the file that proves a complete result)
    "simulate": (["simulate", "triangle", "--t-final", "60", "--out", "OUT"], "summary.json"),
    "verify": (["verify", "triangle", "--quick", "--out", "OUT"], "verify.json"),
    "montecarlo": (["montecarlo", "triangle", "--runs", "24", "--workers", "2", "--out", "OUT"], "montecarlo.json"),
    "certify": (["certify", "triangle", "--k", "40", "--time-limit", "40", "--workers", "2", "--out", "OUT"],
                "certify.json"),
    "certify-find-k": (["certify", "triangle", "--find-k", "--time-limit", "60", "--workers", "1", "--out", "OUT"],
                       "certify.json"),
}


def _popen(argv, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "navsym", *argv], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


@pytest.mark.parametrize("rep", range(REPEAT))
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_signal_at_a_random_point_stops_promptly_and_never_reports_success(command, sig, rep, tmp_path):
    argv, done = COMMANDS[command]
    out = tmp_path / "out"
    argv = [str(out) if a == "OUT" else a for a in argv]
    delay = float(np.random.default_rng([rep, int(sig), len(command)]).uniform(0.5, 8.0))
    p = _popen(argv, tmp_path)
    time.sleep(delay)
    p.send_signal(sig)
    t0 = time.time()
    try:
        code = p.wait(timeout=STOP_SECONDS + 60)
    finally:
        if p.poll() is None:
            p.kill()
    took = time.time() - t0
    err = p.stderr.read()
    assert "Traceback" not in err, err
    left = sorted(os.listdir(tmp_path))
    assert not [n for n in left if n.startswith(".")], f"staging left behind: {left}"
    if code == 0:  # finished before the signal arrived: a complete result, nothing else
        assert (out / done).is_file(), left
        return
    assert took < STOP_SECONDS, f"{command} took {took:.1f} s to stop after {sig!r} at {delay:.1f} s"
    if code == -sig:  # arrived while Python was still importing navsym: the system default, nothing begun
        assert left == [] and err == "", (left, err)
        return
    if command.startswith("certify"):
        # the documented answer: undecided (exit 3) and no certificate; or stopped before it began
        assert code in (3, 128 + sig), (code, err)
        if code == 3:
            data = json.loads((out / "certify.json").read_text())
            assert data["verdict"] == "undecided" and not (out / "certificate.npz").exists()
            return
    else:
        assert code == 128 + sig, (code, err)
    last = err.strip().splitlines()[-1]
    assert last.startswith("navsym: interrupted"), err
    assert left == [], left  # no result written


def test_pool_workers_of_a_killed_command_exit(tmp_path):
    p = _popen(["montecarlo", "triangle", "--runs", "400", "--workers", "2", "--out", str(tmp_path / "o")], tmp_path)
    children: set[int] = set()
    deadline = time.time() + 120
    while time.time() < deadline and len(children) < 2:
        time.sleep(0.5)
        children = _children(p.pid)
    assert len(children) >= 2, "no pool workers started"
    p.kill()  # SIGKILL: no handler of the parent runs
    p.wait(timeout=30)
    deadline = time.time() + 20
    alive = children
    while alive and time.time() < deadline:
        time.sleep(0.2)
        alive = {c for c in children if _alive(c)}
    assert not alive, f"workers {alive} outlived their parent"


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    try:
        for t in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{t}/children") as f:
                out |= {int(x) for x in f.read().split()}
    except OSError:
        pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_two_certify_runs_into_one_new_directory_exactly_one_wins(tmp_path):
    sc = tmp_path / "pair.toml"
    sc.write_text(PAIR_TOML)
    out = tmp_path / "c"
    procs = [_popen(["certify", str(sc), "--k", k, "--out", str(out), *PAIR_CERTIFY], tmp_path)
             for k in ("600", "700")]
    res = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    assert sorted(c for c, _ in res) == [0, 2], res
    loser = next(e for c, e in res if c == 2)
    assert loser.strip().count("\n") == 0 and ("appeared while" in loser or "already holds" in loser
                                                or "being written" in loser), loser
    data = json.loads((out / "certify.json").read_text())
    assert data["verdict"] == "certified" and sorted(os.listdir(out)) == ["certificate.npz", "certify.json"]
    assert sorted(os.listdir(tmp_path)) == ["c", "pair.toml"]


@pytest.mark.parametrize("mode", ["full", "ro"])
@pytest.mark.parametrize("command", ["certify", "simulate", "codegen"])
def test_long_commands_on_a_full_or_read_only_disk_leave_nothing(command, mode, tmp_path):
    sc = tmp_path / "pair.toml"
    sc.write_text(PAIR_TOML)
    out = str(tmp_path / "mnt" / "o")
    argv = {"certify": ["certify", str(sc), "--out", out, *PAIR_CERTIFY],
            "simulate": ["simulate", "triangle", "--out", out],
            "codegen": ["codegen", "triangle", "--out", out]}[command]
    rc, err, left = run_on_small_disk(tmp_path, argv, mode)
    assert rc in (1, 2), (rc, err)
    assert err.strip().count("\n") == 0 and "Traceback" not in err, err
    assert sorted(left) == (["fill", "keep"] if mode == "full" else ["keep"]), left


def test_a_certify_rerun_after_a_full_disk_is_not_refused(tmp_path):
    """The issue's reproducer: a full disk left certificate.npz beside a 0-byte certify.json, and the
    rerun refused; now nothing is left, so the rerun on a disk with room succeeds."""
    sc = tmp_path / "pair.toml"
    sc.write_text(PAIR_TOML)
    out = tmp_path / "mnt" / "o"
    rc, err, left = run_on_small_disk(tmp_path, ["certify", str(sc), "--out", str(out), *PAIR_CERTIFY], "full")
    assert rc == 1 and sorted(left) == ["fill", "keep"], (rc, err, left)
    r = subprocess.run([sys.executable, "-m", "navsym", "certify", str(sc), "--out", str(out), *PAIR_CERTIFY],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=300)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(out)) == ["certificate.npz", "certify.json"]
    assert Path(out / "certify.json").stat().st_size > 0
