"""Proposition IV.3, strongest form: in the paper's own triangle, no k > 0 makes phi decrease.

Setting: the built-in ``triangle`` scenario (loaded from its TOML file): edges 1->2, 1->3 with
offsets c_12 = (c_x, h), c_13 = (-c_x, h), no obstacles, the paper's premise region
{every edge label > delta^2} with *no clearance assumption* (docs/maths.md, claim P3).

The family (r in (0, d) the distance between agents 2 and 3):

    q_1 = (0, h/2),  q_2 = (r/2, -h/2),  q_3 = (-r/2, -h/2).

Agent 1 sits at the midpoint of its two targets (grad_1 gamma_d1 = 0: the Lemma IV.1 failure),
agents 2 and 3 are on the wrong sides and meet head-on; only b_23 is active.  Derived with sympy
from the definitions (symbolic r, k, c_x, h):

    S(r, k) = 2 exp(-2 beta^(1/k)) (X - 2 V)(X - V),   X = r + 2 c_x,
    V = (X^2 / 4) beta^(1/k - 1) beta'(r) / k,         beta = b_23(r),

so S < 0 exactly when V/X lies in (1/2, 1).  V/X is continuous on (0, d] and 0 at r = d.

* every k > 2: beta = r^2 g(r) with g(0) > 0, so V/X ~ (X/(2k)) g(0)^(1/k) r^(2/k - 1) -> oo
  as r -> 0: V/X takes every value in (0, oo), in particular 3/4 (proof: sympy identities and
  the limit of r^(2/k - 1));
* every k in [K_LO, 2]: a cover of the k-interval by balls on which python-flint's arb encloses
  V/X(r_j, k) above 1/2 at one r_j per ball; with V/X(d) = 0 the intermediate value theorem gives
  a point with V/X = 0.6, hence S < 0 (proof);
* witnesses at sampled k (the paper's 1.2 and 2 among them): r with V/X = 3/4, S < 0 enclosed
  in arb (refutation with witness).

Since the family's labels are (r/2 + c_x)^2 > c_x^2, it lies in the premise region for every
delta < c_x.  For large k the violations sit at r in about (X/(2k), X/k): the clearance a
finite-k statement must assume shrinks like 1/k, and for a clearance eps the family refutes
every k below k_fam(eps) (the largest k with V/X(eps, k) > 1/2).
"""

from __future__ import annotations

from functools import cache

import mpmath as mp
import sympy as sp

from ._sym import is_zero
from .verdict import Verdict, verdict

K_LO = sp.Rational(1, 2)        # the proof's own assumption k > 1/2; the cover starts there
SAMPLE_K = ("1.2", "2", "3", "10", "1000", "1e6")
CLEARANCES = ("0.05", "0.02", "0.01")

r = sp.Symbol("r", positive=True)
k = sp.Symbol("k", positive=True)
cx, h = sp.symbols("c_x h", positive=True)


def scenario_data(name: str = "triangle") -> dict:
    """The built-in scenario's numbers as exact rationals (the binary values stored in its TOML).

    Raises ValueError when the scenario does not have the family's shape (two edges 1->2, 1->3
    with mirrored offsets, no obstacles, the default lambda).
    """
    from navsym.scenario import load_scenario

    sc = load_scenario(name)
    (i1, j1, c1), (i2, j2, c2) = sc.edges
    if (sc.n_agents, sc.dim, sc.n_obstacles, (i1, j1), (i2, j2)) != (3, 2, 0, (0, 1), (0, 2)) \
            or float(c1[0]) != -float(c2[0]) or float(c1[1]) != float(c2[1]) or not sc.lam_is_default:
        raise ValueError(f"scenario {name!r} does not have the triangle family's shape")
    Q = sp.Rational
    return {"name": name, "c_x": Q(float(c1[0])), "h": Q(float(c1[1])), "d": Q(sc.d), "R": Q(sc.R),
            "k": Q(sc.k)}


def beta_of(rr, dd):
    """b(r) with lambda (5), in the cancellation-free form r^2 (2 d^2 - r^2) / (d^4 (1 + z^2))."""
    z = rr**2 - dd**2
    return rr**2 * (2 * dd**2 - rr**2) / (dd**4 * (1 + z**2))


def reduction_expr(dd) -> tuple[sp.Expr, sp.Expr]:
    """(S_family(r, k), V/X) as sympy expressions of r, k, c_x, h for sensing radius dd."""
    b = beta_of(r, dd)
    X = r + 2 * cx
    V = X**2 / 4 * b ** (1 / k - 1) * sp.diff(b, r) / k
    return 2 * sp.exp(-2 * b ** (1 / k)) * (X - 2 * V) * (X - V), V / X


def family_positions(rr, data: dict) -> list[list]:
    return [[0, data["h"] / 2], [rr / 2, -data["h"] / 2], [-rr / 2, -data["h"] / 2]]


def derived_S(dd) -> sp.Expr:
    """S along the family, from the definitions (3), (7)-(12): sympy, only b_23 active."""
    return _derived(dd)[0]


def derived_local_gradients(dd) -> list[sp.Matrix]:
    """grad_i phi_i (10) along the family for i = 1, 2, 3 (u_i = -K times these)."""
    return _derived(dd)[1]


def _derived(dd) -> tuple[sp.Expr, list[sp.Matrix]]:
    from ._sym import inside

    q = sp.symbols("q0:6", real=True)
    Q = [sp.Matrix(q[0:2]), sp.Matrix(q[2:4]), sp.Matrix(q[4:6])]
    sq = lambda v: (v.T * v)[0, 0]
    g12 = sq(Q[0] - Q[1] - sp.Matrix([cx, h]))
    g13 = sq(Q[0] - Q[2] - sp.Matrix([-cx, h]))
    lam = (1 + dd**4) / dd**4
    b23 = inside(sq(Q[1] - Q[2]), dd, lam)
    gd, gdi = g12 + g13, [g12 + g13, g12, g13]
    beta, beta_i = b23, [sp.Integer(1), b23, b23]
    grad = lambda e, i: sp.Matrix([sp.diff(e, v) for v in Q[i]])
    fam = dict(zip(q, (0, h / 2, r / 2, -h / 2, -r / 2, -h / 2)))
    S = sp.Integer(0)
    local = []
    for i in range(3):
        gphi = sp.exp(-beta ** (1 / k)) * (grad(gdi[i], i) - gd / k * beta ** (1 / k - 1) * grad(beta, i))
        gphii = sp.exp(-beta_i[i] ** (1 / k)) * (grad(gdi[i], i) - gdi[i] / k * beta_i[i] ** (1 / k - 1)
                                                  * grad(beta_i[i], i))
        S += (gphi.T * gphii)[0, 0].subs(fam)
        local.append(gphii.subs(fam))
    return S, local


def only_b23_active(data: dict) -> dict[str, bool]:
    """Along the family (0 < r < d): 1-2 and 1-3 farther than d, every agent >= d from the boundary."""
    dd, R, hh, c = data["d"], data["R"], data["h"], data["c_x"]
    return {
        "|q_1 - q_2| >= h >= d": bool(hh >= dd),
        "|q_i| <= R - d for r < d": bool((dd / 2) ** 2 + (hh / 2) ** 2 <= (R - dd) ** 2),
        "labels (r/2 + c_x)^2 > c_x^2 > 0": bool(c > 0),
    }


# -- arb ------------------------------------------------------------------------------------------

def _arb_ratio(rr, kk, data: dict, prec: int = 200):
    """V/X at r = rr, k = kk (arb balls or exact rationals), enclosed with python-flint arb."""
    import flint

    old = flint.ctx.prec
    flint.ctx.prec = prec
    try:
        A = lambda v: v if isinstance(v, flint.arb) else flint.arb(flint.fmpq(int(sp.Rational(v).p),
                                                                              int(sp.Rational(v).q)))
        rr, kk, dd, c = A(rr), A(kk), A(data["d"]), A(data["c_x"])
        z = rr * rr - dd * dd
        w = rr * rr / (dd * dd)
        b = w * (2 - w) / (1 + z * z)
        lam = (1 + dd**4) / dd**4
        bp = 4 * lam * rr * (-z) / (1 + z * z) ** 2
        X = rr + 2 * c
        return X / (4 * kk) * b ** (1 / kk - 1) * bp, X, b
    finally:
        flint.ctx.prec = old


def arb_S(rr, kk, data: dict, prec: int = 200):
    """S_family(r, k) enclosed in arb (the sign is proved when 0 is outside the ball)."""
    import flint

    ratio, X, b = _arb_ratio(rr, kk, data, prec)
    old = flint.ctx.prec
    flint.ctx.prec = prec
    try:
        kk = kk if isinstance(kk, flint.arb) else flint.arb(flint.fmpq(int(sp.Rational(kk).p),
                                                                      int(sp.Rational(kk).q)))
        return 2 * (-(2 * b ** (1 / kk))).exp() * X * X * (1 - 2 * ratio) * (1 - ratio)
    finally:
        flint.ctx.prec = old


def _ratio_mp(rr, kk, data):
    dd, c = mp.mpf(data["d"].p) / data["d"].q, mp.mpf(data["c_x"].p) / data["c_x"].q
    z = rr * rr - dd * dd
    w = rr * rr / (dd * dd)
    b = w * (2 - w) / (1 + z * z)
    lam = (1 + dd**4) / dd**4
    bp = 4 * lam * rr * (-z) / (1 + z * z) ** 2
    X = rr + 2 * c
    return X / (4 * kk) * b ** (1 / kk - 1) * bp


def _argmax(kk, data):
    """r maximising V/X on (0, d) (golden section in log r, mpmath)."""
    dd = mp.mpf(data["d"].p) / data["d"].q
    f = lambda t: _ratio_mp(mp.e**t, kk, data)
    lo, hi = mp.log(dd) - 40, mp.log(dd) - mp.mpf("1e-12")
    g = (mp.sqrt(5) - 1) / 2
    for _ in range(200):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        if f(a) > f(b):
            hi = b
        else:
            lo = a
    return mp.e ** ((lo + hi) / 2)


def root_ratio(target, kk, data, side: str = "outer"):
    """r in (0, d) with V/X = target: the one nearest d ("outer") or nearest 0 ("inner")."""
    dd = mp.mpf(data["d"].p) / data["d"].q
    peak = _argmax(kk, data)
    if _ratio_mp(peak, kk, data) <= target:
        return None
    lo, hi = (peak, dd * (1 - mp.mpf(10) ** -30)) if side == "outer" else (peak * mp.mpf(10) ** -40, peak)
    f = lambda t: _ratio_mp(t, kk, data) - target
    if side == "inner" and f(lo) > 0:
        return None
    for _ in range(300):
        mid = (lo + hi) / 2
        if (f(mid) > 0) == (side == "outer"):
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def witnesses(data: dict) -> list[dict]:
    """At each sampled k: r with V/X = 3/4 (rational), S enclosed in arb, its sign."""
    out = []
    with mp.workdps(60):
        for ks in SAMPLE_K:
            kk = sp.Rational(ks)
            rw = root_ratio(mp.mpf("0.75"), mp.mpf(kk.p) / kk.q, data)
            if rw is None:
                out.append({"k": ks, "r": None, "S < 0 proved": False})
                continue
            rq = sp.Rational(mp.nstr(rw, 40))
            S = arb_S(rq, kk, data)
            out.append({"k": ks, "r": float(rq), "r exact": str(rq), "S (arb)": S.str(10),
                        "S < 0 proved": bool(S < 0), "k * r": float(kk * rq)})
    return out


def k_cover(data: dict, k_hi: int = 2, n: int = 48) -> dict:
    """Cover [K_LO, k_hi] by n arb balls; on each, V/X(r_j, k) > 1/2 for every k in the ball."""
    import flint

    lo, hi = K_LO, sp.Integer(k_hi)
    step = (hi - lo) / n
    ok, worst = True, None
    with mp.workdps(30):
        for j in range(n):
            a, b = lo + j * step, lo + (j + 1) * step
            mid = (a + b) / 2
            ball = flint.arb(flint.fmpq(int(mid.p), int(mid.q)), flint.arf(float(step / 2) * (1 + 1e-9)))
            rj = sp.Rational(mp.nstr(_argmax(mp.mpf(mid.p) / mid.q, data), 20))
            val, _, _ = _arb_ratio(rj, ball, data)
            above = bool(val > flint.arb(0.5))
            ok = ok and above
            low = float(val.lower())
            worst = low if worst is None else min(worst, low)
    return {"k interval": [float(lo), float(hi)], "balls": n, "V/X > 1/2 on every ball": ok,
            "smallest lower end of V/X": worst}


def large_k_proof(data: dict) -> dict[str, bool]:
    """beta = r^2 g(r) with g(0) > 0 and g' bounded near 0: V/X ~ r^(2/k - 1) -> oo for k > 2."""
    dd = data["d"]
    g = (2 * dd**2 - r**2) / (dd**4 * (1 + (r**2 - dd**2) ** 2))
    b = beta_of(r, dd)
    # V/X = X/(4k) g^(1/k) r^(2/k) (2/r + g'/g), from beta'/beta = 2/r + g'/g
    log_deriv = is_zero(sp.diff(b, r) / b - (2 / r + sp.diff(g, r) / g))
    return {"beta = r^2 g(r)": is_zero(b - r**2 * g), "g(0) > 0": bool(g.subs(r, 0) > 0),
            "g'(0) = 0": is_zero(sp.diff(g, r).subs(r, 0)), "beta'/beta = 2/r + g'/g": log_deriv,
            "g > 0 on [0, d)": bool(sp.solveset(2 * dd**2 - r**2 <= 0, r, sp.Interval.Ropen(0, dd))
                                    == sp.S.EmptySet)}


def clearance_scaling(data: dict) -> dict:
    """For large k the violating r lie in (r_in, r_out) with k r -> (X0/2, X0), X0 = 2 c_x."""
    rows = []
    with mp.workdps(50):
        for ks in ("10", "100", "1000", "1e4", "1e6"):
            kk = mp.mpf(ks)
            ro = root_ratio(mp.mpf("0.5"), kk, data, "outer")
            ri = root_ratio(mp.mpf(1), kk, data, "outer")
            rows.append({"k": float(kk), "r_out (V/X = 1/2)": float(ro), "k r_out": float(kk * ro),
                         "r at V/X = 1 (an equilibrium of the flow)": float(ri), "k r(V/X = 1)": float(kk * ri)})
        kfam = {}
        for es in CLEARANCES:
            eps = mp.mpf(es)
            f = lambda kk: _ratio_mp(eps, kk, data) - mp.mpf("0.5")
            lo, hi = mp.mpf(2), mp.mpf(10) ** 6
            if f(lo) <= 0:
                kfam[es] = None
                continue
            for _ in range(200):
                mid = (lo + hi) / 2
                if f(mid) > 0:
                    lo = mid
                else:
                    hi = mid
            kfam[es] = float(lo)
    return {"rows": rows, "X0 = 2 c_x": float(2 * data["c_x"]), "k_fam(eps)": kfam}


def _pow_range(a: sp.Rational, b: sp.Rational, p: sp.Rational):
    """arb enclosure of r^p for r in [a, b], 0 <= a < b, p >= 0 (monotone: [a^p, b^p])."""
    import flint

    A = lambda v: flint.arb(flint.fmpq(int(v.p), int(v.q)))
    if p == 0:
        return flint.arb(1)
    lo = flint.arb(0) if a == 0 else A(a) ** A(p)
    return lo.union(A(b) ** A(p))


def sup_ratio(data: dict, kk: sp.Rational, n: int = 600, prec: int = 80) -> dict:
    """An arb upper bound of V/X over r in (0, d) for 0 < k <= 2, by a cover with n pieces.

    V/X = X/(4k) g^(1/k) (2 r^(2/k - 1) + r^(2/k) g'/g), beta = r^2 g(r) (so no 0/0 at r = 0).
    """
    import flint

    if not 0 < kk <= 2:
        raise ValueError("sup_ratio needs 0 < k <= 2 (for k > 2, V/X is unbounded)")
    old = flint.ctx.prec
    flint.ctx.prec = prec
    try:
        A = lambda v: flint.arb(flint.fmpq(int(sp.Rational(v).p), int(sp.Rational(v).q)))
        dd, c = data["d"], data["c_x"]
        ad, ac, ak = A(dd), A(c), A(kk)
        worst = flint.arb(0)
        for j in range(n):
            a, b = dd * j / n, dd * (j + 1) / n
            rb = A(a).union(A(b))
            z = rb * rb - ad * ad
            g = (2 * ad * ad - rb * rb) / (ad**4 * (1 + z * z))
            glog = -2 * rb / (2 * ad * ad - rb * rb) - 4 * rb * z / (1 + z * z)     # g'/g
            X = rb + 2 * ac
            val = X / (4 * ak) * g ** (1 / ak) * (2 * _pow_range(a, b, 2 / kk - 1) + _pow_range(a, b, 2 / kk) * glog)
            worst = worst.union(val) if j else val
        return {"k": str(kk), "pieces": n, "sup V/X <= ": float(worst.upper()), "sup V/X < 1": bool(worst < 1)}
    finally:
        flint.ctx.prec = old


def invariant_line(dd) -> dict[str, bool]:
    """The family's line is invariant and r' = -2K e^(-beta^(1/k)) (X - V) on it (sympy, symbolic r, k)."""
    g1, g2, g3 = derived_local_gradients(dd)
    b = beta_of(r, dd)
    X = r + 2 * cx
    V = X**2 / 4 * b ** (1 / k - 1) * sp.diff(b, r) / k
    simp = lambda e: sp.powsimp(sp.expand(e), force=True)
    return {"grad_1 phi_1 = 0 (u_1 = 0)": all(is_zero(e) for e in g1),
            "grad_2 phi_2 horizontal": is_zero(g2[1]), "grad_3 phi_3 = mirror of grad_2 phi_2":
                is_zero(g3[1]) and is_zero(simp(g3[0] + g2[0])),
            "grad_2 phi_2 = e^(-beta^(1/k)) (X - V) e_x": is_zero(simp(g2[0] - sp.exp(-b ** (1 / k)) * (X - V)))}


def collision_on_the_line(data: dict) -> dict:
    """r' <= -2K e^(-1) 2 c_x (1 - sup V/X) < 0 on (0, d), r' = -2K e^(-1) X for r >= d: contact in finite time."""
    sc_k = {"1.2": sp.Rational(6, 5), "2": sp.Integer(2)}
    out = {"line": invariant_line(data["d"]), "sup": {}, "T bound from r0 = 2d, K = 1": {}}
    r0 = 2 * data["d"]
    for key, kk in sc_k.items():
        s = sup_ratio(data, kk)
        out["sup"][key] = s
        # speed of r inside d (the float upper end is moved up by 1e-12 so it stays an upper bound)
        rate_in = 2 * sp.exp(-1) * 2 * data["c_x"] * (1 - sp.Rational(s["sup V/X <= "]) - sp.Rational(1, 10**12))
        rate_out = 2 * sp.exp(-1) * 2 * data["c_x"]                                          # outside d: V = 0
        out["T bound from r0 = 2d, K = 1"][key] = float((r0 - data["d"]) / rate_out + data["d"] / rate_in)
    return out


@cache
def verdicts() -> tuple[Verdict, ...]:
    data = scenario_data()
    S_red, _ = reduction_expr(data["d"])
    S_der = derived_S(data["d"])
    red_ok = is_zero(sp.powsimp(sp.expand(S_der - S_red), force=True))
    active = only_b23_active(data)
    lk = large_k_proof(data)
    cover = k_cover(data)
    wit = witnesses(data)
    scal = clearance_scaling(data)
    at_d = is_zero(sp.diff(beta_of(r, data["d"]), r).subs(r, data["d"]))
    checks = {"S along the family equals 2 e^(-2 beta^(1/k)) (X - 2V)(X - V) (sympy, symbolic r, k)": red_ok,
              "V/X = 0 at r = d (beta'(d) = 0)": at_d,
              **{f"family: {key}": v for key, v in active.items()},
              **{f"k > 2: {key}": v for key, v in lk.items()},
              "k in [1/2, 2]: arb cover, V/X > 1/2 on every k-ball": cover["V/X > 1/2 on every ball"]}
    for w in wit:
        checks[f"witness k = {w['k']}: S < 0 enclosed in arb"] = w["S < 0 proved"]
    kf = scal["k_fam(eps)"]
    rows = scal["rows"]
    w_by_k = {w["k"]: w for w in wit}
    paper_ks = ", ".join(f"k = {key}: r = {w_by_k[key]['r']:.4g}, S = {w_by_k[key]['S (arb)']}"
                         for key in ("1.2", "2"))
    scal_txt = ", ".join(f"k = {row['k']:g}: k r_out = {row['k r_out']:.4g}" for row in rows)
    kf_txt = ", ".join(f"eps = {e}: k >= {v:.4g}" for e, v in kf.items() if v is not None)
    col = collision_on_the_line(data)
    col_checks = {**{f"invariant line: {key}": v for key, v in col["line"].items()},
                  **{f"k = {key}: sup V/X < 1 on (0, d) (arb cover)": s["sup V/X < 1"]
                     for key, s in col["sup"].items()}}
    sup_txt = ", ".join(f"k = {key}: sup V/X <= {s['sup V/X <= ']:.4g}" for key, s in col["sup"].items())
    T_txt = ", ".join(f"k = {key}: T <= {t:.3g}" for key, t in col["T bound from r0 = 2d, K = 1"].items())
    collision = verdict(
        "collision avoidance at the paper's k in the paper's triangle", "abstract, Sec. V-VI",
        paper="collision avoidance, among agents and with obstacles, is guaranteed (runs at k = 2 and k = 1.2)",
        correct=(f"false at k = 1.2 and k = 2 in the built-in triangle: the line q_1 = (0, h/2), q_2 = (r/2, -h/2), "
                 f"q_3 = (-r/2, -h/2) is invariant, on it r' = -2K e^(-beta^(1/k)) (X - V), and V/X < 1 on (0, d) "
                 f"({sup_txt}), so r decreases at a rate bounded away from 0 and agents 2 and 3 collide in finite "
                 f"time from every start on the line ({T_txt} from r = 2d with K = 1). For k > 2 the line carries "
                 f"an equilibrium at V/X = 1 instead"),
        refutes=col_checks,
        counterexample={"scenario": data["name"], "start": "q1 = (0, h/2), q2 = (d, -h/2), q3 = (-d, -h/2)",
                        "sup V/X": {key: s["sup V/X <= "] for key, s in col["sup"].items()},
                        "contact time bound (K = 1)": col["T bound from r0 = 2d, K = 1"]},
        explanation=("sympy derives grad_i phi_i along the line from the definitions: u_1 = 0, u_2 and u_3 are "
                     "horizontal mirror images, so the line is invariant (uniqueness of solutions away from "
                     "contact) and r' = -2K e^(-beta^(1/k)) (X - V). python-flint arb encloses V/X on a cover of "
                     f"[0, d] by {col['sup']['2']['pieces']} pieces, written as X/(4k) g^(1/k) (2 r^(2/k-1) + "
                     "r^(2/k) g'/g) with beta = r^2 g. The closed-loop runs (proofs_check.closed_loop) reach "
                     "contact from this line at both k."),
        module=__name__, evidence=col)
    prop = verdict(
        "Proposition IV.3 in the paper's triangle, no clearance: no k works", "Prop. IV.3, (23)",
        paper="there exists a sufficiently large k such that phi decreases along the closed loop",
        correct=(f"false for every k >= 1/2 (the proof's own range), with no clearance assumption, in the built-in "
                 f"triangle: on the family q_1 = (0, h/2), q_2 = (r/2, -h/2), q_3 = (-r/2, -h/2) (labels > delta^2 "
                 f"for every delta < c_x = {float(data['c_x']):g}), S = 2 e^(-2 beta^(1/k)) (X - 2V)(X - V) < 0 "
                 f"wherever V/X is in (1/2, 1), and such r exists for every k. The violating distances shrink "
                 f"like 1/k ({scal_txt}; X0 = 2 c_x = {scal['X0 = 2 c_x']:g}), so a finite k needs a clearance "
                 f"assumption eps, and then k must exceed this family's k_fam(eps) ({kf_txt}); under clearance eps "
                 f"with gamma_d > 0 a finite k exists: the aggregate bound (navsym.bounds, docs/maths.md) and "
                 f"`navsym certify` give it"),
        refutes=checks,
        counterexample={"scenario": data["name"], "family": "q1 = (0, h/2), q2 = (r/2, -h/2), q3 = (-r/2, -h/2)",
                        "c_x": float(data["c_x"]), "h": float(data["h"]),
                        "witnesses": [{key: w[key] for key in ("k", "r", "S (arb)")} for w in wit if w["r"]]},
        explanation=(f"sympy derives S along the family from the definitions and reduces it to the scalar form "
                     f"(difference simplifies to 0, symbolic r and k). For k > 2: beta = r^2 g(r), g(0) > 0, so "
                     f"V/X ~ r^(2/k-1) -> oo at r -> 0 while V/X(d) = 0. For k in [1/2, 2]: {cover['balls']} arb "
                     f"k-balls, V/X > 1/2 on each (smallest lower end {cover['smallest lower end of V/X']:.4g}). "
                     f"Witnesses with S enclosed in arb at the paper's own k: {paper_ks}."),
        module=__name__,
        evidence={"k cover": cover, "witnesses": wit, "clearance scaling": scal},
    )
    eq_rows = [{"k": row["k"], "r (V/X = 1)": row["r at V/X = 1 (an equilibrium of the flow)"]} for row in rows]
    equilibria = verdict(
        "convergence: S = 0 contains equilibria other than the formation (k > 2)", "Prop. IV.3, Sec. VI",
        paper=("if the inner products are positive, phi decreases, 'implying that the system will eventually reach "
               "its desired configuration' (proof of Prop. IV.3)"),
        correct=("false for every k > 2 in the built-in triangle: on the invariant line, u = 0 exactly where V = X, "
                 "and V/X runs from oo (r -> 0) to 0 (r = d), so an equilibrium with gamma_d >= 2 c_x^2 > 0 exists "
                 "(intermediate value theorem); LaSalle's set {S = 0} contains it. At the paper's k = 1.2 and 2 "
                 "the line has none (sup V/X < 1); equilibria there are found numerically (proofs_check."
                 "closed_loop, evidence)"),
        refutes={**{f"invariant line: {key}": v for key, v in col["line"].items()},
                 **{f"k > 2: {key}": v for key, v in lk.items()}, "V/X = 0 at r = d": at_d,
                 "labels (r/2 + c_x)^2 > c_x^2 > 0 (gamma_d > 0)": active["labels (r/2 + c_x)^2 > c_x^2 > 0"]},
        counterexample={"scenario": data["name"], "family": "q1 = (0, h/2), q2 = (r/2, -h/2), q3 = (-r/2, -h/2)",
                        "equilibria (V/X = 1)": eq_rows},
        explanation=("The same sympy identities as the two rows above: u_1 = 0 and "
                     "u_2 = -K e^(-beta^(1/k)) (X - V) e_x "
                     "on the line, beta = r^2 g with g(0) > 0 so V/X -> oo for k > 2, V/X(d) = 0. The located "
                     "equilibria (bisection, mpmath) are listed; closed-loop runs from the line at k = 3 stop there."),
        module=__name__, evidence={"located": eq_rows})
    return (prop, collision, equilibria)
