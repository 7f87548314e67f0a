"""The |a_i|, |b_i| bound witness is proved in arb (its 2.6x margin), in agreement with mpmath."""

from __future__ import annotations

import pytest

from derivations import _mpeval, prop_iv3


def test_ab_witness_is_proved_with_its_margin():
    ab = prop_iv3.ab_bound_counterexample()
    mp_ratio = ab["|a_1|"] / ab["gamma_d |grad_1 beta|"]
    arb_lo = ab["|a_1| / (gamma_d |grad_1 beta|) lower bound (arb)"]
    assert 2.6 < arb_lo <= mp_ratio < arb_lo + 1e-9        # arb and mpmath agree; the margin is 2.6x
    assert ab["|b_1| / (gamma_d1 |grad_1 beta_1|) lower bound (arb)"] > 1.7
    v = next(v for v in prop_iv3.verdicts() if v.claim == "bounds on |a_i| and |b_i|")
    assert v.status == "false" and v.strength == "refutation with witness"
    assert f"{arb_lo:.4g}" in v.explanation


def test_arb_evaluation_refuses_an_undecided_branch():
    # an agent exactly at distance d = 0.2 from another (a ball around 1/5): r < d is undecided
    with pytest.raises(ArithmeticError, match="undecided"):
        _mpeval.evaluate([("0", "0"), ("0.2", "0")], [(0, 1, (0.3, 0.0))], [], 1.0, "0.2", 2.0, arith="arb")
