"""``navsym audit``: the report in every format, the proofs_check hook, refusal to clobber."""

from __future__ import annotations

import json
import sys

import pytest

from navsym.cli import main
from navsym.commands import audit


@pytest.fixture(autouse=True)
def _no_closed_loop(request, monkeypatch):
    # the closed-loop evidence (simulations, IPOPT) is exercised once, in test_closed_loop_rows
    if "closed_loop" not in request.node.name and "json_report" not in request.fixturenames:
        monkeypatch.setattr(audit, "load_closed_loop", lambda: None)


@pytest.fixture(scope="module")
def json_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("audit") / "audit.json"
    assert main(["audit", "--format", "json", "--out", str(out)]) == 0
    return json.loads(out.read_text())


def test_every_record_states_its_strength(json_report):
    strengths = {"proof", "refutation with witness", "refutation with witness; correction proved", "evidence",
                 "undecided"}
    for r in json_report:
        assert r["strength"] in strengths, r["claim"]
        if r["verdict"] == "unclear":
            assert r["strength"] == "undecided" and r["counterexample"] is None
        if r["strength"] == "undecided":
            assert r["verdict"] == "unclear"


def test_strongest_forms_in_the_report(json_report):
    by = {r["claim"]: r for r in json_report}
    fam = by["Proposition IV.3 in the paper's triangle, no clearance: no k works"]
    assert fam["verdict"] == "false" and fam["strength"] == "refutation with witness"
    assert {w["k"] for w in fam["counterexample"]["witnesses"]} >= {"1.2", "2"}
    col = by["collision avoidance at the paper's k in the paper's triangle"]
    assert col["verdict"] == "false" and col["strength"] == "refutation with witness"
    assert all(v < 1 for v in col["counterexample"]["sup V/X"].values())
    eq = by["convergence: S = 0 contains equilibria other than the formation (k > 2)"]
    assert eq["verdict"] == "false" and eq["strength"] == "refutation with witness"
    for claim in ("beta's product over all i, j includes i = j", "the offsets c_ij must be consistent",
                  "(8) over the neighbour set vs stored edges, and (11)", "the workspace term beta_i0",
                  "the sign of V-dot", "Figure 2's caption", "u_i = -K d phi_i / d a_i",
                  "index notation: gamma_il, c_il and the obstacle index"):
        assert by[claim]["verdict"] == "holds_with_correction", claim
    # closed loop (evidence): the invariant-line start collides at the paper's k; equilibria besides the formation
    ca = by["collision avoidance in closed-loop runs at the scenario's k"]
    assert ca["verdict"] == "false" and ca["strength"] == "evidence"
    assert ca["counterexample"]["scenario"] == "triangle_k1.2" and ca["counterexample"]["contact"]["confirmed"]
    conv = by["convergence: what S = 0 contains (LaSalle)"]
    assert conv["verdict"] == "false" and conv["counterexample"]["scenario"] == "diamond"
    assert "refuted for diamond" in conv["correct"] and "proved in arb" in conv["correct"]
    assert "consistent with almost global" not in conv["correct"]


def test_json_records(json_report):
    assert len(json_report) >= 30
    for r in json_report:
        assert {"claim", "equation", "verdict", "paper", "correct", "counterexample"} <= set(r)
        assert r["verdict"] in ("holds", "holds_with_correction", "false", "unclear")
    by = {r["claim"]: r for r in json_report}
    assert by["Lemma IV.2: the bound (18)"]["verdict"] == "false"
    assert by["Lemma IV.1 for n_i >= 2"]["verdict"] == "false"
    assert by["the bound (23) and Proposition IV.3"]["counterexample"]["S"] < 0
    assert by["corrected sufficient condition on k"]["verdict"] == "holds"


def test_markdown_table_and_bound(capsys, monkeypatch):
    monkeypatch.setattr(audit, "load_evidence", lambda names: None)
    assert main(["audit"]) == 0
    text = capsys.readouterr().out
    assert "| # | equation | claim | verdict | strength |" in text
    assert "**false**" in text and "Corrected sufficient condition on k" in text
    assert "| triangle |" in text and "| diamond |" in text


def test_html(tmp_path, monkeypatch):
    monkeypatch.setattr(audit, "load_evidence", lambda names: [])
    out = tmp_path / "a.html"
    assert main(["audit", "--format", "html", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("<!DOCTYPE html>") and "<table>" in text and "proofs_check is not installed" in text
    assert "<td><strong>false</strong></td>" in text  # the verdict table rendered from the Markdown


def test_refuses_to_clobber(tmp_path, capsys):
    out = tmp_path / "x.md"
    out.write_text("keep")
    assert main(["audit", "--out", str(out)]) == 2
    assert out.read_text() == "keep"
    assert "exists" in capsys.readouterr().err


def test_evidence_hook_absent(monkeypatch):
    monkeypatch.setitem(sys.modules, "proofs_check", None)  # import raises ImportError
    assert audit.load_evidence(["triangle"]) is None


def test_evidence_hook_present(monkeypatch):
    import types

    fake = types.ModuleType("proofs_check")
    fake.run_all = lambda sc: [{"claim": "c", "equation": "(18)", "value": 1.0, "bound": 2.0, "configuration": []}]
    monkeypatch.setitem(sys.modules, "proofs_check", fake)
    ev = audit.load_evidence(["triangle"])
    assert ev == [{"scenario": "triangle", "claim": "c", "equation": "(18)", "value": 1.0, "bound": 2.0,
                   "configuration": [], "decision": "fails", "holds": False}]   # no kind, no holds: not a pass


def _fake_run_all(sc):
    rows = [{"claim": "Lemma IV.2: max |grad beta_it| <= (18)", "equation": "(18)", "value": 7.7, "bound": 1.2,
             "holds": False, "configuration": []},
            {"claim": "Proposition IV.3 with k = (23) as printed: S > 0", "equation": "(23)", "value": 3.0e-3,
             "bound": 0.0, "holds": True, "configuration": [], "region": {"epsilon": 0.02}}]
    if sc.name == "diamond":
        rows[0] = {**rows[0], "value": 9.9}
    return rows


def test_evidence_labelled_by_scenario_with_holds_flags(monkeypatch, capsys):
    import types

    fake = types.ModuleType("proofs_check")
    fake.run_all = _fake_run_all
    monkeypatch.setitem(sys.modules, "proofs_check", fake)
    assert main(["audit"]) == 0
    text = capsys.readouterr().out
    ev = text[text.index("## Numeric evidence (proofs_check)"):]
    for name in ("diamond", "triangle", "triangle_k1.2"):
        assert f"### scenario {name}: 1/2 checks hold" in ev
    assert ev.count("[FAILS] Lemma IV.2") == 2 and ev.count("[holds] Proposition IV.3") == 2  # k1.2 not repeated
    assert "Identical to scenario triangle (it differs from triangle only in k (1.2 vs 2)" in ev
    # the (23) row from proofs_check carries its clearance and the pointer to the audit's premise row
    line = next(ln for ln in ev.splitlines() if "[holds] Proposition IV.3" in ln)
    assert "clearance epsilon = 0.02" in line and "premise has no clearance" in line and "4.5e-17" in line
    assert "the bound (23) and Proposition IV.3" in line


def test_bad_epsilon_is_a_parameter_error(capsys):
    assert main(["audit", "--epsilon", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--epsilon" in err[0]
