"""(19)-(21): the gradient of the product beta_i and the (s + 1) factor of its bound.

Derived:

* (19), the product rule grad prod_t beta_it = sum_t bar_beta_it grad beta_it, holds
  (sympy, undefined factors);
* the paper writes beta_i = prod_{t=0}^{s} beta_it, dropping the inter-agent factors b_ij of (9);
  beta_i has up to 1 + s + (N - 1) = s + N factors, so (20) must read
  |grad_i beta_i| <= (s + N) max_t |grad beta_it| (and "=" is only "<=");
* counterexample in the built-in triangle scenario (s = 0, so the paper's factor is 1): agent 2
  between agent 3 and the boundary, both pushing it the same way, has |grad_i beta_i| = 1.38 times
  the true per-term maximum;
* (21) has the same bound (grad_i beta = bar_beta_i grad_i beta_i, 0 <= bar_beta_i <= 1,
  see eq12_grad_phi) and needs the same correction.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from . import lemma_iv2
from ._sym import LAMBDA_PAPER, d, grad, inside, is_zero, sqnorm, vec
from .verdict import Verdict, verdict

X = vec("x", 2)


def product_rule(n_factors: int = 3) -> bool:
    fs = [sp.Function(f"f{t}", positive=True)(*X) for t in range(n_factors)]
    prod = sp.Mul(*fs)
    rhs = sum((sp.Mul(*(fs[u] for u in range(n_factors) if u != t)) * grad(fs[t], X) for t in range(n_factors)),
              sp.zeros(2, 1))
    return all(is_zero(a - b) for a, b in zip(grad(prod, X), rhs))


def triangle_counterexample() -> dict:
    """Agent '2' at distance r_b from the boundary with agent '3' between it and the boundary."""
    from navsym.scenario import load_scenario

    sc = load_scenario("triangle")
    dv, R = sp.Rational(sc.d), sp.Rational(sc.R)
    lamv = LAMBDA_PAPER.subs(d, dv)
    r_b, r_j = sp.Rational(29, 200), sp.Rational(13, 100)
    qi = vec("qi", 2)
    q_agent2 = sp.Matrix([R - r_b, 0])
    q_agent3 = q_agent2 + sp.Matrix([r_j, 0])
    q_agent1 = sp.Matrix([-sp.Rational(1, 2), 0])
    rb = R - sp.sqrt(sqnorm(qi))
    b_boundary = inside(rb**2, dv, lamv)
    b_23 = inside(sqnorm(qi - q_agent3), dv, lamv)
    beta_i = b_boundary * b_23          # agent 1 is farther than d
    g = grad(beta_i, qi).subs(dict(zip(qi, q_agent2)))
    norm = sp.sqrt(sqnorm(g))
    _, m = lemma_iv2.true_max(0.2)
    return {
        "scenario": "triangle", "q": [[float(v) for v in p] for p in (q_agent1, q_agent2, q_agent3)],
        "distance to boundary": r_b, "distance to agent 3": r_j, "|grad_i beta_i|": sp.N(norm, 15),
        "(s + 1) * max |grad beta_it| (true max, s = 0)": m, "ratio": sp.N(norm, 15) / m,
        "(s + 1) * printed (18)": float(lemma_iv2.PAPER_18.subs(d, dv)),
        "|grad_i beta_i| exact": norm,
        "max F = 8 (1 + d^4)/(3 sqrt(3) d) (>= true max)": lemma_iv2.CORRECT_18.subs(d, dv),
        "d": dv,
    }


def centralized_counterexample() -> dict:
    """(21): agent 2 with agents 1 and 3 at 0.13 on rays +-60 degrees, 1 and 3 out of each other's range.

    Then bar_beta_2 = 1 (no other active factor), so |grad_2 beta| = |grad_2 beta_2|.
    """
    from navsym.scenario import load_scenario

    sc = load_scenario("triangle")
    dv = sp.Rational(sc.d)
    lamv = LAMBDA_PAPER.subs(d, dv)
    rr = sp.Rational(13, 100)
    q2 = vec("q2", 2)
    q1 = sp.Matrix([rr / 2, rr * sp.sqrt(3) / 2])
    q3 = sp.Matrix([rr / 2, -rr * sp.sqrt(3) / 2])
    origin = sp.Matrix([0, 0])
    beta_2 = inside(sqnorm(q2 - q1), dv, lamv) * inside(sqnorm(q2 - q3), dv, lamv)
    g = grad(beta_2, q2).subs(dict(zip(q2, origin)))
    norm = sp.sqrt(sqnorm(g))
    premises = {"|q1 - q3| > d": bool(sqnorm(q1 - q3) > dv**2), "|q2 - q1| = |q2 - q3| < d": bool(rr < dv),
                "every agent >= d inside the boundary": bool(rr < sp.Rational(sc.R) - dv)}
    bound = lemma_iv2.CORRECT_18.subs(d, dv)
    return {"scenario": "triangle", "q": [[0.0, 0.0], [float(v) for v in q1], [float(v) for v in q3]],
            "agent": "2", "bar_beta_2": 1, "|grad_2 beta|": sp.N(norm, 15), "exact": norm, "max F": bound,
            "premises": premises}


@cache
def verdicts() -> tuple[Verdict, ...]:
    pr = product_rule()
    ce = triangle_counterexample()
    # rigorous: the exact |grad_i beta_i| exceeds even max F, an upper bound of every single factor's gradient
    ce21 = centralized_counterexample()
    loose = float(ce["(s + 1) * printed (18)"]) / float(ce["(s + 1) * max |grad beta_it| (true max, s = 0)"])
    exceeds = bool(ce["|grad_i beta_i| exact"] > ce["max F = 8 (1 + d^4)/(3 sqrt(3) d) (>= true max)"])
    corr = {"product rule (19)": pr, "bar_beta_it in [0, 1] (eq02: each factor in [0, 1])":
            # the range claim holds as corrected (lambda <= (1 + d^4)/d^4): each factor in [0, 1] either way
            all(v.status in ("holds", "holds_with_correction")
                for v in __import__(f"{__package__}.eq02_ranges", fromlist=["x"]).verdicts()[:1])}
    count_txt = ("|grad_i beta_i| <= (s + N) max |grad beta_it| (boundary, s obstacles, N - 1 agents), with the "
                 "per-term max of Lemma IV.2 (corrected); '=' is only '<='")
    return (
        verdict("gradient of the product beta_i", "(19)", holds={"sympy product rule": pr},
                paper="grad_i prod_t beta_it = sum_t bar_beta_it grad_i beta_it", correct="holds",
                explanation="sympy product rule with three undefined factors.", module=__name__),
        verdict("bound on |grad_i beta_i|: the (s + 1) factor", "(20)",
                refutes={"exact |grad_i beta_i| > max F (so > (s + 1) x the true per-term max, s = 0)": exceeds},
                corrects=corr,
                paper="max |grad_i beta_i| = (s + 1) {8 (1 + d^4) / (3 sqrt(3) d^7)}  (beta_i ="
                      " prod_{t=0}^{s} beta_it)",
                correct=count_txt, counterexample=ce,
                explanation=("The paper's product omits the b_ij of (9). Exact evaluation in the triangle scenario "
                             f"(s = 0): |grad_i beta_i| = {float(ce['|grad_i beta_i|']):.6g} ="
                             f" {float(ce['ratio']):.4f} x the "
                             "true per-term max, so (s + 1) terms do not suffice. Against the printed (18) at d = 0.2 "
                             f"the violation is masked by that bound's looseness (factor "
                             f"{loose:.4g})."),
                module=__name__),
        verdict("bound on |grad_i beta| for the centralized beta", "(21)",
                gap=("the printed count (s + 1) omits the N - 1 inter-agent factors of beta_i; insufficient for (20) "
                     "(witness above); for the centralized beta no witness is exhibited (the tried one "
                     "is in evidence)"),
                corrects=corr,
                paper="max |grad_i beta| = (s + 1) {8 (1 + d^4) / (3 sqrt(3) d^7)}",
                correct="|grad_i beta| = bar_beta_i |grad_i beta_i| <= " + count_txt.split("<= ", 1)[1],
                evidence={"tried witness": {k_: v for k_, v in ce21.items() if k_ != "exact"},
                          "tried witness exceeds max F": bool(ce21["exact"] > ce21["max F"])},
                explanation=(f"|grad_i beta| = bar_beta_i |grad_i beta_i| <= |grad_i beta_i| (0 <= "
                             f"bar_beta_i <= 1), so "
                             f"the corrected (20) bounds it. Tried witness (agents 1 and 3 at 0.13 from "
                             f"agent 2 on rays "
                             f"+-60 degrees): |grad_2 beta| = {float(ce21['exact']):.6g} vs max F = "
                             f"{float(ce21['max F']):.6g}, not a violation."),
                module=__name__),
    )
