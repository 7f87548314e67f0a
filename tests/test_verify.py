"""navsym verify and navsym check: the files, the JSON, refusal to clobber."""

from __future__ import annotations

import json

import numpy as np
import pytest

import navsym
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
    md = (out / "report.md").read_text()
    # every figure the Markdown names is embedded in the HTML (markdown-it-py rendering)
    assert html.count("<img") == md.count("![") >= 4 and html.count('src="data:image/png;base64,') == md.count("![")
    for section in ("## 1. Simulation", "## 2. The decrease condition", "## 3. How large must k be?",
                    "## 4. Lemma checks", "## 5. Equilibria other than the formation"):
        assert section in md
    assert "| decision |" in md
    data = json.loads((out / "verify.json").read_text())
    assert data["scenario"] == "triangle"
    assert data["check"]["verdict"] in ("violated", "no violation found") and data["lemmas"]
    assert data["check"]["violated"] == (data["check"]["verdict"] == "violated")
    # no rounding-noise failure: a "fails" row misses its bound by more than the stated tolerance
    for r in data["lemmas"]:
        short = (r["value"] - r["bound"]) if r["kind"] == "maximum" else (r["bound"] - r["value"])
        assert (r["decision"] == "fails") == (short > 1e-12 * max(abs(r["value"]), abs(r["bound"]))
                                             and r["decision"] != "zero at the formation set"), r["claim"]
    # A second run refuses to overwrite the report.
    assert main(["verify", "--out", str(out), "--quick"]) == 2


def test_check_cli_json_and_files(tmp_path, capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    rc = main(["check", "triangle", "--json", "--samples", "128", "--starts", "1", "--epsilon", "0.03",
               "--delta", "0.05", "--seed", "3", "--out", str(tmp_path / "c")])
    data = json.loads(capsys.readouterr().out)
    assert rc == (1 if data["violated"] else 0) and data["evidence"] == "optimised"
    for key in ("holds", "worst_value", "worst_configuration", "k", "region"):
        assert key in data
    assert data["k"] == 2.0 and data["region"] == {"epsilon": 0.03, "delta": 0.05, "gamma_floor": None,
                                                   "box": None, "grad_floor": None, "boundary_clearance": None}
    assert len(data["worst_configuration"]) == 3
    assert (tmp_path / "c" / "check.json").exists() and (tmp_path / "c" / "worst_configuration.png").exists()


def test_check_cli_table_and_bad_input(capsys, cache_dir, monkeypatch, get_model):
    # Diamond at k = 1 violates (tests/test_check.py shows it against an independent reference):
    # check says so and exits 1, like a linter.
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    assert main(["check", "diamond", "--k", "1", "--samples", "256", "--starts", "2"]) == 1
    text = capsys.readouterr().out
    assert "S(q) > 0 VIOLATED" in text and "no violation" not in text
    assert "per agent" in text
    assert main(["check", "diamond", "--k", "1", "--samples", "256", "--starts", "2", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    m = get_model("diamond").with_k(1.0)
    assert m.S(np.array(data["worst_configuration"])) == pytest.approx(data["worst_value"], rel=1e-10)
    assert data["worst_value"] < 0 and data["verdict"] == "violated"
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


THREE_D = """
name = "triangle3d"
dim = 3
R = 1.0
d = 0.2
k = 2.0
K = 1.0
obstacles = [[0.0, 0.0, 0.3]]

[[agents]]
name = "1"
position = [0.128, 0.287, 0.1]

[[agents]]
name = "2"
position = [0.279, -0.305, -0.1]

[[agents]]
name = "3"
position = [-0.384, -0.313, 0.05]

[[edges]]
from = "1"
to = "2"
offset = [0.2, 0.3, 0.1]

[[edges]]
from = "1"
to = "3"
offset = [-0.2, 0.3, -0.1]
"""


@pytest.mark.slow
def test_verify_on_a_3d_scenario_writes_the_whole_report(tmp_path, capsys, cache_dir, monkeypatch, get_model):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    path = tmp_path / "tri3d.toml"
    path.write_text(THREE_D)
    out = tmp_path / "v3"
    assert main(["verify", str(path), "--out", str(out), "--quick", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for f in REPORT_FILES:
        assert (out / f).exists() and (out / f).stat().st_size > 0, f
    md = (out / "report.md").read_text()
    assert "R^3" in md and "## 3. How large must k be?" in md and str(tmp_path) not in md  # no machine paths
    # The report's numbers are the data's: the check's worst S and the empirical k.
    assert f"{data['check']['worst_value']:.4g}" in md
    assert f"{data['kbound']['empirical_k']:.4g}" in md
    # and the data's worst case is the model's S at that configuration (3-D model, independent call)
    m = get_model(navsym.load_scenario(path)).with_k(data["check"]["k"])
    assert m.S(np.array(data["check"]["worst_configuration"])) == pytest.approx(data["check"]["worst_value"],
                                                                                 rel=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["triangle", "diamond", "triangle_complete"])
def test_kbound_and_verify_never_contradict_each_other(name, tmp_path, capsys, cache_dir, monkeypatch, get_model):
    # Same region and budget: verify's empirical k is kbound's, and no configuration either found
    # violates at the other's empirical k (S recomputed by the model at every trail configuration).
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    common = ["--samples", "512", "--starts", "2"]  # what --quick uses
    main(["kbound", name, "--json", "--epsilons", "none", "--bisection", "2", *common])
    kb = json.loads(capsys.readouterr().out)
    assert main(["verify", name, "--out", str(tmp_path / "v"), "--json", "--quick", *common]) == 0
    vf = json.loads(capsys.readouterr().out)
    trails = kb["empirical"]["trail"] + vf["kbound"]["empirical"]["trail"]
    m = get_model(name)
    for k_emp in (kb["empirical_k"], vf["kbound"]["empirical_k"]):
        if k_emp is None:
            continue
        mk = m.with_k(k_emp)
        for t in trails:
            assert mk.S(np.array(t["configuration"])) >= -1e-9 * abs(t["worst_S"]), (k_emp, t["k"])
