"""`navsym show`: the summary a user sees first."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np

import navsym
from navsym.cli import main


def test_show_triangle_prints_the_summary(capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    assert main(["show", "triangle"]) == 0
    out = capsys.readouterr().out
    sc = navsym.load_scenario("triangle")
    m = navsym.build_model(sc, cache=cache_dir)
    q = sc.positions
    assert "scenario triangle" in out and "N = 3" in out and "compiled" in out
    assert f"phi = {m.phi(q):.10g}" in out
    assert f"|grad phi| = {np.linalg.norm(m.grad_phi(q)):.10g}" in out
    # degrees and the decentralization map, one row per agent
    for i, name in enumerate(sc.agent_names):
        row = next(line for line in out.splitlines() if re.match(rf"\W*{name}\s*│", line))
        assert f"│ {sc.degrees[i]} " in row and "ok" in row
    assert "1 -> 2" in out and "1 -> 3" in out


def test_show_k_override_and_toml(capsys):
    assert main(["show", "triangle", "--k", "1.5", "--toml"]) == 0
    text = capsys.readouterr().out
    assert navsym.Scenario.from_toml(text) == navsym.load_scenario("triangle").replace(k=1.5)


def test_bad_arguments_one_line_exit_2():
    for args in (["show"], ["show", "triangle", "--k", "abc"], ["nonsense"],
                 ["show", "triangle", "--k", "-1"]):
        out = subprocess.run([sys.executable, "-m", "navsym.cli", *args], capture_output=True, text=True)
        assert out.returncode == 2, args
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr, out.stderr
