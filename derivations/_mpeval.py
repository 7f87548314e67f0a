"""High-precision (mpmath) evaluation of P_i and S from the derived formulas (10), (12).

An implementation independent of CasADi, used for counterexamples far beyond double
precision (agents 1e-17 from an obstacle at k ~ 1e15).
"""

from __future__ import annotations

from collections.abc import Sequence

import mpmath as mp

from navsym import proximity


class _Arith:
    """The number system of an evaluation: mpmath (default) or python-flint arb balls (rigorous)."""

    def __init__(self, kind: str):
        self.kind = kind
        if kind == "arb":
            from flint import arb

            self.num = lambda x: arb(x) if not isinstance(x, str) else arb(x)
            self.sqrt = lambda x: x.sqrt()
            self.exp = lambda x: x.exp()
        elif kind == "mpmath":
            self.num, self.sqrt, self.exp = mp.mpf, mp.sqrt, (lambda x: mp.e ** x)
        else:
            raise ValueError(f"arith must be 'mpmath' or 'arb', got {kind!r}")

    def lt(self, a, b) -> bool:
        """a < b, decided (an undecided arb comparison raises instead of choosing a branch)."""
        if self.kind == "mpmath":
            return bool(a < b)
        if a < b:
            return True
        if a >= b:
            return False
        raise ArithmeticError("a branch (r < d) is undecided on the balls")


_A = _Arith("mpmath")


def _v(p):
    return [_A.num(x) for x in p]


def _norm(v):
    return _A.sqrt(sum(x * x for x in v))


def _prox(r, d, lam):
    """beta and d beta / dr (r < d branch) from navsym.proximity, the one definition; lam None: (5)."""
    return proximity.inside_value(r * r, d, lam), proximity.inside_slope(r, d, lam)


def evaluate(positions: Sequence, edges: Sequence, obstacles: Sequence, R, d, k, dps: int = 60,
             arith: str = "mpmath") -> dict:
    """P_i for every agent and S = sum P_i (edges: (i, j, offset)), with the pieces of Prop. IV.3.

    ``arith="arb"`` evaluates the same formulas on python-flint arb balls (rigorous enclosures;
    numbers given as strings are read as decimals, e.g. "0.2" is the ball around 1/5).

    Returns a dict with P, S, beta, beta_i, gamma_d and, per agent, gamma_di, x (grad_i gamma_di),
    a (a_i), b (b_i), grad_beta_i (grad_i beta_i), grad_beta (grad_i beta = bar_beta_i grad_i beta_i)
    and bar_beta (bar_beta_i = beta / beta_i).
    """
    global _A
    saved = _A
    _A = _Arith(arith)
    try:
        if arith == "arb":
            from flint import ctx

            old_dps, ctx.dps = ctx.dps, dps
            try:
                return _evaluate(positions, edges, obstacles, R, d, k)
            finally:
                ctx.dps = old_dps
        with mp.workdps(dps):
            return _evaluate(positions, edges, obstacles, R, d, k)
    finally:
        _A = saved


def _evaluate(positions, edges, obstacles, R, d, k) -> dict:
    q = [_v(p) for p in positions]
    obs = [_v(p) for p in obstacles]
    R, d, k = _A.num(R), _A.num(d), _A.num(k)
    N, n = len(q), len(q[0])
    edges = [(i, j, _v(c)) for i, j, c in edges]
    lab = lambda i, j, c: sum((q[i][a] - q[j][a] - c[a]) ** 2 for a in range(n))
    gd = sum(lab(i, j, c) for i, j, c in edges)
    env, grads = [], []
    for i in range(N):
        terms = []  # (value, gradient vector) of every active factor of beta_i
        rb = R - _norm(q[i])
        if _A.lt(rb, d):
            b, s = _prox(rb, d, None)
            terms.append((b, [-s * x / _norm(q[i]) for x in q[i]]))
        for p in obs + [q[j] for j in range(N) if j != i]:
            diff = [q[i][a] - p[a] for a in range(n)]
            r = _norm(diff)
            if _A.lt(r, d):
                b, s = _prox(r, d, None)
                terms.append((b, [s * x / r for x in diff]))
        bi = _A.num(1)
        for b, _ in terms:
            bi *= b
        g = [_A.num(0)] * n
        for t, (_, gv) in enumerate(terms):
            other = _A.num(1)
            for u, (bu, _) in enumerate(terms):
                if u != t:
                    other *= bu
            g = [g[a] + other * gv[a] for a in range(n)]
        env.append(bi)
        grads.append(g)
    # centralized beta: every agent's environment factors once, every pair once
    beta = _A.num(1)
    for i in range(N):
        rb = R - _norm(q[i])
        if _A.lt(rb, d):
            beta *= _prox(rb, d, None)[0]
        for p in obs:
            r = _norm([q[i][a] - p[a] for a in range(n)])
            if _A.lt(r, d):
                beta *= _prox(r, d, None)[0]
        for j in range(i + 1, N):
            r = _norm([q[i][a] - q[j][a] for a in range(n)])
            if _A.lt(r, d):
                beta *= _prox(r, d, None)[0]
    P, pieces = [], {key: [] for key in ("gamma_di", "x", "a", "b", "grad_beta_i", "grad_beta", "bar_beta")}
    for i in range(N):
        gdi = sum(lab(a, b, c) for a, b, c in edges if i in (a, b))
        x = [_A.num(0)] * n
        for a, b, c in edges:
            if a == i:
                x = [x[t] + 2 * (q[a][t] - q[b][t] - c[t]) for t in range(n)]
            elif b == i:
                x = [x[t] - 2 * (q[a][t] - q[b][t] - c[t]) for t in range(n)]
        bbar = beta / env[i]
        gi = grads[i]
        A = [gd * beta ** (1 / k - 1) * bbar * g for g in gi]         # a_i = gamma_d beta^(1/k-1) grad_i beta
        B = [gdi * env[i] ** (1 / k - 1) * g for g in gi]             # b_i
        inner = sum((x[t] - A[t] / k) * (x[t] - B[t] / k) for t in range(n))
        P.append(_A.exp(-(beta ** (1 / k) + env[i] ** (1 / k))) * inner)
        for key, val in (("gamma_di", gdi), ("x", x), ("a", A), ("b", B), ("grad_beta_i", gi),
                         ("grad_beta", [bbar * g for g in gi]), ("bar_beta", bbar)):
            pieces[key].append(val)
    return {"P": P, "S": sum(P), "beta": beta, "beta_i": env, "gamma_d": gd, **pieces}
