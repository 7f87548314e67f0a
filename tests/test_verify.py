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
    printed = capsys.readouterr().out.strip().splitlines()[-1]
    assert printed.endswith("report.html")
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
                                                   "box": None, "grad_floor": None}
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
