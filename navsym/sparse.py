"""SparseModel: the navigation functions of a large scenario from one per-agent kernel.

:class:`navsym.NavModel` builds one symbolic model per scenario with every agent pair in
beta, and its build cost grows like N^3.  The controller is decentralized, and the
centralized quantities are sparse too: a proximity factor differs from 1 only for pairs
closer than d, so (docs/maths.md)

* beta = prod_i own_i with own_i = beta_i0 prod_t beta_it prod_{j > i, close} b_ij
  (each environment factor once, each close pair once);
* grad_i phi = e^(-beta^(1/k)) [x_i - (gamma_d / k) beta^(1/k - 1) bar_beta_i grad_i beta_i]
  (12) with beta^(1/k - 1) bar_beta_i = beta^(1/k) / beta_i, x_i = grad_i gamma_di (11);
* P_i = <grad_i phi, grad_i phi_i>, S = sum_i P_i,

all in O(N + close pairs) from the outputs of :mod:`navsym.kernel` (compiled once per
dimension and slot capacities, reused for every N).  beta and beta^(1/k) are formed from the
sum of log own_i, so the gradient coefficient stays exact even where the product of 10^4
factors underflows (the dense form then returns 0 or NaN for it).

Neighbour search.  Agents within d: ``scipy.spatial.cKDTree.query_pairs`` with the radius
widened by a relative 1e-9, so no pair with r < d can be missed by the tree's own rounding;
the kernel's proximity branch ``r^2 < d^2`` (the same test as the dense model's) then decides,
so a pair at exactly d, or a candidate just beyond, contributes exactly 1.  Obstacles: one
static tree, ``sparse_distance_matrix`` against the agents' tree.  Formation neighbours are
static.  Slots are packed with vectorised numpy (one stable argsort by agent, rank within
agent).  Every slot is evaluated (both branches of each ``if_else``), so the capacities are
kept tight: what the initial configuration needs, rounded up to even; when a configuration
needs more sensed-agent or obstacle slots, a wider kernel (by at least 25 %) is built (compiled
once per capacity and cached) and the evaluation repeats.  ``u`` alone goes through a u-only
map of the same kernel (about half the instructions); everything else through the full one.

Singularity.  At exact contact (some beta_i = 0) the numpy methods raise
:class:`~navsym.errors.SingularityError` where the dense model does (k > 1), and also for
k = 1 exactly (there the dense model's gradient needs the product of the other factors, which
the sparse form does not keep).

Example
-------
>>> import navsym
>>> from navsym.sparse import SparseModel
>>> m = SparseModel(navsym.load_scenario("diamond"), backend="interpreted")
>>> m.u(m.scenario.positions).shape
(4, 2)
"""

from __future__ import annotations

import math
import os
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from .errors import NavsymError, SingularityError
from .kernel import chunk_for, compiled_kernel
from .scenario import Scenario

__all__ = ["SparseModel", "build_sparse_model", "SEARCH_RTOL", "SPARSE_NAMES", "SPARSE_ABOVE"]

SPARSE_ABOVE = 12
"""``build_model(form="auto")`` builds the sparse form above this many agents.

From ``benchmarks/bench_crossover.py``: the dense build (symbolic model + C compile) grows like
N^3 and passes ~10 s around N = 12 while the sparse build stays below 1 s; the dense u is
faster per call (~1 us against ~50-100 us of numpy and search overhead), which matters less
than the build for every command navsym runs at that size."""

SEARCH_RTOL = 1e-9
"""Relative widening of the search radius d (the kernel's own r^2 < d^2 test decides)."""

SPARSE_NAMES = ("gamma_d", "beta", "phi", "grad_phi", "gamma_di", "beta_i", "phi_i", "grad_phi_i",
                "u", "P", "S")
"""The functions :meth:`SparseModel.call` evaluates (the dense names minus ``jac_u``)."""

Backend = Literal["compiled", "interpreted"]


def _round_up(v: int, step: int = 2) -> int:
    return max(step, int(math.ceil(v / step)) * step)


class SparseModel:
    """The navigation functions of one scenario, evaluated per agent on neighbour lists.

    The numpy interface of :class:`navsym.NavModel` (``phi``, ``grad_phi``, ``u``, ``P``,
    ``S``, ``gamma_d``, ``beta``, ``gamma_di``, ``beta_i``, ``phi_i``, ``grad_phi_i``,
    ``call``, ``flat``, ``with_k``); positions of shape (N, n) or (N*n,).  There are no
    whole-model ``casadi.Function``s (``functions`` is empty): consumers that need them
    (the CasADi stepping of :func:`navsym.simulate`, batched checks) use the dense model.

    Parameters
    ----------
    scenario : Scenario
    backend : {"compiled", "interpreted"}
        Compiled C of the mapped kernel (cached by content) or the SX virtual machine.
    cache : path, optional
        Cache root of the compiled kernel.
    slots : (int, int), optional
        Initial sensed-agent and sensed-obstacle capacities (default: what the scenario's
        initial positions need, rounded up); they grow when a denser configuration appears.

    Attributes
    ----------
    scenario, backend, params (k, K), n_agents, dim
    capacities : (M, A, B)
        Current neighbour, sensed-agent and sensed-obstacle slots.
    rebuilds : int
        How many times the slots grew.
    """

    def __init__(self, scenario: Scenario, backend: Backend = "compiled",
                 cache: str | os.PathLike | None = None, slots: tuple[int, int] | None = None,
                 _shared: dict | None = None):
        if not isinstance(scenario, Scenario):
            raise NavsymError(f"SparseModel needs a Scenario, got {type(scenario).__name__}")
        if backend not in ("compiled", "interpreted"):
            raise NavsymError(f"backend must be 'compiled' or 'interpreted', got {backend!r}")
        sc = scenario
        self.scenario = sc
        self.backend = backend
        self.cache = cache
        self.functions: dict = {}
        self.params = np.array([sc.k, sc.K], dtype=float)
        N, n = sc.n_agents, sc.dim
        self._shape = (N, n)
        self._chunk = chunk_for(N)
        self._npad = int(math.ceil(N / self._chunk)) * self._chunk
        par = [sc.R, sc.d, sc.k, sc.K] + ([] if sc.lam_is_default else [sc.lam])
        self._par = np.array(par, dtype=float)
        self._r_search = sc.d * (1.0 + SEARCH_RTOL)
        if _shared is not None:
            self.__dict__.update({k: v for k, v in _shared.items()})
        else:
            self._static_graph()
        self.rebuilds = 0
        self._last_q: np.ndarray | None = None
        self._last: dict | None = None
        if slots is None:
            need = self._needs(np.asarray(sc.positions, dtype=float))
            # Every slot is evaluated (both branches of if_else), so capacities stay tight;
            # they grow when needed.  No obstacle slots when the scenario has none.
            slots = (_round_up(need[0], 2), _round_up(need[1], 2) if len(self._obs) else 0)
        self._set_capacities(self._M, int(slots[0]), int(slots[1]))

    # -- static data ---------------------------------------------------------------------
    def _static_graph(self) -> None:
        sc = self.scenario
        N, n = self._shape
        E = len(sc.edges)
        EI = np.fromiter((i for i, _, _ in sc.edges), dtype=np.intp, count=E)
        EJ = np.fromiter((j for _, j, _ in sc.edges), dtype=np.intp, count=E)
        EC = np.array([c for _, _, c in sc.edges], dtype=float).reshape(E, n)
        self._EI, self._EJ, self._EC = EI, EJ, EC
        # One neighbour slot per stored edge at the agent, in edge order (as the embedded
        # controller's controller_inputs packs them), offset signed by direction.
        src = np.concatenate([EI, EJ])
        partner = np.concatenate([EJ, EI])
        offs = np.concatenate([EC, -EC])
        order = np.lexsort((np.concatenate([np.arange(E), np.arange(E)]), src))
        src, partner, offs = src[order], partner[order], offs[order]
        deg = np.bincount(src, minlength=N)
        M = max(1, int(deg.max()) if E else 1)
        start = np.concatenate([[0], np.cumsum(deg)[:-1]])
        rank = np.arange(len(src)) - start[src]
        nb_idx = np.zeros((self._npad, M), dtype=np.intp)
        nb_idx[src, rank] = partner
        off = np.zeros((self._npad, M, n))
        off[src, rank] = offs
        self._M = M
        self._nb_idx = nb_idx
        self._off = off.reshape(self._npad, M * n)
        self._deg = np.zeros(self._npad)
        self._deg[:N] = deg
        self._obs = np.asarray(sc.obstacles, dtype=float)
        self._otree = cKDTree(self._obs) if len(self._obs) else None

    def _shared_state(self) -> dict:
        keys = ("_chunk", "_npad", "_EI", "_EJ", "_EC", "_M", "_nb_idx", "_off", "_deg", "_obs", "_otree")
        return {k: self.__dict__[k] for k in keys}

    def _set_capacities(self, M: int, A: int, B: int) -> None:
        sc = self.scenario
        n = sc.dim
        self._kernel = compiled_kernel(n, M, A, B, sc.lam_is_default, self.backend, self.cache,
                                       self._chunk)
        self.capacities = (M, A, B)
        P = self._npad
        self._in = {
            "q": np.zeros((P, n)), "nb": np.zeros((P, M * n)), "off": self._off,
            "sa": np.zeros((P, A * n)), "so": np.zeros((P, B * n)), "cnt": np.zeros((P, 4)),
        }
        self._in["cnt"][:, 0] = self._deg
        self._out = {"u": np.zeros((P, n)), "g": np.zeros((P, n)), "x": np.zeros((P, n)),
                     "gb": np.zeros((P, n)), "loc": np.zeros((P, 4))}
        self._bufs = {}
        for kind, f in (("full", self._kernel.mapped), ("u", self._kernel.mapped_u)):
            buf, trig = f.buffer()
            buf.set_arg(6, memoryview(self._par))
            self._bufs[kind] = (buf, trig)
        self._last_q = None
        self._last_kind = None

    @property
    def build_info(self):
        """The compiled kernel's :class:`~navsym.build.BuildInfo` (None when interpreted)."""
        return self._kernel.build_info

    @property
    def n_agents(self) -> int:
        return self.scenario.n_agents

    @property
    def dim(self) -> int:
        return self.scenario.dim

    def __repr__(self) -> str:
        return (f"SparseModel({self.scenario.name!r}, backend={self.backend!r}, k={self.scenario.k}, "
                f"slots={self.capacities})")

    def with_k(self, k: float) -> SparseModel:
        """The same kernel and neighbour data with another k (k is a run-time parameter)."""
        return SparseModel(self.scenario.replace(k=k), self.backend, self.cache,
                           slots=self.capacities[1:], _shared=self._shared_state())

    # -- neighbour search and packing ----------------------------------------------------
    def flat(self, q: np.ndarray) -> np.ndarray:
        """Validate positions of shape (N, n) or (N*n,) and return them flat, float64."""
        a = np.asarray(q, dtype=float)
        N, n = self._shape
        if a.shape not in ((N, n), (N * n,)):
            raise NavsymError(f"positions must have shape ({N}, {n}) or ({N * n},), got {a.shape}")
        return a.reshape(-1)

    def _search(self, Q: np.ndarray):
        tree = cKDTree(Q)
        pairs = tree.query_pairs(self._r_search, output_type="ndarray")
        if self._otree is not None:
            sdm = tree.sparse_distance_matrix(self._otree, self._r_search, output_type="ndarray")
            obs = (sdm["i"].astype(np.intp), sdm["j"].astype(np.intp))
        else:
            obs = (np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp))
        return pairs, obs

    def _needs(self, Q: np.ndarray) -> tuple[int, int]:
        pairs, (oa, _) = self._search(Q)
        N = self.n_agents
        a = np.bincount(pairs.ravel(), minlength=N).max() if len(pairs) else 0
        b = np.bincount(oa, minlength=N).max() if len(oa) else 0
        return int(a), int(b)

    def _pack(self, Q: np.ndarray) -> bool:
        """Fill the slot arrays from Q (N, n); return False if the capacities are too small."""
        N, n = self._shape
        _, A, B = self.capacities
        pairs, (oa, ob) = self._search(Q)
        inp = self._in
        cnt = inp["cnt"]
        if len(pairs):
            p0, p1 = pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp)  # p0 < p1
            src = np.concatenate([p0, p1])
            dst = np.concatenate([p1, p0])
            count = np.bincount(src, minlength=N)
            need_a = int(count.max())
        else:
            need_a = 0
        need_b = int(np.bincount(oa, minlength=N).max()) if len(oa) else 0
        if need_a > A or need_b > B:
            self._grow(need_a, need_b)
            return False
        cnt[:, 1:] = 0.0
        self._slots_a = None
        if need_a:
            # Owned pairs (j > i) first, then the others: own_i multiplies the first cnt[3].
            # key 2 src + 1 (not owned): one stable argsort groups by agent, owned pairs first.
            key = 2 * src
            key[len(p0):] += 1
            order = np.argsort(key, kind="stable")
            s_sorted, d_sorted = src[order], dst[order]
            start = np.concatenate([[0], np.cumsum(count)[:-1]])
            rank = np.arange(len(s_sorted)) - start[s_sorted]
            sa = inp["sa"].reshape(self._npad, A, n)
            sa[s_sorted, rank] = Q[d_sorted]
            self._slots_a = (s_sorted, rank, d_sorted)
            cnt[:N, 1] = count
            cnt[:N, 3] = np.bincount(p0, minlength=N)
        if need_b:
            order = np.lexsort((ob, oa))
            a_s, b_s = oa[order], ob[order]
            ocount = np.bincount(a_s, minlength=N)
            start = np.concatenate([[0], np.cumsum(ocount)[:-1]])
            rank = np.arange(len(a_s)) - start[a_s]
            so = inp["so"].reshape(self._npad, B, n)
            so[a_s, rank] = self._obs[b_s]
            cnt[:N, 2] = ocount
        inp["q"][:N] = Q
        inp["nb"].reshape(self._npad, self._M, n)[:] = inp["q"][self._nb_idx]
        return True

    def _grow(self, need_a: int, need_b: int) -> None:
        M, A, B = self.capacities
        A2 = A if need_a <= A else _round_up(max(need_a, int(1.25 * A)), 2)
        B2 = B if need_b <= B else _round_up(max(need_b, int(1.25 * B)), 2)
        self.rebuilds += 1
        self._set_capacities(M, A2, B2)

    # -- evaluation ----------------------------------------------------------------------
    def _kernel_pass(self, qf: np.ndarray, kind: str = "full") -> dict:
        if (self._last_q is not None and (self._last_kind == "full" or kind == "u")
                and np.array_equal(qf, self._last_q)):
            return self._last
        N, n = self._shape
        Q = qf.reshape(N, n)
        if not np.isfinite(Q).all():
            bad = sorted({int(i) for i in np.argwhere(~np.isfinite(Q))[:, 0]})[:5]
            raise SingularityError("the positions of agent(s) "
                                   f"{', '.join(self.scenario.agent_names[i] for i in bad)} are not finite")
        while not self._pack(Q):
            pass
        (buf, trigger), inp, out = self._bufs[kind], self._in, self._out
        names_in = ("q", "nb", "off", "sa", "so", "cnt")
        names_out = ("u", "g", "x", "gb", "loc") if kind == "full" else ("u",)
        ch = self._chunk
        for c in range(self._npad // ch):
            sl = slice(c * ch, (c + 1) * ch)
            for a, nm in enumerate(names_in):
                buf.set_arg(a, memoryview(inp[nm][sl]))
            for r, nm in enumerate(names_out):
                buf.set_res(r, memoryview(out[nm][sl]))
            trigger()
        res = {k: out[k][:N] for k in names_out}
        self._last_q = qf.copy()
        self._last = res
        self._last_kind = kind
        return res

    def _local(self, q: np.ndarray) -> dict:
        return self._kernel_pass(self.flat(q))

    def _central(self, q: np.ndarray) -> dict:
        """gamma_d, beta, phi, grad phi and P at q (cached with the kernel pass)."""
        qf = self.flat(q)
        r = self._kernel_pass(qf)
        if "P" in r:
            return r
        N, n = self._shape
        Q = qf.reshape(N, n)
        sc = self.scenario
        k = sc.k
        e = Q[self._EI] - Q[self._EJ] - self._EC
        gamma = float(np.einsum("ij,ij->", e, e))
        loc = r["loc"]
        beta_i, own = loc[:, 1], loc[:, 3]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            logb = float(np.sum(np.log(own)))
            contact = not np.all(beta_i > 0)
            if contact:
                if k > 1.0 or k == 1.0:
                    raise SingularityError(self._singularity_message("grad_phi", Q))
                coef = np.zeros(N)
            else:
                # beta^(1/k - 1) bar_beta_i = beta^(1/k) / beta_i, in logs (no underflow).
                coef = np.exp(logb / k - np.log(beta_i))
            b_k = math.exp(logb / k) if logb > -math.inf else 0.0
            ek = math.exp(-b_k)
            grad = ek * (r["x"] - (gamma / k) * coef[:, None] * r["gb"])
        beta = math.exp(logb) if logb > -math.inf else 0.0
        P = np.einsum("ij,ij->i", grad, r["g"])
        r.update(gamma_d=gamma, beta=beta, phi=gamma * ek, grad_phi=grad, P=P, S=float(P.sum()))
        return r

    def _checked(self, name: str, a, q):
        if not np.all(np.isfinite(a)):
            N, n = self._shape
            raise SingularityError(self._singularity_message(name, self.flat(q).reshape(N, n)))
        return a

    def _singularity_message(self, name: str, Q: np.ndarray) -> str:
        sc = self.scenario
        names = sc.agent_names
        pairs, (oa, ob) = self._search(Q)
        worst = (math.inf, "")
        if len(pairs):
            r = np.linalg.norm(Q[pairs[:, 0]] - Q[pairs[:, 1]], axis=1)
            t = int(np.argmin(r))
            worst = min(worst, (float(r[t]), f"agents {names[pairs[t, 0]]} and {names[pairs[t, 1]]}"))
        if len(oa):
            r = np.linalg.norm(Q[oa] - self._obs[ob], axis=1)
            t = int(np.argmin(r))
            worst = min(worst, (float(r[t]), f"agent {names[oa[t]]} and obstacle {sc.obstacle_names[ob[t]]}"))
        rb = sc.R - np.linalg.norm(Q, axis=1)
        t = int(np.argmin(rb))
        worst = min(worst, (float(rb[t]), f"agent {names[t]} and the workspace boundary"))
        return (f"{name} is not finite at this configuration: beta = 0 (contact of {worst[1]}, "
                f"distance {worst[0]:.3g}); for k = {sc.k} >= 1 the sparse gradient of beta^(1/k) is "
                "undefined there")

    # -- the NavModel numpy interface ----------------------------------------------------
    def u(self, q: np.ndarray) -> np.ndarray:
        """The stacked controller u = -K [grad_i phi_i]_i, shape (N, n)."""
        return self._checked("u", self._kernel_pass(self.flat(q), "u")["u"], q).copy()

    def grad_phi_i(self, q: np.ndarray, i: int) -> np.ndarray:
        """grad_i phi_i(q), shape (n,)."""
        return self._checked("grad_phi_i", self._local(q)["g"][self._agent(i)], q).copy()

    def gamma_di(self, q: np.ndarray, i: int) -> float:
        """gamma_di(q) (8) of agent i."""
        return float(self._local(q)["loc"][self._agent(i), 0])

    def beta_i(self, q: np.ndarray, i: int) -> float:
        """beta_i(q) (9) of agent i."""
        return float(self._local(q)["loc"][self._agent(i), 1])

    def phi_i(self, q: np.ndarray, i: int) -> float:
        """phi_i(q) = gamma_di exp(-beta_i^(1/k)) (7) of agent i."""
        return float(self._local(q)["loc"][self._agent(i), 2])

    def gamma_d(self, q: np.ndarray) -> float:
        """gamma_d(q) (3)."""
        qf = self.flat(q)
        N, n = self._shape
        Q = qf.reshape(N, n)
        e = Q[self._EI] - Q[self._EJ] - self._EC
        return float(np.einsum("ij,ij->", e, e))

    def beta(self, q: np.ndarray) -> float:
        """The centralized beta(q) = prod_i own_i."""
        own = self._local(q)["loc"][:, 3]
        with np.errstate(divide="ignore"):
            logb = float(np.sum(np.log(own)))
        return math.exp(logb) if logb > -math.inf else 0.0

    def phi(self, q: np.ndarray) -> float:
        """phi(q) = gamma_d exp(-beta^(1/k)) (2)."""
        return float(self._checked("phi", self._central(q)["phi"], q))

    def grad_phi(self, q: np.ndarray) -> np.ndarray:
        """grad phi(q), shape (N, n)."""
        return self._checked("grad_phi", self._central(q)["grad_phi"], q).copy()

    def P(self, q: np.ndarray) -> np.ndarray:
        """P_i = <grad_i phi, grad_i phi_i> for every agent, shape (N,)."""
        return self._checked("P", self._central(q)["P"], q).copy()

    def S(self, q: np.ndarray) -> float:
        """S = sum_i P_i; phi' = -K S along the closed loop."""
        return float(self._checked("S", self._central(q)["S"], q))

    def call(self, name: str, q: np.ndarray) -> np.ndarray:
        """Evaluate ``name`` (one of :data:`SPARSE_NAMES`) at q; a fresh flat array, as NavModel.call."""
        if name not in SPARSE_NAMES:
            raise NavsymError(f"unknown function {name!r}; the sparse model has: {', '.join(SPARSE_NAMES)}")
        if name in ("gamma_d", "beta", "phi", "S"):
            return np.array([getattr(self, name)(q)])
        if name in ("grad_phi", "P", "u"):
            return getattr(self, name)(q).reshape(-1)
        loc = self._local(q)
        col = {"gamma_di": 0, "beta_i": 1, "phi_i": 2}
        if name in col:
            return loc["loc"][:, col[name]].copy()
        return self._checked(name, loc["g"], q).reshape(-1).copy()

    def _agent(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.n_agents:
            raise NavsymError(f"agent index must be an integer in 0..{self.n_agents - 1}, got {i!r}")
        return int(i)

    @property
    def symbolic(self) -> dict:
        """The dense model's SX functions of this scenario, built on first use (O(N^2) pairs).

        For consumers written against the dense model's symbolic functions (the checker's
        batches and IPOPT worst cases): correct, but as costly as the dense form.
        """
        if self._symbolic is None:
            from .model import symbolic_functions

            self._symbolic = symbolic_functions(self.scenario)
        return self._symbolic

    _symbolic = None

    def allowed_dependencies(self, q: np.ndarray) -> list[set[int]]:
        """For each agent i: {i} | N_i | {j : ||q_i - q_j|| < d} (what docs/maths.md lets u_i use)."""
        N = self.n_agents
        out = [{i} | set(self.scenario.neighbours(i)) for i in range(N)]
        for i, j in self.close_pairs(q).tolist():
            out[i].add(j)
            out[j].add(i)
        return out

    def dependencies(self, q: np.ndarray) -> list[set[int]]:
        """For each agent i, the agents whose position u_i depends on at q.

        Read off the kernel's Jacobian of u_i with respect to its neighbour and sensed-agent
        slots at the packed inputs (a slot with a nonzero block names its agent); i itself is
        always listed.  (The kernel sees nothing else, so nothing else can enter.)
        """
        import casadi as ca

        qf = self.flat(q)
        self._kernel_pass(qf)
        f = self._kernel.function
        ins = [ca.SX.sym(nm, f.size1_in(a)) for a, nm in enumerate(f.name_in())]
        u = f(*ins)[0]
        jac = ca.Function("jac_slots", ins, [ca.jacobian(u, ins[1]), ca.jacobian(u, ins[3])])
        N, n = self._shape
        M, A, _ = self.capacities
        sa_idx = np.full((N, A), -1, dtype=np.intp)
        if self._slots_a is not None:
            s_sorted, rank, d_sorted = self._slots_a
            sa_idx[s_sorted, rank] = d_sorted
        out = []
        for i in range(N):
            args = [self._in[nm][i] for nm in ("q", "nb", "off", "sa", "so", "cnt")] + [self._par]
            Jn, Ja = (np.array(v) for v in jac(*args))
            deps = {i}
            for m in range(M):
                if np.any(Jn[:, m * n:(m + 1) * n] != 0.0):
                    deps.add(int(self._nb_idx[i, m]))
            for m in range(A):
                if np.any(Ja[:, m * n:(m + 1) * n] != 0.0):
                    deps.add(int(sa_idx[i, m]))
            out.append(deps)
        return out

    def close_pairs(self, q: np.ndarray) -> np.ndarray:
        """Agent pairs (i < j) closer than d at q, shape (P, 2) (the kernel's r^2 < d^2 test)."""
        N, n = self._shape
        Q = self.flat(q).reshape(N, n)
        pairs, _ = self._search(Q)
        if not len(pairs):
            return np.zeros((0, 2), dtype=int)
        e = Q[pairs[:, 0]] - Q[pairs[:, 1]]
        return pairs[np.einsum("ij,ij->i", e, e) < self.scenario.d ** 2]


def build_sparse_model(scenario: Scenario, backend: Backend = "compiled",
                       cache: str | os.PathLike | None = None) -> SparseModel:
    """Build the :class:`SparseModel` of ``scenario`` (the kernel is compiled once per capacities).

    Example
    -------
    >>> import navsym
    >>> m = build_sparse_model(navsym.load_scenario("triangle"), backend="interpreted")
    >>> round(m.phi(m.scenario.positions), 6) > 0
    True
    """
    return SparseModel(scenario, backend, cache)
