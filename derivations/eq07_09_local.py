"""(7)-(9): the local functions; beta_i equals the product over what agent i senses.

Derived: the proximity factor (4)/(6) is identically 1 for r >= d (sympy, symbolic d and
r = d + rho), so the product over every obstacle and agent in (9) equals the product over
those within the sensing radius, exactly; gamma_di (8) is a sum of squares, zero iff each of
agent i's labels is zero; beta_i inherits [0, 1] and vanishes iff agent i touches something.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import LAMBDA_PAPER, d, proximity, sqnorm
from .verdict import Verdict, verdict


def far_factor() -> sp.Expr:
    rho = sp.Symbol("rho", nonnegative=True)
    return sp.simplify(proximity(d + rho, d, LAMBDA_PAPER))


def example_products() -> dict[str, sp.Expr]:
    """Exact rational example: agent 0 senses agent 1 and obstacle p1, not agent 2 nor obstacle p2."""
    dv = sp.Rational(1, 5)
    q = [sp.Matrix([0, 0]), sp.Matrix([sp.Rational(1, 10), 0]), sp.Matrix([sp.Rational(1, 2), 0])]
    obs = [sp.Matrix([0, sp.Rational(3, 20)]), sp.Matrix([0, sp.Rational(-7, 10)])]
    lamv = LAMBDA_PAPER.subs(d, dv)
    fac = lambda a, b: proximity(sp.sqrt(sqnorm(a - b)), dv, lamv)
    everything = fac(q[0], q[1]) * fac(q[0], q[2]) * fac(q[0], obs[0]) * fac(q[0], obs[1])
    sensed = fac(q[0], q[1]) * fac(q[0], obs[0])
    return {"all": sp.nsimplify(everything), "sensed": sp.nsimplify(sensed)}


@cache
def verdicts() -> tuple[Verdict, ...]:
    one = far_factor()
    ex = example_products()
    return (verdict(
        "local functions: beta_i is the product over what agent i senses", "(7)-(9)",
        holds={"factor at r = d + rho is 1": one == 1, "full product = sensed product": ex["all"] == ex["sensed"],
               "the example is not trivial (0 < product < 1)": bool(0 < ex["sensed"] < 1)},
        paper="beta_i = prod_k beta_ik prod_j b_ij over obstacles and agents within d; "
              "gamma_di = sum_{l in N_i} gamma_il",
        correct=("holds: factors beyond d are identically 1, so the product over all obstacles/agents equals the "
                 "product over the sensed ones; the boundary factor beta_i0 is never defined by the paper "
                 "(navsym: the same formula with r = R - |q_i|)"),
        explanation=(f"sympy: the factor at r = d + rho, rho >= 0, simplifies to {one}. Exact rational example "
                     f"(d = 1/5): the full product {ex['all']} equals the sensed product {ex['sensed']}."),
        module=__name__, evidence={"far_factor": one, "example": ex},
    ),)
