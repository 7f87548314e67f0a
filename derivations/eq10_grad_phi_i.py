"""(10): grad_i phi_i = exp(-beta_i^(1/k)) [grad_i gamma_di - (gamma_di/k) beta_i^(1/k-1) grad_i beta_i].

Derived with generic (undefined) functions gamma(x), beta(x) > 0 of x in R^3: the sympy
gradient of gamma exp(-beta^(1/k)) minus the formula is exactly zero.  The extracted text
prints the prefactor as "1/rho_i^(1/k)"; the correct prefactor (the preamble's reading) is
exp(-beta_i^(1/k)) = 1/e^(beta_i^(1/k)).
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import grad, is_zero, k
from .verdict import Verdict, verdict

X = sp.Matrix(sp.symbols("x_0:3", real=True))
GAMMA = sp.Function("gamma", positive=True)(*X)
BETA = sp.Function("beta", positive=True)(*X)
PHI = GAMMA * sp.exp(-BETA ** (1 / k))
DERIVED = grad(PHI, X)
PAPER = sp.exp(-BETA ** (1 / k)) * (grad(GAMMA, X) - GAMMA / k * BETA ** (1 / k - 1) * grad(BETA, X))


def nav_gradient_identity() -> bool:
    """grad(gamma exp(-beta^(1/k))) == exp(-beta^(1/k)) [grad gamma - gamma/k beta^(1/k-1) grad beta]."""
    return all(is_zero(a - b) for a, b in zip(DERIVED, PAPER))


@cache
def verdicts() -> tuple[Verdict, ...]:
    return (verdict(
        "gradient of phi_i", "(10)",
        gap="the printed prefactor 1/rho_i^(1/k) uses a rho_i the paper never defines",
        corrects={"sympy gradient = (10) with the prefactor exp(-beta_i^(1/k)), componentwise":
                  nav_gradient_identity()},
        paper="grad_i phi_i = (1/rho_i^(1/k)) [grad_i gamma_di - (gamma_di/k) beta_i^(1/k-1) grad_i beta_i]",
        correct="grad_i phi_i = e^(-beta_i^(1/k)) [grad_i gamma_di - (gamma_di/k) beta_i^(1/k-1) grad_i beta_i] "
                "(the printed 1/rho_i^(1/k) must be 1/e^(beta_i^(1/k)))",
        explanation="sympy differentiates gamma(x) exp(-beta(x)^(1/k)) for undefined gamma, beta; the difference "
                    "from the corrected formula simplifies to 0 in every component. Valid wherever beta > 0.",
        module=__name__,
    ),)
