"""Every verdict of the audit, asserted: a test fails if a derivation's result changes."""

from __future__ import annotations

import math

import pytest
import sympy as sp

from derivations import (
    aggregate_bound,
    corrected_bound,
    eq02_ranges,
    eq05_lambda,
    eq07_09_local,
    eq10_grad_phi_i,
    eq11_gamma,
    eq12_grad_phi,
    eq19_21_product,
    lemma_iv1,
    lemma_iv2,
    notation,
    prop_iv3,
    prop_iv3_family,
    report,
    safety,
)
from derivations._sym import LAMBDA_PAPER, d, lam
from derivations.verdict import STATUSES, Verdict

EXPECTED = {
    "eq02_ranges": ["holds_with_correction", "holds", "holds"],
    "eq05_lambda": ["false"],
    "eq07_09_local": ["holds"],
    "eq10_grad_phi_i": ["holds_with_correction"],
    "eq11_gamma": ["holds", "holds"],
    "eq12_grad_phi": ["holds", "holds"],
    "lemma_iv1": ["false", "false", "holds_with_correction", "false"],
    "lemma_iv2": ["holds", "holds", "holds", "holds", "false", "false"],
    "eq19_21_product": ["holds", "holds_with_correction", "holds_with_correction"],
    "prop_iv3": ["holds", "holds_with_correction", "holds", "holds_with_correction", "holds_with_correction",
                 "holds_with_correction", "false", "false", "false"],
    "prop_iv3_family": ["false", "false", "false"],
    "safety": ["false", "holds_with_correction", "false", "holds_with_correction"],
    "notation": ["holds_with_correction"] * 8,
    "corrected_bound": ["holds"],
    "aggregate_bound": ["holds"],
}
MODULES = {m.__name__.split(".")[-1]: m for m in (
    eq02_ranges, eq05_lambda, eq07_09_local, eq10_grad_phi_i, eq11_gamma, eq12_grad_phi, lemma_iv1, lemma_iv2,
    eq19_21_product, prop_iv3, prop_iv3_family, safety, notation, corrected_bound, aggregate_bound)}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_module_verdicts(name):
    got = [v.status for v in MODULES[name].verdicts()]
    assert got == EXPECTED[name]


def test_report_covers_every_module():
    assert set(report.MODULES) == set(EXPECTED)
    recs = report.to_records()
    assert len(recs) == sum(map(len, EXPECTED.values()))
    for r in recs:
        assert {"claim", "equation", "verdict", "paper", "correct", "counterexample"} <= set(r)
        assert r["verdict"] in STATUSES
        if r["verdict"] == "false":
            assert r["counterexample"], r["claim"]


def test_verdict_rejects_unknown_status():
    with pytest.raises(ValueError):
        Verdict("c", "(1)", "maybe", "p", "q")


def test_ranges_expressions():
    assert sp.simplify(eq02_ranges.BETA_PAPER_LAMBDA - eq02_ranges.FACTORED) == 0
    s = eq02_ranges.one_sided_at_d()
    assert (s["inside_0"], s["inside_1"]) == (1, 0)
    assert sp.simplify(s["inside_2"] + 8 * lam * d**2) == 0


def test_lambda_expressions():
    assert eq05_lambda.SLOPE_AT_D == 0
    assert len(eq05_lambda.LAMBDA_FOR_CONTACT_ZERO) == 1
    assert sp.simplify(eq05_lambda.LAMBDA_FOR_CONTACT_ZERO[0] - LAMBDA_PAPER) == 0


def test_lemma_iv1_numbers():
    tri = lemma_iv1.triangle_counterexample()
    assert tri["|grad_i gamma_di|"] == 0 and min(tri["labels"]) > tri["delta^2"]
    one = lemma_iv1.single_edge_counterexample()
    assert one["|grad_i gamma_di|"] == sp.Rational(33, 5) and one["paper bound delta^2/R"] == sp.Rational(54, 5)
    for n in (1, 2, 3):
        assert all(lemma_iv1.decomposition(n).values())


def test_lemma_iv2_expressions():
    assert sp.simplify(lemma_iv2.CORRECT_18 - 8 * (1 + d**4) / (3 * sp.sqrt(3) * d)) == 0
    dstar = lemma_iv2.crossover()
    assert 1.1152 < dstar < 1.1154
    z02, m02 = lemma_iv2.true_max(0.2)
    assert m02 == pytest.approx(7.699376656096, rel=1e-11)
    # the maximiser satisfies the cubic and beats nearby points
    f = sp.lambdify(sp.Symbol("z", real=True), lemma_iv2.PAPER_16.subs(lam, LAMBDA_PAPER).subs(d, 0.2))
    assert f(z02) >= max(f(z02 - 1e-4), f(z02 + 1e-4))


def test_product_counterexample_exceeds_true_max():
    ce = eq19_21_product.triangle_counterexample()
    assert float(ce["ratio"]) == pytest.approx(1.35142, abs=1e-5)


def test_prop_iv3_pieces():
    assert sp.expand(prop_iv3.TRUE_PRODUCT - prop_iv3.CORRECT_EXPANSION) == 0
    assert prop_iv3.k_half_role() == sp.Interval(sp.Rational(1, 2), sp.oo)
    assert prop_iv3.a_parallel_b() and prop_iv3.sharp_factorization()
    assert prop_iv3.paper_condition_sufficient(samples=300) == 0


def test_ab_bounds_fail_at_a_computed_triangle_configuration():
    ab = prop_iv3.ab_bound_counterexample()
    assert ab["|a_1|"] == pytest.approx(1.60564462628, rel=1e-10)
    assert ab["|a_1|"] > 2.6 * ab["gamma_d |grad_1 beta|"]            # 1.606 vs 0.608
    assert ab["|b_1|"] > 1.7 * ab["gamma_d1 |grad_1 beta_1|"]         # 2.429 vs 1.390
    assert ab["|grad_1 beta|"] < 0.45 * ab["|grad_1 beta_1|"]         # 3.545 vs 8.109: the chain is reversed
    assert min(ab["|a_1|"], ab["|b_1|"]) > ab["(N/2) max gamma_di |grad_1 beta|"]
    # |a_1| = mu |b_1| exactly (a_i parallel to b_i), mu = (gamma_d/gamma_d1) bar_beta_1^(1/k)
    mu = ab["gamma_d"] / ab["gamma_d1"] * math.sqrt(ab["bar_beta_1"])
    assert ab["|a_1|"] == pytest.approx(mu * ab["|b_1|"], rel=1e-12)


def test_23_assembled_from_the_chain():
    c = prop_iv3.chain_bound()
    N, R, s, n, dl, G, Gam = (prop_iv3.N_, prop_iv3.R_, prop_iv3.s_, prop_iv3.n_i, prop_iv3.delta, prop_iv3.G_,
                              prop_iv3.Gamma)
    assert c["intermediate matches print"]
    ref = sp.Rational(1, 2) + N**2 * Gam**2 * (s + 1) ** 2 * G**2 * R**2 / (2 * n**2 * dl**4)   # the reviewer's
    assert sp.simplify(c["derived (23)"] - ref) == 0
    assert sp.simplify(c["printed/derived excess"] - 4 * R**2 / (G * Gam**2)) == 0
    assert c["derived with Gamma = 2R, G^2 -> G minus printed"] == 0
    # the printed (23) is not the chain's bound: triangle numbers, Gamma = 0.245 (two labels 0.1225), d = 0.2
    vals = {N: 3, R: 1, s: 0, n: 2, dl: sp.Rational(1, 10), Gam: sp.Rational(49, 200),
            G: 8 * (1 + sp.Rational(1, 5) ** 4) / (3 * sp.sqrt(3) * sp.Rational(1, 5) ** 7)}
    assert float(c["printed (23)"].subs(vals)) != pytest.approx(float(c["derived (23)"].subs(vals)), rel=1e-3)


def test_chain_counterexample_at_paper_k():
    ce = prop_iv3.chain_counterexample()
    assert ce["k"] > 1e15 and ce["S"] < 0 and ce["P"][0] < 0
    assert min(ce["labels"]) > ce["delta"] ** 2
    assert ce["S"] == pytest.approx(-3.27489e-4, rel=1e-4)


def test_safety_limits():
    assert safety.repulsion_limit(sp.Rational(6, 5)) == 0
    assert safety.repulsion_limit(3) == sp.oo
    assert sp.simplify(safety.repulsion_limit(2) - 2 * sp.sqrt(2) / (d * sp.sqrt(1 + d**4))) == 0
    assert safety.diamond_collision_minimum()["gamma_d"] == 0


def test_corrected_bound_chain_is_earned():
    assert all(corrected_bound.cauchy_schwarz_step().values())
    assert corrected_bound.positivity_step()
    assert all(corrected_bound.bounded_factor_steps().values())
    num = corrected_bound.numeric_chain()
    assert set(num) == {"step 2", "step 4", "step 5", "step 6"}
    for key, v in num.items():
        assert v <= 1 + 1e-9, key            # no inequality of the chain violated at the worst points found
        assert v > 0.99, key                 # and the search reaches the tight cases (not vacuous)


def test_numeric_chain_detects_a_false_step(monkeypatch):
    # with H_max halved, step 6 (sum h <= m H_k) is violated at the worst point
    real = corrected_bound.H_max
    monkeypatch.setattr(corrected_bound, "H_max", lambda *a, **kw: real(*a, **kw) / 2)
    assert corrected_bound.numeric_chain(samples=20)["step 6"] > 1.5


def test_corrected_verdict_needs_every_step(monkeypatch):
    corrected_bound.verdicts.cache_clear()
    monkeypatch.setattr(corrected_bound, "positivity_step", lambda: False)
    try:
        assert corrected_bound.verdicts()[0].status == "unclear"
    finally:
        corrected_bound.verdicts.cache_clear()


def test_corrected_bound_pieces():
    assert corrected_bound.step4_identity()
    assert corrected_bound.H_max(math.inf, 0.05, 0.2) == pytest.approx(38.717166887, rel=1e-9)
    assert corrected_bound.H_max(1.0, 0.01, 0.2) == pytest.approx(lemma_iv2.true_max(0.2)[1], rel=1e-12)
