"""Lemma bounds certified by convex relaxation (cvxpy), each turned into an exact proof.

Three polynomial statements, each solved as an SDP through cvxpy (CLARABEL, else SCS) and then
*proved* from the float solution by exact rational arithmetic (python-flint ``fmpq`` through
:func:`navsym.bounds.is_psd_exact`):

* **Lemma IV.1** (14), agent i on its premise region {every stored label of i >= delta^2, the
  agents involved in the ball of radius R}: a lower bound t of min ||grad_i gamma_di||^2 by the
  Shor relaxation  f - t - sum_j l_j g_j  SOS  (l_j >= 0; quadratics, so the SOS Gram matrix in the
  basis [1, w] is unique).  Proof: l_j and t rounded to rationals (t downwards), the Gram matrix
  formed exactly, PSD decided exactly.
* **Lemma IV.2** (18): an upper bound t of max_{0 <= r <= d} |beta'(r)| = 4 lam r (d^2 - r^2)/(1 + z^2)^2
  from  t (1 + z^2)^2 - 4 lam r (d^2 - r^2) = sigma_0(s) + s (1 - s) sigma_1(s)  (r = d s, Lukacs-type
  certificate on [0, 1]).  Proof: t rounded up with a margin, a strictly feasible certificate re-solved
  at that t, sigma_1's Gram rounded to rationals, sigma_0's Gram rounded and projected exactly onto
  the coefficient equations (each anti-diagonal sum corrected equally), both positive (semi)definite
  exactly.
* **The aggregate inequality** ||grad gamma_d||^2 >= c gamma_d of navsym.bounds (item 1): the
  largest c = 4 lam with L^2 - lam L >= 0 (the dual of the Shor relaxation of
  min ||grad gamma_d||^2 s.t. gamma_d = 1, in z = q - q*), lam rounded down, PSD decided exactly.

Where the relaxation is tight the attaining point is read from the moment (dual) solution and
compared with the IPOPT optimum of proofs_check: the maximiser r* of |beta'|, the Fiedler direction
of the aggregate.  :func:`rows` gives, per lemma and scenario, the certified bound, the optimised
value, the paper's bound and the gap.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Any

import casadi as ca
import cvxpy as cp
import numpy as np

from navsym import bounds
from navsym.bounds import is_psd_exact

__all__ = ["solver", "Quadratic", "lemma_iv1_certificate", "lemma_iv2_certificate", "aggregate_certificate",
           "verify_quadratic_certificate", "verify_univariate_certificate", "verify_witness",
           "univariate_upper_certificate",
           "repulsion_inf_certificate", "rows", "markdown_table"]


def solver() -> str:
    """The SDP solver shipped with cvxpy: CLARABEL if installed, else SCS."""
    return "CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS"


def _solve(prob: cp.Problem) -> None:
    """Solve quietly: an "inaccurate" float solution is fine, the exact check decides what is proved."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver=solver())


def _F(x: Any) -> Fraction:
    return x if isinstance(x, Fraction) else Fraction(x)  # floats convert exactly


def _round(x: float, den: int) -> Fraction:
    return Fraction(x).limit_denominator(den)


def _float_down(q: Fraction) -> float:
    """The largest float <= q."""
    f = float(q)
    while Fraction(f) > q:
        f = math.nextafter(f, -math.inf)
    return f


def _float_up(q: Fraction) -> float:
    f = float(q)
    while Fraction(f) < q:
        f = math.nextafter(f, math.inf)
    return f


# ------------------------------------------------------------------------------------------------
# quadratics and the Shor relaxation
# ------------------------------------------------------------------------------------------------
class Quadratic:
    """w^T A w + 2 b^T w + c0 with exact rational data; ``gram()`` is [[c0, b^T], [b, A]]."""

    def __init__(self, A, b, c0):
        self.A = [[_F(x) for x in row] for row in A]
        self.b = [_F(x) for x in b]
        self.c0 = _F(c0)

    @classmethod
    def sqnorm_affine(cls, M: np.ndarray, v: np.ndarray, scale: Any = 1) -> Quadratic:
        """scale * ||M w - v||^2 (M, v exact: entries taken as exact rationals)."""
        Mf = [[_F(x) for x in row] for row in np.asarray(M).tolist()]
        vf = [_F(x) for x in np.asarray(v).tolist()]
        s = _F(scale)
        p = len(Mf[0])
        A = [[s * sum(Mf[r][i] * Mf[r][j] for r in range(len(Mf))) for j in range(p)] for i in range(p)]
        b = [-s * sum(Mf[r][i] * vf[r] for r in range(len(Mf))) for i in range(p)]
        return cls(A, b, s * sum(x * x for x in vf))

    def __add__(self, o: Quadratic) -> Quadratic:
        return Quadratic([[a + b for a, b in zip(r1, r2)] for r1, r2 in zip(self.A, o.A)],
                         [a + b for a, b in zip(self.b, o.b)], self.c0 + o.c0)

    def scaled(self, s: Any) -> Quadratic:
        s = _F(s)
        return Quadratic([[s * a for a in r] for r in self.A], [s * a for a in self.b], s * self.c0)

    def shifted(self, t: Any) -> Quadratic:
        return Quadratic(self.A, self.b, self.c0 - _F(t))

    def gram(self) -> list[list[Fraction]]:
        return [[self.c0, *self.b]] + [[bi, *row] for bi, row in zip(self.b, self.A)]

    def gram_float(self) -> np.ndarray:
        return np.array([[float(x) for x in row] for row in self.gram()])

    def __call__(self, w: np.ndarray) -> float:
        G = self.gram_float()
        v = np.concatenate([[1.0], np.asarray(w, dtype=float)])
        return float(v @ G @ v)


def verify_quadratic_certificate(f: Quadratic, constraints: list[Quadratic], t: Fraction,
                                 multipliers: list[Fraction]) -> bool:
    """Exactly: every multiplier >= 0 and f - t - sum l_j g_j has a PSD Gram matrix (so f >= t where g_j >= 0)."""
    if any(_F(m) < 0 for m in multipliers):
        return False
    sigma = f.shifted(t)
    for g, m in zip(constraints, multipliers):
        sigma = sigma + g.scaled(-_F(m))
    return is_psd_exact(sigma.gram())


def verify_witness(f: Quadratic, constraints: list[Quadratic], w: np.ndarray, bound: Any) -> bool:
    """Exactly (the float point taken as rationals): every g_j(w) >= 0 and f(w) < bound."""
    wq = [_F(float(x)) for x in w]
    ev = lambda q: (q.c0 + 2 * sum((bi * x for bi, x in zip(q.b, wq)), Fraction(0))
                    + sum((q.A[i][j] * wq[i] * wq[j] for i in range(len(wq)) for j in range(len(wq))), Fraction(0)))
    return all(ev(g) >= 0 for g in constraints) and ev(f) < _F(bound)


def _shor(f: Quadratic, constraints: list[Quadratic]) -> dict:
    """max t s.t. Gram(f) - t E00 - sum l_j Gram(g_j) >= 0, l >= 0; the dual gives the moment matrix."""
    n = len(f.b) + 1
    t = cp.Variable()
    lam = cp.Variable(len(constraints), nonneg=True) if constraints else None
    expr = f.gram_float() - t * np.eye(n)[:, [0]] @ np.eye(n)[[0], :]
    for j, g in enumerate(constraints):
        expr = expr - lam[j] * g.gram_float()
    S = cp.Variable((n, n), PSD=True)
    con = [S == expr]
    prob = cp.Problem(cp.Maximize(t), con)
    _solve(prob)
    moment = con[0].dual_value
    return {"t": float(t.value), "multipliers": [] if lam is None else [float(v) for v in lam.value],
            "status": prob.status, "moment": None if moment is None else np.asarray(moment)}


def _certify_quadratic(f: Quadratic, constraints: list[Quadratic]) -> dict:
    """Shor bound, then the exact proof: the largest rational t (of a few roundings) that verifies."""
    sol = _shor(f, constraints)
    best = None
    scale = max(1.0, abs(sol["t"]))
    for den in (10**3, 10**6, 10**9, 10**12):
        mults = [Fraction(0) if m < 1e-7 else _round(m, den) for m in sol["multipliers"]]
        # candidates from the largest down (a rounded value may exceed the float optimum: the check decides)
        cands = sorted({_round(sol["t"], den)} | {Fraction(sol["t"] - mg * scale) for mg in (0.0, 1e-9, 1e-6, 1e-3)},
                       reverse=True)
        for t in cands:
            if verify_quadratic_certificate(f, constraints, t, mults):
                if best is None or t > best[0]:
                    best = (t, mults)
                break
    out = {"sdp_value": sol["t"], "status": sol["status"], "solver": solver(), "verified": best is not None}
    if best is not None:
        out.update({"t": best[0], "multipliers": best[1], "certified": _float_down(best[0])})
    else:
        out.update({"t": None, "multipliers": None, "certified": None})
    M = sol["moment"]
    if M is not None and M[0, 0] > 1e-9:
        M = M / M[0, 0]
        ev = np.linalg.eigvalsh(M)
        out["moment_rank"] = int(np.sum(ev > 1e-6 * ev.max()))
        out["moment_point"] = M[0, 1:].tolist()
    return out


# ------------------------------------------------------------------------------------------------
# Lemma IV.1
# ------------------------------------------------------------------------------------------------
def lemma_iv1_problem(scenario, i: int, delta: float) -> tuple[Quadratic, list[Quadratic], list[int]]:
    """f = ||grad_i gamma_di||^2 and the premise constraints, in w = (q_i, q_l for the neighbours l of i)."""
    sc, n = scenario, scenario.dim
    stored = []
    for a, b, c in sc.edges:
        if a == i:
            stored.append((int(b), np.asarray(c, dtype=float)))
        elif b == i:
            stored.append((int(a), -np.asarray(c, dtype=float)))
    agents = [i] + sorted({o for o, _ in stored})
    pos = {a: k for k, a in enumerate(agents)}
    p = n * len(agents)

    def diff(o):  # the matrix of q_i - q_o in w
        M = np.zeros((n, p), dtype=object)
        for a in range(n):
            M[a, a] += 1
            M[a, pos[o] * n + a] -= 1
        return M

    G = np.zeros((n, p), dtype=object)
    v = np.zeros(n, dtype=object)
    for o, c in stored:
        G = G + 2 * diff(o)
        v = v + 2 * np.array([_F(x) for x in c], dtype=object)
    v = np.array([_F(0) + x for x in v], dtype=object)
    f = Quadratic.sqnorm_affine(G, v)
    cons = []
    d2 = _F(delta) ** 2
    for o, c in stored:
        cons.append(Quadratic.sqnorm_affine(diff(o), np.array([_F(x) for x in c], dtype=object)).shifted(d2))
    R2 = _F(sc.R) ** 2
    for a in agents:  # R^2 - |q_a|^2 >= 0
        E = np.zeros((n, p), dtype=object)
        for t in range(n):
            E[t, pos[a] * n + t] = 1
        cons.append(Quadratic.sqnorm_affine(E, np.zeros(n, dtype=object), -1).shifted(-R2))
    return f, cons, agents


def lemma_iv1_certificate(scenario, i: int, delta: float) -> dict:
    """A proved lower bound of min ||grad_i gamma_di||^2 on Lemma IV.1's premise for agent i (Shor, exact)."""
    f, cons, agents = lemma_iv1_problem(scenario, i, delta)
    out = _certify_quadratic(f, cons)
    out.update({"agents": agents, "n_constraints": len(cons)})
    return out


# ------------------------------------------------------------------------------------------------
# Lemma IV.2: univariate certificate on [0, 1]
# ------------------------------------------------------------------------------------------------
def _poly_mul(a: list, b: list) -> list:
    out = [0] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] += x * y
    return out


def lemma_iv2_polys(d: float, lam: float | None) -> tuple[list[Fraction], list[Fraction]]:
    """(D, N) in s = r/d, exact: |beta'(r)| = N(s) / D(s), D = (1 + d^4 (s^2 - 1)^2)^2, N = 4 lam d^3 s (1 - s^2)."""
    dq = _F(d)
    lq = (1 + dq**4) / dq**4 if lam is None else _F(lam)
    one_z2 = [1 + dq**4, 0, -2 * dq**4, 0, dq**4]          # 1 + d^4 (s^2 - 1)^2
    D = _poly_mul(one_z2, one_z2)
    N = [0, 4 * lq * dq**3, 0, -4 * lq * dq**3] + [0] * (len(D) - 4)
    return D, N


def _pair_terms(h1: int, w: list, kk: int):
    """(i, j, coefficient) with coefficient of s^kk in w(s) s^(i + j)."""
    for i in range(h1):
        for j in range(h1):
            e = kk - i - j
            if 0 <= e < len(w) and w[e] != 0:
                yield i, j, w[e]


def _univariate_sdp(D: list[float], N: list[float], w: list[float], t_fixed: float | None = None):
    """min t (or max eta at fixed t): t D - N = m0^T G0 m0 + w(s) m1^T G1 m1, w = (s - a)(b - s)."""
    deg = len(D) - 1
    h0, h1 = deg // 2 + 1, (deg - 2) // 2 + 1
    G0 = cp.Variable((h0, h0), symmetric=True)
    G1 = cp.Variable((h1, h1), symmetric=True)
    t = cp.Variable() if t_fixed is None else t_fixed
    eta = cp.Variable()
    eqs = []
    for kk in range(deg + 1):
        s0 = sum(G0[i, kk - i] for i in range(h0) if 0 <= kk - i < h0)
        s1 = sum((c * G1[i, j] for i, j, c in _pair_terms(h1, w, kk)), 0)
        eqs.append(s0 + s1 == t * D[kk] - N[kk])
    if t_fixed is None:
        prob = cp.Problem(cp.Minimize(t), eqs + [G0 >> 0, G1 >> 0])
    else:
        prob = cp.Problem(cp.Maximize(eta), eqs + [G0 - eta * np.eye(h0) >> 0, G1 - eta * np.eye(h1) >> 0,
                                                   eta <= 1])
    _solve(prob)
    moments = [float(c.dual_value) for c in eqs] if t_fixed is None else None
    return (float(t.value) if t_fixed is None else t_fixed), G0.value, G1.value, prob.status, moments, (
        None if t_fixed is None else float(eta.value))


def verify_univariate_certificate(D: list[Fraction], N: list[Fraction], t: Fraction, G0, G1,
                                  interval: tuple[Any, Any] = (0, 1)) -> bool:
    """Exactly: t D - N == m0^T G0 m0 + (s - a)(b - s) m1^T G1 m1 coefficientwise and G0, G1 PSD.

    Then t D - N >= 0 on [a, b], i.e. N / D <= t there (D > 0).
    """
    a, b = (_F(x) for x in interval)
    w = [-a * b, a + b, Fraction(-1)]
    h0, h1 = len(G0), len(G1)
    for kk in range(len(D)):
        s = sum((G0[i][kk - i] for i in range(h0) if 0 <= kk - i < h0), Fraction(0))
        s += sum((c * G1[i][j] for i, j, c in _pair_terms(h1, w, kk)), Fraction(0))
        if s != t * D[kk] - N[kk]:
            return False
    return is_psd_exact(G0) and is_psd_exact(G1)


def univariate_upper_certificate(D: list[Fraction], N: list[Fraction], interval: tuple[Any, Any] = (0, 1),
                                 margin: float = 1e-7) -> dict:
    """A proved upper bound t of N(s)/D(s) on [a, b] (D > 0 there): SDP, then an exact certificate at t.

    The optimum t* of the SOS relaxation; t = t* (1 + margin) rounded to a rational; a strictly feasible
    certificate re-solved at t; sigma_1's Gram rounded, sigma_0's rounded and projected exactly onto the
    coefficient equations; :func:`verify_univariate_certificate` decides.  The maximiser is read from the
    moments (the duals of the coefficient equations): s* = y_1 / y_0.
    """
    a, b = (_F(x) for x in interval)
    wq = [-a * b, a + b, Fraction(-1)]
    wf = [float(x) for x in wq]
    Df, Nf = [float(x) for x in D], [float(x) for x in N]
    t_opt, _, _, status, moments, _ = _univariate_sdp(Df, Nf, wf)
    t_up = Fraction(t_opt * (1 + margin)).limit_denominator(10**12)
    if t_up < Fraction(t_opt):  # pragma: no cover - limit_denominator may round down
        t_up += Fraction(1, 10**12)
    _, G0, G1, _, _, eta = _univariate_sdp(Df, Nf, wf, float(t_up))
    h0, h1 = G0.shape[0], G1.shape[0]
    verified, G0q, G1q = False, None, None
    for den in (10**8, 10**10, 10**12, 10**14):
        G1q = [[_round(G1[min(i, j)][max(i, j)], den) for j in range(h1)] for i in range(h1)]
        G0q = [[_round(G0[min(i, j)][max(i, j)], den) for j in range(h0)] for i in range(h0)]
        # exact projection of G0 onto the coefficient equations: spread each residual over its anti-diagonal
        for kk in range(len(D)):
            cells = [(i, kk - i) for i in range(h0) if 0 <= kk - i < h0]
            s = sum((G0q[i][j] for i, j in cells), Fraction(0))
            s += sum((c * G1q[i][j] for i, j, c in _pair_terms(h1, wq, kk)), Fraction(0))
            corr = (t_up * D[kk] - N[kk] - s) / len(cells)
            for i, j in cells:
                G0q[i][j] += corr
        if verify_univariate_certificate(D, N, t_up, G0q, G1q, (a, b)):
            verified = True
            break
    s_star = moments[1] / moments[0] if moments is not None and abs(moments[0]) > 1e-12 else None
    return {"sdp_value": t_opt, "status": status, "solver": solver(), "t": t_up if verified else None,
            "certified": _float_up(t_up) if verified else None, "verified": verified, "margin_eta": eta,
            "s_star": s_star, "G0": G0q if verified else None, "G1": G1q if verified else None, "D": D, "N": N,
            "interval": (a, b)}


def lemma_iv2_certificate(d: float, lam: float | None = None, margin: float = 1e-7) -> dict:
    """A proved upper bound of max_{0 <= r <= d} |grad beta_it| = |beta'(r)| (SOS on [0, 1], exact)."""
    D, N = lemma_iv2_polys(d, lam)
    out = univariate_upper_certificate(D, N, (0, 1), margin)
    out["r_star"] = None if out["s_star"] is None else abs(out["s_star"]) * d
    return out


def repulsion_inf_polys(d: float) -> tuple[list[Fraction], list[Fraction]]:
    """(D, N) in s = r/d with |beta'|/beta = N/D, paper's lambda (5): N = 4 lam d^3 s (1 - s^2),
    D = s^2 (2 - s^2)(1 + d^4 (s^2 - 1)^2)  (beta = s^2 (2 - s^2) / (1 + z^2); numerator and denominator
    multiplied by s > 0 for an even degree)."""
    dq = _F(d)
    lq = (1 + dq**4) / dq**4
    one_z2 = [1 + dq**4, 0, -2 * dq**4, 0, dq**4]
    D = _poly_mul([0, 0, 2, 0, -1], one_z2)              # both sides times s > 0: even degree 8
    N = [0, 4 * lq * dq**3, 0, -4 * lq * dq**3] + [0] * (len(D) - 4)
    return D, N


def repulsion_inf_certificate(epsilon: float, d: float, margin: float = 1e-7) -> dict:
    """A proved upper bound of H_oo(epsilon) = sup_{epsilon <= r <= d} |beta'(r)| / beta(r) (paper's lambda).

    It cross-checks :func:`navsym.bounds.repulsion_max` at k = inf (which enters every bound's C_inf).
    """
    D, N = repulsion_inf_polys(d)
    out = univariate_upper_certificate(D, N, (Fraction(epsilon) / Fraction(d), 1), margin)
    out["r_star"] = None if out["s_star"] is None else out["s_star"] * d
    return out


# ------------------------------------------------------------------------------------------------
# the aggregate inequality
# ------------------------------------------------------------------------------------------------
def aggregate_certificate(scenario) -> dict:
    """max lam s.t. L^2 - lam L >= 0 by SDP, rounded down and proved exactly; the Fiedler direction recovered."""
    L = bounds.formation_laplacian(scenario)
    Li = [[int(round(v)) for v in row] for row in L]
    lam = cp.Variable()
    # on the range of L (its kernel, the translations, makes the full matrix never strictly feasible)
    w, V = np.linalg.eigh(L)
    Vr = V[:, w > 1e-9 * max(1.0, float(w.max()))]
    con = [Vr.T @ (L @ L - lam * L) @ Vr >> 0]
    prob = cp.Problem(cp.Maximize(lam), con)
    _solve(prob)
    val = float(lam.value)
    best = None
    L2 = np.array(Li, dtype=object) @ np.array(Li, dtype=object)
    for den in (10**3, 10**6, 10**9, 10**12):
        cands = sorted({_round(val, den)} | {Fraction(val * (1 - mg)) for mg in (0.0, 1e-9, 1e-6)}, reverse=True)
        for q in cands:
            M = [[Fraction(int(L2[i][j])) - q * Li[i][j] for j in range(len(Li))] for i in range(len(Li))]
            if is_psd_exact(M):
                if best is None or q > best:
                    best = q
                break
    Z = con[0].dual_value
    direction, multiplicity = None, None
    if Z is not None:
        # the moment matrix of z (in range(L)): rank 1 = a unique attaining direction (a Fiedler vector)
        ez, Vz = np.linalg.eigh((Z + Z.T) / 2)
        multiplicity = int(np.sum(ez > 1e-6 * max(ez.max(), 1e-300)))
        direction = (Vr @ Vz[:, -1]).tolist()
    return {"sdp_value": val, "status": prob.status, "solver": solver(), "lambda": best,
            "certified_c": _float_down(4 * best) if best is not None else None, "verified": best is not None,
            "direction": direction, "moment_rank": multiplicity}


def _ipopt_ratio(model, epsilon: float, samples: int, seed: int) -> tuple[float, np.ndarray]:
    """IPOPT minimum of ||grad gamma_d||^2 / gamma_d on {clearance >= epsilon, gamma_d >= 1e-4}."""
    from navsym import potentials as pot
    from navsym.region import Region

    from ._optimise import extreme

    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    region = Region(epsilon=epsilon, gamma_floor=1e-4)
    x = ca.SX.sym("q", N * n)
    gam = pot.gamma_d(pot.agent_columns(x, N, n), sc)
    expr = ca.sumsqr(ca.gradient(gam, x)) / gam
    g, lbg, ubg = region.constraints(sc, x)
    lbx, ubx = region.variable_bounds(sc)
    Q = region.sample(sc, samples, seed=seed).reshape(samples, -1)
    value, arg, _ = extreme(x, expr, Q, g, lbg, ubg, lbx, ubx,
                            lambda q: region.contains(sc, q.reshape(N, n), tol=1e-9), maximise=False, n_starts=4)
    return value, arg.reshape(N, n)


# ------------------------------------------------------------------------------------------------
# the report rows
# ------------------------------------------------------------------------------------------------
def rows(scenario, model=None, delta: float | None = None, epsilon: float | None = None, samples: int = 512,
         seed: int = 0, optimised: dict | None = None) -> list[dict]:
    """Per lemma and scenario: certified bound, optimised value, the paper's bound and the gap.

    ``optimised`` may pass IPOPT values already computed by proofs_check (keys ("(14)", agent name)
    and "(18)"); missing ones are computed here.  Every row: claim, equation, scenario, agent,
    sense ("lower"/"upper": the certified number bounds the true extreme from that side),
    certified, optimised, paper_bound, gap (|optimised - certified|: how far the proof is from the
    best configuration found; 0 where the relaxation is tight),
    verified (the exact check passed), status: "proved" (the certified bound implies the paper's),
    "refuted" (the optimised configuration beats the paper's bound; a witness, evaluated in floats),
    or "unclear".  A refutation of (14) is the IPOPT configuration checked exactly: every premise
    constraint holds and ||grad_i gamma_di||^2 < (n_i delta^2 / R)^2 in rational arithmetic.
    """
    import navsym
    from navsym.kbound import default_delta
    from navsym.region import default_region

    from . import lemma_iv1, lemma_iv2

    sc = navsym.load_scenario(scenario) if isinstance(scenario, str) else scenario
    if model is None:
        model = navsym.build_model(sc, backend="interpreted")
    delta = default_delta(sc) if delta is None else float(delta)
    epsilon = default_region(sc).epsilon if epsilon is None else float(epsilon)
    optimised = dict(optimised or {})
    out = []

    def gap(cert, opt):  # optimised minus certified (lower) or certified minus optimised (upper): >= 0
        if cert is None or opt is None:
            return None
        return abs(opt - cert)

    # Lemma IV.1 per agent (values as ||grad||: square roots, rounded outwards)
    need = [i for i in range(sc.n_agents) if sc.degrees[i] > 0
            and ("(14)", sc.agent_names[i]) not in optimised]
    if need:
        for r in lemma_iv1.check(model, delta, samples=samples, seed=seed, n_starts=3):
            optimised[("(14)", r["agent"])] = r["value"]
            optimised[("(14) configuration", r["agent"])] = r["configuration"]
    for i in range(sc.n_agents):
        if sc.degrees[i] == 0:
            continue
        cert = lemma_iv1_certificate(sc, i, delta)
        c = None if cert["certified"] is None else math.nextafter(math.sqrt(max(cert["certified"], 0.0)), 0.0)
        if c is not None and cert["certified"] <= 0:
            c = 0.0
        opt = optimised[("(14)", sc.agent_names[i])]
        paper = int(sc.degrees[i]) * delta**2 / sc.R
        witness = None
        conf = optimised.get(("(14) configuration", sc.agent_names[i]))
        if conf is not None:
            f, cons, agents = lemma_iv1_problem(sc, i, delta)
            w = np.concatenate([np.asarray(conf, dtype=float)[a] for a in agents])
            witness = verify_witness(f, cons, w, (_F(int(sc.degrees[i])) * _F(delta) ** 2 / _F(sc.R)) ** 2)
        # proved: the certified bound implies the paper's; refuted: the IPOPT configuration satisfies the
        # premise and beats the paper's bound, both decided in exact rational arithmetic
        status = "proved" if (c is not None and c >= paper) else ("refuted" if witness else "unclear")
        out.append({"claim": f"Lemma IV.1, agent {sc.agent_names[i]}: min ||grad_i gamma_di|| on the premise",
                    "equation": "(14)", "scenario": sc.name, "agent": sc.agent_names[i], "sense": "lower",
                    "certified": c, "optimised": opt, "paper_bound": paper, "gap": gap(c, opt),
                    "verified": cert["verified"], "status": status, "method": f"Shor SDP ({cert['solver']}), exact PSD",
                    "details": {"sdp_value_squared": cert["sdp_value"], "certified_squared": cert["certified"],
                                "multipliers": [str(m) for m in (cert["multipliers"] or [])],
                                "moment_rank": cert.get("moment_rank"), "delta": delta,
                                "witness_verified_exactly": witness}})
    # Lemma IV.2
    if "(18)" not in optimised:
        (r18,) = lemma_iv2.check(model, samples=samples, seed=seed, n_starts=3)
        optimised["(18)"] = r18["value"]
        optimised["(18) distance"] = r18["distance"]
    cert = lemma_iv2_certificate(sc.d, None if sc.lam_is_default else sc.lam)
    paper = bounds.paper_grad_bound(sc.d)
    c = cert["certified"]
    out.append({"claim": "Lemma IV.2: max ||grad_i beta_it|| over one proximity term", "equation": "(18)",
                "scenario": sc.name, "agent": None, "sense": "upper", "certified": c, "optimised": optimised["(18)"],
                "paper_bound": paper, "gap": gap(c, optimised["(18)"]), "verified": cert["verified"],
                "status": "proved" if (c is not None and c <= paper) else "unclear",
                "method": f"SOS on [0, d] ({cert['solver']}), exact Gram matrices",
                "details": {"sdp_value": cert["sdp_value"], "r_star_from_moments": cert["r_star"],
                            "r_star_ipopt": optimised.get("(18) distance"),
                            "closed_form_max": bounds.grad_beta_max(sc.d, sc.lam)}})
    # the repulsion supremum at k = inf (enters C_inf of both corrected bounds), paper's lambda only
    if sc.lam_is_default and epsilon < sc.d:
        hc = repulsion_inf_certificate(epsilon, sc.d)
        h_num = bounds.repulsion_max(math.inf, epsilon, sc.d, sc.lam)
        out.append({"claim": f"H_oo(epsilon) = sup over [{epsilon:g}, d) of |beta'| / beta", "equation": "H_oo",
                    "scenario": sc.name, "agent": None, "sense": "upper", "certified": hc["certified"],
                    "optimised": h_num, "paper_bound": None, "gap": gap(hc["certified"], h_num),
                    "verified": hc["verified"], "status": "proved" if hc["verified"] else "unclear",
                    "method": f"SOS on [epsilon, d] ({hc['solver']}), exact Gram matrices",
                    "details": {"sdp_value": hc["sdp_value"], "r_star_from_moments": hc["r_star"],
                                "epsilon": epsilon, "optimised_by": "navsym.bounds.repulsion_max (grid + golden)"}})
    # the aggregate inequality
    agg = aggregate_certificate(sc)
    opt, q = _ipopt_ratio(model, epsilon, samples, seed)
    out.append({"claim": "aggregate: inf ||grad gamma_d||^2 / gamma_d (= c of navsym.bounds.aggregate_k_bound)",
                "equation": "aggregate", "scenario": sc.name, "agent": None, "sense": "lower",
                "certified": agg["certified_c"], "optimised": opt, "paper_bound": None,
                "gap": gap(agg["certified_c"], opt), "verified": agg["verified"],
                "status": "proved" if agg["verified"] else "unclear",
                "method": f"SDP max lam: L^2 - lam L >= 0 ({agg['solver']}), exact PSD",
                "details": {"sdp_value_lambda": agg["sdp_value"], "lambda": str(agg["lambda"]),
                            "fiedler_direction": agg["direction"], "ipopt_configuration": q.tolist(),
                            "epsilon": epsilon}})
    return out


def markdown_table(rows_: list[dict]) -> str:
    """The rows as a Markdown table (certified, optimised, paper's bound, gap, status)."""
    fmt = lambda v: "-" if v is None else f"{v:.6g}"
    lines = ["| scenario | claim | sense | certified | optimised | paper | gap | status |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows_:
        lines.append(f"| {r['scenario']} | {r['equation']} {r['agent'] or ''} | {r['sense']} | {fmt(r['certified'])} "
                     f"| {fmt(r['optimised'])} | {fmt(r['paper_bound'])} | {fmt(r['gap'])} | {r['status']} |")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m proofs_check.sdp [SCENARIO ...]: the certified-bounds table
    import sys

    for _name in sys.argv[1:] or ["triangle", "diamond", "triangle_complete"]:
        print(markdown_table(rows(_name)))
