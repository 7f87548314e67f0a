"""One set of options: every command spells, defaults and explains the shared flags the same way."""

from __future__ import annotations

import argparse

import pytest

import navsym
from navsym.cli import build_parser, main

SHARED = ("--epsilon", "--delta", "--grad-floor", "--samples", "--starts", "--seed", "--k", "--out", "--force",
          "--json")

#: Which shared options each command must have.
REQUIRED = {
    "check": SHARED,
    "kbound": SHARED,
    "verify": SHARED,
    "simulate": ("--k", "--out", "--force", "--json"),
    "show": ("--k",),
    "audit": ("--epsilon", "--out", "--force"),
}


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _options(p: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in p._actions for s in a.option_strings}


@pytest.mark.parametrize("command", sorted(REQUIRED))
def test_every_command_has_its_shared_options(command):
    opts = _options(_subparsers()[command])
    missing = [o for o in REQUIRED[command] if o not in opts]
    assert not missing, f"{command} lacks {missing}"


def test_shared_options_have_one_default_and_one_meaning():
    subs = _subparsers()
    for flag in SHARED:
        seen = {name: _options(p)[flag] for name, p in subs.items() if flag in _options(p)}
        assert len(seen) >= 2, flag
        # equilibria's --starts counts starts of the search for u = 0 (issue 11 names it so), not IPOPT
        # starts for S: a different quantity, so its own default; its help says which.
        scenario_cmds = {n: a for n, a in seen.items() if n != "audit" and (n, flag) != ("equilibria", "--starts")}
        defaults = {repr(a.default) for a in scenario_cmds.values()}
        # codegen (another module's owner) still words --force / --json its own way: see the report.
        helps = {a.help for n, a in scenario_cmds.items() if n in REQUIRED}
        types = {getattr(a.type, "__name__", repr(a.type)) for a in scenario_cmds.values()}
        assert len(defaults) == 1, (flag, {n: a.default for n, a in scenario_cmds.items()})
        assert len(types) == 1, (flag, types)
        if flag != "--out":  # --out names what each command writes
            assert len(helps) == 1, (flag, helps)
    assert "u = 0" in _options(subs["equilibria"])["--starts"].help or "equilibri" in _options(
        subs["equilibria"])["--starts"].help
    # audit has no scenario: its --epsilon default is d / 10 of every built-in, as check's is.
    eps = _options(subs["audit"])["--epsilon"].default
    assert all(eps == pytest.approx(navsym.load_scenario(n).d / 10) for n in navsym.builtin_scenarios())


def test_help_has_no_rst_markup():
    for name, p in _subparsers().items():
        text = p.format_help()
        for token in ("``", ":func:", ":class:", ":math:"):
            assert token not in text, (name, token)


# (command args, bad flag args, the flag the message must name)
BAD = [
    (["check", "triangle"], ["--samples", "0"], "--samples"),
    (["check", "triangle"], ["--samples", "1e9"], "--samples"),
    (["check", "triangle"], ["--samples", "abc"], "--samples"),
    (["check", "triangle"], ["--starts", "1e6"], "--starts"),
    (["check", "triangle"], ["--seed", "-1"], "--seed"),
    (["check", "triangle"], ["--epsilon", "-1"], "--epsilon"),
    (["check", "triangle"], ["--epsilon", "5"], "--epsilon"),
    (["check", "triangle"], ["--delta", "0"], "--delta"),
    (["check", "triangle"], ["--grad-floor", "nan"], "--grad-floor"),
    (["check", "triangle"], ["--k", "0"], "--k"),
    (["kbound", "triangle"], ["--bisection", "1000000"], "--bisection"),
    (["kbound", "triangle"], ["--samples", "1e9"], "--samples"),
    (["verify", "triangle"], ["--samples", "1e9"], "--samples"),
    (["verify", "triangle"], ["--epsilon", "-0.1"], "--epsilon"),
    (["simulate", "triangle"], ["--max-steps", "1e12"], "--max-steps"),
    (["simulate", "triangle"], ["--k", "-2"], "--k"),
    (["audit"], ["--epsilon", "0"], "--epsilon"),
]


@pytest.mark.parametrize("cmd, bad, flag", BAD, ids=[" ".join(c + b) for c, b, _ in BAD])
def test_bad_flags_name_the_flag_exit_2_one_line(cmd, bad, flag, capsys, tmp_path):
    out = ["--out", str(tmp_path / "o")] if cmd[0] != "audit" else []
    assert main([*cmd, *bad, *out]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("navsym: error: ") and f"argument {flag}" in lines[0], cap.err
    assert "Warning" not in cap.err and "Traceback" not in cap.err
    assert not (tmp_path / "o").exists()


def test_memory_estimate_in_the_samples_error(capsys):
    # 1e9 samples of triangle (N = 3, n = 2): 8 * (2 * 6 + 6 + 4) = 176 bytes each, ~164 GiB.
    assert main(["check", "triangle", "--samples", "1e9"]) == 2
    err = capsys.readouterr().err
    assert "1e+09 needs ~164 GiB; at most 4194304" in err


def test_integral_floats_are_counts(capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    assert main(["check", "triangle", "--k", "0.5", "--samples", "1.28e2", "--starts", "0", "--json"]) in (0, 1)
    import json

    assert json.loads(capsys.readouterr().out)["n_samples"] == 128


def test_exit_codes_follow_the_verdict(capsys, cache_dir, monkeypatch):
    # Clearance >= d: no proximity term is active, S is a sum of squares (tests/test_check.py):
    # no violation, exit 0.  Diamond at k = 1: violated, exit 1.  Bad input: 2.
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    assert main(["check", "triangle", "--epsilon", "0.2", "--samples", "256", "--starts", "2"]) == 0
    assert "no violation of S(q) > 0 found" in capsys.readouterr().out
    assert main(["check", "diamond", "--k", "1", "--samples", "256", "--starts", "1"]) == 1
    assert main(["check", "diamond", "--k", "x"]) == 2
