"""The decrease condition S(q) > 0 on a :class:`~navsym.sparse.SparseModel`, without the dense model.

:class:`SparseConditionChecker` has the interface of :class:`navsym.search.ConditionChecker`
(``run(k, ...)`` -> :class:`~navsym.results.CheckResult`, ``evaluate(q, k)``, ``region``), so
``check_condition``, ``kbound`` and ``verify`` dispatch to it for a sparse model.  Every
evaluation of S is the sparse model's (O(N + close pairs)); no whole-scenario function is built.

Why local.  With x_i = grad_i gamma_di, g_i = grad_i phi_i, B = beta^(1/k) (docs/maths.md, (12))

    S = e^(-B) [ sum_i <x_i, g_i> - (gamma_d / k) B sum_i <grad_i beta_i, g_i> / beta_i ],

and grad_i beta_i = 0 for an agent with nothing within d: an agent far from everything adds
e^(-B) e^(-1) |x_i|^2 >= 0.  S < 0 needs a few agents close to each other, to an obstacle or to
the boundary; the rest of the configuration enters only through the scalars gamma_d, beta and
the two sums.  So the search

1. **samples** configurations: for N <= :data:`UNIFORM_LIMIT` exactly the dense checker's
   (the region's uniform samples and :func:`navsym.search.start_families`); above it a uniform
   draw of N agents essentially never meets the clearance, and the samples are *local
   perturbations* of base configurations of the region (the scenario's start, the formation, a
   noisy formation): a small cluster of agents moved close together (one pair at the clearance),
   into the boundary's sensing band, near an obstacle, shrunk to a small copy of its formation
   shape, or two formation neighbours swapped;
2. **refines** the worst of them by IPOPT over the coordinates of the agents involved only: the
   cluster (the agent with the lowest P_i and the agents within d of it, at most
   :data:`CLUSTER_SIZE`; every agent, with every term and no trust ball, for N <= :data:`FULL_NLP_LIMIT`:
   the dense checker's NLP), the others fixed.  The
   NLP's objective is the exact S restricted to those coordinates: the per-agent kernel
   (:func:`navsym.kernel.agent_function`, CasADi SX, exact derivatives by AD) on every agent
   whose terms can change, the fixed agents' sums as constants.  It is exact inside a trust
   ball of radius rho around the start (no pair can cross d unseen); an end point on the trust
   boundary starts another round from there;
3. **judges** every candidate with the sparse model's full S (classification as in
   :func:`navsym.evaluate.classify`).

The result is evidence (sampling / local optimisation), exactly like the dense check's:
``CheckResult.evidence`` is "optimised" or "sampling", and a violation carries the configuration.

Example
-------
>>> import navsym
>>> from navsym.sparse import SparseModel
>>> from navsym.region import Region
>>> m = SparseModel(navsym.load_scenario("triangle"), backend="interpreted")
>>> ch = SparseConditionChecker(m, Region(epsilon=0.02), samples=64)
>>> ch.run(2.0, optimise=False).evidence
'sampling'
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import casadi as ca
import numpy as np
from scipy.spatial import cKDTree

from . import interrupt
from .errors import ParameterError, SingularityError
from .evaluate import classify, formation_tolerance
from .kernel import agent_function
from .region import Region, RegionError, SampleMethod, default_region
from .results import CheckResult, WorstCase
from .search import FAMILIES, SEARCH_IPOPT_OPTIONS, _no_better, _unique, distinct_indices, ipopt_solver, start_families
from .validate import check_int, check_number

__all__ = ["SparseConditionChecker", "UNIFORM_LIMIT", "FULL_NLP_LIMIT", "CLUSTER_SIZE", "LOCAL_FAMILIES",
           "CLUSTER_IPOPT_OPTIONS",
           "sparse_contains", "sparse_tightest_clearance", "sparse_fields"]

Progress = Callable[[str, float], None]

UNIFORM_LIMIT = 30
"""Up to this many agents the samples and start families are the dense checker's (uniform + families)."""

FULL_NLP_LIMIT = 32
"""Up to this many agents the local optimisation moves every agent (the dense checker's NLP)."""

CLUSTER_SIZE = 8
"""Above :data:`FULL_NLP_LIMIT`, at most this many agents move in one local optimisation."""

CLUSTER_IPOPT_OPTIONS = {"hessian_approximation": "limited-memory"}
"""IPOPT settings added to :data:`navsym.search.SEARCH_IPOPT_OPTIONS` for a cluster of a large formation."""

LOCAL_FAMILIES = ("pair", "cluster", "boundary", "obstacle", "formation", "swapped")
"""The local perturbations sampled above :data:`UNIFORM_LIMIT` agents (pair and cluster are the samples)."""


# ---------------------------------------------------------------------------------------------
# region membership and clearance in O(N log N)
# ---------------------------------------------------------------------------------------------
def sparse_contains(scenario, region: Region, Q: np.ndarray, tol: float = 0.0) -> bool:
    """Whether one configuration Q (N, n) lies in the region (within ``tol``), with a k-d tree.

    The same constraints as :meth:`Region.margins` (distances, not squares, except the label and
    gamma_d floors), without the N^2 pair list.
    """
    sc, r = scenario, region
    Q = np.asarray(Q, dtype=float).reshape(sc.n_agents, sc.dim)
    if np.any((sc.R - r.boundary_margin) - np.linalg.norm(Q, axis=1) < -tol):
        return False
    lim = r.epsilon - tol
    if lim > 0 and sc.n_agents > 1:
        tree = cKDTree(Q)
        pairs = tree.query_pairs(lim, output_type="ndarray")
        if len(pairs) and np.any(np.linalg.norm(Q[pairs[:, 0]] - Q[pairs[:, 1]], axis=1) < lim):
            return False
        if sc.n_obstacles:
            dd, _ = cKDTree(sc.obstacles).query(Q)
            if np.any(dd < lim):
                return False
    EI, EJ, EC = _edges(sc)
    if len(EI) and (r.delta is not None or r.gamma_floor is not None):
        lab = np.einsum("ij,ij->i", Q[EI] - Q[EJ] - EC, Q[EI] - Q[EJ] - EC)
        if r.delta is not None and np.any(lab - r.delta ** 2 < -tol):
            return False
        if r.gamma_floor is not None and lab.sum() - r.gamma_floor < -tol:
            return False
    if r.grad_floor is not None and len(EI):
        G = _goal_gradients(sc, Q)
        active = np.bincount(np.concatenate([EI, EJ]), minlength=sc.n_agents) > 0
        if np.any(np.linalg.norm(G, axis=1)[active] - r.grad_floor < -tol):
            return False
    if r.box is not None and (np.any(Q - r.box[0] < -tol) or np.any(r.box[1] - Q < -tol)):
        return False
    return True


def sparse_tightest_clearance(scenario, q: np.ndarray) -> tuple[float, str]:
    """:func:`navsym.region.tightest_clearance` in O(N log N) (the same value and wording).

    Example
    -------
    >>> import navsym
    >>> sc = navsym.load_scenario("triangle")
    >>> from navsym.region import tightest_clearance
    >>> sparse_tightest_clearance(sc, sc.positions) == tightest_clearance(sc, sc.positions)
    True
    """
    sc = scenario
    Q = np.asarray(q, dtype=float).reshape(sc.n_agents, sc.dim)
    names, obs = sc.agent_names, sc.obstacle_names
    rb = sc.R - np.linalg.norm(Q, axis=1)
    a = int(np.argmin(rb))
    best = (float(rb[a]), f"agent {names[a]} and the boundary")
    if sc.n_agents > 1:
        dd, jj = cKDTree(Q).query(Q, k=2)
        i = int(np.argmin(dd[:, 1]))
        j = int(jj[i, 1])
        i, j = min(i, j), max(i, j)
        cand = (float(np.linalg.norm(Q[i] - Q[j])), f"agents {names[i]} and {names[j]}")
        if cand[0] < best[0]:
            best = cand
    if sc.n_obstacles:
        dd, tt = cKDTree(sc.obstacles).query(Q)
        i = int(np.argmin(dd))
        t = int(tt[i])
        cand = (float(np.linalg.norm(Q[i] - sc.obstacles[t])), f"agent {names[i]} and obstacle {obs[t]}")
        if cand[0] < best[0]:
            best = cand
    return best


def _edges(sc):
    E = len(sc.edges)
    EI = np.fromiter((i for i, _, _ in sc.edges), dtype=np.intp, count=E)
    EJ = np.fromiter((j for _, j, _ in sc.edges), dtype=np.intp, count=E)
    EC = np.array([c for _, _, c in sc.edges], dtype=float).reshape(E, sc.dim)
    return EI, EJ, EC


def _goal_gradients(sc, Q: np.ndarray) -> np.ndarray:
    EI, EJ, EC = _edges(sc)
    G = np.zeros_like(Q)
    e = 2.0 * (Q[EI] - Q[EJ] - EC)
    np.add.at(G, EI, e)
    np.add.at(G, EJ, -e)
    return G


# ---------------------------------------------------------------------------------------------
# evaluation
# ---------------------------------------------------------------------------------------------
def sparse_fields(model, Q: np.ndarray) -> dict[str, np.ndarray]:
    """The columns of :meth:`navsym.evaluate.BatchEvaluator.evaluate` from the sparse model.

    Q of shape (M, N, n); P, P_scale (M, N), S, grad_norm, gamma_d, scale, goal_grad_sq,
    margin, on_formation (M,).  A configuration at exact contact gives a NaN row.
    """
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    Q = np.asarray(Q, dtype=float).reshape(-1, N, n)
    M = len(Q)
    P, Ps = np.full((M, N), np.nan), np.full((M, N), np.nan)
    S, gn, gam, scale, ggs = (np.full(M, np.nan) for _ in range(5))
    for m in range(M):
        try:
            r = model._central(Q[m])
        except (SingularityError, ArithmeticError):
            continue
        gphi, g = r["grad_phi"], r["g"]
        P[m] = r["P"]
        Ps[m] = np.sqrt(np.einsum("ij,ij->i", gphi, gphi) * np.einsum("ij,ij->i", g, g))
        S[m] = r["S"]
        gn[m] = math.sqrt(float(np.einsum("ij,ij->", gphi, gphi)))
        gam[m] = r["gamma_d"]
        scale[m] = Ps[m].sum()
        ggs[m] = float(np.einsum("ij,ij->", r["x"], r["x"]))
    on = gam <= formation_tolerance(sc)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = np.where(on, np.nan, S / ggs)
    return {"P": P, "P_scale": Ps, "S": S, "grad_norm": gn, "gamma_d": gam, "scale": scale,
            "goal_grad_sq": ggs, "margin": margin, "on_formation": on}


# ---------------------------------------------------------------------------------------------
# local perturbations (large N)
# ---------------------------------------------------------------------------------------------
def _unit(rng, m: int, n: int) -> np.ndarray:
    u = rng.normal(size=(m, n))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _base_configurations(sc, region: Region, seed: int) -> list[np.ndarray]:
    """Configurations of the region the local perturbations start from."""
    rng = np.random.default_rng(seed)
    Q0 = np.asarray(sc.positions, dtype=float)
    F = _formation(sc)
    EI, EJ, EC = _edges(sc)
    spacing = float(np.median(np.linalg.norm(EC, axis=1))) if len(EC) else sc.d
    cands = [Q0, F, 0.5 * (Q0 + F)]
    for s in (0.05, 0.15, 0.3):
        cands.append(F + rng.uniform(-1, 1, F.shape) * s * spacing)
    out = [q for q in cands if sparse_contains(sc, region, q)]
    if not out:
        raise RegionError("no base configuration for the sparse search lies in the region (the scenario's "
                          f"start, its formation and noisy formations all break: {region.describe(sc)})")
    return out


def _formation(sc) -> np.ndarray:
    """The formation points placed at the start's centroid (from the offsets along a spanning tree)."""
    N, n = sc.n_agents, sc.dim
    EI, EJ, EC = _edges(sc)
    Q0 = np.asarray(sc.positions, dtype=float)
    F = np.full((N, n), np.nan)
    adj: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(N)]
    for i, j, c in zip(EI, EJ, EC):
        adj[i].append((j, -c))   # q_j = q_i - c
        adj[j].append((i, c))
    for root in range(N):
        if not np.isnan(F[root, 0]):
            continue
        F[root] = 0.0
        stack, comp = [root], [root]
        while stack:
            a = stack.pop()
            for b, c in adj[a]:
                if np.isnan(F[b, 0]):
                    F[b] = F[a] + c
                    stack.append(b)
                    comp.append(b)
        F[comp] += Q0[comp].mean(axis=0) - F[comp].mean(axis=0)
    return F


class _Local:
    """Draws local perturbations of base configurations."""

    def __init__(self, sc, region: Region, bases: list[np.ndarray], seed: int):
        self.sc, self.region, self.bases = sc, region, bases
        self.rng = np.random.default_rng(seed)
        self.trees = [cKDTree(b) for b in bases]
        self.F = _formation(sc)
        self.nbrs = _neighbour_lists(sc)
        self.size = min(CLUSTER_SIZE, sc.n_agents)

    def draw(self, family: str) -> np.ndarray:
        sc, rng, region = self.sc, self.rng, self.region
        N, n, d, eps = sc.n_agents, sc.dim, sc.d, region.epsilon
        b = int(rng.integers(len(self.bases)))
        Q = self.bases[b].copy()
        i = int(rng.integers(N))
        m = int(rng.integers(2, self.size + 1))
        _, idx = self.trees[b].query(Q[i], k=m)
        cl = np.atleast_1d(idx)
        lo = max(eps, d / 100)
        if family == "pair":
            j = int(cl[1])
            gap = lo * (d / lo) ** rng.random() if eps == 0 else eps * (1 + 1e-3) + (d - eps) * rng.random() ** 2
            Q[j] = Q[i] + gap * _unit(rng, 1, n)[0]
            return Q
        if family == "swapped":
            nb = self.nbrs[i]
            if nb:
                j = nb[int(rng.integers(len(nb)))]
                Q[[i, j]] = Q[[j, i]]
            return Q
        if family == "formation":
            shape = self.F[cl] - self.F[cl].mean(axis=0)
            size = max(float(np.max(np.linalg.norm(shape, axis=1))), 1e-12)
            s = (lo / size) * ((2 * d) / lo) ** rng.random()
            A, Rm = np.linalg.qr(rng.normal(size=(n, n)))
            A = A * np.sign(np.diag(Rm))
            Q[cl] = Q[cl].mean(axis=0) + s * shape @ A.T
            return Q
        if family == "boundary":
            depth = eps + (d - eps) * rng.random()
            centre = _unit(rng, 1, n)[0] * (sc.R - depth)
        elif family == "obstacle":
            if not sc.n_obstacles:
                return Q
            centre = sc.obstacles[int(rng.integers(sc.n_obstacles))] \
                + _unit(rng, 1, n)[0] * (eps + (d - eps) * rng.random())
        else:  # cluster
            centre = Q[i]
        radius = lo * ((2 * d) / lo) ** rng.random()
        Q[cl] = centre + radius * _unit(rng, len(cl), n) * rng.random((len(cl), 1)) ** (1.0 / n)
        gap = eps * (1 + 1e-3 + 0.5 * rng.random()) if eps > 0 else d / 100 * rng.random()
        Q[cl[1]] = Q[cl[0]] + gap * _unit(rng, 1, n)[0]
        return Q

    def sample(self, family: str, m: int, max_tries: int = 40) -> np.ndarray:
        out = []
        for _ in range(max_tries * m):
            Q = self.draw(family)
            if sparse_contains(self.sc, self.region, Q):
                out.append(Q)
                if len(out) == m:
                    break
        N, n = self.sc.n_agents, self.sc.dim
        return np.array(out) if out else np.zeros((0, N, n))


def _neighbour_lists(sc) -> list[list[int]]:
    EI, EJ, _ = _edges(sc)
    nb: list[set[int]] = [set() for _ in range(sc.n_agents)]
    for i, j in zip(EI.tolist(), EJ.tolist()):
        nb[i].add(j)
        nb[j].add(i)
    return [sorted(s) for s in nb]


# ---------------------------------------------------------------------------------------------
# the local NLP over a cluster's coordinates
# ---------------------------------------------------------------------------------------------
class _ClusterNLP:
    """min S over the coordinates of ``cluster`` (others fixed) within a trust ball of radius rho."""

    def __init__(self, model, region: Region, Q0: np.ndarray, cluster: Sequence[int], k: float, rho: float,
                 nbrs: list[list[int]]):
        sc = model.scenario
        N, n, d = sc.n_agents, sc.dim, sc.d
        self.sc, self.Q0, self.k = sc, Q0, k
        C = sorted(int(c) for c in cluster)
        self.C = C
        where = {c: s for s, c in enumerate(C)}
        X = ca.SX.sym("x", len(C) * n)
        self.X = X
        tree = cKDTree(Q0)
        every = not math.isfinite(rho)  # every agent moves, no trust ball: every term listed
        wide = math.inf if every else d * (1 + 1e-6) + 2 * rho

        def ball(p: np.ndarray, r: float) -> list[int]:
            return list(range(N)) if not math.isfinite(r) else tree.query_ball_point(p, r)

        def pos(j: int):
            s = where.get(j)
            return X[s * n:(s + 1) * n] if s is not None else ca.DM(Q0[j])

        inC = np.zeros(N, dtype=bool)
        inC[C] = True
        aff = set(C)
        for c in C:
            aff.update(nbrs[c])
            aff.update(ball(Q0[c], wide))
        aff_l = sorted(aff)
        # Per affected agent: candidate sensed agents (generous; the kernel's r^2 < d^2 decides).
        cand, ocand = {}, {}
        otree = cKDTree(sc.obstacles) if sc.n_obstacles else None
        for a in aff_l:
            near = set(ball(Q0[a], wide if inC[a] else d * (1 + 1e-6)))
            near |= {c for c in C if np.linalg.norm(Q0[c] - Q0[a]) < wide}
            near.discard(a)
            if not inC[a]:  # a fixed agent sees fixed agents only as they are now
                near = {j for j in near if inC[j] or np.linalg.norm(Q0[j] - Q0[a]) < d * (1 + 1e-6)}
            cand[a] = sorted(near, key=lambda j: (j < a, j))  # owned (j > a) first
            if otree is None:
                ocand[a] = []
            elif every:
                ocand[a] = list(range(sc.n_obstacles))
            else:
                ocand[a] = sorted(otree.query_ball_point(Q0[a], wide if inC[a] else d * (1 + 1e-6)))
        Mcap = model.capacities[0]
        A = max(1, max(len(v) for v in cand.values()))
        B = max([len(v) for v in ocand.values()] + [0])
        f = agent_function(n, Mcap, A, B, sc.lam_is_default)
        par = [sc.R, d, k, sc.K] + ([] if sc.lam_is_default else [sc.lam])
        nb_idx = model._nb_idx
        off = model._off
        deg = model._deg
        A1 = A2 = logown = ca.SX(0)
        xs = {}
        for a in aff_l:
            nb = ca.vertcat(*[pos(int(nb_idx[a, m])) for m in range(Mcap)])
            sa = ca.vertcat(*([pos(j) for j in cand[a]] + [ca.DM.zeros(n)] * (A - len(cand[a]))))
            so = ca.vertcat(*([ca.DM(sc.obstacles[t]) for t in ocand[a]] + [ca.DM.zeros(n)] * (B - len(ocand[a]))))
            owned = sum(1 for j in cand[a] if j > a)
            cnt = ca.DM([deg[a], len(cand[a]), len(ocand[a]), owned])
            u, g, x, gb, loc = f(pos(a), nb, ca.DM(off[a]), sa if A else ca.DM.zeros(0), so if B else ca.DM.zeros(0),
                                 cnt, ca.DM(par))
            A1 += ca.dot(x, g)
            A2 += ca.dot(gb, g) / loc[1]
            logown += ca.log(loc[3])
            xs[a] = x
        # the fixed agents' sums at Q0 (exact constants)
        r = model._central(Q0)
        fixed = np.ones(N, dtype=bool)
        fixed[aff_l] = False
        lo_ = r["loc"]
        A1 += float(np.einsum("ij,ij->", r["x"][fixed], r["g"][fixed]))
        A2 += float(np.sum(np.einsum("ij,ij->i", r["gb"][fixed], r["g"][fixed]) / lo_[fixed, 1]))
        logown += float(np.sum(np.log(lo_[fixed, 3])))
        EI, EJ, EC = _edges(sc)
        touch = inC[EI] | inC[EJ]
        e0 = Q0[EI[~touch]] - Q0[EJ[~touch]] - EC[~touch]
        labels = [ca.sumsqr(pos(int(i)) - pos(int(j)) - ca.DM(c)) for i, j, c in zip(EI[touch], EJ[touch], EC[touch])]
        gamma = float(np.einsum("ij,ij->", e0, e0)) + (ca.sum1(ca.vertcat(*labels)) if labels else 0)
        Bk = ca.exp(logown / k)
        S = ca.exp(-Bk) * (A1 - (gamma / k) * Bk * A2)
        # constraints: the region restricted to the moving agents, and the trust ball
        g, lb, ub = [], [], []

        def con(expr, lo: float, hi: float) -> None:
            g.append(expr)
            lb.append(lo)
            ub.append(hi)

        eps2 = region.epsilon ** 2
        for c in C:
            xc = pos(c)
            con(ca.sumsqr(xc), 0.0, (sc.R - region.boundary_margin) ** 2)
            if not every:
                con(ca.sumsqr(xc - ca.DM(Q0[c])), 0.0, rho ** 2)
            if region.epsilon > 0:
                for j in ball(Q0[c], region.epsilon + 2 * rho):
                    if j == c or (inC[j] and j < c):
                        continue
                    con(ca.sumsqr(xc - pos(j)), eps2, np.inf)
                if otree is not None:
                    for t in (range(sc.n_obstacles) if every else otree.query_ball_point(Q0[c], region.epsilon + rho)):
                        con(ca.sumsqr(xc - ca.DM(sc.obstacles[t])), eps2, np.inf)
        if region.delta is not None:
            for lab in labels:
                con(lab, region.delta ** 2, np.inf)
        if region.gamma_floor is not None and len(EI):
            con(gamma, region.gamma_floor, np.inf)
        if region.grad_floor is not None:
            dg = np.bincount(np.concatenate([EI, EJ]), minlength=N)
            for a, x in xs.items():
                if dg[a] and (inC[a] or any(inC[j] for j in nbrs[a])):
                    con(ca.sumsqr(x), region.grad_floor ** 2, np.inf)
        from .search import inner_bounds

        self.lbg, self.ubg = inner_bounds(np.array(lb), np.array(ub))
        p = ca.SX.sym("p")
        # A cluster of a large formation: a limited-memory Hessian (measured on a 1000-agent ring: NLP
        # build 0.3 s instead of 1.1 s, solve 0.7 s instead of 3.6 s, an end point as low); every agent
        # moving (small N): the dense checker's exact Hessian.
        opts = SEARCH_IPOPT_OPTIONS if every else {**SEARCH_IPOPT_OPTIONS, **CLUSTER_IPOPT_OPTIONS}
        self.solver = ipopt_solver("navsym_sparse_worst", {"x": X, "p": p, "f": S / p, "g": ca.vertcat(*g)}, opts)
        self.S = ca.Function("S_cluster", [X], [S])
        lo, hi = region.variable_bounds(sc)
        self.lbx, self.ubx = lo[:len(C) * n], hi[:len(C) * n]

    def solve(self) -> tuple[np.ndarray, str, int]:
        x0 = np.clip(self.Q0[self.C].ravel(), self.lbx, self.ubx)
        f0 = float(self.S(x0))
        scale = abs(f0) if math.isfinite(f0) and f0 != 0 else 1.0
        r = self.solver(x0=x0, p=max(scale, 1e-300), lbg=self.lbg, ubg=self.ubg, lbx=self.lbx, ubx=self.ubx)
        interrupt.check()  # CasADi swallows a Ctrl-C inside IPOPT (navsym.interrupt)
        st = self.solver.stats()
        Q = self.Q0.copy()
        Q[self.C] = np.array(r["x"], dtype=float).reshape(len(self.C), self.sc.dim)
        return Q, str(st.get("return_status", "")), int(st.get("iter_count", -1))


# ---------------------------------------------------------------------------------------------
# the checker
# ---------------------------------------------------------------------------------------------
class SparseConditionChecker:
    """Samples of one region searched for S < 0 at any k on a SparseModel (see the module docstring).

    Parameters
    ----------
    model : SparseModel
    region : Region, optional
        Default :func:`navsym.region.default_region` (clearance d / 10).
    samples : int
        Configurations sampled (uniformly for N <= :data:`UNIFORM_LIMIT`, else local perturbations).
    method : {"sobol", "random"}
        The uniform sampler (small N only).
    seed : int
    rtol, grad_tol : float
        As :class:`navsym.search.ConditionChecker`.
    family_size : int, optional
        Probes per start family (default max(64, samples / 16) for small N, max(16, samples / 64) above).
    rho : float, optional
        Trust radius of one local solve (default d / 2).
    chunk : int, optional
        Accepted for interface compatibility (the sparse model is not batched); ignored.
    """

    def __init__(self, model, region: Region | None = None, samples: int = 4096, method: SampleMethod = "sobol",
                 seed: int = 0, rtol: float = 1e-9, grad_tol: float = 1e-7, progress: Progress | None = None,
                 family_size: int | None = None, rho: float | None = None, chunk: int | None = None):
        from .sparse import SparseModel

        if not isinstance(model, SparseModel):
            raise ParameterError(f"SparseConditionChecker needs a SparseModel, got {type(model).__name__}")
        samples = check_int("samples", samples, minimum=1)
        seed = check_int("seed", seed, minimum=0)
        rtol = check_number("rtol", rtol, minimum=0.0)
        grad_tol = check_number("grad_tol", grad_tol, minimum=0.0)
        if method not in ("sobol", "random"):
            raise ParameterError(f"method must be 'sobol' or 'random', got {method!r}")
        self.model = model
        sc = model.scenario
        self.region = default_region(sc) if region is None else region
        self.method, self.seed, self.rtol, self.grad_tol = method, seed, rtol, grad_tol
        self.progress = progress
        self.rho = sc.d / 2 if rho is None else check_number("rho", rho, minimum=0.0, strict=True)
        self.nbrs = _neighbour_lists(sc)
        self._models: dict[float, object] = {}
        self._report("sampling the region", 0.0)
        N = sc.n_agents
        self.uniform = N <= UNIFORM_LIMIT
        if self.uniform:
            self.q = self.region.sample(sc, samples, method=method, seed=seed)
            size = max(64, samples // 16) if family_size is None else check_int("family_size", family_size, minimum=1)
            fams = start_families(sc, self.region, size, seed=seed)
            self.families = FAMILIES
        else:
            bases = _base_configurations(sc, self.region, seed)
            loc = _Local(sc, self.region, bases, seed)
            half = samples // 2
            self.q = np.concatenate([loc.sample("pair", samples - half), loc.sample("cluster", half)])
            if not len(self.q):
                raise RegionError(f"no local perturbation fell in the region ({self.region.describe(sc)})")
            size = max(16, samples // 64) if family_size is None else check_int("family_size", family_size, minimum=1)
            self.families = tuple(f for f in LOCAL_FAMILIES if f not in ("pair", "cluster"))
            fams = {f: loc.sample(f, size) for f in self.families}
            self.n_bases = len(bases)
        self.probes = np.concatenate([fams[f] for f in self.families])
        self.probe_family = np.concatenate([np.full(len(fams[f]), f, dtype=object) for f in self.families])
        self.family_sizes = {f: len(fams[f]) for f in self.families}

    def _report(self, what: str, fraction: float) -> None:
        if self.progress is not None:
            self.progress(what, fraction)

    def model_at(self, k: float):
        """The sparse model at this k (shares the kernel and neighbour data)."""
        m = self._models.get(float(k))
        if m is None:
            m = self._models[float(k)] = self.model if k == self.model.scenario.k else self.model.with_k(float(k))
        return m

    def evaluate(self, q: np.ndarray, k: float) -> dict[str, np.ndarray]:
        """The evaluated columns (P, S, grad_norm, gamma_d, scale, margin, ...) at q (M, N, n)."""
        return sparse_fields(self.model_at(k), q)

    def _cluster(self, Q: np.ndarray, P: np.ndarray) -> list[int]:
        sc = self.model.scenario
        N = sc.n_agents
        if N <= FULL_NLP_LIMIT:
            return list(range(N))
        i = int(np.nanargmin(P)) if np.isfinite(P).any() else 0
        dd, idx = cKDTree(Q).query(Q[i], k=min(CLUSTER_SIZE, N))
        idx = np.atleast_1d(idx)
        dd = np.atleast_1d(dd)
        # the agent, everything within d of it (nearest first), then its formation neighbours
        out = [int(j) for j, r in zip(idx, dd) if r < sc.d * (1 + 1e-9)]
        for j in self.nbrs[i]:
            if len(out) >= CLUSTER_SIZE:
                break
            if j not in out:
                out.append(j)
        return out[:CLUSTER_SIZE]

    def minimise(self, start: np.ndarray, k: float, rounds: int = 3) -> tuple[np.ndarray, str, int, str]:
        """Local minimisation of S from ``start`` over its worst cluster (trust-region rounds).

        Returns (configuration, IPOPT status, iterations, note); never a point worse than the start.
        """
        mk = self.model_at(k)
        sc = mk.scenario
        Q = np.asarray(start, dtype=float).reshape(sc.n_agents, sc.dim)
        f_start = sparse_fields(mk, Q[None])
        best, fbest = Q, float(f_start["S"][0])
        status, iters, note = "", 0, ""
        full = sc.n_agents <= FULL_NLP_LIMIT  # every agent moves: the dense checker's NLP, no trust ball
        for _ in range(1 if full else rounds):
            P = sparse_fields(mk, best[None])["P"][0]
            cl = self._cluster(best, P)
            nlp = _ClusterNLP(mk, self.region, best, cl, k, math.inf if full else self.rho, self.nbrs)
            Qn, status, it = nlp.solve()
            iters += it
            fn = float(sparse_fields(mk, Qn[None])["S"][0])
            note = _no_better(fbest, fn, bool(sparse_contains(sc, self.region, Qn, tol=1e-9)))
            if note:
                break
            moved = np.linalg.norm(Qn[cl] - best[cl], axis=1).max()
            best, fbest = Qn, fn
            if full or moved < 0.99 * self.rho:  # an interior end point: a local minimum of the restricted S
                break
        return best, status, iters, note

    def run(self, k: float | None = None, optimise: bool = True, n_starts: int = 8, agents: bool = False,
            extra_starts: Sequence[np.ndarray] = (), keep_samples: bool = False) -> CheckResult:
        """Search for S < 0 at k; the :class:`~navsym.results.CheckResult` of the dense checker.

        ``agents`` is accepted for compatibility: the sparse search minimises S only (no P_i
        objectives); the per-agent table is left empty.
        """
        t0 = time.perf_counter()
        sc = self.model.scenario
        N, n = sc.n_agents, sc.dim
        k = check_number("k", sc.k if k is None else k, minimum=0.0, strict=True)
        n_starts = check_int("n_starts", n_starts, minimum=0)
        self._report(f"evaluating {len(self.q)} samples at k = {k:.4g}", 0.05)
        vals = self.evaluate(self.q, k)
        S = vals["S"]
        kinds = classify(S, vals["grad_norm"], vals["scale"], self.rtol, self.grad_tol)
        n_viol, n_crit, n_undef = (int(np.sum(kinds == x)) for x in ("violation", "critical", "undefined"))
        self._report(f"evaluating {len(self.probes)} probes at k = {k:.4g}", 0.2)
        pv = self.evaluate(self.probes, k) if len(self.probes) else None
        if pv is not None:
            pkinds = classify(pv["S"], pv["grad_norm"], pv["scale"], self.rtol, self.grad_tol)
            n_probe_viol = int(np.sum(pkinds == "violation"))
        else:
            pkinds, n_probe_viol = np.zeros(0, dtype=object), 0
        cand: list[dict] = []

        def add(q, src, start, status="", it=0, end=math.nan, note="", family=""):
            cand.append(dict(q=q, src=src, start=start, status=status, it=it, end=end, note=note, family=family))

        def lowest(v: np.ndarray, idx: np.ndarray) -> int | None:
            w = np.where(np.isfinite(v[idx]), v[idx], np.inf)
            return int(idx[int(np.argmin(w))]) if np.isfinite(w).any() else None

        groups = [(self.q, vals, kinds, "sample", np.arange(len(self.q)), "")]
        if pv is not None:
            groups += [(self.probes, pv, pkinds, "probe", np.flatnonzero(self.probe_family == f), f)
                       for f in self.families if self.family_sizes[f]]
        for pts, v, kd, src, idx, fam in groups:
            picks = {lowest(v["S"], idx), lowest(v["margin"], idx)}
            viol = idx[kd[idx] == "violation"]
            if len(viol):
                picks.add(lowest(v["S"], viol))
            for j in sorted(p for p in picks if p is not None):
                add(pts[j], src, float(v["S"][j]), family=fam)
        carried = [np.asarray(q, dtype=float).reshape(N, n) for q in extra_starts
                   if sparse_contains(sc, self.region, q, tol=1e-9)]
        for q in carried:
            add(q, "carried", math.nan)
        n_local = 0
        if optimise and n_starts > 0:
            order = np.argsort(np.where(np.isfinite(S), S, np.inf))
            norm = np.where(np.isfinite(S), S / np.maximum(vals["scale"], 1e-300), np.inf)
            picks = distinct_indices(order, self.q, (n_starts + 1) // 2)
            by_norm = distinct_indices(np.argsort(norm), self.q, n_starts)
            picks += [j for j in by_norm if j not in picks][: n_starts // 2]
            starts = [(self.q[j], "", float(S[j])) for j in picks] + [(c, "", math.nan) for c in carried]
            if pv is not None:
                pnorm = np.where(np.isfinite(pv["S"]), pv["S"] / np.maximum(pv["scale"], 1e-300), np.inf)
                per_family = max(1, n_starts // 4)
                for f in self.families:
                    idx = np.flatnonzero(self.probe_family == f)
                    if len(idx):
                        for j in distinct_indices(idx[np.argsort(pnorm[idx])], self.probes, per_family):
                            starts.append((self.probes[j], f, float(pv["S"][j])))
            for m, (q, fam, s0) in enumerate(starts):
                self._report(f"local optimisation of S at k = {k:.4g} ({m + 1}/{len(starts)})",
                             0.3 + 0.65 * m / max(len(starts), 1))
                qe, status, it, note = self.minimise(q, k)
                add(qe, "ipopt", s0, status, it, note=note, family=fam)
            n_local = len(starts)
        Cq = np.array([c["q"] for c in cand])
        cv = self.evaluate(Cq, k)
        ckind = classify(cv["S"], cv["grad_norm"], cv["scale"], self.rtol, self.grad_tol)
        cases = []
        for c, info in enumerate(cand):
            start = float(cv["S"][c]) if info["src"] == "carried" else float(info["start"])
            if info["src"] == "ipopt" and not math.isfinite(start):
                start = float(cv["S"][c])
            cases.append(WorstCase(
                objective="S", value=float(cv["S"][c]), S=float(cv["S"][c]), grad_norm=float(cv["grad_norm"][c]),
                normalised=float(cv["S"][c] / cv["scale"][c]) if cv["scale"][c] > 0 else 0.0,
                kind=str(ckind[c]), configuration=Cq[c], source=info["src"], start_value=start,
                status=info["status"], iterations=info["it"], end_value=float(cv["S"][c]), note=info["note"],
                gamma_d=float(cv["gamma_d"][c]), margin=float(cv["margin"][c]), family=info["family"]))
        finite = [c for c in cases if math.isfinite(c.S)]
        worst = min(finite, key=lambda c: c.S) if finite else cases[0]
        off = [c for c in finite if math.isfinite(c.margin)]
        tightest = min(off, key=lambda c: c.margin) if off else None
        s_cases = sorted((c for c in cases if c.source == "ipopt"), key=lambda c: c.S)
        holds = not any(c.kind == "violation" for c in cases) and n_viol == 0 and n_probe_viol == 0
        settings = {
            "samples": len(self.q), "method": self.method if self.uniform else "local perturbations",
            "seed": self.seed, "optimise": optimise, "n_starts": n_starts, "agents_optimised": False,
            "extra_starts": len(extra_starts), "probes": len(self.probes), "families": dict(self.family_sizes),
            "rtol": self.rtol, "grad_tol": self.grad_tol, "backend": self.model.backend,
            "ipopt": dict(SEARCH_IPOPT_OPTIONS) if N <= FULL_NLP_LIMIT else {**SEARCH_IPOPT_OPTIONS,
                                                                             **CLUSTER_IPOPT_OPTIONS},
            "region_description": self.region.describe(sc),
            "model": "sparse", "trust_radius": self.rho,
            "local_optimisation": ("IPOPT over every agent's coordinates" if N <= FULL_NLP_LIMIT else
                                   f"IPOPT over at most {CLUSTER_SIZE} agents (the lowest P_i and the agents "
                                   "within d of it), the others fixed; exact AD of the per-agent kernel"),
            "sampling": ("the region's uniform samples and the dense checker's start families" if self.uniform else
                         "local perturbations of base configurations of the region (uniform sampling of "
                         f"{N} agents is not attempted above N = {UNIFORM_LIMIT})"),
        }
        kept = None
        if keep_samples:
            kept = {"q": self.q.copy(), **{key: np.array(v, copy=True) for key, v in vals.items()},
                    "probes": self.probes.copy(), "probe_S": None if pv is None else pv["S"].copy(),
                    "probe_family": self.probe_family.copy()}
        self._report("done", 1.0)
        return CheckResult(
            holds=holds, worst_value=worst.S, worst_configuration=worst.configuration, worst=worst,
            n_samples=len(self.q), n_violating=n_viol, violating_fraction=n_viol / len(self.q),
            n_critical=n_crit, sampled_min=float(np.nanmin(S)) if np.isfinite(S).any() else math.nan,
            worst_cases=_unique(s_cases), agents=[], k=k, K=sc.K, region=self.region, scenario=sc.name,
            settings=settings, seconds=time.perf_counter() - t0, samples=kept, n_undefined=n_undef,
            n_probes=len(self.probes), n_probe_violating=n_probe_viol, n_climbed=sum(c.climbed for c in cases),
            evidence="optimised" if n_local else "sampling", n_local_searches=n_local, tightest=tightest,
        )
