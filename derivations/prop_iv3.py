"""Proposition IV.3: the inner product, its expansion, (22), the k-condition and the bound (23).

Derived:

* P_i = <grad_i phi, grad_i phi_i> = exp(-(beta^(1/k) + beta_i^(1/k))) (x_i - a_i/k)^T (x_i - b_i/k): holds;
* the printed expansion has the wrong sign on a_i^T b_i / k^2 (it is +); (22) is consistent with +;
* {A} <= {B} (AM-GM, equality possible, so '<' is '<='); the identity for {B} holds;
* k > 1/2 is exactly |1 - 1/k| <= 1, which the step needs in general; but a_i = mu_i b_i with
  mu_i = (gamma_d/gamma_di) bar_beta_i^(1/k) >= 0 (from beta = bar_beta_i beta_i), so a_i^T b_i >= 0 and
  the assumption is superfluous;
* the condition k > (1/2)[1 + (|a_i| + |b_i|)^2/|x_i|^2] is sufficient; a sharper one follows from
  a_i = mu_i b_i: P_i e^(...) >= (|x_i| - |b_i|/k)(|x_i| - |a_i|/k), so k > max(|a_i|, |b_i|)/|x_i| suffices;
* |a_i| <= gamma_d |grad_i beta| and |b_i| <= gamma_di |grad_i beta_i| drop beta^(1/k-1) >= 1 (k > 1),
  unbounded near contact: false; |grad_i beta_i| <= |grad_i beta| is reversed: false (a computed
  configuration of the built-in triangle violates all three);
* the proof's own substitutions give k > 1/2 + N^2 Gamma^2 (s+1)^2 G^2 R^2 / (2 n_i^2 delta^4)
  (Gamma = max gamma_di, G = (18)); (23) as printed has R^4 and G instead of Gamma^2 R^2 and G^2;
* (23) (first power of the squared bound (18), no bound on max gamma_di, R^4, (s + 1)) is false: a
  7-agent chain with one obstacle at k equal to (23) has S < 0, i.e. phi increases.
"""

from __future__ import annotations

from functools import cache

import mpmath as mp
import numpy as np
import sympy as sp

from . import _mpeval
from ._sym import dot, is_zero, k, sqnorm, vec
from .verdict import Check, Verdict, verdict

DIM = 3
x, a, b = vec("x", DIM), vec("a", DIM), vec("b", DIM)
TRUE_PRODUCT = dot(x - a / k, x - b / k)
PAPER_EXPANSION = dot(x, x) - dot(x, a + b) / k - dot(a, b) / k**2
CORRECT_EXPANSION = dot(x, x) - dot(x, a + b) / k + dot(a, b) / k**2
A_EXPR = dot(x, a + b) - dot(a, b) / k
B_EXPR = sp.Rational(1, 2) * (dot(x, x) + dot(a, a) + dot(b, b) + 2 * (k - 1) / k * dot(a, b))

# (23) as printed, symbolic
N_, R_, s_, d_, n_i, delta = sp.symbols("N R s d n_i delta", positive=True)
PAPER_23 = sp.Rational(1, 2) + 2 * N_**2 * R_**4 * (s_ + 1) ** 2 * (8 * (1 + d_**4) / (3 * sp.sqrt(3) * d_**7)) / (
    n_i**2 * delta**4)


# what the proof's own chain gives: Gamma = max gamma_di, G = (18)'s printed value
Gamma, G_, ax, bx, gb, xn = sp.symbols("Gamma G a_norm b_norm grad_beta_norm x_norm", positive=True)
PAPER_CONDITION = sp.Rational(1, 2) * (1 + (ax + bx) ** 2 / xn**2)       # k > this, from (22)
PAPER_INTERMEDIATE = sp.Rational(1, 2) + N_**2 * Gamma**2 * gb**2 / (2 * xn**2)  # printed line before (23)


def chain_bound() -> dict[str, sp.Expr]:
    """Assemble (23) from the proof's own steps, exactly as they are stated.

    |a_i|, |b_i| <= (N/2) Gamma |grad_i beta| (printed), |grad_i beta| <= (s + 1) G (21),
    |x_i| >= n_i delta^2 / R (14): each bound is substituted at its worst value.
    """
    step1 = PAPER_CONDITION.subs({ax: N_ / 2 * Gamma * gb, bx: N_ / 2 * Gamma * gb})
    derived = step1.subs({gb: (s_ + 1) * G_, xn: n_i * delta**2 / R_})
    printed = PAPER_23.subs(8 * (1 + d_**4) / (3 * sp.sqrt(3) * d_**7), G_)
    return {
        "intermediate": sp.simplify(step1), "intermediate matches print": is_zero(step1 - PAPER_INTERMEDIATE),
        "derived (23)": sp.factor(derived - sp.Rational(1, 2)) + sp.Rational(1, 2), "printed (23)": printed,
        "printed/derived excess": sp.simplify((printed - sp.Rational(1, 2)) / (derived - sp.Rational(1, 2))),
        "derived with Gamma = 2R, G^2 -> G minus printed":
            sp.simplify(derived.subs(Gamma, 2 * R_).subs(G_**2, G_) - printed),
    }


def ab_bound_counterexample() -> dict:
    """Built-in triangle at k = 2: the printed bounds on |a_i|, |b_i| fail at a concrete configuration.

    Agent 1 (index 0) is 0.1 from agent 2, and agent 2 is 0.1 from agent 3 (so bar_beta_1 < 1).
    Evaluated with the mpmath implementation (30 digits); tests cross-check with CasADi.
    """
    from navsym.scenario import load_scenario

    sc = load_scenario("triangle")
    offsets = [(i, j, tuple(float(v) for v in c)) for i, j, c in sc.edges]
    q = [(0.0, 0.3), (0.0, 0.2), (0.1, 0.2)]
    ev = _mpeval.evaluate(q, offsets, [], sc.R, repr(sc.d), sc.k, dps=30)
    nrm = lambda v: float(mp.sqrt(sum(t * t for t in v)))
    gd, gdi = float(ev["gamma_d"]), float(ev["gamma_di"][0])
    N, gam_max = sc.n_agents, max(float(v) for v in ev["gamma_di"])
    gbeta, gbeta_i = nrm(ev["grad_beta"][0]), nrm(ev["grad_beta_i"][0])
    # the same formulas on arb balls (python-flint): the margins of the witness, proved
    eb = _mpeval.evaluate(q, offsets, [], sc.R, repr(sc.d), sc.k, dps=30, arith="arb")
    anrm = lambda v: sum(t * t for t in v).sqrt()  # noqa: E731
    gda, gdia = eb["gamma_d"], eb["gamma_di"][0]
    ratio_a = anrm(eb["a"][0]) / (gda * anrm(eb["grad_beta"][0]))
    ratio_b = anrm(eb["b"][0]) / (gdia * anrm(eb["grad_beta_i"][0]))
    ratio_g = anrm(eb["grad_beta_i"][0]) / anrm(eb["grad_beta"][0])
    proved = {"|a_1| / (gamma_d |grad_1 beta|) lower bound (arb)": float(ratio_a.lower()),
              "|b_1| / (gamma_d1 |grad_1 beta_1|) lower bound (arb)": float(ratio_b.lower()),
              "|grad_1 beta_1| / |grad_1 beta| lower bound (arb)": float(ratio_g.lower())}
    return {"scenario": "triangle", "k": float(sc.k), "q": q, "agent": "1", "beta": float(ev["beta"]), **proved,
            "beta_1": float(ev["beta_i"][0]), "bar_beta_1": float(ev["bar_beta"][0]), "gamma_d": gd,
            "gamma_d1": gdi, "|a_1|": nrm(ev["a"][0]), "gamma_d |grad_1 beta|": gd * gbeta,
            "|b_1|": nrm(ev["b"][0]), "gamma_d1 |grad_1 beta_1|": gdi * gbeta_i,
            "(N/2) max gamma_di |grad_1 beta|": N / 2 * gam_max * gbeta,
            "|grad_1 beta|": gbeta, "|grad_1 beta_1|": gbeta_i}


def inner_product_identity() -> bool:
    g, gi, B, Bi = sp.symbols("gamma gamma_i beta beta_i", positive=True)
    gb, gbi = vec("gb", DIM), vec("gbi", DIM)
    grad_phi = sp.exp(-B ** (1 / k)) * (x - g / k * B ** (1 / k - 1) * gb)
    grad_phi_i = sp.exp(-Bi ** (1 / k)) * (x - gi / k * Bi ** (1 / k - 1) * gbi)
    aa, bb = g * B ** (1 / k - 1) * gb, gi * Bi ** (1 / k - 1) * gbi
    return is_zero(dot(grad_phi, grad_phi_i) - sp.exp(-(B ** (1 / k) + Bi ** (1 / k))) * dot(x - aa / k, x - bb / k))


def a_parallel_b() -> bool:
    """a_i = mu_i b_i with mu_i = (gamma_d/gamma_di) bar_beta^(1/k), given beta = bar_beta beta_i."""
    gd, gdi, bbar, bi = sp.symbols("gamma_d gamma_di bar_beta beta_i", positive=True)
    gbi = vec("gbi", DIM)
    ai = gd * (bbar * bi) ** (1 / k - 1) * (bbar * gbi)
    bi_vec = gdi * bi ** (1 / k - 1) * gbi
    mu = gd / gdi * bbar ** (1 / k)
    simp = lambda e: sp.powsimp(sp.expand_power_base(e, force=True), force=True)
    return all(is_zero(simp(u - mu * w)) for u, w in zip(ai, bi_vec))


def sharp_factorization() -> bool:
    """With a = mu v k, b = v k and x parallel to v: (x - a/k).(x - b/k) = (|x| - |v|)(|x| - mu |v|)."""
    X, V, mu = sp.symbols("X V mu", positive=True)
    return is_zero((X**2 - (1 + mu) * X * V + mu * V**2) - (X - V) * (X - mu * V))


def k_half_role() -> sp.Set:
    """{k > 0 : |1 - 1/k| <= 1}."""
    kk = sp.Symbol("kk", positive=True)
    return sp.solveset(sp.Abs(1 - 1 / kk) <= 1, kk, sp.Interval.open(0, sp.oo))


N_SAMPLES = 2000


def paper_condition_sufficient(samples: int = N_SAMPLES, seed: int = 7) -> int:
    """Random vectors: count violations of P > 0 when k > (1/2)(1 + (|a|+|b|)^2/|x|^2)."""
    rng = np.random.default_rng(seed)
    bad = 0
    for _ in range(samples):
        xv, av, bv = rng.normal(size=(3, DIM)) * rng.uniform(0.1, 10, size=(3, 1))
        kk = 0.5 * (1 + (np.linalg.norm(av) + np.linalg.norm(bv)) ** 2 / (xv @ xv)) * (1 + 1e-9)
        if (xv - av / kk) @ (xv - bv / kk) <= 0:
            bad += 1
    return bad


def chain_counterexample(k_value: float | None = None, eps: str = "0.05", M: int = 6, dps: int = 60) -> dict:
    """A chain of M + 1 agents, one obstacle: S < 0 at k = (23) (or at a given k > 2).

    Agent 0 sits right above an obstacle with its goal behind it; the others are far from
    everything, their labels decaying along the chain like cos(pi l / (2M)) so their own
    P_j are small.  The distance r of agent 0 to the obstacle solves |b_0|/k = |x_0| (1 + mu)/(2 mu),
    the minimiser of (|x| - |b|/k)(|x| - mu |b|/k).
    """
    with mp.workdps(dps):
        e = mp.mpf(eps)
        s = [mp.cos(mp.pi * l / (2 * M)) for l in range(M)]
        c = (-0.25, 0.0)
        q = [(mp.mpf("-0.75"), mp.mpf(0))]
        for l in range(M):
            q.append((q[-1][0] - c[0], q[-1][1] - e * s[l]))
        labels = [(e * s[l]) ** 2 for l in range(M)]
        delta2 = min(labels) * mp.mpf("0.99")
        N, R, d, nobs = M + 1, 1, mp.mpf("0.2"), 1
        if k_value is None:
            kk = float(PAPER_23.subs({N_: N, R_: R, s_: nobs, d_: sp.Rational(1, 5), n_i: 1,
                                      delta: sp.sqrt(sp.Float(delta2, 30))}))
            kk = float(np.nextafter(kk, np.inf))
        else:
            kk = float(k_value)
        km = mp.mpf(kk)
        gd, gd0 = sum(labels), labels[0]
        mu = gd / gd0
        X = 2 * e * s[0]
        target = X * (1 + mu) / (2 * mu)
        lam = (1 + d**4) / d**4

        def logV(lr):
            r = mp.e**lr
            w, z = r * r / (d * d), r * r - d * d
            beta = w * (2 - w) / (1 + z * z)
            slope = 4 * lam * r * (-z) / (1 + z * z) ** 2
            return mp.log(gd0 * beta ** (1 / km - 1) * slope / km) - mp.log(target)

        r = mp.e ** mp.findroot(logV, mp.log(4 * mu * gd0 / (km * X * (1 + mu))))
        positions = [(float(px), float(py)) for px, py in q]
        positions[0] = (-0.75, float(r))
        edges = [(l, l + 1, c) for l in range(M)]
        ev = _mpeval.evaluate(positions, edges, [(-0.75, 0.0)], R, "0.2", kk, dps=dps)
        return {
            "positions": positions, "edges": edges, "obstacles": [(-0.75, 0.0)], "R": 1.0, "d": 0.2, "k": kk,
            "delta": float(mp.sqrt(delta2)), "labels": [float(v) for v in labels], "distance to obstacle": float(r),
            "P": [float(v) for v in ev["P"]], "S": float(ev["S"]),
        }


def b_step_checks() -> dict[str, bool]:
    """The step {B} <= (1/2)[|x|^2 + (|a| + |b|)^2] with a_i parallel to b_i (a^T b = |a| |b|), and x = 0."""
    X_, A_, B_ = sp.symbols("X A B", nonnegative=True)
    brace_b = (X_**2 + A_**2 + B_**2 + 2 * (k - 1) / k * A_ * B_) / 2
    rhs = (X_**2 + (A_ + B_) ** 2) / 2
    a3, b3 = vec("a", 3), vec("b", 3)
    x0 = sp.zeros(3, 1)
    at_zero = dot(x0 - a3 / k, x0 - b3 / k) - dot(a3, b3) / k**2
    return {"difference": is_zero(rhs - brace_b - A_ * B_ / k),
            "equality at a = 0": is_zero((rhs - brace_b).subs(A_, 0)),
            "x = 0": is_zero(at_zero)}


@cache
def verdicts() -> tuple[Verdict, ...]:
    ip = inner_product_identity()
    exp_right = is_zero(TRUE_PRODUCT - CORRECT_EXPANSION)
    eq22 = is_zero((dot(x, x) - A_EXPR / k) - TRUE_PRODUCT)
    amgm = is_zero((dot(x, x) + sqnorm(a + b)) / 2 - dot(x, a + b) - sqnorm(x - a - b) / 2)
    bexp = is_zero(((dot(x, x) + sqnorm(a + b)) / 2 - dot(a, b) / k) - B_EXPR)
    par = a_parallel_b()
    sharp = sharp_factorization()
    khalf = k_half_role()
    bad = paper_condition_sufficient()
    ce = chain_counterexample()
    ce3 = chain_counterexample(3.0)
    xv = sp.Matrix([1, 0, 0])
    num = {"x": [1, 0, 0], "a": [1, 0, 0], "b": [1, 0, 0], "k": 1,
           "(x - a/k).(x - b/k)": TRUE_PRODUCT.subs({**dict(zip(x, xv)), **dict(zip(a, xv)), **dict(zip(b, xv)), k: 1}),
           "paper expansion": PAPER_EXPANSION.subs({**dict(zip(x, xv)), **dict(zip(a, xv)), **dict(zip(b, xv)), k: 1})}
    chain = chain_bound()
    exp_wrong = (num["(x - a/k).(x - b/k)"] - num["paper expansion"]).is_zero is False   # exact witness
    excess_at = chain["printed/derived excess"].subs({R_: 1, G_: 2, Gamma: 1})
    ab = ab_bound_counterexample()
    b_gap = b_step_checks()
    M = __name__
    return (
        verdict("inner product <grad_i phi, grad_i phi_i>", "Prop. IV.3", holds={"identity": ip}, paper=
                "[grad_i gamma_di - (gamma_d/k) beta^(1/k-1) grad_i beta]^T [grad_i gamma_di - (gamma_di/k)"
                " beta_i^(1/k-1) "
                "grad_i beta_i] / e^(beta^(1/k) + beta_i^(1/k))", correct="holds",
                explanation="sympy: the product of (12) and (10) with symbolic vectors equals the printed formula.",
                module=M),
        verdict("expansion of (x_i - a_i/k)^T (x_i - b_i/k)", "Prop. IV.3",
                refutes={"printed expansion differs at x = a = b = e_1, k = 1": exp_wrong},
                corrects={"expansion with + a^T b / k^2": exp_right},
                paper="x^T x - (1/k) x^T (a + b) - (1/k^2) a^T b", correct="x^T x - (1/k) x^T (a + b) + (1/k^2) a^T b",
                counterexample=num, explanation="sympy expansion; the sign of the last term is +. (22) uses"
                                                " the + sign.",
                module=M),
        verdict("sufficient condition (22)", "(22)", holds={"identity": eq22},
                paper="|x_i|^2 > (1/k)[x_i^T (a_i + b_i) - (1/k) a_i^T b_i]", correct="holds (equivalent to the correct"
                                                                        " expansion > 0)",
                explanation="sympy: |x|^2 - {A}/k equals (x - a/k).(x - b/k) identically.", module=M),
        verdict("bound {A} < {B}", "Prop. IV.3",
                refutes={"equality at x = a + b: (|x|^2 + |a+b|^2)/2 - x.(a+b) = |x - a - b|^2/2": amgm},
                corrects={"{B} expression": bexp, "AM-GM identity": amgm},
                paper="{A} < (|x|^2 + |a + b|^2)/2 - (1/k) a^T b = (1/2)[|x|^2 + |a|^2 + |b|^2 + 2 ((k-1)/k) a^T b]",
                correct="'<=' (equality when x_i = a_i + b_i); the expression for {B} is right",
                counterexample={"x": "a + b", "gap": 0},
                explanation="sympy: (|x|^2 + |a+b|^2)/2 - x.(a+b) = |x - a - b|^2/2 >= 0, zero at x = a + b.",
                module=M),
        verdict("role of k > 1/2", "Prop. IV.3",
                refutes={"equality {B} = (1/2)[|x|^2 + (|a| + |b|)^2] at a_i = 0 (a_i parallel to b_i)":
                         b_gap["equality at a = 0"]},
                corrects={"{k : |1 - 1/k| <= 1} = [1/2, oo)": khalf == sp.Interval(sp.Rational(1, 2), sp.oo),
                          "a_i = mu_i b_i": par,
                          "(1/2)[|x|^2 + (|a| + |b|)^2] - {B} = |a| |b| / k >= 0 (a_i parallel to b_i)":
                          b_gap["difference"]},
                paper="assuming k > 1/2, {B} < (1/2)[|x|^2 + (|a| + |b|)^2]",
                correct="'<=', not '<': since a_i = mu_i b_i (mu_i >= 0), (1/2)[|x|^2 + (|a| + |b|)^2] - {B} = "
                        "|a_i| |b_i| / k >= 0 for every k > 0, with equality when a_i = 0 or b_i = 0 (nothing "
                        "within d of agent i); {k > 0 : |1 - 1/k| <= 1} = [1/2, oo)",
                counterexample={"a_i": 0, "gap": 0},
                explanation=f"sympy solveset gives {khalf}; a_i = (gamma_d/gamma_di) bar_beta_i^(1/k) b_i identically; "
                            "with a_i^T b_i = |a_i| |b_i| the difference of the two sides is |a_i| |b_i| / k "
                            "(sympy identity), zero at a_i = 0.",
                module=M),
        verdict("condition on k from (22)", "Prop. IV.3",
                gap="the step divides by |x_i|^2 and needs x_i = grad_i gamma_di != 0, which the proof does not "
                    "state (x_i = 0 at agent i's local formation: there P_i e^(...) = a_i^T b_i / k^2 >= 0)",
                corrects={"(22) identity": eq22, "AM-GM step": amgm, "{B} expression": bexp,
                          "|1 - 1/k| <= 1 for k >= 1/2": khalf == sp.Interval(sp.Rational(1, 2), sp.oo),
                          "sharp factorization": sharp, "at x_i = 0: (x - a/k).(x - b/k) = a.b / k^2": b_gap["x = 0"]},
                evidence={"random (x, a, b) just above the condition with P <= 0": bad},
                paper="k > (1/2)[1 + (|a_i| + |b_i|)^2 / |x_i|^2]",
                correct="for x_i != 0: sufficient; sharper: k > max(|a_i|, |b_i|) / |x_i|, because "
                "P_i e^(beta^(1/k)+beta_i^(1/k)) >= (|x_i| - |b_i|/k)(|x_i| - |a_i|/k) when a_i = mu_i b_i",
                explanation=f"Proof: the chain (22), AM-GM and Cauchy-Schwarz with |1 - 1/k| <= 1 (sympy identities); "
                            f"{N_SAMPLES} random (x, a, b) at k just above the condition: {bad} with P <= 0; the sharp "
                            "factorization X^2 - (1+mu) X V + mu V^2 = (X - V)(X - mu V) is a sympy identity.",
                module=M),
        verdict("bounds on |a_i| and |b_i|", "Prop. IV.3",
                refutes=[Check("|a_1| > gamma_d |grad_1 beta| (arb: the ratio's lower bound > 1)",
                               bool(ab["|a_1| / (gamma_d |grad_1 beta|) lower bound (arb)"] > 1), "proof"),
                         Check("|b_1| > gamma_d1 |grad_1 beta_1| (arb: the ratio's lower bound > 1)",
                               bool(ab["|b_1| / (gamma_d1 |grad_1 beta_1|) lower bound (arb)"] > 1), "proof"),
                         Check("|grad_1 beta| < |grad_1 beta_1| (arb: the ratio's lower bound > 1)",
                               bool(ab["|grad_1 beta_1| / |grad_1 beta| lower bound (arb)"] > 1), "proof"),
                         Check("a_i = mu_i b_i", par)],
                paper="|a_i| <= gamma_d |grad_i beta| <= (N/2) max gamma_di |grad_i beta|, "
                "|b_i| <= gamma_di |grad_i beta_i| <= (N/2) max gamma_di |grad_i beta|",
                correct="|a_i| = gamma_d beta^(1/k-1) |grad_i beta|, |b_i| = gamma_di beta_i^(1/k-1) |grad_i beta_i|:"
                " the factor "
                "beta^(1/k-1) >= 1 for k > 1 is unbounded near contact; and |grad_i beta| = bar_beta_i |grad_i beta_i| "
                "<= |grad_i beta_i| (the second chain is reversed). gamma_d <= (N/2) max gamma_di holds",
                counterexample=ab,
                explanation=(f"Built-in triangle, k = 2, q = {ab['q']} (agent 1 at 0.1 from agent 2, agent 2 at 0.1"
                             f" from agent 3), mpmath: |a_1| = {ab['|a_1|']:.6g} > gamma_d |grad_1 beta| = "
                             f"{ab['gamma_d |grad_1 beta|']:.6g}; |b_1| = {ab['|b_1|']:.6g} > gamma_d1 |grad_1 beta_1|"
                             f" = {ab['gamma_d1 |grad_1 beta_1|']:.6g}; |grad_1 beta| = {ab['|grad_1 beta|']:.6g} <"
                             f" |grad_1 beta_1| = {ab['|grad_1 beta_1|']:.6g} (bar_beta_1 = {ab['bar_beta_1']:.4g}); "
                             f"both exceed (N/2) max gamma_di |grad_1 beta| = "
                             f"{ab['(N/2) max gamma_di |grad_1 beta|']:.6g}. Proved on arb balls (python-flint, the "
                             f"same formulas): |a_1| / (gamma_d |grad_1 beta|) >= "
                             f"{ab['|a_1| / (gamma_d |grad_1 beta|) lower bound (arb)']:.4g}, |b_1| / (gamma_d1 "
                             f"|grad_1 beta_1|) >= {ab['|b_1| / (gamma_d1 |grad_1 beta_1|) lower bound (arb)']:.4g}, "
                             f"|grad_1 beta_1| / |grad_1 beta| >= "
                             f"{ab['|grad_1 beta_1| / |grad_1 beta| lower bound (arb)']:.4g}. The dropped factor "
                             "beta^(1/k-1) grows like 1/r^(2 - 2/k) at contact."),
                module=M),
        verdict("assembly of (23) from the proof's chain", "(23)",
                refutes={"intermediate line reproduced": chain["intermediate matches print"],
                         "printed/derived excess != 1 at R = 1, G = 2, Gamma = 1": excess_at.is_zero is False,
                         "equal after Gamma -> 2R, G^2 -> G":
                             chain["derived with Gamma = 2R, G^2 -> G minus printed"] == 0},
                paper="k > 1/2 + N^2 max{gamma_di}^2 |grad_i beta|^2 / (2 |x_i|^2) and, using (21) and (14), (23)",
                correct=f"the chain's own substitutions give k > {chain['derived (23)']} (Gamma = max "
                        f"gamma_di, G = (18)); "
                "(23) instead has R^4 for Gamma^2 R^2 (as if Gamma = 2R, a length for a squared length), G for G^2,"
                " and Gamma is never bounded",
                counterexample={"printed/derived": chain["printed/derived excess"],
                                "derived at Gamma = 2R, G^2 -> G, minus printed": 0},
                explanation=("sympy: substituting |a_i|, |b_i| <= (N/2) Gamma |grad_i beta| into k > (1/2)[1 + "
                             "(|a_i| + |b_i|)^2/|x_i|^2] reproduces the printed intermediate line exactly; then "
                             "|grad_i beta| <= (s+1) G and |x_i| >= n_i delta^2/R give the derived bound; the printed "
                             f"(23) is {chain['printed/derived excess']} times its k-excess over 1/2, and equals it "
                             "exactly after Gamma -> 2R and G^2 -> G."),
                module=M, evidence={k_: v for k_, v in chain.items()}),
        verdict("the bound (23) and Proposition IV.3", "(23)",
                refutes=[Check("S < 0 at k = (23) (60-digit mpmath, not interval)", bool(ce["S"] < 0), "evidence"),
                         Check("S < 0 at k = 3 (60-digit mpmath)", bool(ce3["S"] < 0), "evidence")],
                paper="k > 1/2 + 2 N^2 R^4 (s+1)^2 {8 (1+d^4)/(3 sqrt(3) d^7)} / (n_i^2 delta^4) implies dphi/dt < 0",
                correct=f"no k makes dphi/dt < 0 on {{labels > delta^2}} without a clearance assumption "
                        f"(for every k > 2 a "
                f"configuration with S < 0 exists; at k = (23) the counterexample has agent 1 only "
                f"{ce['distance to obstacle']:.2g} from the obstacle: the paper's premise has no clearance, and with "
                f"a clearance the corrected condition applies); see the corrected sufficient condition (clearance "
                f"epsilon, gradient floor) in derivations/corrected_bound.py; the proof for every k >= 1/2 in the "
                f"paper's own triangle is the row 'Proposition IV.3 in the paper's triangle, no clearance'",
                counterexample={k_: ce[k_] for k_ in ("positions", "obstacles", "R", "d", "k", "delta", "labels",
                                                     "distance to obstacle", "P", "S")},
                explanation=(f"A {len(ce['positions'])}-agent chain (edges l -> l+1, offset "
                             f"{tuple(ce['edges'][0][2])}), {len(ce['obstacles'])} obstacle, d = {ce['d']:g}, R"
                             f" = {ce['R']:g}, every label "
                             f"> delta^2, k = (23) = {ce['k']:.6g}: S = {ce['S']:.6g} < 0 (60-digit mpmath;"
                             f" the CasADi model "
                             f"agrees, tests/test_derivations_crosscheck.py). The same construction at k = 3 gives "
                             f"S = {ce3['S']:.6g}. (23) is also mis-assembled: (18) enters to the first"
                             f" power, max gamma_di is "
                             "never bounded, and the beta^(1/k-1) factor and the b_ij terms are missing."),
                module=M, evidence={"k=3": {k_: ce3[k_] for k_ in ("distance to obstacle", "S", "P")}}),
    )
