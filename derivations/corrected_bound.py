"""The corrected sufficient condition on k (what navsym.bounds evaluates numerically).

Region (assumptions): clearance >= epsilon for agent-agent, agent-obstacle, agent-boundary;
|grad_i gamma_di| >= g_i; gamma_d <= gamma_max; at most m proximity terms per agent;
lambda <= (1 + d^4)/d^4.

Chain (each step an identity or inequality derived here or in prop_iv3 / eq12_grad_phi):

1. a_i = mu_i b_i, mu_i = (gamma_d/gamma_di) bar_beta_i^(1/k)                     (prop_iv3)
2. P_i e^(beta^(1/k) + beta_i^(1/k)) >= (|x_i| - |b_i|/k)(|x_i| - |a_i|/k)        (prop_iv3)
3. max(|a_i|, |b_i|) <= gamma_d beta_i^(1/k-1) |grad_i beta_i|                   (bar_beta_i <= 1, gamma_di <= gamma_d)
4. beta_i^(1/k-1) bar_beta_tau = beta_tau^(1/k-1) bar_beta_tau^(1/k) for beta_i = beta_tau bar_beta_tau,
   hence beta_i^(1/k-1) |grad_i beta_i| <= sum_tau h_k(r_tau), h_k = beta^(1/k-1) |beta'|
5. so k g_i > gamma_max m H_k(epsilon), H_k(epsilon) = sup_{epsilon <= r < d} h_k(r), implies P_i > 0.
"""

from __future__ import annotations

from functools import cache

import mpmath as mp
import sympy as sp

from ._sym import LAMBDA_PAPER, d, inside, is_zero, k, r
from .verdict import Verdict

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


@cache
def verdicts() -> tuple[Verdict, ...]:
    ok4 = step4_identity()
    # H_k increases with k (beta <= 1): the condition's set of k is an interval
    mono = all(H_max(k1, 0.02, 0.2) <= H_max(k2, 0.02, 0.2) for k1, k2 in ((0.8, 1.5), (1.5, 3.0), (3.0, 30.0)))
    return (Verdict(
        claim="corrected sufficient condition on k", equation="(23) corrected",
        status="holds" if (ok4 and mono) else "unclear",
        paper="k > 1/2 + 2 N^2 R^4 (s+1)^2 {8 (1+d^4)/(3 sqrt(3) d^7)} / (n_i^2 delta^4)",
        correct=("on {clearance >= epsilon, |grad_i gamma_di| >= g_i}: P_i > 0 whenever k g_i > gamma_max m"
                 " H_k(epsilon), "
                 "H_k(epsilon) = sup_{epsilon <= r < d} beta(r)^(1/k-1) |beta'(r)|, gamma_max = sum_edges"
                 " (2(R - epsilon) + "
                 "|c_ij|)^2, m = s + N; an edge floor delta gives g_i = 2 n_s (delta - rho) when all n_s stored edges "
                 "at i join one neighbour (offsets c_t seen from i, rho = min_t |c_t - mean c| < delta; 2 delta for"
                 " one edge), none otherwise (edges (i, l) and (l, i) together, or two or more neighbours). "
                 "The least such k is the largest fixed point of k = gamma_max m H_k(epsilon)/g_i (navsym.bounds)"),
        explanation=("Steps 1-2 in prop_iv3, step 3 from bar_beta_i <= 1 and gamma_di <= gamma_d, step 4 a"
                     " sympy identity; "
                     "H_k is increasing in k (checked), so the admissible k form an interval."),
        module=__name__, evidence={"h_k": str(H), "condition": str(CONDITION)},
    ),)
