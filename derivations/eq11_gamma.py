"""(11): gamma_d = (1/2) sum_i gamma_di and grad_i gamma_d = grad_i gamma_di, directed edges with offsets.

Derived on a 4-agent planar graph with fully symbolic positions and offsets whose edges point
both ways (0->1, 2->0, 1->2, 3->1, and the pair 2->3, 3->2 both stored): every stored edge at i
is counted once in gamma_di whatever its direction (docs/maths.md, section 2); then the identities hold exactly,
and (13) holds with c_il := -c_li for edges stored as (l, i).
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import grad, is_zero, sqnorm, vec
from .verdict import Verdict, verdict

N, DIM = 4, 2
EDGES = ((0, 1), (2, 0), (1, 2), (3, 1), (2, 3), (3, 2))
Q = [vec(f"q{i}", DIM) for i in range(N)]
C = {e: vec(f"c{e[0]}{e[1]}", DIM) for e in EDGES}


def label(e: tuple[int, int]) -> sp.Expr:
    i, j = e
    return sqnorm(Q[i] - Q[j] - C[e])


GAMMA_D = sum(label(e) for e in EDGES)
GAMMA_DI = [sum(label(e) for e in EDGES if i in e) for i in range(N)]


def offset_from(i: int, e: tuple[int, int]) -> sp.Matrix:
    """c_il seen from agent i: c_il for (i, l), -c_li for (l, i)."""
    return C[e] if e[0] == i else -C[e]


def other(i: int, e: tuple[int, int]) -> int:
    return e[1] if e[0] == i else e[0]


def eq13(i: int) -> sp.Matrix:
    """(13): 2 sum_{l in N_i} (q_i - q_l - c_il), one term per stored edge at i."""
    return 2 * sum((Q[i] - Q[other(i, e)] - offset_from(i, e) for e in EDGES if i in e), sp.zeros(DIM, 1))


@cache
def verdicts() -> tuple[Verdict, ...]:
    half_sum = is_zero(GAMMA_D - sp.Rational(1, 2) * sum(GAMMA_DI))
    grads = all(is_zero(a - b) for i in range(N) for a, b in zip(grad(GAMMA_D, Q[i]), grad(GAMMA_DI[i], Q[i])))
    e13 = all(is_zero(a - b) for i in range(N) for a, b in zip(grad(GAMMA_DI[i], Q[i]), eq13(i)))
    return (
        verdict(
            "gamma_d = (1/2) sum gamma_di and grad_i gamma_d = grad_i gamma_di", "(11)",
            holds={"gamma_d = (1/2) sum gamma_di": half_sum, "grad_i gamma_d = grad_i gamma_di": grads},
            paper="gamma_d = (1/2) sum_i gamma_di,  grad_i gamma_d = grad_i gamma_di",
            correct="holds when gamma_di counts every stored edge at i once, whichever its direction",
            explanation=("sympy, 4 agents, symbolic positions and offsets, edges in both directions and one pair "
                         "stored twice: gamma_d - (1/2) sum gamma_di and grad_i (gamma_d - gamma_di) expand to 0."),
            module=__name__,
        ),
        verdict(
            "gradient of the local goal function", "(13)", holds={"sympy gradient of gamma_di = (13)": e13},
            paper="grad_i gamma_di = 2 sum_{l in N_i} (q_i - q_l - c_il)",
            correct="holds with c_il := -c_li for edges stored as (l, i), one term per stored edge",
            explanation="sympy gradient of gamma_di equals (13) for every agent of the same graph.",
            module=__name__,
        ),
    )
