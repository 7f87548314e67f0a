"""The corrected per-agent sufficient condition on k (what navsym.bounds.corrected_k_bound evaluates).

This is the second, per-agent statement (P_i > 0 for each agent, given a goal-gradient floor); the
first statement, finite for every formation without any floor, is derivations/aggregate_bound.py
(navsym.bounds.aggregate_k_bound).

Region (assumptions): clearance >= epsilon for agent-agent, agent-obstacle, agent-boundary;
|grad_i gamma_di| >= g_i; gamma_d <= gamma_max; at most m proximity terms per agent;
lambda <= (1 + d^4)/d^4.

Chain (each step an identity or inequality derived here or in prop_iv3 / eq12_grad_phi):

1. a_i = mu_i b_i, mu_i = (gamma_d/gamma_di) bar_beta_i^(1/k) >= 0                (prop_iv3, sympy)
2. P_i e^(beta^(1/k) + beta_i^(1/k)) = <x - mu v, x - v> (v = b_i/k)
      = (|x| - |v|)(|x| - mu |v|) + (1 + mu)(|x||v| - x.v) >= (|x| - |b_i|/k)(|x| - |a_i|/k)
   (sympy identity; Cauchy-Schwarz from the Lagrange identity |x|^2|v|^2 - (x.v)^2 = |x cross v|^2)
3. the product is > 0 when k |x_i| > max(|a_i|, |b_i|)                       (sympy, cases mu <= 1, mu >= 1)
4. max(|a_i|, |b_i|) <= gamma_d beta_i^(1/k-1) |grad_i beta_i|   (gamma_d - gamma_di a sum of squares;
   bar_beta_i^(1/k) <= 1: exp(-w/k) decreases from 1 for w = -log bar_beta_i >= 0)
5. beta_i^(1/k-1) bar_beta_tau = beta_tau^(1/k-1) bar_beta_tau^(1/k) for beta_i = beta_tau bar_beta_tau,
   hence beta_i^(1/k-1) |grad_i beta_i| <= sum_tau h_k(r_tau), h_k = beta^(1/k-1) |beta'|
6. sum_tau h_k(r_tau) <= m H_k(epsilon) on the clearance region; gamma_d <= gamma_max (triangle inequality)
7. H_k increases with k (d/dk beta^(1/k-1) >= 0 for beta <= 1, pointwise in r), so on a k interval
   [k_lo, k_hi] the right side gamma_max m H_k(epsilon) is at most gamma_max m H_(k_hi)(epsilon); and
   k g_i > gamma_max m H_k(epsilon) implies P_i > 0.

Steps 1-5 and 7 are sympy identities / sign facts; 2, 4, 5, 6 are also checked numerically
(:func:`numeric_chain`: the ratio of each inequality's two sides, maximised by Nelder-Mead from
the worst of random configurations, with the independent mpmath evaluation of _mpeval): that check
is evidence on top of the proofs.

The numbers are proved in navsym.bounds, not here: H_k(epsilon) by an arb branch and bound
(``repulsion_upper``), and "every k above the returned k* satisfies step 7's inequality" by a
chain of k intervals checked in arb (``_certify_above``, using step 7's monotonicity).  Nothing
here assumes that the fixed point of k = gamma_max m H_k / g_i is unique.  :func:`H_max` below
(mpmath stationary points) is an independent estimate used as a reference by the tests.
"""

from __future__ import annotations

from functools import cache

import mpmath as mp
import numpy as np
import sympy as sp

from . import _mpeval, prop_iv3
from ._sym import LAMBDA_PAPER, d, dot, inside, is_zero, k, r, sqnorm, vec
from .verdict import Verdict, check, verdict

BETA = inside(r**2, d, LAMBDA_PAPER)
SLOPE = sp.diff(BETA, r)                     # >= 0 on [0, d]
H = BETA ** (1 / k - 1) * SLOPE               # h_k(r)
L = SLOPE / BETA                              # h_oo(r) = |beta'| / beta
g, gamma_max, m, eps = sp.symbols("g gamma_max m epsilon", positive=True)
H_sym = sp.Function("H")(k, eps)
CONDITION = sp.StrictGreaterThan(k * g, gamma_max * m * H_sym)
C_OF_K = gamma_max * m * H_sym / g

_h = sp.lambdify((r, d, k), H, "mpmath")
_dh = sp.lambdify((r, d, k), sp.diff(sp.log(H), r), "mpmath")


def step4_identity() -> bool:
    bt, bb = sp.symbols("beta_tau bar_beta_tau", positive=True)
    lhs = (bt * bb) ** (1 / k - 1) * bb
    rhs = bt ** (1 / k - 1) * bb ** (1 / k)
    return is_zero(sp.powsimp(sp.expand_power_base(lhs - rhs, force=True), force=True))


def H_max(kv: float, epsilon: float, dv: float, dps: int = 30) -> float:
    """sup over [epsilon, d) of h_k by mpmath: endpoints and every stationary point of log h_k."""
    if epsilon >= dv:
        return 0.0
    with mp.workdps(dps):
        kk = mp.inf if kv == float("inf") else mp.mpf(kv)
        e, dd = mp.mpf(epsilon), mp.mpf(dv)
        if kk == mp.inf:
            f = sp.lambdify((r, d), L, "mpmath")
            fd = sp.lambdify((r, d), sp.diff(sp.log(L), r), "mpmath")
            val, der = (lambda x: f(x, dd)), (lambda x: fd(x, dd))
        else:
            val, der = (lambda x: _h(x, dd, kk)), (lambda x: _dh(x, dd, kk))
        cands = [e]
        n = 60
        pts = [e + (dd - e) * mp.mpf(j) / n for j in range(n)] + [dd * (1 - mp.mpf(10) ** -12)]
        for lo, hi in zip(pts[:-1], pts[1:]):
            if der(lo) * der(hi) < 0:
                cands.append(mp.findroot(der, (lo, hi), solver="anderson"))
        return float(max(val(c) for c in cands))


def corrected_k(gmax: float, terms: int, floor: float, epsilon: float, dv: float) -> float:
    """Largest fixed point of k = gmax terms H_k(epsilon)/floor (monotone iteration from k = oo)."""
    coef = gmax * terms / floor
    kv = coef * H_max(float("inf"), epsilon, dv)
    for _ in range(400):
        new = coef * H_max(kv, epsilon, dv)
        if kv - new <= 1e-11 * kv:
            return kv
        kv = new
    return kv


def cauchy_schwarz_step() -> dict[str, bool]:
    """Step 2: the identity, the Lagrange identity, and mu >= 0 (a product of positive factors)."""
    x, v = vec("x", 3), vec("v", 3)
    X, V, mu = sp.symbols("X V mu", positive=True)
    lhs = dot(x - mu * v, x - v)
    rhs = (X - V) * (X - mu * V) + (1 + mu) * (X * V - dot(x, v))
    diff = sp.expand(lhs - rhs).subs({sp.expand(sqnorm(x)): X**2, sp.expand(sqnorm(v)): V**2})
    cross = x.cross(v)
    lagrange = is_zero(sqnorm(x) * sqnorm(v) - dot(x, v) ** 2 - sqnorm(cross))
    gd, gdi, bbar = sp.symbols("gamma_d gamma_di bar_beta", positive=True)
    return {"identity": is_zero(sp.expand(diff.subs(X**2, sqnorm(x)).subs(V**2, sqnorm(v)))),
            "lagrange": lagrange, "mu >= 0": bool((gd / gdi * bbar ** (1 / k)).is_positive),
            "a = mu b": prop_iv3.a_parallel_b()}


def positivity_step() -> bool:
    """Step 3: (X - V)(X - mu V) > 0 for X > max(V, mu V), both cases, by sympy's sign rules."""
    V, t, w = sp.symbols("V t w", positive=True)
    small = (lambda mu: ((V + t) - V) * ((V + t) - mu * V))(1 / (1 + w))         # mu <= 1, X = V + t
    big = (lambda mu: ((mu * V + t) - V) * ((mu * V + t) - mu * V))(1 + w)       # mu >= 1, X = mu V + t
    return bool(sp.factor(small).is_positive) and bool(sp.factor(big).is_positive)


def bounded_factor_steps() -> dict[str, bool]:
    """Steps 4, 5, 7: gamma_di <= gamma_d, bar^(1/k) <= 1, the step-5 identity, H_k increasing in k."""
    from . import eq11_gamma

    w = sp.Symbol("w", nonnegative=True)                    # w = -log(bar_beta) or -log(beta), beta in (0, 1]
    dec = sp.diff(sp.exp(-w / k), w)
    f_k = sp.exp(-w * (1 / k - 1))                          # beta^(1/k-1)
    rest = [eq11_gamma.GAMMA_D - eq11_gamma.GAMMA_DI[i] for i in range(eq11_gamma.N)]
    sums = [sum((eq11_gamma.label(e) for e in eq11_gamma.EDGES if i not in e), sp.Integer(0))
            for i in range(eq11_gamma.N)]
    return {"gamma_d - gamma_di = sum of the other labels": all(is_zero(a - b) for a, b in zip(rest, sums)),
            "bar^(1/k) <= 1": sp.exp(-w / k).subs(w, 0) == 1 and bool(dec.is_nonpositive),
            "step 5 identity": step4_identity(),
            "H_k increasing in k": bool(sp.simplify(sp.diff(f_k, k)).is_nonnegative)}


def numeric_chain(seed: int = 3, samples: int = 60, dps: int = 20) -> dict[str, float]:
    """Largest ratio (left side / right side) of steps 2, 4, 5, 6 found on a 3-agent scenario.

    Agents 0-1-2 with edges (0, 1), (0, 2), one obstacle at the origin, R = 1, d = 0.3,
    clearance epsilon = 0.02, k in {1.5, 3, 10}.  For each step and k: the worst of ``samples``
    random configurations (agent 0 near the obstacle and the others), refined by Nelder-Mead.
    Step 2's ratio is <P_i e^(...), the product bound> in the form
    (product bound - P_i e^(...)) / (|x|^2 + |a||b|/k^2) + 1, so <= 1 means the step holds.
    """
    from scipy.optimize import minimize

    dv, R, eps = 0.3, 1.0, 0.02
    edges = [(0, 1, [0.25, 0.1]), (0, 2, [-0.2, 0.15])]
    obs = [[0.0, 0.0]]
    nrm = lambda u: float(mp.sqrt(sum(t * t for t in u)))
    rng = np.random.default_rng(seed)
    gmax = sum((2 * (R - eps) + float(np.hypot(*c))) ** 2 for _, _, c in edges)
    out: dict[str, float] = {}

    def clear(q: np.ndarray) -> float:
        dists = [R - np.linalg.norm(p) for p in q] + [np.linalg.norm(p - obs[0]) for p in q]
        dists += [np.linalg.norm(q[a] - q[b]) for a in range(3) for b in range(a + 1, 3)]
        return min(dists)

    def ratios(flat: np.ndarray, kv: float) -> dict[str, float]:
        q = flat.reshape(3, 2)
        if clear(q) < eps:
            return {key: 0.0 for key in ("2", "4", "5", "6")}
        ev = _mpeval.evaluate(q.tolist(), edges, obs, R, dv, kv, dps=dps)
        x, a, b = nrm(ev["x"][0]), nrm(ev["a"][0]), nrm(ev["b"][0])
        bi, gbi = float(ev["beta_i"][0]), nrm(ev["grad_beta_i"][0])
        scaled = float(ev["P"][0] * mp.e ** (ev["beta"] ** (1 / mp.mpf(kv)) + ev["beta_i"][0] ** (1 / mp.mpf(kv))))
        prod = (x - b / kv) * (x - a / kv)
        rs = [R - np.linalg.norm(q[0]), np.linalg.norm(q[0])] + [np.linalg.norm(q[0] - q[j]) for j in (1, 2)]
        hs = [float(_h(rv, dv, kv)) if rv < dv else 0.0 for rv in rs]
        lead = bi ** (1 / kv - 1) * gbi
        return {"2": 1.0 + (prod - scaled) / (x * x + a * b / kv**2),
                "4": max(a, b) / (float(ev["gamma_d"]) * lead) if lead > 0 else 0.0,
                "5": lead / sum(hs) if sum(hs) > 0 else 0.0,
                "6": max(max(hs) / hmax[kv], float(ev["gamma_d"]) / gmax)}

    hmax: dict[float, float] = {}
    for kv in (1.5, 3.0, 10.0):
        hmax[kv] = H_max(kv, eps, dv)
        starts = []
        for _ in range(samples):
            q0 = rng.normal(size=2) * 0.1
            q = np.array([q0, q0 + rng.normal(size=2) * 0.15, q0 + rng.normal(size=2) * 0.15])
            starts.append(q.ravel())
        vals = [ratios(s_, kv) for s_ in starts]
        for key in ("2", "4", "5", "6"):
            best = int(np.argmax([v[key] for v in vals]))
            res = minimize(lambda f: -ratios(f, kv)[key], starts[best], method="Nelder-Mead",
                           options={"maxfev": 150, "xatol": 1e-10, "fatol": 1e-14})
            worst = max(vals[best][key], -float(res.fun))
            out[f"step {key}"] = max(out.get(f"step {key}", 0.0), worst)
    return out


@cache
def verdicts() -> tuple[Verdict, ...]:
    cs = cauchy_schwarz_step()
    pos = positivity_step()
    fac = bounded_factor_steps()
    num = numeric_chain()
    # H_k increases with k (beta <= 1) is proved by the sympy sign in bounded_factor_steps; the mpmath maxima at a
    # few k are a numeric cross-check (evidence), so they count with the numeric checks, not the symbolic ones
    mono = all(H_max(k1, 0.02, 0.2) <= H_max(k2, 0.02, 0.2) for k1, k2 in ((0.8, 1.5), (1.5, 3.0), (3.0, 30.0)))
    numeric_ok = all(v <= 1.0 + 1e-9 for v in num.values()) and mono
    symbolic_ok = all(cs.values()) and pos and all(fac.values())
    checks = [check("sympy: Cauchy-Schwarz, positivity and bounded-factor steps", symbolic_ok)]
    if not numeric_ok:  # the stress test is evidence on top of the proof; a violated step makes it unclear
        checks.append(check("numeric stress test: no step's worst ratio above 1, H_k increasing", False, "evidence"))
    return (verdict(
        claim="corrected sufficient condition on k", equation="(23) corrected",
        holds=checks,
        paper="k > 1/2 + 2 N^2 R^4 (s+1)^2 {8 (1+d^4)/(3 sqrt(3) d^7)} / (n_i^2 delta^4)",
        correct=("on {clearance >= epsilon, |grad_i gamma_di| >= g_i}: P_i > 0 whenever k g_i > gamma_max m"
                 " H_k(epsilon), "
                 "H_k(epsilon) = sup_{epsilon <= r < d} beta(r)^(1/k-1) |beta'(r)|, gamma_max = sum_edges"
                 " (2(R - epsilon) + "
                 "|c_ij|)^2, m = s + N; an edge floor delta gives g_i = 2 n_s (delta - rho) when all n_s stored edges "
                 "at i join one neighbour (offsets c_t seen from i, rho = min_t |c_t - mean c| < delta; 2 delta for"
                 " one edge), none otherwise (edges (i, l) and (l, i) together, or two or more neighbours). "
                 "The least such k is the largest fixed point of k = gamma_max m H_k(epsilon)/g_i (navsym.bounds)"),
        explanation=("Each step of the chain earned: sympy identities for a_i = mu_i b_i (mu_i >= 0), "
                     "<x - mu v, x - v> = (|x| - |v|)(|x| - mu|v|) + (1 + mu)(|x||v| - x.v) with Cauchy-Schwarz from "
                     "the Lagrange identity, positivity of the product above max(|a_i|, |b_i|)/k (both cases), "
                     "gamma_d - gamma_di a sum of squares, bar_beta^(1/k) <= 1, the product-rule identity, "
                     "d/dk beta^(1/k-1) >= 0. Numerically (mpmath, worst of random configurations refined by "
                     "Nelder-Mead, k = 1.5, 3, 10) the largest ratio left/right of steps 2, 4, 5, 6 is "
                     + ", ".join(f"{v:.12g}" for v in num.values()) + " (<= 1: no step violated; step 2 is tight,"
                     " attained when x_i is parallel to b_i)."),
        module=__name__, evidence={"h_k": str(H), "condition": str(CONDITION), "Cauchy-Schwarz step": cs,
                                   "positivity step": pos, "bounded factors": fac,
                                   "numeric worst ratios": num, "H_k increasing (mpmath)": mono},
    ),)
