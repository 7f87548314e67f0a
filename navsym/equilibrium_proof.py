"""Proof that a stable equilibrium other than the formation exists: Krawczyk in arb, then Lyapunov.

docs/maths.md, "Proving a stable non-formation equilibrium".  For a floating-point equilibrium
q~ of q' = u(q) (from :func:`navsym.find_equilibria`) and a box X = q~ + [-r, r]^(N n):

1. **existence and uniqueness** (Krawczyk): with Y ~ J_u(q~)^-1 (floating point),
   K(X) = q~ - Y u(q~) + (I - Y J_u(X)) (X - q~); if K(X) lies in the interior of X, u has exactly
   one zero q* in X.  u(q~) and the interval Jacobian J_u(X) are evaluated in arb (python-flint
   ball arithmetic, rigorous) on the model's own SX graphs of u and du/dq (the same expression
   graph the simulator runs), instruction by instruction;
2. **not the formation**: gamma_d > 0 on X (arb lower bound);
3. **stability** (Lyapunov): with P from A^T P + P A = -I at A = mid J_u(X) (floating point,
   symmetrised), P is positive definite and -(J^T P + P J) is positive definite for every J in
   the interval matrix J_u(X), both decided by interval Cholesky in arb (every pivot's lower
   bound > 0).  Then J_u(q*) (in J_u(X)) has every eigenvalue in the open left half plane, q* is
   asymptotically stable, and its basin is an open set that never reaches the formation: almost
   global convergence fails for that scenario.

Each step is a **proof** (outward-rounded ball arithmetic); a step that cannot be decided makes
the result "undecided", never "false".  Valid for models without translation symmetry (isolated
equilibria: obstacles or an active boundary term); with translation symmetry J_u is singular and
step 1 is undecided.  The statement is about the model as built: the scenario's parameters are
the doubles stored in it.

Example
-------
>>> import navsym
>>> from navsym.equilibrium_proof import prove_stable_equilibrium
>>> m = navsym.build_model(navsym.load_scenario("diamond"))
>>> res = navsym.find_equilibria(m, 50, seed=0, basin_radii=())        # doctest: +SKIP
>>> e = next(e for e in res.equilibria if e.kind == "stable")             # doctest: +SKIP
>>> prove_stable_equilibrium(m, e.configuration).status                   # doctest: +SKIP
'proved'
"""

from __future__ import annotations

import dataclasses
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["EquilibriumProof", "ArbFunction", "prove_stable_equilibrium"]


class _Undecided(ArithmeticError):
    pass


class ArbFunction:
    """An SX ``casadi.Function`` evaluated on arb balls (python-flint), instruction by instruction.

    Comparisons decided by the balls give 0 or 1; an undecided one gives the hull [0, 1] and
    ``if_else_zero(c, x)`` then the hull of x and 0 (sound: the result is x or 0).
    """

    def __init__(self, f: ca.Function):
        if not f.is_a("SXFunction"):
            raise TypeError("ArbFunction needs an SX casadi.Function")
        self.f = f
        self.sizes_out = [f.nnz_out(i) for i in range(f.n_out())]
        self.sparsity_out = [f.sparsity_out(i) for i in range(f.n_out())]

    def __call__(self, *inputs: list) -> list[list]:
        from flint import arb

        f = self.f
        work: dict[int, Any] = {}
        outs = [[None] * n for n in self.sizes_out]
        zero, one = arb(0), arb(1)
        half = zero.union(one)

        def cmp(yes: bool, no: bool):
            return one if yes else (zero if no else half)

        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            i = f.instruction_input(k)
            o = f.instruction_output(k)
            if op == ca.OP_OUTPUT:
                outs[o[0]][o[1]] = work[i[0]]
                continue
            if op == ca.OP_CONST:
                v = arb(float(f.instruction_constant(k)))
            elif op == ca.OP_INPUT:
                v = inputs[i[0]][i[1]]
            else:
                a = work[i[0]]
                b = work.get(i[1]) if len(i) > 1 else None
                if op == ca.OP_ADD:
                    v = a + b
                elif op == ca.OP_SUB:
                    v = a - b
                elif op == ca.OP_MUL:
                    v = a * b
                elif op == ca.OP_DIV:
                    v = a / b
                elif op == ca.OP_NEG:
                    v = -a
                elif op == ca.OP_SQ:
                    v = (a * a).nonnegative_part()
                elif op == ca.OP_TWICE:
                    v = 2 * a
                elif op == ca.OP_INV:
                    v = 1 / a
                elif op == ca.OP_SQRT:
                    v = a.sqrt()
                elif op == ca.OP_EXP:
                    v = a.exp()
                elif op == ca.OP_LOG:
                    v = a.log()
                elif op in (ca.OP_POW, ca.OP_CONSTPOW):
                    v = a ** b
                elif op == ca.OP_LT:
                    v = cmp(bool(a < b), bool(a >= b))
                elif op == ca.OP_LE:
                    v = cmp(bool(a <= b), bool(a > b))
                elif op == ca.OP_NOT:
                    v = cmp(bool(a == zero), bool(a == one))
                elif op == ca.OP_IF_ELSE_ZERO:
                    v = b if bool(a == one) else (zero if bool(a == zero) else b.union(zero))
                elif op == ca.OP_FABS:
                    v = abs(a)
                else:
                    raise _Undecided(f"no arb rule for SX operation {op}")
            if not v.is_finite():
                raise _Undecided("a value is not finite on the box (u undefined there?)")
            work[o[0]] = v
        return outs


def _cholesky_pd(M: list[list]) -> bool:
    """Interval Cholesky in arb: True if every symmetric matrix in the (symmetric) ball matrix is PD."""
    n = len(M)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = M[j][j] - sum((L[j][k] * L[j][k] for k in range(j)), start=type(M[0][0])(0))
        if not d > 0:
            return False
        L[j][j] = d.sqrt()
        for i in range(j + 1, n):
            s = M[i][j] - sum((L[i][k] * L[j][k] for k in range(j)), start=type(M[0][0])(0))
            L[i][j] = s / L[j][j]
    return True


@dataclasses.dataclass
class EquilibriumProof:
    """The outcome of :func:`prove_stable_equilibrium`.

    status : "proved" (existence, uniqueness in the box, gamma_d > 0 and stability, all proved) or
    "undecided" (``reason`` says which step could not be decided).
    """

    status: str
    reason: str
    radius: float
    center: list
    gamma_d_lower: float | None = None
    krawczyk_margin: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "reason": self.reason, "box_radius": self.radius, "center": self.center,
                "gamma_d_lower": self.gamma_d_lower, "krawczyk_margin": self.krawczyk_margin,
                "strength": "proof (arb ball arithmetic)" if self.status == "proved" else "undecided",
                "method": "Krawczyk existence test and Lyapunov (interval Cholesky) stability test in arb"}


def _functions(model):
    sc = model.scenario
    nx = sc.n_agents * sc.dim
    q = ca.SX.sym("q", nx)
    p = ca.SX.sym("p", 2)
    sym = model.symbolic
    u = sym["u"](q, p)
    J = ca.densify(ca.jacobian(u, q))
    g = sym["gamma_d"](q, p)
    return (ArbFunction(ca.Function("u", [q, p], [u])), ArbFunction(ca.Function("J", [q, p], [J])),
            ArbFunction(ca.Function("g", [q, p], [g])))


def prove_stable_equilibrium(model, q: Any, radius: float | None = None) -> EquilibriumProof:
    """Prove (arb) that an equilibrium exists in a small box around q, is not the formation, and is stable.

    Parameters
    ----------
    model : NavModel
        Its ``symbolic`` SX functions are evaluated in arb.
    q : array_like (N, n)
        A floating-point equilibrium (e.g. from :func:`navsym.find_equilibria`).
    radius : float, optional
        Half-width of the box (default 1e-8 max(1, max |q|)).
    """
    from flint import arb
    from scipy.linalg import solve_continuous_lyapunov

    q = np.asarray(q, dtype=float).ravel()
    nx = q.size
    r = 1e-8 * max(1.0, float(np.max(np.abs(q)))) if radius is None else float(radius)
    fu, fJ, fg = _functions(model)
    params = [arb(float(v)) for v in np.asarray(model.params, dtype=float)]
    X = [arb(v - r).union(arb(v + r)) for v in q]
    c = [arb(float(v)) for v in q]
    try:
        u_c = fu(c, params)[0]
        J_X = fJ(X, params)[0]           # column-major dense nx x nx
        g_X = fg(X, params)[0][0]
    except _Undecided as exc:
        return EquilibriumProof("undecided", str(exc), r, q.tolist())
    JX = [[J_X[i + nx * j] for j in range(nx)] for i in range(nx)]
    Jmid = np.array([[float(JX[i][j].mid()) for j in range(nx)] for i in range(nx)])
    try:
        Y = np.linalg.inv(Jmid)
    except np.linalg.LinAlgError:
        return EquilibriumProof("undecided", "the Jacobian at the centre is singular (translation symmetry?)", r,
                                q.tolist())
    Ya = [[arb(float(Y[i, j])) for j in range(nx)] for i in range(nx)]
    # K(X) = c - Y u(c) + (I - Y J(X)) (X - c)
    D = [X[j] - c[j] for j in range(nx)]
    margin = np.inf
    for i in range(nx):
        Ki = c[i] - sum((Ya[i][j] * u_c[j] for j in range(nx)), start=arb(0))
        for j in range(nx):
            Mij = (arb(1) if i == j else arb(0)) - sum((Ya[i][k] * JX[k][j] for k in range(nx)), start=arb(0))
            Ki += Mij * D[j]
        lo_gap = float((Ki - (c[i] - r)).lower())
        hi_gap = float(((c[i] + r) - Ki).lower())
        margin = min(margin, lo_gap, hi_gap)
        if not (lo_gap > 0 and hi_gap > 0):
            return EquilibriumProof("undecided", f"Krawczyk: K(X) not inside X in coordinate {i}", r, q.tolist(),
                                    krawczyk_margin=min(lo_gap, hi_gap))
    g_lo = float(g_X.lower())
    if not g_lo > 0:
        return EquilibriumProof("undecided", "gamma_d > 0 not proved on the box", r, q.tolist(), g_lo, margin)
    P = solve_continuous_lyapunov(Jmid.T, -np.eye(nx))
    P = 0.5 * (P + P.T)
    Pa = [[arb(float(P[i, j])) for j in range(nx)] for i in range(nx)]
    if not _cholesky_pd(Pa):
        return EquilibriumProof("undecided", "Lyapunov: P not proved positive definite", r, q.tolist(), g_lo, margin)
    M = [[None] * nx for _ in range(nx)]
    for i in range(nx):
        for j in range(i, nx):
            s = sum((JX[k][i] * Pa[k][j] + Pa[i][k] * JX[k][j] for k in range(nx)), start=arb(0))
            M[i][j] = M[j][i] = -s
    if not _cholesky_pd(M):
        return EquilibriumProof("undecided", "Lyapunov: -(J^T P + P J) not proved positive definite on the box", r,
                                q.tolist(), g_lo, margin)
    return EquilibriumProof("proved", "an equilibrium exists and is unique in the box, gamma_d > 0 there, and "
                                      "every eigenvalue of du/dq there has negative real part", r, q.tolist(),
                            g_lo, margin)
