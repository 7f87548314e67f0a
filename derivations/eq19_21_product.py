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
from .verdict import Verdict

X = vec("x", 2)


def product_rule(n_factors: int = 3) -> bool:
    fs = [sp.Function(f"f{t}", positive=True)(*X) for t in range(n_factors)]
    prod = sp.Mul(*fs)
    rhs = sum((sp.Mul(*(fs[u] for u in range(n_factors) if u != t)) * grad(fs[t], X) for t in range(n_factors)),
              sp.zeros(2, 1))
    return all(is_zero(a - b) for a, b in zip(grad(prod, X), rhs))


def triangle_counterexample() -> dict:
    """Agent '2' at distance r_b from the boundary with agent '3' between it and the boundary."""
    dv, R = sp.Rational(1, 5), 1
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
    }


@cache
def verdicts() -> tuple[Verdict, ...]:
    pr = product_rule()
    ce = triangle_counterexample()
    exceeds = float(ce["ratio"]) > 1
    count_txt = ("|grad_i beta_i| <= (s + N) max |grad beta_it| (boundary, s obstacles, N - 1 agents), with the "
                 "per-term max of Lemma IV.2 (corrected); '=' is only '<='")
    return (
        Verdict(claim="gradient of the product beta_i", equation="(19)", status="holds" if pr else "false",
                paper="grad_i prod_t beta_it = sum_t bar_beta_it grad_i beta_it", correct="holds",
                explanation="sympy product rule with three undefined factors.", module=__name__),
        Verdict(claim="bound on |grad_i beta_i|: the (s + 1) factor", equation="(20)",
                status="holds_with_correction" if exceeds else "unclear",
                paper="max |grad_i beta_i| = (s + 1) {8 (1 + d^4) / (3 sqrt(3) d^7)}  (beta_i ="
                      " prod_{t=0}^{s} beta_it)",
                correct=count_txt, counterexample=ce,
                explanation=("The paper's product omits the b_ij of (9). Exact evaluation in the triangle scenario "
                             f"(s = 0): |grad_i beta_i| = {float(ce['|grad_i beta_i|']):.6g} ="
                             f" {float(ce['ratio']):.4f} x the "
                             "true per-term max, so (s + 1) terms do not suffice. Against the printed (18) at d = 0.2 "
                             "the violation is masked by that bound's looseness (factor 15 600)."),
                module=__name__),
        Verdict(claim="bound on |grad_i beta| for the centralized beta", equation="(21)",
                status="holds_with_correction" if exceeds else "unclear",
                paper="max |grad_i beta| = (s + 1) {8 (1 + d^4) / (3 sqrt(3) d^7)}",
                correct="|grad_i beta| = bar_beta_i |grad_i beta_i| <= " + count_txt.split("<= ", 1)[1],
                counterexample=None,
                explanation="Same count as (20): bar_beta_i in [0, 1] (eq12_grad_phi) and the same missing b_ij.",
                module=__name__),
    )
