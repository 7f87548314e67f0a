"""navsym verify and navsym check: the files, the JSON, refusal to clobber."""

from __future__ import annotations

import json

import pytest

from navsym.cli import main
from navsym.report import REPORT_FILES


def test_verify_writes_every_report_file(tmp_path, capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    out = tmp_path / "v"
    assert main(["verify", "--out", str(out), "--quick"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    printed = lines[-1]
    assert printed.endswith("report.html")
    # The summary is one line (never wrapped by the console), no dangling separator.
    summary = lines[-2]
    assert summary.startswith("triangle: simulation ") and summary.endswith(" s") and len(lines) == 2
    for piece in ("phi monotone", "S > 0", "k: paper", "lemma checks holding"):
        assert summary.count(piece) == 1
    for f in REPORT_FILES:
        assert (out / f).exists() and (out / f).stat().st_size > 0, f
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "<img" in html  # figures embedded
    assert html.count("<img") == sum(f.endswith(".png") for f in REPORT_FILES)
    md = (out / "report.md").read_text()
    for section in ("## 1. Simulation", "## 2. The decrease condition", "## 3. How large must k be?",
                    "## 4. Lemma checks"):
        assert section in md
    data = json.loads((out / "verify.json").read_text())
    assert data["scenario"] == "triangle"
    assert isinstance(data["check"]["holds"], bool) and data["lemmas"]
    # A second run refuses to overwrite the report.
    assert main(["verify", "--out", str(out), "--quick"]) == 2


def test_check_cli_json_and_files(tmp_path, capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    rc = main(["check", "triangle", "--json", "--samples", "128", "--starts", "1", "--epsilon", "0.03",
               "--delta", "0.05", "--seed", "3", "--out", str(tmp_path / "c")])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("holds", "worst_value", "worst_configuration", "k", "region"):
        assert key in data
    assert data["k"] == 2.0 and data["region"] == {"epsilon": 0.03, "delta": 0.05, "gamma_floor": None,
                                                   "box": None, "grad_floor": None, "boundary_clearance": None}
    assert len(data["worst_configuration"]) == 3
    assert (tmp_path / "c" / "check.json").exists() and (tmp_path / "c" / "worst_configuration.png").exists()


def test_check_cli_table_and_bad_input(capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    assert main(["check", "diamond", "--k", "1", "--samples", "256", "--starts", "2"]) == 0
    text = capsys.readouterr().out
    assert "VIOLATED" in text or "HOLDS" in text
    assert "per agent" in text
    assert main(["check", "triangle", "--epsilon", "-1"]) == 2
    assert "epsilon" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["check", "nosuch"], ["kbound", "nosuch"], ["verify", "nosuch"]])
def test_unknown_scenario_exits_2(argv, capsys):
    assert main(argv) == 2


@pytest.mark.parametrize("argv", [
    ["check", "triangle", "--samples", "0"], ["check", "triangle", "--samples", "-5"],
    ["check", "triangle", "--epsilon", "5"], ["check", "triangle", "--seed", "-1"],
    ["check", "triangle", "--starts", "-2"], ["verify", "triangle", "--samples", "0"],
    ["verify", "triangle", "--seed", "-1"],
])
def test_bad_arguments_exit_2_with_exactly_one_line(argv, capsys, tmp_path):
    # No traceback, no stray empty line from a progress bar, nothing written.
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("navsym: error: ") and captured.err.count("\n") == 1
    assert captured.out == ""
    assert not (tmp_path / "o").exists()


def test_check_api_refuses_out_of_range_arguments(get_model):
    from navsym import ParameterError
    from navsym.check import check_condition
    from navsym.region import Region

    m = get_model("triangle")
    for kw in ({"samples": 0}, {"seed": -1}, {"n_starts": -1}, {"k": 0.0}, {"k": float("nan")},
               {"continuation": (0.5, -1.0)}, {"rtol": -1.0}):
        with pytest.raises(ParameterError):
            check_condition(m, Region(epsilon=0.02), **kw)
    with pytest.raises(ParameterError, match="leaves no room"):
        check_condition(m, Region(epsilon=5.0))
