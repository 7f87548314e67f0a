"""The aggregate bound: a finite k for S > 0 for every formation graph with consistent offsets.

Region: clearance >= epsilon (agent-agent, agent-obstacle, agent-boundary), gamma_d > 0, consistent
offsets; no label floor and no gradient floor.  navsym.bounds.aggregate_k_bound evaluates it.

Graph part (the missing step: ||grad gamma_d||^2 >= 4 lambda gamma_d)
  G1. gamma_d = ||e||^2 with e = (B^T x I) q - c (B the N x |E| incidence matrix of the *stored*
      edges, one column per stored edge: repeated and reversed edges are separate columns)  (sympy identity)
  G2. grad gamma_d = 2 (B x I) e, and grad_i gamma_d = grad_i gamma_di = x_i                  (sympy identity)
  G3. B B^T = L, the Laplacian with w_ij = number of stored edges between i and j (either direction)
                                                                                               (sympy identity)
  G4. consistent offsets c = (B^T x I) q*  =>  e = (B^T x I) z, z = q - q*                     (sympy identity)
  G5. ||grad||^2 - 4 lam gamma_d = 4 z^T ((L^2 - lam L) x I) z                                 (sympy identity)
  G6. L^2 - lam L >= 0 iff lam <= every nonzero eigenvalue mu of L: its eigenvalues are
      mu (mu - lam) (same eigenvectors), and mu (mu - lam) >= 0 for mu = 0 or mu >= lam           (sympy sign)
      Exact check on the built-ins: the spectra of L (sympy, exact) and L^2 - lam_2 L >= 0 (exact LDL).
  So ||grad gamma_d||^2 >= 4 lambda_min^+(L) gamma_d: c = 4 lambda_2(L) for a connected graph, with L
  counted with the stored edges (an edge stored twice or in both directions has weight 2).

Repulsion part (with x_i, a_i, b_i, mu_i of corrected_bound / prop_iv3)
  R1. S e^(beta^(1/k)) = sum_i v_i T_i, v_i = e^(-beta_i^(1/k)), T_i = <x_i - a_i/k, x_i - b_i/k>  (definition)
  R2. T_i >= |x_i|^2 - |x_i| (|a_i| + |b_i|)/k:  T - (|x|^2 - (1 + mu)|x||v|) = (1 + mu)(|x||v| - x.v) + mu |v|^2
      with v = b_i/k, a_i = mu b_i, mu >= 0                                          (sympy identity, Cauchy-Schwarz)
  R3. e^(-1) <= v_i <= e^(-beta_lo^(1/k)), beta_lo = beta(epsilon)^m <= beta_i             (monotone exp, beta)
  R4. sum_i v_i T_i >= e^(-1) X^2 - (v_hi/k) sum_i |x_i| c_i, X = ||grad gamma_d||, c_i = |a_i| + |b_i|  (R2, R3)
  R5. sum_i |x_i| c_i <= X ||c|| (Cauchy-Schwarz: Lagrange identity)                       (sympy identity)
  R6. c_i <= 2 gamma_d m H_k(epsilon), so ||c|| <= 2 gamma_d sqrt(n_e) m H_k(epsilon)        (corrected_bound 4-6)
  R7. X >= 2 sqrt(lambda gamma_d) > 0 (G), so sum_i v_i T_i >= e^(-1) X (X - 2 rho gamma_d sqrt(n_e) m H / k) > 0
      when k > rho sqrt(gamma_d n_e / lambda) m H_k(epsilon), rho = v_hi e                        (sympy sign)

  R8. rho(k) = exp(1 - beta_lo^(1/k)) decreases in k and H_k(epsilon) increases in k (pointwise in r,
      beta in (0, 1]), so on [k_lo, k_hi] the right side of R7 is at most rho(k_lo) coef H_(k_hi)(epsilon)
                                                                                                (sympy signs)

The numbers are proved in navsym.bounds (python-flint arb, outward rounding): H_k(epsilon) by branch
and bound (``repulsion_upper``), gamma_max, coef, rho and beta(epsilon)^m by ball arithmetic, and
"every k above the returned k satisfies R7" by a finite chain of k intervals (R8) each checked in
arb (``_certify_above``).  The float search that picks the k to certify is evidence only.

Each inequality is also stress-tested (:func:`numeric_stress`): the worst ratio (left over right side)
of G (the quotient 4 lambda gamma_d / ||grad||^2), R2, R4, R5, R6 and of the final bound over random
scenarios (repeated and reversed edges, 2-D and 3-D, obstacles), random configurations refined by
Nelder-Mead, with the mpmath evaluator of _mpeval (independent of CasADi and of navsym.bounds).
"""

from __future__ import annotations

import itertools
import math
from functools import cache

import mpmath as mp
import numpy as np
import sympy as sp

from . import _mpeval, prop_iv3
from ._sym import dot, is_zero, sqnorm, vec
from .verdict import Verdict, check, verdict

# a small multigraph with a repeated edge (0, 1) twice, a reversed pair (1, 2) / (2, 1), and a leaf
_EDGES = [(0, 1), (0, 1), (1, 2), (2, 1), (2, 3)]
_N, _DIM = 4, 2


def _incidence(edges, N):
    B = sp.zeros(N, len(edges))
    for e, (i, j) in enumerate(edges):
        B[i, e] += 1
        B[j, e] -= 1
    return B


def graph_steps() -> dict[str, bool]:
    """G1-G5 as sympy identities on the multigraph _EDGES in the plane (symbolic q, c, q*)."""
    q = [vec(f"q{i}", _DIM) for i in range(_N)]
    cs = [vec(f"c{e}", _DIM) for e in range(len(_EDGES))]
    B = _incidence(_EDGES, _N)
    qflat = sp.Matrix.vstack(*q)
    cflat = sp.Matrix.vstack(*cs)
    BI = sp.kronecker_product(B.T, sp.eye(_DIM))
    e = BI * qflat - cflat
    gamma = sum((sqnorm(q[i] - q[j] - cs[t]) for t, (i, j) in enumerate(_EDGES)), sp.Integer(0))
    grad = sp.Matrix([sp.diff(gamma, x) for x in qflat])
    gamma_i = [sum((sqnorm(q[a] - q[b] - cs[t]) for t, (a, b) in enumerate(_EDGES) if i in (a, b)), sp.Integer(0))
               for i in range(_N)]
    g2_local = all(is_zero(sp.diff(gamma_i[i], q[i][a]) - grad[i * _DIM + a]) for i in range(_N) for a in range(_DIM))
    L = B * B.T
    W = sp.zeros(_N, _N)
    for i, j in _EDGES:
        W[i, j] += 1
        W[j, i] += 1
    lap = sp.diag(*[sum(W.row(i)) for i in range(_N)]) - W
    qs = [vec(f"p{i}", _DIM) for i in range(_N)]            # q*, a formation
    qsflat = sp.Matrix.vstack(*qs)
    c_cons = BI * qsflat
    e_cons = (BI * qflat - c_cons).applyfunc(sp.expand)
    zflat = qflat - qsflat
    lam = sp.Symbol("lambda", positive=True)
    LI = sp.kronecker_product(L, sp.eye(_DIM))
    grad_cons = 2 * sp.kronecker_product(B, sp.eye(_DIM)) * e_cons
    g5 = sp.expand(sqnorm(grad_cons) - 4 * lam * sqnorm(e_cons)
                   - 4 * (zflat.T * (LI * LI - lam * LI) * zflat)[0, 0])
    return {"G1 gamma_d = |e|^2": is_zero(gamma - sqnorm(e)),
            "G2 grad gamma_d = 2 (B x I) e": all(is_zero(a - b) for a, b in
                                                 zip(grad, 2 * sp.kronecker_product(B, sp.eye(_DIM)) * e)),
            "G2 grad_i gamma_d = grad_i gamma_di": g2_local,
            "G3 B B^T = stored-edge Laplacian": (L - lap) == sp.zeros(_N, _N),
            "G4 e = (B^T x I)(q - q*)": all(is_zero(a - b) for a, b in zip(e_cons, BI * zflat)),
            "G5 |grad|^2 - 4 lam gamma_d = 4 z^T ((L^2 - lam L) x I) z": g5 == 0}


def spectral_step() -> dict[str, bool]:
    """G6: mu (mu - lam) >= 0 for mu in {0} or mu >= lam (sympy signs), and the eigen-relation."""
    lam, t = sp.symbols("lambda t", positive=True)
    mu = lam + t                                             # a nonzero eigenvalue, mu >= lam
    sign = bool(sp.expand(mu * (mu - lam)).is_nonnegative) and sp.Integer(0) * (0 - lam) == 0
    # L v = mu v  =>  (L^2 - lam L) v = mu (mu - lam) v, on exact eigenvectors (a multigraph with rational
    # spectrum: the triangle 0-1-2 with edge (0, 1) stored twice, eigenvalues 0, 3, 5)
    L = _incidence([(0, 1), (1, 0), (1, 2), (2, 0)], 3) * _incidence([(0, 1), (1, 0), (1, 2), (2, 0)], 3).T
    rel = True
    for val, _, vecs in L.eigenvects():
        for v in vecs:
            # (L^2 - lam L) v - mu (mu - lam) v = (L^2 v - mu^2 v) - lam (L v - mu v): both brackets vanish
            rel &= all(sp.expand(t) == 0 for t in list(L * L * v - val**2 * v) + list(L * v - val * v))
    return {"mu (mu - lam) >= 0 for mu >= lam or mu = 0": sign, "eigenvalues of L^2 - lam L": rel}


def builtin_spectra() -> dict[str, dict]:
    """Exact spectra of the built-ins' stored-edge Laplacians (sympy) and the exact PSD check."""
    import navsym
    from navsym.bounds import formation_laplacian, is_psd_exact, laplacian_floor

    out = {}
    for name in ("triangle", "diamond", "triangle_complete"):
        sc = navsym.load_scenario(name)
        L = sp.Matrix(formation_laplacian(sc).round().astype(int).tolist())
        eig = sorted(L.eigenvals(multiple=True))
        lam2 = min(e for e in eig if e != 0)
        psd = is_psd_exact((L * L - lam2 * L).tolist())
        not_above = not is_psd_exact((L * L - (lam2 + sp.Rational(1, 10**6)) * L).tolist())
        lam_num, _ = laplacian_floor(sc)
        out[name] = {"spectrum": [str(e) for e in eig], "lambda_2": str(lam2), "L^2 - lambda_2 L psd": psd,
                     "fails above lambda_2": not_above, "navsym lambda": lam_num,
                     "navsym lambda <= lambda_2": sp.Rational(lam_num) <= lam2}
    return out


def repulsion_steps() -> dict[str, bool]:
    """R2, R5, R7 as sympy identities / sign facts; R1 is prop_iv3's factorisation."""
    x, v = vec("x", 3), vec("v", 3)
    X, V, mu = sp.symbols("X V mu", nonnegative=True)
    T = dot(x - mu * v, x - v)
    rest = (1 + mu) * (X * V - dot(x, v)) + mu * V**2
    r2 = sp.expand(T - (X**2 - (1 + mu) * X * V) - rest).subs({X**2: sqnorm(x), V**2: sqnorm(v)})
    r2 = is_zero(sp.expand(r2).subs(X**2, sqnorm(x)).subs(V**2, sqnorm(v)))
    cs = is_zero(sqnorm(x) * sqnorm(v) - dot(x, v) ** 2 - sqnorm(x.cross(v)))
    a, b = vec("a", 4), vec("b", 4)
    lagrange = is_zero(sqnorm(a) * sqnorm(b) - dot(a, b) ** 2
                       - sum(((a[i] * b[j] - a[j] * b[i]) ** 2 for i, j in itertools.combinations(range(4), 2)),
                             sp.Integer(0)))
    # R7: X >= 2 sqrt(lam g) and k > rho sqrt(g n / lam) M  =>  X (X - 2 rho g sqrt(n) M / k) > 0
    lam, g, n, M, rho, s, t = sp.symbols("lambda gamma n M rho s t", positive=True)
    Xv = 2 * sp.sqrt(lam * g) + s
    kv = rho * sp.sqrt(g * n / lam) * M + t
    inner = sp.simplify(Xv - 2 * rho * g * sp.sqrt(n) * M / kv)
    num = sp.factor(sp.together(inner))
    r7 = bool(num.is_positive)
    # R8: with w = -log(beta) >= 0 (beta in (0, 1]), d/dk exp(1 - exp(-w/k)) <= 0 and d/dk exp(-w (1/k - 1)) >= 0
    w, kk = sp.symbols("w k", positive=True)
    rho_k = sp.exp(1 - sp.exp(-w / kk))
    h_k = sp.exp(-w * (1 / kk - 1))
    r8 = bool(sp.simplify(sp.diff(rho_k, kk)).is_nonpositive) and bool(sp.simplify(sp.diff(h_k, kk)).is_nonnegative)
    return {"R1 P_i = e^(-beta^(1/k)) v_i T_i, a_i = mu_i b_i": prop_iv3.a_parallel_b(),
            "R2 identity": r2, "R2 Cauchy-Schwarz (Lagrange, R^3)": cs,
            "R5 Cauchy-Schwarz (Lagrange, R^4)": lagrange, "R7 sign": r7,
            "R8 rho decreases, H_k increases in k": r8}


# ----------------------------------------------------------------------------------------------------
# numeric stress test (mpmath, independent of CasADi and navsym.bounds' formulas)
# ----------------------------------------------------------------------------------------------------

def _random_case(rng: np.random.Generator, n: int):
    N = int(rng.integers(2, 5))
    target = rng.uniform(-0.25, 0.25, (N, n))
    edges = [(a, int(rng.integers(0, a)), None) for a in range(1, N)]
    edges += [(j, i, None) for i, j, _ in edges[: int(rng.integers(0, N))]]   # reversed copies
    if rng.random() < 0.5:
        edges.append(edges[0])                                                 # a repeated edge
    edges = [(i, j, (target[i] - target[j]).tolist()) for i, j, _ in edges]
    obs = rng.uniform(-0.4, 0.4, (int(rng.integers(0, 3)), n)).tolist()
    return N, edges, obs, target


def numeric_stress(seed: int = 7, cases: int = 4, samples: int = 15, dps: int = 20,
                   lam_scale: float = 1.0) -> dict[str, float]:
    """Worst ratio (left / right side, <= 1 means the step holds) of G, R2, R4, R5, R6 and the final bound.

    Each case: a random multigraph (reversed and repeated edges), 2-D or 3-D, 0-2 obstacles, R = 1,
    d = 0.3, clearance 0.02, k in {1.5, 4, 20}; configurations near the formation and near the obstacles,
    the worst refined by Nelder-Mead.  "final" is (right side of R7's product) / (S e^(beta^(1/k))).
    ``lam_scale`` multiplies lambda (a mutation for the tests: > 1 must make G exceed 1).
    """
    from scipy.optimize import minimize

    from navsym.bounds import repulsion_max

    rng = np.random.default_rng(seed)
    R, dv, eps = 1.0, 0.3, 0.02
    worst: dict[str, float] = {}
    nrm = lambda u: float(mp.sqrt(sum(t * t for t in u)))
    for case in range(cases):
        n = 2 + case % 2
        N, edges, obs, target = _random_case(rng, n)
        B = np.zeros((N, len(edges)))
        for e, (i, j, _) in enumerate(edges):
            B[i, e] += 1
            B[j, e] -= 1
        ev = np.linalg.eigvalsh(B @ B.T)
        lam = float(ev[ev > 1e-9].min()) * lam_scale
        m = len(obs) + N
        n_e = N
        for kv in (1.5, 4.0, 20.0):
            H = repulsion_max(kv, eps, dv)

            def ratios(flat, kv=kv, H=H, N=N, edges=edges, obs=obs, lam=lam, m=m, n_e=n_e, n=n):
                q = flat.reshape(N, n)
                d_all = [R - np.linalg.norm(p) for p in q] + [np.linalg.norm(p - np.array(o)) for p in q for o in obs]
                d_all += [np.linalg.norm(q[a] - q[b]) for a in range(N) for b in range(a + 1, N)]
                if min(d_all) < eps:
                    return None
                E = _mpeval.evaluate(q.tolist(), edges, obs, R, dv, kv, dps=dps)
                gd = float(E["gamma_d"])
                if gd <= 1e-20:
                    return None
                xs = [nrm(x) for x in E["x"]]
                cs = [nrm(a) + nrm(b) for a, b in zip(E["a"], E["b"])]
                X = float(mp.sqrt(sum(t * t for t in xs)))
                k_ = mp.mpf(kv)
                w = mp.e ** (E["beta"] ** (1 / k_))
                v = [float(mp.e ** (-(bi ** (1 / k_)))) for bi in E["beta_i"]]
                T = [float(P * w) / vi for P, vi in zip(E["P"], v)]
                lhs4 = sum(vi * Ti for vi, Ti in zip(v, T))
                blo = min(float(bi) for bi in E["beta_i"])
                v_hi = float(mp.e ** (-(mp.mpf(blo) ** (1 / k_))))
                rhs4 = X * X / float(mp.e) - v_hi / kv * sum(a * b for a, b in zip(xs, cs))
                cn = float(np.sqrt(sum(t * t for t in cs)))
                sc2 = lambda a, b: 1.0 + (a - b) / (abs(b) + X * X + 1e-300)  # a <= b  <=>  ratio <= 1
                final = X / float(mp.e) * (X - 2 * v_hi * float(mp.e) * gd * np.sqrt(n_e) * m * H / kv)
                return {"G": 4 * lam * gd / (X * X),
                        "R2": max(sc2(xs[i] ** 2 - xs[i] * cs[i] / kv, T[i]) for i in range(N)),
                        "R4": sc2(rhs4, lhs4), "R5": sum(a * b for a, b in zip(xs, cs)) / (X * cn) if cn else 0.0,
                        "R6": cn / (2 * gd * np.sqrt(n_e) * m * H) if H else 0.0,
                        "final": sc2(final, float(E["S"] * w))}

            starts = []
            for _ in range(samples):
                q = np.array(target) + rng.normal(size=(N, n)) * rng.choice([0.01, 0.1, 0.3])
                if obs and rng.random() < 0.5:
                    o = np.array(obs[int(rng.integers(len(obs)))])
                    q[int(rng.integers(N))] = o + rng.normal(size=n) * 0.05
                starts.append(q.ravel())
            vals = [(s, ratios(s)) for s in starts]
            vals = [(s, r) for s, r in vals if r is not None]
            for key in ("G", "R2", "R4", "R5", "R6", "final"):
                s0, r0 = max(vals, key=lambda sr: sr[1][key])
                res = minimize(lambda f: -((ratios(f) or {key: -np.inf})[key]), s0, method="Nelder-Mead",
                               options={"maxfev": 80, "xatol": 1e-10, "fatol": 1e-15})
                worst[key] = max(worst.get(key, -np.inf), r0[key], -float(res.fun))
    return worst


@cache
def verdicts() -> tuple[Verdict, ...]:
    gs, sp_, spec, rs = graph_steps(), spectral_step(), builtin_spectra(), repulsion_steps()
    num = numeric_stress()
    symbolic_ok = all(gs.values()) and all(sp_.values()) and all(rs.values()) and all(
        v["L^2 - lambda_2 L psd"] and v["fails above lambda_2"] and v["navsym lambda <= lambda_2"]
        for v in spec.values())
    numeric_ok = all(v <= 1.0 + 1e-9 for v in num.values())
    import navsym
    from navsym.bounds import aggregate_k_bound

    ks = {name: aggregate_k_bound(navsym.load_scenario(name), 0.02).k
          for name in ("triangle", "diamond", "triangle_complete")}
    checks = [check("sympy: graph, spectral and repulsion steps; exact built-in spectra", symbolic_ok),
              check("arb: a finite k proved for every built-in at epsilon 0.02",
                    all(math.isfinite(v) for v in ks.values()))]
    if not numeric_ok:  # the stress test is evidence on top of the proof; a violated step makes it unclear
        checks.append(check("numeric stress test: no step's worst ratio above 1", False, "evidence"))
    return (verdict(
        claim="aggregate sufficient condition on k (no label or gradient floor)", equation="(23) aggregate",
        holds=checks,
        paper="k > 1/2 + 2 N^2 R^4 (s+1)^2 {8 (1+d^4)/(3 sqrt(3) d^7)} / (n_i^2 delta^4), via Lemma IV.1 per agent",
        correct=("on {clearance >= epsilon, gamma_d > 0}, consistent offsets: S > 0 whenever k > rho(k) "
                 "sqrt(gamma_max n_e / lambda) m H_k(epsilon), lambda = smallest nonzero eigenvalue of L = B B^T "
                 "(lambda_2 when connected; stored edges counted, (i, j) and (j, i) both), from "
                 "||grad gamma_d||^2 >= 4 lambda gamma_d; rho(k) = exp(1 - beta(epsilon)^(m/k)) (navsym.bounds."
                 "aggregate_k_bound)"),
        explanation=("Graph part: sympy identities on a multigraph with repeated and reversed edges "
                     "(gamma_d = |e|^2, grad = 2 (B x I) e, B B^T = stored-edge Laplacian, e = (B^T x I) z for "
                     "consistent offsets, |grad|^2 - 4 lam gamma_d = 4 z^T ((L^2 - lam L) x I) z) and the sign "
                     "mu (mu - lam) >= 0; exact spectra of the built-ins: "
                     + ", ".join(f"{n} lambda_2 = {v['lambda_2']}" for n, v in spec.items())
                     + ". Repulsion part: sympy identity for <x - mu v, x - v>, Cauchy-Schwarz by Lagrange "
                     "identities, the final sign. Numerically (mpmath, worst of random multigraph scenarios refined "
                     "by Nelder-Mead) the worst ratios left/right are "
                     + ", ".join(f"{k_} {v:.9g}" for k_, v in num.items())
                     + " (<= 1: no step violated; G reaches 1 along a Fiedler direction; evidence on top of the "
                     "proofs). The numbers are proved in arb: H_k(epsilon) by branch and bound, k by a chain of k "
                     "intervals using R8 (navsym.bounds.repulsion_upper, _certify_above). At epsilon = 0.02: "
                     + ", ".join(f"{n} k > {v:.6g}" for n, v in ks.items()) + "."),
        module=__name__,
        evidence={"graph steps": gs, "spectral step": sp_, "built-in spectra": spec, "repulsion steps": rs,
                  "numeric worst ratios": num, "k at epsilon 0.02": ks},
    ),)


def table(epsilon: float = 0.02, empirical: dict[str, float] | None = None,
          names: tuple[str, ...] = ("triangle", "diamond", "triangle_complete")) -> list[dict]:
    """Per built-in: (23) as printed (delta = d/4), the per-agent corrected bound (edge floor d/4), the
    aggregate bound, and (given) the empirical k with the ratio aggregate / empirical."""
    import navsym
    from navsym import bounds

    out = []
    for name in names:
        sc = navsym.load_scenario(name)
        delta = sc.d / 4
        agg = bounds.aggregate_k_bound(sc, epsilon)
        emp = (empirical or {}).get(name)
        out.append({"scenario": name, "epsilon": epsilon, "paper_23": bounds.paper_k_bound(sc, delta),
                    "per_agent": bounds.corrected_k_bound(sc, epsilon, delta, floor="edge"),
                    "aggregate": agg.k, "lambda": agg.laplacian, "empirical": emp,
                    "aggregate_over_empirical": None if emp is None else agg.k / emp})
    return out


if __name__ == "__main__":  # python -m derivations.aggregate_bound [name=empirical_k ...]
    import sys

    emp = {a.split("=")[0]: float(a.split("=")[1]) for a in sys.argv[1:] if "=" in a}
    fmt = lambda v: "-" if v is None else f"{v:.6g}"
    print("| scenario | (23) printed | per-agent corrected | aggregate | lambda | empirical | aggregate/empirical |")
    print("|---|---|---|---|---|---|---|")
    for r in table(empirical=emp):
        print(f"| {r['scenario']} | {fmt(r['paper_23'])} | {fmt(r['per_agent'])} | {fmt(r['aggregate'])} | "
              f"{fmt(r['lambda'])} | {fmt(r['empirical'])} | {fmt(r['aggregate_over_empirical'])} |")
