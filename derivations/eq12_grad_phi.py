"""(12): grad_i phi = exp(-beta^(1/k)) [grad_i gamma_di - (gamma_d/k) beta^(1/k-1) grad_i beta].

Derived on 3 planar agents with a path graph 0->1, 2->1 (symbolic offsets), the boundary and
two obstacles, every proximity factor an undefined positive function of exactly the positions it
depends on (beta_lt(q_l), b_lj(q_l, q_j)): the sympy gradient of phi equals (12).  Also derived:
beta = beta_i * bar_beta_i with bar_beta_i free of q_i, hence grad_i beta = bar_beta_i grad_i beta_i
(used by (21) and by the corrected bound).
"""

from __future__ import annotations

from functools import cache
from itertools import combinations

import sympy as sp

from ._sym import grad, is_zero, k, sqnorm, vec
from .verdict import Verdict, verdict

N, DIM, S = 3, 2, 2
EDGES = ((0, 1), (2, 1))
Q = [vec(f"q{i}", DIM) for i in range(N)]
C = {e: vec(f"c{e[0]}{e[1]}", DIM) for e in EDGES}
ENV = {(i, t): sp.Function(f"beta_{i}{t}", positive=True)(*Q[i]) for i in range(N) for t in range(S + 1)}
PAIR = {(i, j): sp.Function(f"b_{i}{j}", positive=True)(*Q[i], *Q[j]) for i, j in combinations(range(N), 2)}

GAMMA_D = sum(sqnorm(Q[i] - Q[j] - C[(i, j)]) for i, j in EDGES)
GAMMA_DI = [sum(sqnorm(Q[a] - Q[b] - C[(a, b)]) for a, b in EDGES if i in (a, b)) for i in range(N)]
BETA = sp.Mul(*ENV.values()) * sp.Mul(*PAIR.values())
BETA_I = [sp.Mul(*(ENV[(i, t)] for t in range(S + 1))) * sp.Mul(*(PAIR[tuple(sorted((i, j)))]
                                                                  for j in range(N) if j != i)) for i in range(N)]
PHI = GAMMA_D * sp.exp(-BETA ** (1 / k))


def eq12(i: int) -> sp.Matrix:
    return sp.exp(-BETA ** (1 / k)) * (grad(GAMMA_DI[i], Q[i]) - GAMMA_D / k * BETA ** (1 / k - 1) * grad(BETA, Q[i]))


def omitted(i: int) -> sp.Expr:
    """bar_beta_i = beta / beta_i."""
    return sp.cancel(BETA / BETA_I[i])


@cache
def verdicts() -> tuple[Verdict, ...]:
    ok12 = all(is_zero(a - b) for i in range(N) for a, b in zip(grad(PHI, Q[i]), eq12(i)))
    free = all(not (omitted(i).free_symbols & set(Q[i])) for i in range(N))
    prod = all(is_zero(a - omitted(i) * b) for i in range(N)
               for a, b in zip(grad(BETA, Q[i]), grad(BETA_I[i], Q[i])))
    return (
        verdict(
            "gradient of phi with respect to q_i", "(12)", holds={"sympy gradient of phi = (12)": ok12},
            paper="grad_i phi = (1/e^(beta^(1/k))) [grad_i gamma_di - (gamma_d/k) beta^(1/k-1) grad_i beta]",
            correct="holds (uses (11): grad_i gamma_d = grad_i gamma_di)",
            explanation="sympy gradient of gamma_d exp(-beta^(1/k)) for 3 agents, boundary, 2 obstacles and "
                        "all pairs (undefined proximity factors) equals (12) componentwise.",
            module=__name__,
        ),
        verdict(
            "grad_i beta = bar_beta_i grad_i beta_i, bar_beta_i independent of q_i", "(21)",
            holds={"beta/beta_i free of q_i": free, "grad_i beta = bar_beta_i grad_i beta_i": prod},
            paper="beta = bar_beta_i beta_i, bar_beta_i does not depend on q_i, so grad_i beta = bar_beta_i"
                  " grad_i beta_i",
            correct="holds (each pair b_ij appears once in beta and once in beta_i)",
            explanation="sympy: beta/beta_i contains no coordinate of q_i, and grad_i beta - (beta/beta_i)"
                        " grad_i beta_i = 0.",
            module=__name__,
        ),
    )
