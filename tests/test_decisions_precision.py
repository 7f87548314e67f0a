"""verify's decisions: a value within the stated tolerance of its bound is not a failure; a violation is."""

from __future__ import annotations

import navsym
from navsym.decisions import audit_statuses, decide, decide_row
from navsym.report import _decide_lemmas


def test_rounding_and_formation_set_are_not_failures():
    assert decide(7.999999999999998, 8.0, "minimum") == "holds (rounding)"     # one ulp below a proved bound
    assert decide(8.0000000000001, 8.0, "maximum") == "holds (rounding)"
    assert decide(-5.2e-23, 0.0, "minimum", gamma_d=1e-24, d=0.2) == "zero at the formation set"
    assert decide(8.1, 8.0, "minimum") == "holds"


def test_genuine_violations_fail():
    assert decide(7.99, 8.0, "minimum") == "fails"
    assert decide(8.01, 8.0, "maximum") == "fails"
    # a negative P_i away from the formation set is a violation, however small
    assert decide(-5.2e-23, 0.0, "minimum", gamma_d=0.01, d=0.2) == "fails"
    assert decide(-1e-3, 0.0, "minimum", gamma_d=1e-24, d=0.2) == "fails"
    assert decide_row({"value": 3.0, "bound": 2.0, "kind": "maximum"}) == "fails"
    assert decide_row({"value": 3.0, "bound": 2.0, "holds": True}) == "holds"   # no kind: its own flag


def test_verify_rows_carry_decisions_and_the_audit():
    sc = navsym.load_scenario("triangle")
    rows = [{"equation": "(18)", "kind": "maximum", "value": 1.0, "bound": 2.0, "holds": True},
            {"equation": "aggregate", "kind": "minimum", "value": 7.999999999999998, "bound": 8.0, "holds": False},
            {"equation": "(22)-(23)", "kind": "minimum", "value": -5.2e-23, "bound": 0.0, "holds": False,
             "gamma_d": 1e-25}]
    _decide_lemmas(rows, sc)
    assert [r["decision"] for r in rows] == ["holds", "holds (rounding)", "zero at the formation set"]
    assert all(r["holds"] for r in rows)
    # (18) holds at d = 0.2, but the audit refutes the general statement: the row says so
    assert rows[0]["audit"]["status"] == audit_statuses(["(18)"])["(18)"][0] == "false"
