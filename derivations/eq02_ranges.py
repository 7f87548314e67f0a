"""(2)-(4), (6): ranges of beta_it, b_ij and beta, phi >= 0, smoothness of beta_it at r = d.

Derived:

* with lambda = (1 + d^4)/d^4 the inside branch factors as
  beta(r) = r^2 (2 d^2 - r^2) / (d^4 (1 + (r^2 - d^2)^2)), so on 0 <= r <= d it lies in [0, 1]
  and vanishes only at r = 0 (the other root r = sqrt(2) d is outside the branch);
  1 - beta = lambda z^2 / (1 + z^2) >= 0;
* for lambda above (1 + d^4)/d^4 the range claim fails (beta(0) < 0);
* beta, a product of such factors, lies in [0, 1] and vanishes exactly at a contact; phi >= 0;
* at r = d: value 1 from both sides, first derivative 0 from both sides (for every lambda),
  second derivative -8 lambda d^2 inside versus 0 outside: beta_it is C^1 but not C^2.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import LAMBDA_PAPER, d, inside, is_zero, lam, paper_form, r
from .verdict import Verdict, verdict

BETA_PAPER_LAMBDA = sp.factor(sp.simplify(inside(r**2, d, LAMBDA_PAPER)))
FACTORED = r**2 * (2 * d**2 - r**2) / (d**4 * (1 + (r**2 - d**2) ** 2))
ONE_MINUS = sp.simplify(1 - inside(r**2, d, lam))


def one_sided_at_d() -> dict[str, sp.Expr]:
    """Value, first and second r-derivatives of beta_it at r = d from inside and outside."""
    b_in = inside(r**2, d, lam)
    out = {}
    for order in (0, 1, 2):
        out[f"inside_{order}"] = sp.simplify(sp.diff(b_in, r, order).subs(r, d))
        out[f"outside_{order}"] = sp.Integer(1) if order == 0 else sp.Integer(0)
    return out


def printed_form_agrees() -> bool:
    """The printed exponent form equals the Piecewise form for r < d, r = d and r > d."""
    rho = sp.Symbol("rho", positive=True)
    below, above = d * rho / (1 + rho), d * (1 + rho)   # every r < d, every r > d
    cases = [
        (paper_form(below, d, LAMBDA_PAPER), inside(below**2, d, LAMBDA_PAPER)),
        (paper_form(d, d, LAMBDA_PAPER), sp.Integer(1)),
        (paper_form(above, d, LAMBDA_PAPER), sp.Integer(1)),
    ]
    return all(is_zero(a - b) for a, b in cases)


@cache
def verdicts() -> tuple[Verdict, ...]:
    out = []
    factor_ok = is_zero(BETA_PAPER_LAMBDA - FACTORED)
    # zeros of the numerator on [0, d]: r = 0 (double) and r = sqrt(2) d (outside)
    zeros = sorted(sp.solve(sp.numer(sp.together(FACTORED)), r), key=lambda e: float(e.subs(d, 1)))
    zeros_in = [zz for zz in zeros if bool((zz - d).subs(d, 1) < 0)]
    one_minus_ok = is_zero(ONE_MINUS - lam * (r**2 - d**2) ** 2 / ((r**2 - d**2) ** 2 + 1))
    lam_big = 2 * LAMBDA_PAPER
    b0_big = sp.simplify(inside(sp.Integer(0), d, lam_big))  # = -1 for every d
    checks = {"factorisation with lambda (5)": factor_ok, "only zero in [0, d] is r = 0": zeros_in == [0],
              "1 - beta = lambda z^2/(1+z^2)": one_minus_ok, "beta(0) = -1 for lambda = 2 (5)": b0_big == -1}
    # beta(0) for a general lambda: zero exactly at lambda = (5), positive below (no vanishing at contact)
    b0 = sp.simplify(inside(sp.Integer(0), d, lam))
    lam_zero = sp.solve(sp.Eq(b0, 0), lam)
    b0_small = sp.simplify(inside(sp.Integer(0), d, LAMBDA_PAPER / 2))
    refutes = {"beta(0) = -1 < 0 for lambda = 2 (5) (range fails)": is_zero(b0_big + 1),
               "beta(0) > 0 for lambda = (5)/2 (no zero at contact), at d = 1/5":
                   bool(b0_small.subs(d, sp.Rational(1, 5)) > 0)}
    only_root = len(lam_zero) == 1 and is_zero(lam_zero[0] - LAMBDA_PAPER)
    corrects = {"lambda = (5) is the only root of beta(0) = 0": only_root,
                **{k_: v for k_, v in checks.items() if k_ != "beta(0) = -1 for lambda = 2 (5)"}}
    out.append(verdict(
        "range of beta_it and b_ij", "(4), (6)", refutes=refutes, corrects=corrects,
        paper="beta_it, b_ij in [0, 1], vanishing only at contact (lambda a tuning parameter)",
        correct=("only for lambda = (1+d^4)/d^4 exactly: then beta = r^2 (2 d^2 - r^2) / (d^4 (1 + (r^2-d^2)^2)) in "
                 f"[0, 1] on 0 <= r <= d, zero only at r = 0. beta(0) = {b0}: for a larger lambda beta(0) < 0 (the "
                 "range fails), for a smaller one beta(0) > 0 (beta does not vanish at contact)"),
        explanation=("sympy factors the inside branch with lambda (5); its numerator r^2 (2d^2 - r^2) is >= 0 on "
                     f"[0, d] and 1 - beta = lambda z^2/(1+z^2) >= 0. beta(0) = {b0} has the single root lambda = "
                     f"{lam_zero[0] if lam_zero else '?'}; with twice (5) beta(0) = {b0_big}, with half of it "
                     f"beta(0) = {b0_small} > 0."),
        module=__name__, evidence={"factored": str(FACTORED), "zeros_in_[0,d]": [str(x) for x in zeros_in],
                                   "beta(0) for lambda = 2 (5)": b0_big},
    ))
    out.append(verdict(
        "range of beta and phi >= 0", "(2), (3)", holds=checks,
        paper="beta: F -> [0, 1] vanishing only at contacts; phi = gamma_d / e^(beta^(1/k)) >= 0",
        correct="holds (a product of factors in [0, 1]; gamma_d >= 0 and exp(-beta^(1/k)) > 0)",
        explanation="Follows from the factorization above; each factor vanishes only at its own contact.",
        module=__name__,
    ))
    s = one_sided_at_d()
    c1 = s["inside_0"] == 1 and s["inside_1"] == 0
    c2 = is_zero(s["inside_2"] - s["outside_2"])
    printed_ok = printed_form_agrees()
    out.append(verdict(
        "smoothness of beta_it at r = d", "(4), (5)",
        holds={"value 1 and slope 0 at r = d from inside": c1, "printed form = Piecewise form": printed_ok},
        paper="beta_it is differentiable at r = d (so grad phi is continuous)",
        correct=(f"C^1 at r = d for every lambda (value 1, slope 0 both sides) but not C^2: "
                 f"d2beta/dr2 = {s['inside_2']} inside vs 0 outside"),
        explanation=("One-sided derivatives of the inside branch at r = d computed with sympy; the slope "
                     "-2 lambda z/(1+z^2)^2 * 2r vanishes at z = 0 whatever lambda is. The printed form "
                     "(...)^((sign(d-r)+1)/2) equals the Piecewise form on both sides and at r = d. "
                     "A navigation function in the sense of Rimon-Koditschek must be C^2 (Morse); this one is not."),
        module=__name__, evidence={**{k_: v for k_, v in s.items()}, "C^2 at r = d": c2},
    ))
    return tuple(out)
