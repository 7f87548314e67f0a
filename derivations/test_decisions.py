"""Decisions cannot lie: a broken simplification or a witness moved off its point gives unclear, never the opposite."""

from __future__ import annotations

import pytest
import sympy as sp

from derivations import (
    eq02_ranges,
    eq05_lambda,
    eq10_grad_phi_i,
    eq11_gamma,
    lemma_iv1,
    lemma_iv2,
    notation,
    prop_iv3,
    prop_iv3_family,
)
from derivations.verdict import Check, check, decide, is_true, verdict


def test_is_true_accepts_only_truth():
    assert is_true(True) and is_true(sp.true)
    import numpy as np

    assert is_true(np.bool_(True))
    for v in (None, False, 1, 1.0, "yes", sp.false, sp.Symbol("x") > 0, sp.Integer(1)):
        assert not is_true(v), v


@pytest.mark.parametrize("bad", [None, False, sp.Symbol("x") > 0])
def test_decide_never_turns_failure_into_a_verdict(bad):
    assert decide(holds={"identity": bad}).status == "unclear"
    assert decide(refutes={"S < 0 at the witness": bad}).status == "unclear"
    assert decide(refutes={"w": True}, corrects={"c": bad}).status == "false"      # refuted, correction unproved
    assert decide(refutes={"w": bad}, corrects={"c": True}).status == "unclear"    # never holds_with_correction
    assert decide(gap="undefined", corrects={"c": bad}).status == "unclear"


def test_decide_strengths():
    assert decide(holds={"a": True}).strength == "proof"
    assert decide(holds=[Check("a", True, "evidence")]).strength == "evidence"
    assert decide(refutes={"a": True}).strength == "refutation with witness"
    assert decide(refutes=[check("a", True, "evidence")]).strength == "evidence"
    with pytest.raises(ValueError):
        decide(holds={"a": True}, refutes={"b": True})
    with pytest.raises(ValueError):
        decide()


def test_unclear_verdict_hides_the_counterexample():
    v = verdict("c", "(1)", paper="p", correct="q", refutes={"witness": None}, counterexample={"x": 1})
    assert v.status == "unclear" and v.counterexample is None
    # the rows that do not rest on the sup bound keep their verdicts
    assert [w.status for w in prop_iv3_family.verdicts()[::2]] == ["false", "false"]
    assert v.evidence["candidate counterexample"] == {"x": 1} and "witness" in v.explanation


def _fresh(module, monkeypatch, attr, value):
    module.verdicts.cache_clear()
    monkeypatch.setattr(module, attr, value)


@pytest.fixture(autouse=True)
def _clear_caches():
    yield
    for m in (eq02_ranges, eq05_lambda, eq10_grad_phi_i, eq11_gamma, lemma_iv1, lemma_iv2, notation, prop_iv3,
              prop_iv3_family):
        m.verdicts.cache_clear()


def test_broken_simplification_makes_holds_unclear(monkeypatch):
    # is_zero failing (as sympy does when it cannot simplify) must not turn (10)/(11) into false
    for mod in (eq10_grad_phi_i, eq11_gamma):
        _fresh(mod, monkeypatch, "is_zero", lambda e: False)
        assert {v.status for v in mod.verdicts()} == {"unclear"}
    _fresh(eq02_ranges, monkeypatch, "is_zero", lambda e: False)
    assert [v.status for v in eq02_ranges.verdicts()] == ["unclear"] * 3


@pytest.mark.slow
def test_broken_simplification_never_flips_a_refutation(monkeypatch):
    # lemma_iv2 used to fall back to 'holds' when the max-F comparison failed; prop_iv3 likewise
    _fresh(lemma_iv2, monkeypatch, "is_zero", lambda e: False)
    st = [v.status for v in lemma_iv2.verdicts()]
    assert "holds" not in st[3:] and st[3] == "unclear"
    _fresh(prop_iv3, monkeypatch, "is_zero", lambda e: False)
    st = {v.claim: v.status for v in prop_iv3.verdicts()}
    # the expansion's refutation rests on an exact witness (not on is_zero): still refuted, but its correction
    # (an is_zero identity) is no longer proved, so it drops from holds_with_correction to false, never to holds
    assert st["expansion of (x_i - a_i/k)^T (x_i - b_i/k)"] == "false"
    assert st["inner product <grad_i phi, grad_i phi_i>"] == "unclear"
    assert st["assembly of (23) from the proof's chain"] == "unclear"


def test_moved_counterexample_gives_unclear(monkeypatch):
    # Lemma IV.1: agent 1 moved off the midpoint of its targets -> gradient no longer small -> unclear
    real = lemma_iv1.triangle_counterexample

    def moved():
        ce = real()
        return {**ce, "|grad_i gamma_di|": sp.Integer(1)}
    _fresh(lemma_iv1, monkeypatch, "triangle_counterexample", moved)
    st = [v.status for v in lemma_iv1.verdicts()]
    assert st[0] == "unclear" and st[3] == "unclear"
    # (5): a lambda that does give a barrier is no counterexample
    _fresh(eq05_lambda, monkeypatch, "LAMBDA_FOR_CONTACT_ZERO", [])
    assert eq05_lambda.verdicts()[0].status == "unclear"


@pytest.mark.slow
def test_family_witness_moved_off_its_point_is_unclear(monkeypatch):
    real = prop_iv3_family.witnesses

    def moved(data):
        out = real(data)
        # at r = d the family is outside every sensing range: S > 0, the witness fails
        out[0] = {**out[0], "S < 0 proved": bool(prop_iv3_family.arb_S(data["d"] * sp.Rational(999, 1000),
                                                                         sp.Rational(6, 5), data) < 0)}
        return out
    _fresh(prop_iv3_family, monkeypatch, "witnesses", moved)
    assert prop_iv3_family.verdicts()[0].status == "unclear"


def test_notation_gap_without_proof_is_unclear(monkeypatch):
    _fresh(notation, monkeypatch, "label_symmetry", lambda: None)
    st = {v.claim: v.status for v in notation.verdicts()}
    assert st["index notation: gamma_il, c_il and the obstacle index"] == "unclear"


@pytest.mark.slow
def test_collision_needs_the_arb_bound(monkeypatch):
    # a sup bound that no longer certifies V/X < 1 (as if the cover were too coarse) leaves the row unclear
    real = prop_iv3_family.sup_ratio
    _fresh(prop_iv3_family, monkeypatch, "sup_ratio", lambda data, kk, **kw: {**real(data, kk, n=2),
                                                                               "pieces": 2})
    v = prop_iv3_family.verdicts()[1]
    assert v.claim == "collision avoidance at the paper's k in the paper's triangle"
    assert v.status == "unclear" and v.counterexample is None
    # the rows that do not rest on the sup bound keep their verdicts
    assert [w.status for w in prop_iv3_family.verdicts()[::2]] == ["false", "false"]


def test_sup_ratio_is_an_upper_bound():
    import numpy as np

    data = prop_iv3_family.scenario_data()
    for kk in (sp.Rational(6, 5), sp.Integer(2)):
        bound = prop_iv3_family.sup_ratio(data, kk)["sup V/X <= "]
        with prop_iv3_family.mp.workdps(30):
            vals = [float(prop_iv3_family._ratio_mp(prop_iv3_family.mp.mpf(x), prop_iv3_family.mp.mpf(kk.p) / kk.q,
                                                   data)) for x in np.geomspace(1e-6, 0.1999, 400)]
        assert max(vals) <= bound < max(vals) + 0.01     # an upper bound, and a tight one


def _numbers(text: str) -> list[str]:
    import re

    return re.findall(r"\d+\.\d+|\d{3,}", text)


def test_mutated_derivation_changes_the_numbers_of_its_text(monkeypatch):
    # The (18) verdict quotes the true max (from PAPER_16), the printed bound (PAPER_18) and d*
    # (where they cross): each number is computed from the one copy of the formula.
    lemma_iv2.verdicts.cache_clear()
    base = lemma_iv2.verdicts()[-1]
    _fresh(lemma_iv2, monkeypatch, "PAPER_18", 2 * lemma_iv2.PAPER_18)
    doubled = lemma_iv2.verdicts()[-1]
    assert base.evidence["d*"] != doubled.evidence["d*"]
    assert f"{doubled.evidence['d*']:.6f}" in doubled.explanation
    assert f"{base.evidence['d=2']['paper']:.6g}" not in doubled.explanation
    assert f"{2 * base.evidence['d=2']['paper']:.6g}" in doubled.explanation
    monkeypatch.undo()
    _fresh(lemma_iv2, monkeypatch, "PAPER_16", 3 * lemma_iv2.PAPER_16)
    tripled = lemma_iv2.verdicts()[-1]
    assert abs(tripled.evidence["d=2"]["max"] - 3 * base.evidence["d=2"]["max"]) < 1e-9
    assert f"{tripled.evidence['d=2']['max']:.6g}" in tripled.explanation
    assert _numbers(tripled.explanation) != _numbers(base.explanation)
