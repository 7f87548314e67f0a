"""Safety claims of the abstract and conclusion: is phi a barrier, how does repulsion behave.

Derived (beta ~ 2 r^2 / (d^2 (1 + d^4)) at contact, r the distance):

* at contact phi = gamma_d (beta = 0), away from everything phi = gamma_d / e: phi is no barrier.
  A formation translated so that one agent sits on an obstacle has gamma_d = 0, hence phi = 0,
  the global minimum: every sublevel set of phi contains collisions;
* the repulsive term (gamma/k) beta^(1/k-1) |grad beta| behaves like r^(2/k - 1): it tends to 0 for
  k < 2, to gamma sqrt(2) / (d sqrt(1 + d^4)) for k = 2, to infinity for k > 2; so grad phi does not
  extend continuously to contact for k >= 2 (the paper's continuity sentence is about r = d, where it
  holds; contact is outside the free space), and for k <= 2 a bounded (k = 2) or vanishing (k < 2) repulsion
  lets the attraction drive an agent into an obstacle: collision avoidance is not guaranteed for the
  paper's own k = 2 and k = 1.2;
* as k -> oo, beta^(1/k) -> 1 for beta > 0: phi -> gamma_d / e and the repulsion -> 0 pointwise;
* "decreasing k from 2 to 1.2 makes the proximity functions stronger" holds only where beta > 0.216.
"""

from __future__ import annotations

from functools import cache

import sympy as sp

from ._sym import LAMBDA_PAPER, d, inside, k, r
from .verdict import Check, Verdict, verdict

BETA = sp.factor(inside(r**2, d, LAMBDA_PAPER))
SLOPE = sp.diff(BETA, r)


def repulsion_limit(kv: sp.Expr) -> sp.Expr:
    """lim_{r -> 0+} beta^(1/k - 1) dbeta/dr (times gamma/k it is the repulsive term)."""
    return sp.limit(BETA ** (1 / kv - 1) * SLOPE, r, 0, "+")


def contact_values() -> dict[str, sp.Expr]:
    g, b = sp.symbols("gamma_d beta", nonnegative=True)
    phi = g * sp.exp(-b ** (1 / k))
    return {"phi at contact": phi.subs(b, 0), "phi far": phi.subs(b, 1),
            "phi as k -> oo (beta > 0)": sp.limit(phi.subs(b, sp.Rational(1, 10)), k, sp.oo),
            "repulsion factor as k -> oo": sp.limit(b ** (1 / k - 1) / k, k, sp.oo)}


def diamond_collision_minimum() -> dict:
    """The diamond formation translated so that agent 1 sits on obstacle p1: gamma_d = 0, phi = 0."""
    from navsym.scenario import load_scenario

    sc = load_scenario("diamond")     # offsets and obstacles as stored (exact binary rationals)
    Q = lambda v: tuple(sp.Rational(float(x)) for x in v)
    edges = [(i, j, Q(c)) for i, j, c in sc.edges]
    # the formation's shape from the offsets along a spanning tree rooted at agent 1 (q_j = q_i - c_ij)
    q = {0: (sp.Integer(0), sp.Integer(0))}
    while len(q) < sc.n_agents:
        for i, j, c in edges:
            if i in q and j not in q:
                q[j] = (q[i][0] - c[0], q[i][1] - c[1])
            elif j in q and i not in q:
                q[i] = (q[j][0] + c[0], q[j][1] + c[1])
    shift = Q(sc.obstacles[0])    # put agent 1 on obstacle p1
    q = {a: (p[0] + shift[0], p[1] + shift[1]) for a, p in q.items()}
    gd = sum((q[i][0] - q[j][0] - c[0]) ** 2 + (q[i][1] - q[j][1] - c[1]) ** 2 for i, j, c in edges)
    return {"scenario": "diamond", "q": [[float(v) for v in q[a]] for a in range(sc.n_agents)], "gamma_d": gd,
            "beta": 0, "phi": gd * sp.exp(-sp.Integer(0)), "agent 1 on obstacle p1": [float(v) for v in shift]}


def radial_speed(kv: sp.Expr, gamma: sp.Expr, dv: sp.Expr, rv: sp.Expr) -> sp.Expr:
    """Outward speed of one agent (one edge, label gamma, target straight behind the obstacle), K = 1.

    u . n = -e^(-beta^(1/k)) [x . n - (gamma/k) beta^(1/k-1) beta'] with x . n = 2 sqrt(gamma).
    """
    b = BETA.subs(d, dv)
    sl = SLOPE.subs(d, dv)
    expr = -sp.exp(-b ** (1 / kv)) * (2 * sp.sqrt(gamma) - gamma / kv * b ** (1 / kv - 1) * sl)
    return sp.N(expr.subs(r, rv), 20)


@cache
def verdicts() -> tuple[Verdict, ...]:
    cv = contact_values()
    lims = {str(kv): repulsion_limit(kv) for kv in (sp.Rational(6, 5), 2, 3)}
    lim2 = sp.simplify(lims["2"] - 2 * sp.sqrt(2) / (d * sp.sqrt(1 + d**4)))
    dia = diamond_collision_minimum()
    dv, gam = sp.Rational(1, 5), sp.Rational(1, 20)
    speeds = {f"k={kv}": float(radial_speed(kv, gam, dv, sp.Float("1e-6"))) for kv in (sp.Rational(6, 5), 2)}
    speed3 = float(radial_speed(3, gam, dv, sp.Float("1e-6")))
    kk1, kk2 = sp.Rational(6, 5), 2
    crossover = sp.nsimplify((sp.Rational(kk1) / kk2) ** (1 / (1 / sp.Rational(kk1) - sp.Rational(1, kk2))))
    M = __name__
    return (
        verdict("phi is a barrier (collisions excluded by its sublevel sets)", "(2), abstract",
                refutes={"phi(beta = 0) = gamma_d": cv["phi at contact"] == sp.Symbol("gamma_d", nonnegative=True),
                         "gamma_d = 0 with agent 1 on obstacle p1 (exact)": dia["gamma_d"] == 0},
                paper="beta vanishes at contact so phi keeps agents collision free",
                correct="phi = gamma_d at contact, only e times its value away from obstacles "
                        "(gamma_d/e); a formation placed "
                "with an agent on an obstacle has phi = 0, the global minimum",
                counterexample=dia,
                explanation=f"sympy: phi(beta = 0) = {cv['phi at contact']}, phi(beta = 1) = {cv['phi far']}."
                            f" Exact: the "
                            "diamond translated onto obstacle p1 has gamma_d = 0, so phi = 0 at a collision.",
                module=M, evidence=cv),
        verdict("grad phi at contact (r -> 0): the repulsive term", "(5), (10)",
                gap="'continuous everywhere' is said of r = d; at contact (outside the free space) nothing is stated",
                corrects={"limit 0 for k = 6/5": lims["6/5"] == 0, "finite nonzero limit for k = 2": lim2 == 0,
                          "limit oo for k = 3": lims["3"] == sp.oo},
                paper="grad phi remains continuous everywhere (said of r = d, where it holds: see "
                      "'smoothness of beta_it at"
                " r = d'); read literally 'everywhere' also covers the contact points",
                correct="continuous on the free space (r > 0) and at r = d; at contact it extends "
                        "continuously only for k < 2,"
                " and then the repulsion (gamma/k) beta^(1/k-1) |grad beta| ~ r^(2/k-1) -> 0; for k = 2 it tends to "
                "gamma sqrt(2)/(d sqrt(1+d^4)) (direction-dependent limit: discontinuous), for k > 2 to oo",
                counterexample={"lim beta^(1/k-1) beta' (k = 6/5)": lims["6/5"], "(k = 2)": lims["2"],
                                "(k = 3)": lims["3"]},
                explanation=("sympy limits r -> 0+ of beta^(1/k-1) dbeta/dr for k = 6/5, 2, 3. Contact points lie "
                             "outside the free space, so the paper's sentence (about r = d) stands; the limits say "
                             "what the repulsion does there (consequences: the next row)."),
                module=M),
        verdict("collision avoidance is guaranteed", "abstract, Sec. VI",
                refutes=[Check(f"outward speed < 0 at r = 1e-6, {key} (20-digit evalf)", bool(v < 0), "evidence")
                         for key, v in speeds.items()],
                paper="collision avoidance, both among agents and with obstacles, is guaranteed",
                correct="not for k <= 2 (the paper's runs use k = 2 and k = 1.2): near contact the "
                        "repulsion vanishes (k < 2) "
                "or stays bounded (k = 2) and the attraction wins; for k > 2 the repulsion dominates at contact",
                counterexample={"d": 0.2, "label gamma": float(gam), "distance r": 1e-6, "outward speed": speeds,
                                "k = 3": speed3},
                explanation=("One agent, one edge, target straight behind an obstacle (x . n = 2"
                             " sqrt(gamma)): its outward "
                             "speed at r = 1e-6 is negative for k = 6/5 and k = 2 (it keeps moving into the"
                             " obstacle) and "
                             "positive for k = 3."),
                module=M),
        verdict("obstacle effect as k grows", "(23), Sec. V",
                gap="the paper never says what large k does to the obstacle terms",
                corrects={"phi -> gamma_d/e": cv["phi as k -> oo (beta > 0)"]
                          == sp.exp(-1) * sp.Symbol("gamma_d", nonnegative=True),
                          "repulsion factor -> 0": cv["repulsion factor as k -> oo"] == 0},
                paper="a sufficiently large k makes the local gradients align (and decreasing k "
                      "strengthens the proximity "
                "functions)",
                correct=f"as k -> oo, phi -> gamma_d/e and (1/k) beta^(1/k-1) -> 0 for beta > 0: large "
                        f"k, which (23) demands, "
                f"switches the obstacles off except ever closer to contact; smaller k is stronger only where beta > "
                f"{float(crossover):.4g} (k = 6/5 vs 2)",
                counterexample={"beta crossover (k = 1.2 vs 2)": float(crossover)},
                explanation="sympy limits in k; (1/k1) b^(1/k1-1) = (1/k2) b^(1/k2-1) at b = (k1/k2)^(1/(1/k1-1/k2)).",
                module=M, evidence={"limits": {k_: str(v) for k_, v in cv.items()}}),
    )
