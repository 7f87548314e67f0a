"""The certification problem: coordinates, domain, the closing rules and the per-batch evaluator.

A :class:`Problem` is everything a worker needs to classify a batch of boxes (it is rebuilt once
per process from a small picklable :class:`Spec`).  Each box of the domain is closed by one rule
of ``docs/certificate.md``:

* rule 1 (outside): no point of the region in the box (every clearance test done with bounds
  rounded outward);
* rule 2 (far, statement "S"): every distance >= d on the box;
* rule 0 (enclosure): the interval walk of the model's S (or of every P_i) has a lower end > 0
  on box ∩ region: every register of the graph that computes a constrained squared distance
  (found by exact polynomial identity) is intersected with its range on the region (constraint
  propagation, :meth:`Problem._clamp_distances`); the model graph's enclosure is intersected with
  that of the log-derivative form of the same P_i (:func:`log_derivative_P`), and optionally
  with the mean-value form (gradient enclosure from CasADi AD of the model graph, used only on
  boxes where no clamp acted).

Otherwise the box is split (widest scaled coordinate, or the largest gradient-width product
when the mean-value form is on) and its centre is tried as a witness.
"""

from __future__ import annotations

import dataclasses
import json
from fractions import Fraction
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ParameterError
from ..model import symbolic_functions
from ..region import Region
from ..scenario import Scenario
from .interval import IntervalFunction, down, up

__all__ = ["Spec", "Problem", "RULES", "problem_for", "gamma_min_of"]

#: Rule codes of docs/certificate.md.
RULES = {0: "enclosure", 1: "outside", 2: "far", 3: "formation", 4: "interior"}

# classification codes returned by Problem.classify
CLOSED, SPLIT = 0, 1


@dataclasses.dataclass(frozen=True)
class Spec:
    """A picklable description of one certification problem (scenario and region as JSON)."""

    scenario_json: str
    region_json: str
    statement: str          # "S" or "P"
    coordinates: str        # "absolute" or "relative"
    k_coordinate: bool      # last coordinate is t = 1/k
    mean_value: bool = True
    monotone: bool = True   # monotone enclosures of univariate chains (the proximity terms)
    clamp: bool = True      # squared distances intersected with the region's ranges
    log_form: bool = False   # also enclose the log-derivative form of the same P_i (intersected)
    model_form: bool = False  # enclose the model's own graph of S (with the other forms: intersected)
    # the expanded (True) or difference-of-squares ("square", "square2", "square3") log-derivative
    # form (log_derivative_P); False: none
    expanded_form: bool | str = "square3"
    formation_rule: bool = True  # rule 3 (docs/certificate.md) where it applies
    subdivide: int = 4  # parts of a chain's root interval where its derivative has no sign
    backend: str = "c"      # "c": generated C (navsym.certify.cinterval), "numpy": navsym.certify.interval
    interior: bool = False  # rule 4 (a certificate of the obstacle-free relative problem is at hand)

    @property
    def key(self) -> tuple:
        return ("navsym.certify", self.scenario_json, self.region_json, self.statement,
                self.coordinates, self.k_coordinate, self.mean_value, self.monotone, self.clamp,
                self.log_form, self.model_form, self.expanded_form, self.formation_rule, self.subdivide,
                self.backend, self.interior)


def gamma_min_of(sc: Scenario) -> float:
    """0 when the offsets are exactly consistent (as rationals), else an upper bound of min gamma_d.

    Any configuration gives an upper bound of the minimum; the least-squares one is used and
    gamma_d there is rounded up, so gamma_d > gamma_min excludes every minimiser.
    """
    N, n = sc.n_agents, sc.dim
    pos: list[list[Fraction] | None] = [None] * N
    adj: dict[int, list[tuple[int, np.ndarray, int]]] = {i: [] for i in range(N)}
    for i, j, c in sc.edges:
        adj[i].append((j, c, -1))  # q_j = q_i - c
        adj[j].append((i, c, +1))  # q_i = q_j + c
    consistent = True
    for root in range(N):
        if pos[root] is not None:
            continue
        pos[root] = [Fraction(0)] * n
        stack = [root]
        while stack:
            a = stack.pop()
            for b, c, sgn in adj[a]:
                want = [pa + sgn * Fraction(float(x)) for pa, x in zip(pos[a], c)]
                if pos[b] is None:
                    pos[b] = want
                    stack.append(b)
                elif pos[b] != want:
                    consistent = False
    if consistent:
        return 0.0
    # least squares: gamma_d is a quadratic; any point bounds the minimum from above
    A = np.zeros((len(sc.edges) * n, N * n))
    rhs = np.zeros(len(sc.edges) * n)
    for e, (i, j, c) in enumerate(sc.edges):
        for a in range(n):
            A[e * n + a, i * n + a] = 1.0
            A[e * n + a, j * n + a] = -1.0
            rhs[e * n + a] = c[a]
    q = np.linalg.lstsq(A, rhs, rcond=None)[0]
    g = IntervalFunction(symbolic_functions(sc)["gamma_d"])
    (lo, hi), = g([q, np.array([1.0, 1.0])], [q, np.array([1.0, 1.0])])
    return float(hi[0, 0])


def log_derivative_P(sc: Scenario, q: ca.SX, k: ca.SX, boundary: bool = True, expanded: bool | str = False,
                     parts: dict | None = None) -> ca.SX:
    """P_i of the model in the log-derivative form: the same function, another algebraic form.

    With beta = prod_f b_f(s_f), every factor a proximity function of one squared distance s_f
    (agent-agent, agent-obstacle, and ||q_i||^2 for the boundary term), and
    L_i = grad_i log beta = sum_{f involving i} (b_f'/b_f)(s_f) grad_i s_f (= grad_i log beta_i)::

        grad_i phi   = e^(-beta^(1/k))   [x_i - (gamma_d  / k) beta^(1/k)   L_i]
        grad_i phi_i = e^(-beta_i^(1/k)) [x_i - (gamma_di / k) beta_i^(1/k) L_i]

    with beta^(1/k) = exp(sum_f log b_f / k).  Algebraically identical to (10) and (12) where
    every b_f > 0 (away from contact, which the region's clearance excludes), but free of the
    dependency between beta^(1/k - 1) and grad beta: log b_f and b_f'/b_f are univariate in s_f,
    so the monotone chains of :class:`IntervalFunction` enclose them tightly.  The factors are
    navsym.potentials' own builders applied to a scalar symbol.  ``boundary=False`` leaves the
    boundary factors out (relative coordinates, where they are 1 on the region).

    ``expanded=True``: the dot product written out, with a = gamma_d beta^(1/k) / k,
    b = gamma_di beta_i^(1/k) / k, h_f = b_f'/b_f and g_f = grad_i s_f::

        P_i = e^(-beta^(1/k) - beta_i^(1/k)) [|x_i|^2 - (a + b) sum_f h_f <x_i, g_f>
                                            + a b (sum_f 4 s_f h_f^2 + 2 sum_{f<g} h_f h_g <g_f, g_g>)]

    using |g_f|^2 = 4 s_f (g_f is twice a difference vector whose squared norm is s_f): the
    dominant term near a contact, 4 s_f h_f^2, is then univariate in s_f, free of the direction
    of the contact inside the box.

    ``expanded="square"``: the product as a difference of squares, u.v = |(u+v)/2|^2 - |(u-v)/2|^2
    with u = x_i - a L_i, v = x_i - b L_i::

        P_i = e^(-beta^(1/k) - beta_i^(1/k)) [|x_i - (a + b)/2 L_i|^2 - ((a - b)/2)^2 |L_i|^2]

    with |L_i|^2 written out as above.  The first term is a square (its enclosure never goes below
    0) and the second is negative only through (a - b)^2, so the cancellation between the
    cross term and the quadratic term of the expanded form does not arise.  ``"square2"`` also
    writes (a - b)/2 and (a + b)/2 with beta = beta_i C_i and gamma_d = gamma_di + gamma_not
    (C_i the product of the factors without agent i, exactly 1 where they are all 1);
    ``"square3"`` also groups x_i - (a + b)/2 L_i by difference vector, so that each q_i - q_j
    occurs once.

    ``parts`` (a dict, filled in): the ingredients of rule 3 of docs/certificate.md, ``gamma``
    (gamma_d), ``E`` (per agent e^(-beta^(1/k) - beta_i^(1/k))) and ``c`` (per agent
    E_i (beta^(1/k) + beta_i^(1/k)) |L_i| / k, |L_i| from the smaller of the two forms of
    |L_i|^2 above).
    """
    from .. import potentials as pot

    N, n = sc.n_agents, sc.dim
    qs = pot.agent_columns(q, N, n)
    s = ca.SX.sym("s")
    prox = pot.proximity(s, sc.d, sc.lam, sc.lam_is_default)
    F_pair = ca.Function("logb", [s], [ca.log(prox), ca.jacobian(prox, s) / prox])
    F_bnd = _boundary_log_factor(s, sc)
    logs_all = ca.SX(0)
    logs_i = [ca.SX(0) for _ in range(N)]
    L = [ca.SX.zeros(n) for _ in range(N)]

    terms: list[list[tuple]] = [[] for _ in range(N)]  # per agent: (h_f, g_f, s_f)

    groups: list[list[tuple]] = [[] for _ in range(N)]  # per agent: (h_f, (grad_i s_f) / 2)
    logs_not = [ca.SX(0) for _ in range(N)]  # sum of log b_f over the factors without agent i

    def factor(F, s_expr, grads):
        nonlocal logs_all
        lg, h = F(s_expr)
        logs_all = logs_all + lg
        for i in range(N):
            if i not in grads:
                logs_not[i] = logs_not[i] + lg
        for i, g in grads.items():
            logs_i[i] = logs_i[i] + lg
            L[i] = L[i] + h * g
            terms[i].append((h, g, s_expr))
            groups[i].append((h, g / 2))

    pair_index: list[dict[int, int]] = [{} for _ in range(N)]
    for i in range(N):
        for j in range(i + 1, N):
            e = qs[i] - qs[j]
            pair_index[i][j] = len(groups[i])
            pair_index[j][i] = len(groups[j])
            factor(F_pair, ca.dot(e, e), {i: 2 * e, j: -2 * e})
        for p in sc.obstacles:
            e = qs[i] - ca.DM(np.asarray(p, dtype=float))
            factor(F_pair, ca.dot(e, e), {i: 2 * e})
        if boundary:
            factor(F_bnd, ca.dot(qs[i], qs[i]), {i: 2 * qs[i]})
    gamma = pot.gamma_d(qs, sc)
    bt = ca.exp(logs_all / k)
    # x_i = grad_i gamma_di = grad_i gamma_d (11): gamma_ij = ||q_i - q_j - c_ij||^2
    X = [ca.SX.zeros(n) for _ in range(N)]
    for a, b, c in sc.edges:
        v = qs[a] - qs[b] - ca.DM(np.asarray(c, dtype=float))
        X[a] = X[a] + 2 * v
        X[b] = X[b] - 2 * v
    P = []
    if parts is not None:
        parts.update(gamma=gamma, E=[], c=[], w=[], r=[], u=[], phi=gamma * ca.exp(-bt))
    for i in range(N):
        g_i = pot.gamma_di(qs, sc, i)
        x = X[i]
        bti = ca.exp(logs_i[i] / k)
        if parts is not None:
            Ei = ca.exp(-bt - bti)
            quad = _expanded_norm2(terms[i])
            L2 = ca.fmin(quad, ca.dot(L[i], L[i]))
            parts["E"].append(Ei)
            parts["c"].append(Ei * (bt + bti) / k * ca.sqrt(L2))
            # the drift bound of the safe-set statement (docs/maths.md section 10): w_i and
            # r_i = w_i beta_i^(1/k) |L_i| / k
            parts.setdefault("w", []).append(ca.exp(-bti))
            parts.setdefault("r", []).append(ca.exp(-bti) * bti / k * ca.sqrt(L2))
            parts.setdefault("u", []).append(ca.exp(-bti) * (x - g_i / k * bti * L[i]))  # grad_i phi_i (10)
        if expanded in ("square", "square2", "square3"):
            a, b = gamma / k * bt, g_i / k * bti
            if expanded in ("square2", "square3"):
                # beta = beta_i C_i, gamma = gamma_di + gamma_not: a - b without the cancellation
                # of two correlated products (C_i = 1 exactly when every factor without i is 1)
                C = ca.exp(logs_not[i] / k)
                g_not = ca.SX(0)
                for e_a, e_b, c in sc.edges:
                    if i not in (e_a, e_b):
                        g_not = g_not + pot.edge_label(qs[e_a], qs[e_b], c)
                half_diff = bti * (g_not * C - g_i * (1 - C)) / (2 * k)
                half_sum = bti * (g_not * C + g_i * (1 + C)) / (2 * k)
            else:
                half_diff, half_sum = (a - b) / 2, (a + b) / 2
            T = terms[i]
            quad = _expanded_norm2(T)
            if expanded == "square3":
                # x_i - m L_i grouped by difference vector: sum_j 2 ([ij in E] - m h_ij)(q_i - q_j)
                # + sum_t (-2 m h_it)(q_i - p_t) + (-2 m h_i0) q_i - 2 sum_j +-c_ij, so that each
                # difference vector occurs once
                coef: dict = {}
                vecs: dict = {}
                const = ca.DM.zeros(n)
                for f, (hf, vf) in enumerate(groups[i]):
                    coef[f] = -2 * half_sum * hf
                    vecs[f] = vf
                for e_a, e_b, c in sc.edges:
                    if i not in (e_a, e_b):
                        continue
                    j = e_b if e_a == i else e_a
                    cc = ca.DM(np.asarray(c, dtype=float))
                    const = const - 2 * cc if e_a == i else const + 2 * cc
                    f = pair_index[i].get(j)
                    if f is None:
                        key = ("edge", j)
                        coef[key] = ca.SX(2)
                        vecs[key] = qs[i] - qs[j]
                    else:
                        coef[f] = 2 - 2 * half_sum * groups[i][f][0]
                mvec = const
                for key, cf in coef.items():
                    mvec = mvec + cf * vecs[key]
            else:
                mvec = x - half_sum * L[i]
            P.append(ca.exp(-bt - bti) * (ca.dot(mvec, mvec) - half_diff ** 2 * quad))
            continue
        if expanded:
            a, b = gamma / k * bt, g_i / k * bti
            T = terms[i]
            cross = ca.SX(0)
            quad = _expanded_norm2(T)
            for hf, gf, _ in T:
                cross = cross + hf * ca.dot(x, gf)
            P.append(ca.exp(-bt - bti) * (ca.dot(x, x) - (a + b) * cross + a * b * quad))
            continue
        gp = ca.exp(-bt) * (x - gamma / k * bt * L[i])
        gpi = ca.exp(-bti) * (x - g_i / k * bti * L[i])
        P.append(ca.dot(gp, gpi))
    return ca.vertcat(*P)


def _expanded_norm2(T: list[tuple]) -> ca.SX:
    """|L_i|^2 = sum_f 4 s_f h_f^2 + 2 sum_{f<g} h_f h_g <g_f, g_g> for the terms (h_f, g_f, s_f) of
    agent i (|g_f|^2 = 4 s_f): the dominant term near a contact is univariate in s_f."""
    quad = ca.SX(0)
    for f, (hf, gf, sf) in enumerate(T):
        quad = quad + 4 * sf * (hf * hf)
        for hg, gg, _ in T[f + 1:]:
            quad = quad + 2 * (hf * hg) * ca.dot(gf, gg)
    return quad


def _boundary_log_factor(s: ca.SX, sc: Scenario) -> ca.Function:
    """(log beta_i0, beta_i0' / beta_i0) as functions of s = ||q_i||^2, branching on s itself.

    With r = R - sqrt(s) and T = (R - d)^2 (exact, as a rational), beta_boundary is 1 for s <= T
    and inside(r^2) for T <= s < R^2.  Written with comparisons of s against the doubles
    c_lo <= T <= c_hi (so that the monotone chains of :class:`IntervalFunction` see the branch
    point, which they cannot on beta_boundary's test r < d)::

        s < c_lo: 1;   c_lo <= s < c_hi: inside(min(r^2, d^2));   s >= c_hi: inside(r^2)

    each branch equal to beta_boundary on its range (inside(d^2) = 1 exactly, and r <= d for
    s >= T) for 0 < r, which holds on the region (s <= (R - b)^2 < R^2).  The derivative is
    written out (inside'(m) dr^2/ds, with inside'(d^2) = 0), not taken through min by AD, whose
    tie weights would put an interval containing 0 in a denominator.
    """
    from .. import potentials as pot

    rho = ca.SX.sym("rho")
    ins = pot.proximity_inside(rho, sc.d, sc.lam, sc.lam_is_default)
    F_in = ca.Function("inside", [rho], [ins, ca.jacobian(ins, rho)])
    r = sc.R - ca.sqrt(s)
    dr2 = -r / ca.sqrt(s)  # d(r^2)/ds
    vC, dC = F_in(r * r)
    if sc.R <= sc.d:
        b0, db0 = vC, dC * dr2
    else:
        T = (Fraction(sc.R) - Fraction(sc.d)) ** 2
        c = float(T)
        c_lo = c if Fraction(c) <= T else float(np.nextafter(c, -np.inf))
        c_hi = c if Fraction(c) >= T else float(np.nextafter(c, np.inf))
        vB, dB = F_in(ca.fmin(r * r, sc.d * sc.d))
        b0 = ca.if_else(s < c_lo, 1.0, ca.if_else(s < c_hi, vB, vC))
        db0 = ca.if_else(s < c_lo, 0.0, ca.if_else(s < c_hi, dB * dr2, dC * dr2))
    return ca.Function("logb0", [s], [ca.log(b0), db0 / b0])


def check_region(region: Region, sc: Scenario) -> None:
    """The certifier handles the clearance constraints of a region (rules 1/2 are stated for them)."""
    extra = [name for name in ("delta", "gamma_floor", "box", "grad_floor") if getattr(region, name) is not None]
    if extra:
        raise ParameterError(f"certify: region option(s) {', '.join(extra)} are not supported (the certificate "
                             "format states only the clearance constraints)")
    if region.epsilon <= 0:
        raise ParameterError("argument --epsilon: certify needs a clearance epsilon > 0 (S is undefined at contact)")
    if region.boundary_margin >= sc.R:
        raise ParameterError(f"argument --boundary-clearance: {region.boundary_margin:g} leaves no room "
                             f"in a workspace of R = {sc.R:g}")


def choose_coordinates(sc: Scenario, region: Region) -> str:
    """'relative' when there are no obstacles and the boundary clearance is >= d, else 'absolute'."""
    if sc.n_obstacles == 0 and region.boundary_margin >= sc.d and sc.n_agents > 1:
        return "relative"
    return "absolute"


def domain_of(sc: Scenario, region: Region, coordinates: str,
              k_lo: float, k_hi: float | None, k_coordinate: bool) -> tuple[np.ndarray, np.ndarray]:
    """The domain box of docs/certificate.md, bounds rounded outward."""
    N, n = sc.n_agents, sc.dim
    rb = float(up(np.float64(sc.R - region.boundary_margin)))
    if coordinates == "absolute":
        D, w = N * n, rb
    else:
        D, w = (N - 1) * n, float(up(np.float64(2.0 * rb)))
    lo, hi = np.full(D, -w), np.full(D, w)
    if k_coordinate:
        t_lo = 0.0 if k_hi is None else float(down(np.float64(1.0 / k_hi)))
        t_hi = float(up(np.float64(1.0 / k_lo)))
        lo, hi = np.append(lo, max(t_lo, 0.0)), np.append(hi, t_hi)
    return lo, hi


class Problem:
    """The evaluator of one :class:`Spec` (built once per worker process)."""

    def __init__(self, spec: Spec):
        self.spec = spec
        sc = self.scenario = Scenario.from_dict(json.loads(spec.scenario_json))
        region = self.region = Region.from_dict(json.loads(spec.region_json))
        self.N, self.n = sc.n_agents, sc.dim
        self.relative = spec.coordinates == "relative"
        self.tcoord = spec.k_coordinate
        self.Dq = (self.N - 1) * self.n if self.relative else self.N * self.n
        sym = symbolic_functions(sc)
        # Relative coordinates: S of the configuration (0, x) with the boundary term switched
        # off.  On the region every beta_i0 = 1 (boundary clearance >= d), and S depends on
        # differences only; the model of the same scenario with a workspace radius so large that
        # every beta_i0 is exactly 1 on the whole domain (||q_j|| <= 2 (R - b) < R' - d) is
        # that function.  Witnesses are still proved with the true scenario (f_abs below).
        sym_box = symbolic_functions(sc.replace(R=4.0 * sc.R + 4.0 * sc.d + 1.0)) if self.relative else sym
        name = "S" if spec.statement == "S" else "P"
        x = ca.SX.sym("x", self.Dq)
        kk = ca.SX.sym("k")
        q = ca.vertcat(ca.DM.zeros(self.n), x) if self.relative else x
        out = sym_box[name](q, ca.vertcat(kk, sc.K))
        outs = [out]
        if spec.mean_value:
            outs.append(ca.densify(ca.jacobian(out, x)))
        self.f_box = IntervalFunction(ca.Function("cert_box", [x, kk], outs, {"cse": True}),
                                      monotone=spec.monotone, subdivide=spec.subdivide)
        self.f_point = IntervalFunction(ca.Function("cert_point", [x, kk], [out], {"cse": True}))
        self.f_log = None
        if spec.log_form:
            P = log_derivative_P(sc, q, kk, boundary=not self.relative)
            self.f_log = IntervalFunction(ca.Function("cert_log", [x, kk], [ca.sum1(P) if name == "S" else P],
                                                      {"cse": True}), monotone=spec.monotone, subdivide=spec.subdivide)
        self.f_exp = None
        # rule 3: S > 0 near the formation set from ||grad gamma_d||^2 >= 4 lambda gamma_d
        # (consistent offsets, lambda a proved floor of the Laplacian's nonzero spectrum)
        self.lam_floor = 0.0
        if spec.formation_rule and spec.statement == "S" and sc.edges and gamma_min_of(sc) == 0.0:
            from ..bounds import laplacian_floor

            self.lam_floor = laplacian_floor(sc)[0]
        parts: dict | None = {} if self.lam_floor > 0 else None
        self.f_r3 = None
        if spec.expanded_form:
            P = log_derivative_P(sc, q, kk, boundary=not self.relative, expanded=spec.expanded_form, parts=parts)
            outs_e = [ca.sum1(P) if name == "S" else P]
            if parts is not None:
                outs_e.append(ca.vertcat(parts["gamma"], *parts["E"], *parts["c"]))
            self.f_exp = IntervalFunction(ca.Function("cert_exp", [x, kk], outs_e, {"cse": True}),
                                          monotone=spec.monotone, subdivide=spec.subdivide)
        elif parts is not None:
            log_derivative_P(sc, q, kk, boundary=not self.relative, parts=parts)
            r3_out = ca.vertcat(parts["gamma"], *parts["E"], *parts["c"])
            self.f_r3 = IntervalFunction(ca.Function("cert_r3", [x, kk], [r3_out], {"cse": True}),
                                         monotone=spec.monotone, subdivide=spec.subdivide)
        self.f_abs = IntervalFunction(sym[name])  # witnesses are proved in absolute coordinates
        self.n_out = out.numel()
        eps = region.epsilon
        self.eps2_lo = float(down(np.float64(eps * eps)))
        self.eps2_hi = float(up(np.float64(eps * eps)))
        rb = np.float64(sc.R - region.boundary_margin)
        self.rb2_hi = float(up(up(rb) * up(rb)))
        self.rb2_lo = float(down(down(rb) * down(rb)))
        self.d2_hi = float(up(np.float64(sc.d * sc.d)))
        rd = down(np.float64(sc.R - sc.d))
        self.rd2_lo = float(down(rd * rd)) if sc.R > sc.d else -1.0
        self.obst = np.asarray(sc.obstacles, dtype=float).reshape(-1, self.n)
        self.n_clamps = self._clamp_distances(self.f_box) if spec.clamp else 0
        if spec.clamp and self.f_log is not None:
            self._clamp_distances(self.f_log)
        if spec.clamp and self.f_exp is not None:
            self._clamp_distances(self.f_exp)
        if spec.clamp and self.f_r3 is not None:
            self._clamp_distances(self.f_r3)
        if spec.backend == "c":  # after the clamps: they are compiled in
            self._use_c()
        elif spec.backend != "numpy":
            raise ParameterError(f"certify backend {spec.backend!r}: 'c' or 'numpy'")

    def _use_c(self) -> None:
        """Replace the box evaluators by generated C (navsym.certify.cinterval: the same rules),
        compiled at their first call; numpy stays, with a one-time warning, where no C compiler
        works.  ``f_abs`` (witness proofs, one point each) stays numpy."""
        from .cinterval import CIntervalFunction

        for n in ("f_box", "f_point", "f_log", "f_exp", "f_r3"):
            if getattr(self, n) is not None:
                setattr(self, n, CIntervalFunction(getattr(self, n), lazy=True, fallback=True))

    # -- constraint propagation ------------------------------------------------------------
    def _coordinate_poly(self, a: int, m: int) -> dict[tuple, Fraction]:
        """Coordinate m of agent a as a polynomial in the inputs of ``f_box`` (input 0 = x)."""
        if self.relative:
            return {} if a == 0 else {((0, (a - 1) * self.n + m),): Fraction(1)}
        return {((0, a * self.n + m),): Fraction(1)}

    def _sq_poly(self, a: int, p: list) -> dict[tuple, Fraction]:
        """||q_a - p||^2 exactly, p a list of n polynomials."""
        out: dict[tuple, Fraction] = {}
        for m in range(self.n):
            diff = dict(self._coordinate_poly(a, m))
            for mono, c in p[m].items():
                diff[mono] = diff.get(mono, Fraction(0)) - c
            for m1, c1 in diff.items():
                for m2, c2 in diff.items():
                    mono = tuple(sorted(m1 + m2))
                    out[mono] = out.get(mono, Fraction(0)) + c1 * c2
        return {mono: c for mono, c in out.items() if c != 0}

    def _clamp_distances(self, F: IntervalFunction) -> int:
        """Intersect every register of ``f_box`` computing a constrained squared distance with
        the region's range of it (docs/certificate.md, rule 0: the enclosure is over box ∩ region).

        The registers are recognised by exact polynomial equality (:meth:`IntervalFunction.quadratics`):
        r_ab^2 and ||q_a - p_t||^2 get [epsilon^2, inf), and in absolute coordinates ||q_a||^2 gets
        [0, (R - b)^2], bounds rounded outward.  Returns the number of registers clamped.
        """
        key = lambda P: tuple(sorted(P.items()))  # noqa: E731
        want: dict[tuple, tuple[float, float]] = {}
        for a in range(self.N):
            for b in range(a + 1, self.N):
                P = self._sq_poly(a, [self._coordinate_poly(b, m) for m in range(self.n)])
                want[key(P)] = (self.eps2_lo, np.inf)
            for t in range(len(self.obst)):
                P = self._sq_poly(a, [{(): Fraction(float(c))} if c != 0 else {} for c in self.obst[t]])
                want[key(P)] = (self.eps2_lo, np.inf)
            if not self.relative:
                P = self._sq_poly(a, [{} for _ in range(self.n)])
                want[key(P)] = (0.0, self.rb2_hi)
        count = 0
        for v, P in F.quadratics().items():
            rng = want.get(key(P))
            if rng is not None:
                F.clamp(v, *rng)
                count += 1
        return count

    # -- geometry on boxes (interval arithmetic in numpy) ---------------------------------
    def positions(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Agent position boxes (B, N, n) from coordinate boxes (B, D)."""
        B = len(lo)
        ql, qh = lo[:, :self.Dq].reshape(B, -1, self.n), hi[:, :self.Dq].reshape(B, -1, self.n)
        if self.relative:
            z = np.zeros((B, 1, self.n))
            ql, qh = np.concatenate([z, ql], 1), np.concatenate([z, qh], 1)
        return ql, qh

    @staticmethod
    def _sqdist(al, ah, bl, bh) -> tuple[np.ndarray, np.ndarray]:
        """Enclosure of ||a - b||^2 over boxes (last axis summed), outward rounded."""
        dl, dh = down(al - bh), up(ah - bl)
        m = np.maximum(np.abs(dl), np.abs(dh))
        straddle = (dl < 0) & (dh > 0)
        mn = np.where(straddle, 0.0, np.minimum(np.abs(dl), np.abs(dh)))
        lo = down(mn * mn)
        hi = up(m * m)
        slo, shi = lo[..., 0], hi[..., 0]
        for a in range(1, lo.shape[-1]):
            slo, shi = down(slo + lo[..., a]), up(shi + hi[..., a])
        return np.maximum(slo, 0.0), shi

    def geometry(self, lo: np.ndarray, hi: np.ndarray, with_interior: bool = False):
        """Rule 1 and rule 2 tests: (outside (B,), info (B, 3), far (B,)); ``with_interior``: also
        rule 4's test (every agent >= d from the boundary and every obstacle on the box)."""
        B = len(lo)
        ql, qh = self.positions(lo, hi)
        N = self.N
        outside = np.zeros(B, bool)
        info = np.zeros((B, 3), np.int32)
        far = np.ones(B, bool)
        interior = np.ones(B, bool)
        for a in range(N):
            for b in range(a + 1, N):
                sl, sh = self._sqdist(ql[:, a], qh[:, a], ql[:, b], qh[:, b])
                new = ~outside & (sh < self.eps2_lo)
                info[new] = (0, a, b)
                outside |= new
                far &= sl >= self.d2_hi
            for t in range(len(self.obst)):
                p = self.obst[t]
                sl, sh = self._sqdist(ql[:, a], qh[:, a], p, p)
                new = ~outside & (sh < self.eps2_lo)
                info[new] = (1, a, t)
                outside |= new
                far &= sl >= self.d2_hi
                interior &= sl >= self.d2_hi
            if not self.relative:
                z = np.zeros(self.n)
                sl, sh = self._sqdist(ql[:, a], qh[:, a], z, z)
                new = ~outside & (sl > self.rb2_hi)
                info[new] = (2, a, 0)
                outside |= new
                far &= sh <= self.rd2_lo
                interior &= sh <= self.rd2_lo
        if with_interior:
            return outside, info, far, (interior if not self.relative else np.zeros(B, bool))
        return outside, info, far

    def k_interval(self, lo: np.ndarray, hi: np.ndarray, k_lo: float, k_hi: float | None):
        """The interval of k on each box: [1/t_hi, 1/t_lo] outward (t-coordinate), else [k_lo, k_hi]."""
        B = len(lo)
        if not self.tcoord:
            kh = np.inf if k_hi is None else k_hi
            return np.full((B, 1), k_lo), np.full((B, 1), kh)
        tl, th = lo[:, -1], hi[:, -1]
        with np.errstate(divide="ignore"):
            kl = down(1.0 / th)
            kh = np.where(tl > 0, up(1.0 / np.where(tl > 0, tl, 1.0)), np.inf)
        return kl[:, None], kh[:, None]

    # -- enclosure -------------------------------------------------------------------------
    def enclose(self, lo: np.ndarray, hi: np.ndarray, kl: np.ndarray, kh: np.ndarray):
        """Lower and upper bounds of the statement's function(s) on boxes: (B, n_out) each, and a
        split score per coordinate (B, D)."""
        return self.enclose_rules(lo, hi, kl, kh)[:3]

    def rule3(self, parts_lo: np.ndarray, parts_hi: np.ndarray, empty: np.ndarray) -> np.ndarray:
        """Rule 3 (formation) on boxes, from enclosures of (gamma_d, E_1..E_N, c_1..c_N), (B, 1 + 2N).

        With x_i = grad_i gamma_d, Q = sum |x_i|^2, a = gamma_d B / k, b_i = gamma_di B_i / k
        (B = beta^(1/k), B_i = beta_i^(1/k)), the log-derivative form gives
        P_i = E_i (|x_i|^2 - (a + b_i) <x_i, L_i> + a b_i |L_i|^2) >= E_i |x_i|^2 - gamma_d c_i |x_i|
        (a, b_i >= 0, gamma_di <= gamma_d, Cauchy-Schwarz), so S >= E_min Q - gamma_d |c| sqrt(Q)
        (Cauchy-Schwarz over i), and Q >= 4 lambda gamma_d (L^2 >= lambda L, consistent offsets):
        S > 0 wherever gamma_d > 0 as soon as gamma_d |c|^2 < 4 lambda E_min^2.  Decided with the
        upper ends of gamma_d and c, the lower ends of E, every step rounded outward.
        """
        N = self.N
        g_hi = parts_hi[:, 0]
        e_lo = np.maximum(parts_lo[:, 1:1 + N].min(1), 0.0)
        c_hi = np.maximum(parts_hi[:, 1 + N:1 + 2 * N], 0.0)
        csq = up(c_hi[:, 0] * c_hi[:, 0])
        for i in range(1, N):
            csq = up(csq + up(c_hi[:, i] * c_hi[:, i]))
        with np.errstate(invalid="ignore", over="ignore"):
            lhs = up(np.maximum(g_hi, 0.0) * csq)
            rhs = down(down(4.0 * self.lam_floor * down(e_lo * e_lo)))
        return np.isfinite(lhs) & (lhs < rhs) & ~empty

    def enclose_rules(self, lo: np.ndarray, hi: np.ndarray, kl: np.ndarray, kh: np.ndarray):
        """:meth:`enclose` and, per box, whether rule 3 closes it ((B,) bool, all False where it
        does not apply)."""
        xl, xh = lo[:, :self.Dq], hi[:, :self.Dq]
        B = len(lo)
        flo = np.full((B, self.n_out), -np.inf)
        fhi = np.full((B, self.n_out), np.inf)
        clamped = np.zeros(B, bool)
        empty = np.zeros(B, bool)
        res = None
        if self.spec.model_form or self.spec.mean_value or (self.f_log is None and self.f_exp is None):
            flags: dict = {}
            res = self.f_box([xl, kl], [xh, kh], flags)
            flo, fhi = res[0]
            clamped |= flags["clamped"]
            empty |= flags["empty"]
        if self.f_log is not None:
            lflags: dict = {}
            (llo, lhi), = self.f_log([xl, kl], [xh, kh], lflags)
            flo, fhi = np.maximum(flo, llo), np.minimum(fhi, lhi)
            clamped |= lflags["clamped"]
            empty |= lflags["empty"]
        r3 = np.zeros(B, bool)
        if self.f_exp is not None:
            eflags: dict = {}
            res_e = self.f_exp([xl, kl], [xh, kh], eflags)
            elo, ehi = res_e[0]
            flo, fhi = np.maximum(flo, elo), np.minimum(fhi, ehi)
            clamped |= eflags["clamped"]
            empty |= eflags["empty"]
            if len(res_e) > 1:
                r3 = self.rule3(*res_e[1], eflags["empty"])
        if self.f_r3 is not None:
            rflags: dict = {}
            (plo, phi_), = self.f_r3([xl, kl], [xh, kh], rflags)
            r3 = self.rule3(plo, phi_, rflags["empty"])
        # no point of the box meets the clamps: rule 1's own test decides such boxes, not rule 0
        flo = np.where(empty[:, None], -np.inf, flo)
        w = xh - xl
        if self.spec.mean_value:
            c = 0.5 * (xl + xh)
            (clo, chi), = self.f_point([c, kl], [c, kh])
            glo, ghi = res[1]  # (B, n_out * Dq), column-major jacobian nonzeros: dense (n_out, Dq)
            B = len(lo)
            glo = glo.reshape(B, self.Dq, self.n_out).transpose(0, 2, 1)
            ghi = ghi.reshape(B, self.Dq, self.n_out).transpose(0, 2, 1)
            # sum_j G_j * (X_j - c_j), X_j - c_j in [-(c - xl), xh - c] rounded outward
            dl, dh = down(xl - c)[:, None, :], up(xh - c)[:, None, :]
            with np.errstate(invalid="ignore"):
                p = np.stack([glo * dl, glo * dh, ghi * dl, ghi * dh])
            plo = np.where(np.isnan(p), -np.inf, p).min(0)
            phi_ = np.where(np.isnan(p), np.inf, p).max(0)
            slo, shi = clo, chi
            for j in range(self.Dq):
                slo, shi = down(slo + down(plo[:, :, j])), up(shi + up(phi_[:, :, j]))
            # the mean-value form needs the gradient on the whole segment from the centre, which
            # may leave the region: where a clamp acted, the clamped gradient does not bound it
            slo = np.where(clamped[:, None], -np.inf, slo)
            shi = np.where(clamped[:, None], np.inf, shi)
            flo, fhi = np.maximum(flo, slo), np.minimum(fhi, shi)
            mag = np.maximum(np.abs(glo), np.abs(ghi)).max(1)  # (B, Dq)
            score = mag * w
        else:
            score = w
        return flo, fhi, score, r3

    def point_upper(self, x: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Outward-rounded upper end of the function(s) at points x (B, Dq), k (B, 1): max over outputs."""
        (lo, hi), = self.f_point([x, k], [x, k])
        return hi.max(1) if self.spec.statement == "S" else hi.min(1)

    def witness_config(self, x: np.ndarray) -> np.ndarray:
        """The absolute configuration (N, n) of coordinates x (relative: centred on the mean)."""
        if not self.relative:
            return x.reshape(self.N, self.n).copy()
        q = np.vstack([np.zeros(self.n), x.reshape(self.N - 1, self.n)])
        return q - 0.5 * (q.max(0) + q.min(0))

    def prove_witness(self, q: np.ndarray, k: float) -> tuple[bool, float, bool]:
        """(ok, upper end of S (statement "S") or of the most negative P_i, in_region), outward rounded."""
        q = np.asarray(q, dtype=float).reshape(self.N, self.n)
        x = q.reshape(1, -1)
        p = np.array([[k, self.scenario.K]])
        (lo, hi), = self.f_abs([x, p], [x, p])
        upper = float(hi.max()) if self.spec.statement == "S" else float(hi.min())
        inside = self.in_region(q)
        return bool(inside and upper < 0), upper, inside

    def in_region(self, q: np.ndarray) -> bool:
        """Region membership of a point configuration, every test with outward rounding."""
        q = np.asarray(q, dtype=float).reshape(1, self.N, self.n)
        for a in range(self.N):
            sl, sh = self._sqdist(q[:, a], q[:, a], np.zeros(self.n), np.zeros(self.n))
            if not sh[0] <= self.rb2_lo:
                return False
            for b in range(a + 1, self.N):
                sl, sh = self._sqdist(q[:, a], q[:, a], q[:, b], q[:, b])
                if not sl[0] >= self.eps2_hi:
                    return False
            for t in range(len(self.obst)):
                p = self.obst[t]
                sl, sh = self._sqdist(q[:, a], q[:, a], p, p)
                if not sl[0] >= self.eps2_hi:
                    return False
        return True


def problem_for(spec: Spec) -> Problem:
    """The :class:`Problem` of ``spec``, built once per process."""
    from ..executor import worker_cache

    worker_cache("navsym.certify.sigint", _ignore_sigint_in_workers)
    return worker_cache(spec.key, lambda: Problem(spec))


def _ignore_sigint_in_workers() -> bool:
    """In a worker process, Ctrl-C is the parent's business (it stops the search and reports
    ``undecided``); the workers ignore SIGINT instead of printing tracebacks."""
    import multiprocessing
    import signal

    if multiprocessing.parent_process() is None:
        return False
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread (a Dask worker thread)
        return False
    return True


def classify_batch(task: tuple) -> dict[str, Any]:
    """Worker task: classify boxes ``(spec, lo, hi, k_lo, k_hi, dom_w, gamma_min)``.

    Returns arrays: ``code`` (CLOSED / SPLIT), ``rule``, ``bound``, ``info``, ``split``,
    ``flo`` (lower bound of the function on the box, NaN if not evaluated), and the best
    witness candidate of the batch (index of the box, or -1).
    """
    spec, lo, hi, k_lo, k_hi, dom_w = task
    pb = problem_for(spec)
    B, D = lo.shape
    rule = np.full(B, -1, np.int8)
    bound = np.full(B, np.nan)
    flo_all = np.full(B, np.nan)
    outside, info, far, interior = pb.geometry(lo, hi, with_interior=True)
    rule[outside] = 1
    if spec.statement == "S":
        far &= ~outside
        rule[far] = 2
        if spec.interior:  # rule 4: S = S° there, certified by the embedded relative certificate
            rule[interior & ~outside & ~far] = 4
    info[rule != 1] = 0
    todo = np.flatnonzero(rule < 0)
    split = np.full(B, -1, np.int16)
    cand_x = np.zeros((0, pb.Dq))
    cand_k = np.zeros((0, 1))
    cand_i = np.zeros(0, int)
    if len(todo):
        l, h = lo[todo], hi[todo]
        kl, kh = pb.k_interval(l, h, k_lo, k_hi)
        flo, fhi, score, r3 = pb.enclose_rules(l, h, kl, kh)
        fmin = flo.min(1)
        flo_all[todo] = fmin
        # rule 3 first: its re-check is one evaluation per leaf, rule 0's may subdivide
        rule[todo[r3]] = 3
        ok = (fmin > 0) & ~r3
        rule[todo[ok]] = 0
        bound[todo[ok]] = fmin[ok]
        ok |= r3
        rest = ~ok
        # split coordinate: largest score among the spatial ones; t when it is much wider (scaled)
        scaled = (h - l) / dom_w
        # an unbounded gradient enclosure says nothing about which coordinate matters: widest
        # scaled coordinate there (else one coordinate would be split forever)
        j_wide = np.argmax(scaled[:, :pb.Dq], axis=1)
        if spec.mean_value:
            finite = np.isfinite(score).all(axis=1)
            j = np.where(finite, np.argmax(np.where(np.isfinite(score), score, 0.0), axis=1), j_wide)
        else:
            j = j_wide
        if pb.tcoord:
            tbig = scaled[:, -1] > 4.0 * scaled[:, :pb.Dq].max(1)
            j = np.where(tbig, D - 1, j)
        split[todo[rest]] = j[rest]
        # witness candidates: centres of the boxes whose enclosure is not positive
        cand = np.flatnonzero(rest & (fmin <= 0))
        if len(cand):
            c = 0.5 * (l[cand] + h[cand])
            if pb.tcoord:
                ck = 1.0 / np.maximum(c[:, -1:], 1e-300)
            else:
                ck = np.full((len(cand), 1), k_lo)
            cand_x, cand_k, cand_i = c[:, :pb.Dq], ck, todo[cand]
    witness = None
    pt_min = np.inf
    if len(cand_i):
        u = pb.point_upper(cand_x, cand_k)
        pt_min = float(u.min())
        neg = np.flatnonzero(u < 0)
        for m in neg:  # first in box order: deterministic
            q = pb.witness_config(cand_x[m])
            kw = float(cand_k[m, 0])
            ok, upper, inside = pb.prove_witness(q, kw)
            if ok:
                witness = {"box": int(cand_i[m]), "configuration": q, "k": kw, "upper": upper}
                break
    return {"rule": rule, "bound": bound, "info": info, "split": split, "flo": flo_all, "witness": witness,
            "point_min": pt_min}
