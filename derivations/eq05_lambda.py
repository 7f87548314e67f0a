"""(5): what lambda = (1 + d^4)/d^4 achieves, against the paper's stated reason.

The paper: "By appropriately tuning the parameter lambda the function beta_it becomes
differentiable at d".  Derived: the slope of beta_it at r = d is 0 for every lambda (so no
tuning is needed for differentiability), while beta_it(r = 0) = 0 has the unique solution
lambda = (1 + d^4)/d^4: lambda is what makes beta vanish at contact, as (2) requires.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import LAMBDA_PAPER, d, inside, is_zero, lam, r
from .verdict import Verdict, verdict

SLOPE_AT_D = sp.simplify(sp.diff(inside(r**2, d, lam), r).subs(r, d))
LAMBDA_FOR_CONTACT_ZERO = sp.solve(sp.Eq(inside(sp.Integer(0), d, lam), 0), lam)


@cache
def verdicts() -> tuple[Verdict, ...]:
    slope_free = SLOPE_AT_D == 0
    unique = len(LAMBDA_FOR_CONTACT_ZERO) == 1 and is_zero(LAMBDA_FOR_CONTACT_ZERO[0] - LAMBDA_PAPER)
    # a concrete lambda other than (5), differentiable at d all the same
    lam_other = sp.Rational(1, 2) * LAMBDA_PAPER.subs(d, sp.Rational(1, 5))
    b_other = sp.nsimplify(inside(sp.Integer(0), sp.Rational(1, 5), lam_other))
    return (verdict(
        "purpose of lambda", "(5)",
        refutes={"slope at r = d is 0 for symbolic lambda": slope_free,
                 "beta_it(0) = 0 has the unique solution (5)": unique,
                 "half of (5) at d = 1/5: beta_it(0) > 0": bool(b_other > 0)},
        paper="lambda = (1 + d^4)/d^4 is chosen so that beta_it becomes differentiable at r = d",
        correct=("beta_it is differentiable (C^1) at r = d for every lambda; lambda = (1+d^4)/d^4 is the unique "
                 "value with beta_it = 0 at r = 0, i.e. it makes beta vanish at contact (and it is the largest "
                 "lambda keeping beta_it >= 0)"),
        counterexample={"d": 0.2, "lambda": float(lam_other), "dbeta/dr at r = d": SLOPE_AT_D,
                        "beta_it at contact": float(b_other)},
        explanation=(f"sympy: d beta_it/dr at r = d is {SLOPE_AT_D} for symbolic lambda; solving beta_it(0) = 0 "
                     f"for lambda gives {LAMBDA_FOR_CONTACT_ZERO}. With half the paper's lambda at d = 0.2, "
                     f"beta_it is still differentiable at d but beta_it(0) = {float(b_other):.6g} > 0: no"
                     f" barrier at contact."),
        module=__name__,
        evidence={"slope_at_d": SLOPE_AT_D, "lambda_solutions": [str(x) for x in LAMBDA_FOR_CONTACT_ZERO]},
    ),)
