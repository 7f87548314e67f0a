"""Shared sympy building blocks of the paper's functions (independent of navsym/CasADi)."""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

r = sp.Symbol("r", nonnegative=True)          # a distance
d = sp.Symbol("d", positive=True)             # sensing radius
z = sp.Symbol("z", real=True)                 # z = r^2 - d^2
lam = sp.Symbol("lambda", positive=True)
k = sp.Symbol("k", positive=True)
R = sp.Symbol("R", positive=True)

LAMBDA_PAPER = (1 + d**4) / d**4               # (5)


def inside(r2: sp.Expr, d_: sp.Expr = d, lam_: sp.Expr = lam) -> sp.Expr:
    """1 - lam z^2 / (z^2 + 1), z = r^2 - d^2: the r < d branch of (4)/(6)."""
    zz = r2 - d_**2
    return 1 - lam_ * zz**2 / (zz**2 + 1)


def beta_z(z_: sp.Expr = z, lam_: sp.Expr = lam) -> sp.Expr:
    """The inside branch as a function of z."""
    return 1 - lam_ * z_**2 / (z_**2 + 1)


def proximity(r_: sp.Expr, d_: sp.Expr = d, lam_: sp.Expr = lam) -> sp.Expr:
    """(4)/(6) as a Piecewise of the distance r."""
    return sp.Piecewise((inside(r_**2, d_, lam_), r_ < d_), (1, True))


def paper_form(r_: sp.Expr, d_: sp.Expr = d, lam_: sp.Expr = lam) -> sp.Expr:
    """(4) exactly as printed: (inside)^((sign(d - r) + 1) / 2)."""
    return inside(r_**2, d_, lam_) ** ((sp.sign(d_ - r_) + 1) / 2)


def beta_r(r_: sp.Expr = r, d_: sp.Expr = d) -> sp.Expr:
    """Inside branch with the paper's lambda, as a function of r."""
    return inside(r_**2, d_, LAMBDA_PAPER.subs(d, d_))


def vec(name: str, n: int) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"{name}_0:{n}", real=True))


def sqnorm(v: sp.Matrix) -> sp.Expr:
    return (v.T * v)[0, 0]


def grad(expr: sp.Expr, v: sp.Matrix) -> sp.Matrix:
    return sp.Matrix([sp.diff(expr, x) for x in v])


def dot(a: sp.Matrix, b: sp.Matrix) -> sp.Expr:
    return (a.T * b)[0, 0]


def is_zero(expr: sp.Expr) -> bool:
    """Exact symbolic zero test (simplify, then expand as a fallback)."""
    if sp.expand(expr) == 0:
        return True
    if sp.cancel(sp.together(expr)) == 0:
        return True
    e = sp.simplify(expr)
    if e == 0:
        return True
    return sp.expand(sp.together(e)) == 0


def all_zero(exprs: Sequence[sp.Expr]) -> bool:
    return all(is_zero(e) for e in exprs)
