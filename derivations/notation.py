"""Claims of the paper's text that the equation-by-equation modules do not cover.

Each verdict is decided by :func:`derivations.verdict.verdict` from computed checks
(docs/maths.md, claims T1-T8):

* T1 the product in beta over "i, j in {1..N}" includes i = j: b_ii = 0, so beta = 0 everywhere;
* T2 the offsets c_ij must be consistent around every cycle, else gamma_d has no zero;
* T3 (8)'s sum over the neighbour *set* versus the stored edges when (i, j) and (j, i) are both
  stored, and what it does to (11);
* T4 the workspace term beta_i0, named but never defined;
* T5 the index notation: gamma_il / c_il for a neighbour stored as (l, i); the obstacle index k
  (also the tuning parameter) and j (also an agent index);
* T6 u_i = -K d phi_i / d a_i (a_i is not a coordinate);
* T7 the sign of V-dot in the introduction;
* T8 Figure 2's caption ("the gradient of F has a unique maximum").
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import LAMBDA_PAPER, d, grad, inside, is_zero, k, lam, r, sqnorm, vec
from .verdict import Verdict, verdict


def _scenario(name: str):
    from navsym.scenario import load_scenario

    return load_scenario(name)


def _exact(v) -> sp.Matrix:
    return sp.Matrix([sp.Rational(float(x)) for x in v])


def self_pair() -> dict:
    """b_ii: the proximity of an agent to itself (r = 0) with lambda (5), and the triangle start."""
    b_ii = sp.simplify(inside(sp.Integer(0), d, LAMBDA_PAPER))
    sc = _scenario("triangle")
    q = [_exact(p) for p in sc.positions]
    dv, lamv = sp.Rational(sc.d), LAMBDA_PAPER.subs(d, sp.Rational(sc.d))
    prox = lambda a, b: inside(sqnorm(a - b), dv, lamv) if sqnorm(a - b) < dv**2 else sp.Integer(1)
    N = len(q)
    pairs_lt = sp.Mul(*(prox(q[i], q[j]) for i in range(N) for j in range(i + 1, N)))
    pairs_all = sp.Mul(*(inside(sqnorm(q[i] - q[j]), dv, lamv) if i == j else prox(q[i], q[j])
                         for i in range(N) for j in range(N)))
    # ordered pairs i != j: every unordered pair twice
    f = [sp.Function(f"b{i}{j}")(*vec("x", 2)) for i in range(3) for j in range(i + 1, 3)]
    twice = is_zero(sp.Mul(*f) ** 2 - sp.Mul(*(f + f)))
    return {"b_ii (lambda (5))": b_ii, "beta as printed at the triangle start": pairs_all,
            "beta over i < j at the triangle start": pairs_lt, "ordered i != j = (i < j)^2": twice}


def inconsistent_offsets(shift: str = "1/10") -> dict:
    """triangle_complete with c_23 moved by (shift, 0): min gamma_d = |w|^2 / 3 > 0.

    Cycle 1 -> 2 -> 3 -> 1: e_12 + e_23 - e_13 = -w with w = c_12 + c_23 - c_13, so
    gamma_d = sum |e|^2 = sum |e_l + s_l w / 3|^2 + |w|^2 / 3 (s_l = +1, +1, -1).
    """
    sc = _scenario("triangle_complete")
    (_, _, c12), (_, _, c13), (_, _, c23) = sc.edges
    c12, c13, c23 = _exact(c12), _exact(c13), _exact(c23) + sp.Matrix([sp.Rational(shift), 0])
    q = [vec(f"q{i}", 2) for i in range(3)]
    e12, e13, e23 = q[0] - q[1] - c12, q[0] - q[2] - c13, q[1] - q[2] - c23
    gd = sqnorm(e12) + sqnorm(e13) + sqnorm(e23)
    w = c12 + c23 - c13
    sos = sqnorm(e12 + w / 3) + sqnorm(e23 + w / 3) + sqnorm(-e13 + w / 3) + sqnorm(w) / 3
    stored_w = _exact(sc.edges[0][2]) + _exact(sc.edges[2][2]) - _exact(sc.edges[1][2])
    return {"w": list(w), "min gamma_d = |w|^2/3": sqnorm(w) / 3, "identity": is_zero(gd - sos),
            "stored offsets: w": list(stored_w), "shift": shift}


def double_stored_edge() -> dict:
    """Two agents, (0, 1) and (1, 0) both stored, c_10 = -c_01: set reading vs stored-edge reading."""
    q0, q1, c = vec("q0", 2), vec("q1", 2), vec("c", 2)
    lab01, lab10 = sqnorm(q0 - q1 - c), sqnorm(q1 - q0 + c)
    gd = lab01 + lab10
    set_reading = [lab01, lab10]               # N_0 = {1}: one label each (gamma_01, gamma_10)
    stored = [lab01 + lab10, lab01 + lab10]    # every stored edge at i
    witness = {**dict(zip(q0, (1, 0))), **dict(zip(q1, (0, 0))), **dict(zip(c, (0, 0)))}
    gap_set = (gd - sp.Rational(1, 2) * sum(set_reading)).subs(witness)
    grad_set = (grad(gd, q0) - grad(set_reading[0], q0)).subs(witness)
    return {
        "(11) with the set reading at q0 = (1, 0), q1 = 0, c = 0: gamma_d - (1/2) sum gamma_di": gap_set,
        "grad_0 gamma_d - grad_0 gamma_d0 (set reading) there": list(grad_set),
        "(11) with stored edges": is_zero(gd - sp.Rational(1, 2) * sum(stored)),
        "grad (11) with stored edges": all(is_zero(a - b) for a, b in zip(grad(gd, q0), grad(stored[0], q0))),
        "grad_0 gamma_d = 2 grad_0 gamma_d0 (set reading)":
            all(is_zero(a - 2 * b) for a, b in zip(grad(gd, q0), grad(set_reading[0], q0))),
    }


def _positive_coefficients(expr: sp.Expr, x: sp.Symbol) -> bool:
    """expr = p(x) / q(x) with every coefficient of p and q positive: expr > 0 for x > 0 (a proof)."""
    num, den = sp.fraction(sp.together(expr))
    try:
        return all(c > 0 for e in (num, den) for c in sp.Poly(sp.expand(e), x).coeffs())
    except (sp.PolynomialError, TypeError):
        return False


def boundary_term() -> dict:
    """navsym's beta_i0 = b(R - |q_i|): range, zero at the boundary, C^1 at R - |q_i| = d."""
    factored = r**2 * (2 * d**2 - r**2) / (d**4 * (1 + (r**2 - d**2) ** 2))
    rho = sp.Symbol("rho", positive=True)
    inner = d * rho / (1 + rho)    # every r in (0, d)
    scs = {n: _scenario(n) for n in ("triangle", "diamond", "triangle_complete")}
    return {
        "inside branch = r^2 (2d^2 - r^2) / (d^4 (1 + z^2)) (lambda (5))":
            is_zero(inside(r**2, d, LAMBDA_PAPER) - factored),
        "numerator > 0 on (0, d)": _positive_coefficients((2 * d**2 - inner**2) / d**2, rho),
        "1 - beta_i0 = lambda z^2/(1 + z^2) >= 0": is_zero(1 - inside(r**2, d, lam)
                                                             - lam * (r**2 - d**2) ** 2 / ((r**2 - d**2) ** 2 + 1)),
        "value 0 at the boundary (r = 0)": is_zero(inside(sp.Integer(0), d, LAMBDA_PAPER)),
        "slope 0 at r = d (C^1 join with 1)": is_zero(sp.diff(inside(r**2, d, lam), r).subs(r, d)),
        "d < R in every built-in (beta_i0 = 1 near q_i = 0, no kink of |q_i|)":
            all(sp.Rational(sc.d) < sp.Rational(sc.R) for sc in scs.values()),
    }


def label_symmetry() -> bool:
    """gamma_il with c_il := -c_li equals gamma_li identically."""
    qi, ql, c = vec("qi", 3), vec("ql", 3), vec("c", 3)
    return is_zero(sqnorm(qi - ql - (-c)) - sqnorm(ql - qi - c))


def a_i_derivative() -> dict:
    """phi_i has no argument a_i: d phi_i / d a_i = 0, while grad_i phi_i != 0 at the triangle start."""
    sc = _scenario("triangle")
    q = [_exact(p) for p in sc.positions]
    qi = vec("q", 2)
    ai = vec("a", 2)
    labels = [sqnorm(qi - q[j] - _exact(c)) for i, j, c in sc.edges if i == 0]
    gdi = sum(labels)
    # at the start no agent is within d of agent 1 or of the boundary: beta_1 = 1 (checked exactly)
    dv, R = sp.Rational(sc.d), sp.Rational(sc.R)
    far = all(sqnorm(q[0] - q[j]) > dv**2 for j in (1, 2)) and sqnorm(q[0]) < (R - dv) ** 2
    phi_i = gdi * sp.exp(-sp.Integer(1) ** (1 / k))
    lit = [sp.diff(phi_i, a) for a in ai]
    g = [e.subs(dict(zip(qi, q[0]))) for e in grad(phi_i, qi)]
    return {"beta_1 = 1 at the start": far, "d phi_1 / d a_1 (literal)": lit,
            "grad_1 phi_1 at the start": g, "grad nonzero": any(bool(sp.simplify(x) != 0) for x in g)}


def v_dot_sign() -> dict:
    """d/dt V(q(t)) = grad V . q' (chain rule); the printed -grad V . q' with q' = -grad V is |grad V|^2."""
    t = sp.Symbol("t", real=True)
    x = [sp.Function(f"x{j}")(t) for j in range(2)]
    V = sp.Function("V")
    Vt = V(*x)
    chain = sp.diff(Vt, t) - sum(sp.diff(Vt, xi) * sp.diff(xi, t) for xi in x)
    y = vec("y", 2)
    Vq = sqnorm(y)
    gV = grad(Vq, y)
    at = dict(zip(y, (1, 0)))
    qdot = -gV
    return {"chain rule V' = grad V . q'": is_zero(sp.simplify(chain.doit())),
            "V = |q|^2, q = (1, 0), q' = -grad V: true V'": (gV.T * qdot)[0, 0].subs(at),
            "printed -grad V . q'": (-(gV.T * qdot))[0, 0].subs(at)}


def figure2() -> dict:
    """F(z) = -4 lambda z sqrt(z + d^2): F' unbounded at z -> -d^2+, F has the unique maximum."""
    from . import lemma_iv2

    z = lemma_iv2.z
    F = lemma_iv2.F
    dF = sp.diff(F, z)
    lim = sp.limit(dF.subs({lam: LAMBDA_PAPER}).subs(d, sp.Rational(1, 5)), z, -sp.Rational(1, 25), "+")
    crit = [s for s in sp.solve(sp.numer(sp.together(dF)), z)]
    second = sp.simplify(sp.diff(F, z, 2).subs(z, -sp.Rational(2, 3) * d**2))
    return {"lim F'(z), z -> -d^2+ (d = 1/5)": lim, "critical points of F": crit,
            "F'' at -2d^2/3": second, "F(-d^2)": sp.simplify(F.subs(z, -d**2)), "F(0)": F.subs(z, 0)}


@cache
def verdicts() -> tuple[Verdict, ...]:
    M = __name__
    sp_ = self_pair()
    inc = inconsistent_offsets()
    dbl = double_stored_edge()
    bnd = boundary_term()
    ai = a_i_derivative()
    vd = v_dot_sign()
    f2 = figure2()
    gap11 = dbl["(11) with the set reading at q0 = (1, 0), q1 = 0, c = 0: gamma_d - (1/2) sum gamma_di"]
    minw = inc["min gamma_d = |w|^2/3"]
    true_vdot, printed_vdot = vd["V = |q|^2, q = (1, 0), q' = -grad V: true V'"], vd["printed -grad V . q'"]
    crit_all = f2["critical points of F"]
    crit_in = [c for c in crit_all if c != 0]
    lim_f2, second_f2 = f2["lim F'(z), z -> -d^2+ (d = 1/5)"], f2["F'' at -2d^2/3"]
    return (
        verdict("beta's product over all i, j includes i = j", "(3)",
                paper="beta = prod_{i,k} beta_ik prod_{i,j} b_ij, i, j in {1..N}",
                correct="the product must run over unordered pairs i < j (navsym): b_ii = 0 makes beta = 0 "
                        "everywhere (phi = gamma_d, no repulsion at all), and ordered pairs i != j square every b_ij",
                refutes={"b_ii = 0 with lambda (5)": sp_["b_ii (lambda (5))"] == 0,
                         "beta as printed = 0 at the triangle start":
                             sp_["beta as printed at the triangle start"] == 0},
                corrects={"beta over i < j > 0 at the triangle start": bool(sp_["beta over i < j at the triangle start"]
                                                                             > 0),
                          "ordered pairs i != j give (prod_{i<j} b_ij)^2": sp_["ordered i != j = (i < j)^2"]},
                counterexample={"scenario": "triangle", "b_ii": sp_["b_ii (lambda (5))"],
                                "beta as printed": sp_["beta as printed at the triangle start"],
                                "beta over i < j": sp_["beta over i < j at the triangle start"]},
                explanation=(f"sympy: the proximity at r = 0 with lambda (5) is {sp_['b_ii (lambda (5))']}; exact "
                             f"rationals of the triangle's start give beta = "
                             f"{sp_['beta as printed at the triangle start']}"
                             f" as printed and {sp_['beta over i < j at the triangle start']} over i < j."),
                module=M, evidence=sp_),
        verdict("the offsets c_ij must be consistent", "Def. II.1, (3)",
                paper="gamma_d vanishes only in the desired formation (any labels c_ij)",
                correct="gamma_d has a zero only if the offsets are consistent (c_ij = p_i - p_j for one shape p: "
                        "their signed sum around every cycle is 0); otherwise min gamma_d > 0, e.g. |w|^2/3 on a "
                        "3-cycle with cycle sum w, and phi has no zero (navsym's Scenario rejects inconsistent offsets "
                        "unless allow_inconsistent_offsets = true)",
                refutes={"gamma_d = sum of squares + |w|^2/3 (identity)": inc["identity"],
                         "|w|^2/3 > 0": bool(minw > 0)},
                corrects={"the stored triangle_complete offsets have cycle sum 0": all(
                    x == 0 for x in inc["stored offsets: w"])},
                counterexample={"scenario": "triangle_complete with c_23 + (1/10, 0)", "w": inc["w"],
                                "min gamma_d": minw},
                explanation=(f"sympy identity gamma_d = sum_l |e_l + s_l w/3|^2 + |w|^2/3 on the cycle 1->2->3->1 "
                             f"(e_12 + e_23 - e_13 = -w); with c_23 moved by {inc['shift']} the minimum is "
                             f"{minw} > 0. The paper never states the requirement (its conclusion calls c_ij's "
                             f"structure future work)."),
                module=M, evidence={k_: v for k_, v in inc.items()}),
        verdict("(8) over the neighbour set vs stored edges, and (11)", "(8), (11)",
                paper="gamma_di = sum_{l in N_i} gamma_il and gamma_d = (1/2) sum_i gamma_di",
                correct="read as a sum over the neighbour *set*, (8) counts an edge stored as both (i, j) and (j, i) "
                        "once, gamma_d counts it twice and (11) fails (grad_i gamma_d = 2 grad_i gamma_di); (11) holds "
                        "when gamma_di sums every stored edge at i (navsym's decision)",
                refutes={"(11) violated at the witness (set reading)": bool(gap11 != 0)},
                corrects={"(11) with stored edges": dbl["(11) with stored edges"],
                          "grad_i gamma_d = grad_i gamma_di with stored edges": dbl["grad (11) with stored edges"]},
                counterexample={"agents": 2, "edges": "(0, 1) and (1, 0), c_10 = -c_01", "q0": [1, 0], "q1": [0, 0],
                                "c_01": [0, 0], "gamma_d - (1/2) sum gamma_di": gap11},
                explanation=(f"sympy, symbolic positions and offset: with the set reading gamma_d - (1/2) sum gamma_di "
                             f"= {gap11} at the witness and grad_0 gamma_d = 2 grad_0 gamma_d0 identically "
                             f"({dbl['grad_0 gamma_d = 2 grad_0 gamma_d0 (set reading)']}); with stored edges both "
                             "identities of (11) hold."),
                module=M, evidence=dbl),
        verdict("the workspace term beta_i0", "(3), (4)",
                paper="the boundary of the workspace is represented by beta_i0 (t = 0)",
                correct="beta_i0 = b(R - |q_i|) for 0 < R - |q_i| < d, 1 for R - |q_i| >= d and 0 on or beyond the "
                        "boundary (navsym): in [0, 1], zero exactly at the boundary, C^1 where it joins 1, smooth "
                        "at q_i = 0 because d < R",
                gap="beta_i0 is named but never defined", corrects=bnd,
                explanation="sympy: the factorisation, 1 - beta >= 0, the zero at r = 0 and the zero "
                            "slope at r = d for "
                            "the distance r = R - |q_i| to the boundary sphere; d < R checked for every built-in.",
                module=M),
        verdict("index notation: gamma_il, c_il and the obstacle index", "(3), (8), (9), (13), (19)-(21)",
                paper="gamma_il = ||q_i - q_l - c_il||^2 for l in N_i; obstacles indexed by k in (3), (9) and by j "
                      "in (19)-(21)",
                correct="labels exist only for stored edges (i, j); for a neighbour stored as (l, i), gamma_il means "
                        "gamma_li with c_il := -c_li (identical); obstacles should carry one index t, distinct from "
                        "the tuning k and the agent index j",
                gap="gamma_il and c_il are undefined for edges stored as (l, i); k and j are reused as "
                    "obstacle indices",
                corrects={"||q_i - q_l + c_li||^2 = ||q_l - q_i - c_li||^2": label_symmetry()},
                explanation="sympy identity of the two readings of the label.", module=M),
        verdict("u_i = -K d phi_i / d a_i", "Sec. II",
                paper="u_i = -K d phi_i / d a_i = -K grad_i phi_i",
                correct="u_i = -K d phi_i / d q_i = -K grad_i phi_i (a_i is the vector field of Prop. IV.3, not a "
                        "coordinate)",
                refutes={"beta_1 = 1 at the triangle start": ai["beta_1 = 1 at the start"],
                         "literal d phi_1 / d a_1 = 0": all(x == 0 for x in ai["d phi_1 / d a_1 (literal)"]),
                         "grad_1 phi_1 != 0 there": ai["grad nonzero"]},
                corrects={"(10) is grad_i phi_i": __import__(f"{__package__}.eq10_grad_phi_i",
                                                             fromlist=["x"]).nav_gradient_identity()},
                counterexample={"scenario": "triangle (start)", "d phi_1/d a_1": ai["d phi_1 / d a_1 (literal)"],
                                "grad_1 phi_1": ai["grad_1 phi_1 at the start"]},
                explanation="Read literally the derivative with respect to a_i vanishes (phi_i has no argument a_i) "
                            "while grad_1 phi_1 at the triangle's start is the exact vector shown.",
                module=M),
        verdict("the sign of V-dot", "Sec. I",
                paper="any control scheme which makes V' = -grad V . q' < 0 also solves the problem",
                correct="V' = grad V . q' (chain rule); the condition is grad V . q' < 0",
                refutes={"chain rule": vd["chain rule V' = grad V . q'"],
                         "printed expression has the opposite sign of V'": bool(true_vdot < 0 < printed_vdot)},
                corrects={"chain rule V' = grad V . q'": vd["chain rule V' = grad V . q'"]},
                counterexample={"V": "|q|^2", "q": [1, 0], "q'": "-grad V", "V'": true_vdot,
                                "printed -grad V . q'": printed_vdot},
                explanation=f"sympy chain rule; for V = |q|^2 at q = (1, 0) under q' = -grad V the true V' is "
                            f"{true_vdot} while the printed expression gives {printed_vdot}.",
                module=M, evidence=vd),
        verdict("Figure 2's caption", "Fig. 2, (17)",
                paper="the gradient of F has a unique maximum",
                correct="F (not its gradient) has a unique maximum on (-d^2, 0), at z = -2d^2/3; F' is unbounded "
                        "as z -> -d^2",
                refutes={"F' -> oo at z -> -d^2+": f2["lim F'(z), z -> -d^2+ (d = 1/5)"] == sp.oo},
                corrects={"one interior critical point -2d^2/3": len(crit_in) == 1
                          and is_zero(crit_in[0] + sp.Rational(2, 3) * d**2),
                          "F'' < 0 there": bool(f2["F'' at -2d^2/3"].is_negative),
                          "F = 0 at both ends": f2["F(-d^2)"] == 0 and f2["F(0)"] == 0},
                counterexample={"d": "1/5", "lim F'(z), z -> -d^2+": f2["lim F'(z), z -> -d^2+ (d = 1/5)"]},
                explanation=f"sympy: lim F' = {lim_f2} at the left end; the critical points of F are {crit_all}, "
                            f"F''(-2d^2/3) = {second_f2}.",
                module=M, evidence=f2),
    )
