"""Lemma IV.1, (13)-(14): the lower bound |grad_i gamma_di| >= n_i delta^2 / R.

Derived (agent i with neighbours l, targets a_l = q_l + c_il, m = mean of the a_l):

* gamma_di = n_i |q_i - m|^2 + sum_l |a_l - m|^2 (exact identity), so
  min over q_i of gamma_di = sum_l |a_l - m|^2, which is 0 only when all targets coincide:
  the proof's "min gamma_di = 0" is false for n_i >= 2;
* |grad_i gamma_di|^2 = 4 n_i (gamma_di - min_{q_i} gamma_di) (exact identity): the gradient
  vanishes at q_i = m while every label is large, so the lemma is false for n_i >= 2
  (counterexample in the paper's own triangle scenario, agent 1);
* for n_i = 1: |grad_i gamma_di| = 2 sqrt(gamma_il) > 2 delta, which implies the printed
  delta^2 / R only when delta <= 2R; the proof's |y - x| <= R is false (the minimiser
  x = a_l need not lie in the workspace: |y - x| reaches 2R + |c_il|).
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import dot, grad, is_zero, sqnorm, vec
from .verdict import Verdict, verdict

DIM = 2


def decomposition(n_i: int) -> dict[str, bool]:
    """The two identities above for n_i targets in the plane."""
    q = vec("q", DIM)
    targets = [vec(f"a{l}", DIM) for l in range(n_i)]
    m = sum(targets, sp.zeros(DIM, 1)) / n_i
    g = sum(sqnorm(q - a) for a in targets)
    spread = sum(sqnorm(a - m) for a in targets)
    gr = grad(g, q)
    return {
        "split": is_zero(g - (n_i * sqnorm(q - m) + spread)),
        "grad_norm": is_zero(sqnorm(gr) - 4 * n_i * (g - spread)),
        "grad_at_centroid_zero": all(is_zero(x) for x in gr.subs(dict(zip(q, m)))),
    }


def triangle_counterexample() -> dict:
    """Agent 1 (index 0) of the built-in 'triangle' scenario at the midpoint of its two targets."""
    from navsym.scenario import load_scenario

    sc = load_scenario("triangle")   # offsets as stored (exact binary rationals)
    (_, _, e1), (_, _, e2) = sc.edges
    c01, c02 = sp.Matrix([sp.Rational(float(v)) for v in e1]), sp.Matrix([sp.Rational(float(v)) for v in e2])
    q0 = sp.Matrix([0, 0])
    q1 = sp.Matrix([sp.Rational(7, 20), 0]) - c01
    q2 = sp.Matrix([-sp.Rational(7, 20), 0]) - c02
    l01, l02 = sqnorm(q0 - q1 - c01), sqnorm(q0 - q2 - c02)
    x = 2 * ((q0 - q1 - c01) + (q0 - q2 - c02))
    delta2 = sp.Rational(3, 25)  # 0.12 < both labels (0.1225)
    R = sp.Rational(sc.R)
    return {
        "scenario": "triangle", "agent": "1", "q": [[float(v) for v in p] for p in (q0, q1, q2)],
        "labels": [l01, l02], "delta^2": delta2, "|grad_i gamma_di|": sp.sqrt(sqnorm(x)),
        "paper bound n_i delta^2 / R": 2 * delta2 / R,
    }


def single_edge_counterexample() -> dict:
    """n_i = 1 with a large offset: the printed bound delta^2/R exceeds the true gradient."""
    R = 1
    qi, ql, c = sp.Matrix([-sp.Rational(9, 10), 0]), sp.Matrix([sp.Rational(9, 10), 0]), \
        sp.Matrix([sp.Rational(3, 2), 0])
    lab = sqnorm(qi - ql - c)
    delta2 = sp.Rational(54, 5)  # 10.8 < label 10.89
    x = 2 * (qi - ql - c)
    xmin = ql + c  # the global minimiser of gamma_di over q_i
    return {
        "R": R, "q_i": list(qi), "q_l": list(ql), "c_il": list(c), "label": lab, "delta^2": delta2,
        "|grad_i gamma_di|": sp.sqrt(sqnorm(x)), "paper bound delta^2/R": delta2 / R,
        "minimiser x": list(xmin), "|y - x|": sp.sqrt(sqnorm(qi - xmin)),
    }


@cache
def verdicts() -> tuple[Verdict, ...]:
    d1, d2, d3 = decomposition(1), decomposition(2), decomposition(3)
    tri = triangle_counterexample()
    one = single_edge_counterexample()
    tri_fails = tri["|grad_i gamma_di|"] < tri["paper bound n_i delta^2 / R"] and min(tri["labels"]) > tri["delta^2"]
    one_fails = one["|grad_i gamma_di|"] < one["paper bound delta^2/R"] and one["label"] > one["delta^2"]
    ident = all(v for dd in (d1, d2, d3) for v in dd.values())
    q = vec("q", DIM)
    a = vec("a", DIM)
    exact1 = is_zero(sqnorm(grad(sqnorm(q - a), q)) - 4 * sqnorm(q - a))
    # first-order convexity step: gamma(x) - gamma(y) - grad(y).(x - y) = |x - y|^2 >= 0 (n_i = 1)
    y = vec("y", DIM)
    g = lambda p: sqnorm(p - a)
    conv = is_zero(g(q) - g(y) - dot(grad(g(y), y), q - y) - sqnorm(q - y))
    return (
        verdict(
            "Lemma IV.1 proof: min over q_i of gamma_di is 0", "(14)",
            refutes={"identities for n_i = 1, 2, 3": ident,
                     "triangle witness: labels > delta^2, gradient 0": tri_fails},
            paper="with x the globally optimal argument, gamma_di(x) = 0",
            correct="min_{q_i} gamma_di = sum_l |a_l - m|^2 (a_l = q_l + c_il, m their mean): zero only if"
                    " all targets coincide",
            counterexample={"labels": tri["labels"], "min_q_i gamma_di": sum(tri["labels"]), "n_i": 2},
            explanation=("sympy identity gamma_di = n_i |q_i - m|^2 + sum |a_l - m|^2 for n_i = 1, 2, 3; at"
                         " the triangle "
                         f"counterexample the minimum is the sum of the two labels, "
                         f"{float(sum(tri['labels'])):.6g}, not 0."),
            module=__name__, evidence={"n_i=1": d1, "n_i=2": d2, "n_i=3": d3},
        ),
        verdict(
            "Lemma IV.1 proof: |y - x| <= R", "(14)",
            refutes={"|y - x| > 2R at the witness": bool(one["|y - x|"] > 2 * one["R"])},
            paper="minimising gamma_di(y)/|y - x| gives n_i delta^2 / R (|y - x| at most R)",
            correct="|y - x| <= |y| + |x| with x = q_l + c_il possibly outside the workspace: up to 2R + |c_il|",
            counterexample={k_: one[k_] for k_ in ("R", "q_i", "minimiser x", "|y - x|")},
            explanation=(f"Exact numbers: the minimiser lies at distance {float(one['|y - x|']):.4g} from q_i in a "
                         f"workspace of radius {one['R']}."),
            module=__name__,
        ),
        verdict(
            "Lemma IV.1 for n_i = 1", "(14)", refutes={"witness: label > delta^2, |grad| < delta^2/R": one_fails},
            corrects={"|grad|q - a|^2|^2 = 4|q - a|^2": exact1, "convexity step": conv},
            paper="|grad_i gamma_di| >= n_i delta^2 / R",
            correct="|grad_i gamma_di| = 2 sqrt(gamma_il) > 2 delta; the printed delta^2/R follows only if delta <= 2R",
            counterexample={k_: one[k_] for k_ in ("R", "q_i", "q_l", "c_il", "label", "delta^2",
                                                  "|grad_i gamma_di|", "paper bound delta^2/R")},
            explanation=("sympy: |grad|q - a|^2|^2 = 4|q - a|^2 exactly, and the convexity step holds "
                         f"(gamma(x) - gamma(y) - grad(y).(x - y) = |x - y|^2). With offset {float(one['c_il'][0]):g} "
                         f"in R = {one['R']} the label {float(one['label']):g} > delta^2 = "
                         f"{float(one['delta^2']):g} but "
                         f"|grad| = {float(one['|grad_i gamma_di|']):g} < delta^2/R = "
                         f"{float(one['paper bound delta^2/R']):g}."),
            module=__name__,
        ),
        verdict(
            "Lemma IV.1 for n_i >= 2", "(14)",
            refutes={"identities for n_i = 1, 2, 3": ident,
                     "triangle witness: labels > delta^2, gradient 0": tri_fails},
            paper="gamma_il > delta^2 for all l in N_i implies |grad_i gamma_di| >= n_i delta^2 / R",
            correct=("|grad_i gamma_di|^2 = 4 n_i (gamma_di - min_{q_i} gamma_di); no lower bound follows"
                     " from edge labels "
                     "(the gradient vanishes at the centroid of the targets). A sufficient premise must bound "
                     "|grad_i gamma_di| (or |q_i - m|) itself"),
            counterexample={k_: tri[k_] for k_ in ("scenario", "agent", "q", "labels", "delta^2",
                                                  "|grad_i gamma_di|", "paper bound n_i delta^2 / R")},
            explanation=("Exact: in the built-in triangle scenario (offsets as stored), agent 1 at the midpoint of its "
                         f"targets has both labels {float(min(tri['labels'])):.6g} > delta^2 = "
                         f"{float(tri['delta^2']):g} "
                         f"and gradient {float(tri['|grad_i gamma_di|']):g}, below the claimed "
                         f"{float(tri['paper bound n_i delta^2 / R']):g}."),
            module=__name__,
        ),
    )
