"""Closed-loop properties with a quantitative robustness (negative exactly when violated).

A property maps one closed-loop run to a real number, its *robustness* (as in falsification of
cyber-physical systems: S-TaLiRo, Breach): positive when the run satisfies the property, negative
when it violates it, and the larger the value the further the run is from a violation.

=============== ===================================================================================
property        robustness rho of a run on [0, T]
=============== ===================================================================================
``collision``   min over t of the smallest agent-agent and agent-obstacle distance, minus
                ``contact_tol``.  A run stopped by a contact has rho < 0 (the distance below the
                tolerance attained on the step into contact; ``-contact_tol`` when u became
                undefined inside that step, i.e. at exact contact).
``workspace``   min over t and agents of ``R - ||q_i||``, minus ``contact_tol`` (the run stops when
                an agent comes within ``contact_tol`` of the boundary).
``convergence`` ``formation_tol - max_e ||q_i - q_j - c_ij||`` at the deadline T (the run is not
                stopped at convergence); a run that ends before T (contact, leaving the
                workspace, failed integration) violates it: rho = min(that, -formation_tol).
``monotone``    ``tol - (largest rise of phi)``, the largest rise being max over s <= t of
                phi(t) - phi(s); ``tol`` defaults to 1e-8 max phi (rises below it are integration
                error of the dense output, rtol 1e-6, not a property of the flow).
=============== ===================================================================================

Where the values come from.  Every time-quantified value is taken along the integrator's
continuous solution (the Dormand-Prince dense output, or for RK4 the cubic Hermite interpolant
that the simulator's contact check uses; ``Trajectory.dense``), not only at the recorded steps:
each step is sampled at 17 points and the smallest distance is refined by minimising the step's
polynomial exactly (roots of the derivative of the squared norm) around the best samples.  This is *evidence* about the
computed trajectory (integration error ~rtol), not a proof about the exact flow; only the
simulator's contact stop is a rigorous statement about the interpolant.

Sensitivities.  :func:`fixed_step_robustness` builds a CasADi function of (q0, k) whose value is
the same robustness of a fixed-step RK4 discretisation (value at every step) and whose
derivatives are exact derivatives of that discretised robustness (reverse-mode AD through the
unrolled scheme, ``mapaccum``).  At a min over time the derivative is the one of the active time
and pair (a subgradient where two are tied).  The local stage of :mod:`navsym.falsify` uses it.

Uses from the model: ``model.scenario``, ``model.functions['phi']`` (monotone, batched via
``map``) and, for the fixed-step sensitivities, ``model.symbolic['u']`` and
``model.symbolic['phi']`` (SX functions of (q, p = [k, K])), falling back to
``model.functions`` when a model has no ``symbolic`` dict.

Example
-------
>>> import navsym
>>> from navsym.properties import make_property, evaluate
>>> m = navsym.build_model(navsym.load_scenario("triangle_k1.2"))
>>> rho, tr = evaluate(m, make_property("collision"))
>>> rho > 0
True
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import casadi as ca
import numpy as np

from .errors import ParameterError
from .model import NavModel
from .simulate import DEFAULT_CONTACT_TOL, DEFAULT_FORMATION_TOL, simulate
from .trajectory import Trajectory

__all__ = ["Property", "Collision", "Workspace", "Convergence", "Monotone", "PROPERTIES", "make_property",
           "evaluate", "dense_states", "fixed_step_robustness", "recorded_min_distance"]

_SAMPLES_PER_STEP = 16
"""Each dense-output step is sampled at theta = j / 16, j = 0..16, before refinement."""


# -- dense output --------------------------------------------------------------------------------------

def _dense(tr: Trajectory) -> np.ndarray:
    dense = getattr(tr, "dense", None)
    if dense is None:
        raise ParameterError("this Trajectory has no dense output (a reloaded file); robustness needs a fresh "
                             "navsym.simulate run")
    return dense


def dense_states(tr: Trajectory, per_step: int = _SAMPLES_PER_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Times and flat states of the integrator's continuous solution, ``per_step + 1`` samples per step.

    Parameters
    ----------
    tr : Trajectory
        From :func:`navsym.simulate` (carries ``tr.dense``).
    per_step : int
        Sub-intervals per step.

    Returns
    -------
    times : ndarray, shape (S, per_step + 1)
    states : ndarray, shape (S, per_step + 1, N n)

    Example
    -------
    >>> import navsym
    >>> tr = navsym.simulate(navsym.build_model(navsym.load_scenario("triangle")), t_final=2.0)
    >>> t, X = dense_states(tr)
    >>> t.shape == X.shape[:2] and X.shape[2] == tr.positions[0].size
    True
    """
    dense = _dense(tr)
    th = np.linspace(0.0, 1.0, per_step + 1)
    V = th[:, None] ** np.arange(dense.shape[1])[None, :]
    X = np.einsum("mj,sjx->smx", V, dense)
    t0 = tr.times[:-1][:dense.shape[0]]
    h = np.diff(tr.times)[:dense.shape[0]]
    return t0[:, None] + h[:, None] * th[None, :], X


def _term_poly(sc, C: np.ndarray, term: int, kind: str) -> np.ndarray:
    """Coefficients (D+1, n) of the vector whose norm is term ``term`` (pair, agent-obstacle or agent)."""
    N, n = sc.n_agents, sc.dim
    Cq = C.reshape(C.shape[0], N, n)
    if kind == "boundary":
        return Cq[:, term]
    n_pair = N * (N - 1) // 2
    if term < n_pair:
        iu, ju = np.triu_indices(N, 1)
        return Cq[:, iu[term]] - Cq[:, ju[term]]
    a, o = divmod(term - n_pair, sc.n_obstacles)
    E = Cq[:, a].copy()
    E[0] -= sc.obstacles[o]
    return E


def _poly_extreme_norm(E: np.ndarray, lo: float, hi: float, largest: bool) -> float:
    """min (or max) over theta in [lo, hi] of ||sum_j E[j] theta^j||: roots of the squared norm's derivative."""
    sq = sum(np.convolve(E[:, d], E[:, d]) for d in range(E.shape[1]))  # ascending powers
    der = sq[1:] * np.arange(1, sq.size)
    cand = [lo, hi]
    nz = np.flatnonzero(der)
    if nz.size and nz[-1] > 0:
        r = np.roots(der[:nz[-1] + 1][::-1])
        cand += [float(x.real) for x in r if abs(x.imag) < 1e-9 and lo <= x.real <= hi]
    t = np.array(cand)
    vals = np.polyval(sq[::-1], t)
    v = float(np.max(vals) if largest else np.min(vals))
    return math.sqrt(max(v, 0.0))


def _distance_terms(sc, X: np.ndarray) -> np.ndarray:
    """Agent-agent (i < j) then agent-obstacle distances; X of shape (..., N, n) -> (..., P + N s)."""
    N = sc.n_agents
    parts = []
    iu, ju = np.triu_indices(N, 1)
    if iu.size:
        parts.append(np.linalg.norm(X[..., iu, :] - X[..., ju, :], axis=-1))
    if sc.n_obstacles:
        od = np.linalg.norm(X[..., :, None, :] - sc.obstacles, axis=-1)
        parts.append(od.reshape(*od.shape[:-2], -1))
    if not parts:
        return np.full(X.shape[:-2] + (1,), np.inf)
    return np.concatenate(parts, axis=-1)


def _min_along(tr: Trajectory, term_fn, kind: str, n_refine: int = 3, per_step: int = _SAMPLES_PER_STEP
               ) -> tuple[float, float]:
    """(smallest value of term_fn over the dense output, its time): samples, then the best steps refined.

    ``kind`` "distance": the terms are norms of relative positions (pairs, then agent-obstacle);
    "boundary": R - ||q_i||.  The refinement minimises the exact step polynomial between the
    neighbours of the best samples (roots of the derivative of the squared norm).
    """
    sc = tr.scenario
    N, n = sc.n_agents, sc.dim
    dense = _dense(tr)
    if dense.shape[0] == 0:
        v = term_fn(tr.positions[0].reshape(N, n))
        return float(np.min(v)), float(tr.times[0])
    if tr.info.get("model") == "sparse":  # large N: only the terms that can reach the minimum
        return _min_along_pruned(tr, kind, n_refine, per_step)
    times, X = dense_states(tr, per_step)
    vals = term_fn(X.reshape(*X.shape[:2], N, n))  # (S, m, T)
    per_sample = vals.min(axis=2)
    best = float(per_sample.min())
    flat = np.argsort(per_sample, axis=None)[:n_refine]
    t_best = float(times.reshape(-1)[flat[0]])
    m = per_sample.shape[1]
    for f in flat:
        s, j = divmod(int(f), m)
        term = int(np.argmin(vals[s, j]))
        lo, hi = max(0.0, (j - 1) / (m - 1)), min(1.0, (j + 1) / (m - 1))
        E = _term_poly(sc, dense[s], term, kind)
        if kind == "boundary":
            v = sc.R - _poly_extreme_norm(E, lo, hi, largest=True)
        else:
            v = _poly_extreme_norm(E, lo, hi, largest=False)
        if v < best:
            best, t_best = v, float(times[s, j])
    return best, t_best


def _min_along_pruned(tr: Trajectory, kind: str, n_refine: int = 3, per_step: int = _SAMPLES_PER_STEP
                      ) -> tuple[float, float]:
    """:func:`_min_along` in O(N log N) per step, for the sparse simulator's runs (large N).

    The same samples and the same exact refinement, over only the terms that can attain the
    minimum: on step s agent i stays within D_si = sum_{j >= 1} ||C_sj,i|| of its start (theta in
    [0, 1]), so a pair farther apart than r + D_si + D_sj at the step's start (r an upper bound of
    the minimum: the smallest recorded value) stays above r along the whole step; likewise for
    agent-obstacle terms and for the boundary (R - ||q_i|| >= R - ||q_i(0)|| - D_si).  Every term
    pruned is provably above the minimum, so the smallest sample and its refinement are the
    unpruned ones.
    """
    from scipy.spatial import cKDTree

    sc = tr.scenario
    N, n = sc.n_agents, sc.dim
    dense = _dense(tr)
    S = dense.shape[0]
    C = dense.reshape(S, dense.shape[1], N, n)
    D = np.linalg.norm(C[:, 1:], axis=3).sum(axis=1)        # (S, N) displacement bounds
    starts = C[:, 0]
    if kind == "boundary":
        rb = sc.R - np.linalg.norm(tr.positions.reshape(-1, N, n), axis=2)
        r = float(rb.min())
    else:
        r = math.inf
        otree = cKDTree(sc.obstacles) if sc.n_obstacles else None
        for Q in tr.positions.reshape(-1, N, n):
            if N > 1:
                r = min(r, float(cKDTree(Q).query(Q, k=2)[0][:, 1].min()))
            if otree is not None:
                r = min(r, float(otree.query(Q)[0].min()))
        if not math.isfinite(r):
            return math.inf, float(tr.times[0])
    th = np.linspace(0.0, 1.0, per_step + 1)
    V = th[:, None] ** np.arange(dense.shape[1])[None, :]
    t0, h = tr.times[:-1][:S], np.diff(tr.times)[:S]
    samples = []  # (value, step, sample index, term vector coefficients)
    slack = 1e-12 * max(1.0, sc.R)
    for s_ in range(S):
        terms = []
        if kind == "boundary":
            for i in np.flatnonzero(sc.R - np.linalg.norm(starts[s_], axis=1) - D[s_] <= r + slack):
                terms.append(C[s_, :, i])
        else:
            reach = r + 2.0 * float(D[s_].max()) + slack
            if N > 1:
                for i, j in cKDTree(starts[s_]).query_pairs(reach, output_type="ndarray"):
                    terms.append(C[s_, :, i] - C[s_, :, j])
            if sc.n_obstacles:
                for i, lst in enumerate(cKDTree(sc.obstacles).query_ball_point(starts[s_], r + float(D[s_].max())
                                                                               + slack)):
                    for o in lst:
                        E = C[s_, :, i].copy()
                        E[0] -= sc.obstacles[o]
                        terms.append(E)
        if not terms:
            continue
        E = np.array(terms)                                   # (T, deg + 1, n)
        X = np.einsum("mj,tjx->mtx", V, E)                    # (m, T, n)
        norms = np.linalg.norm(X, axis=2)
        vals = sc.R - norms if kind == "boundary" else norms
        for j in range(len(th)):
            t = int(np.argmin(vals[j]))
            samples.append((float(vals[j, t]), s_, j, E[t]))
    if not samples:
        return r, float(tr.times[0])
    samples.sort(key=lambda x: x[0])
    best, _, _, _ = samples[0]
    t_best = float(t0[samples[0][1]] + h[samples[0][1]] * th[samples[0][2]])
    m = len(th)
    for _val, s_, j, E in samples[:n_refine]:
        lo, hi = max(0.0, (j - 1) / (m - 1)), min(1.0, (j + 1) / (m - 1))
        if kind == "boundary":
            v = sc.R - _poly_extreme_norm(E, lo, hi, largest=True)
        else:
            v = _poly_extreme_norm(E, lo, hi, largest=False)
        if v < best:
            best, t_best = v, float(t0[s_] + h[s_] * th[j])
    return best, t_best


def recorded_min_distance(tr: Trajectory, n_refine: int = 3) -> float:
    """Smallest agent-agent / agent-obstacle distance: the recorded states, refined on the dense output.

    A cheaper variant of the ``collision`` measurement for Monte Carlo: the ``n_refine`` smallest
    recorded distances (state, term) are refined by the exact minimum of that term over both steps
    adjacent to the state.  It can miss a dip inside a step whose end points are not among the
    smallest recorded values (the full :class:`Collision` samples every step).  For a run of the
    sparse simulator (no dense output) it is the recorded minimum.
    """
    sc = tr.scenario
    parts = [tr.pair_distances, tr.obstacle_distances.reshape(len(tr.times), -1)]
    D = np.concatenate([x for x in parts if x.size], axis=1) if any(x.size for x in parts) else None
    if D is None:
        return math.inf
    best = float(D.min())
    if tr.info.get("events") == "chord":
        # The sparse (large-N) simulator keeps no dense output and records only the pairs that came
        # within d: the recorded minimum is what is known (weaker; its info says "chord").
        return best
    dense = _dense(tr)
    S = dense.shape[0]
    flat = D.ravel()
    picks = np.argpartition(flat, min(n_refine, flat.size) - 1)[:n_refine] if flat.size > n_refine else range(flat.size)
    for f in picks:
        k, term = divmod(int(f), D.shape[1])
        for s in (k - 1, k):
            if 0 <= s < S:
                best = min(best, _poly_extreme_norm(_term_poly(sc, dense[s], term, "distance"), 0.0, 1.0, False))
    return best


# -- properties ----------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Property:
    """A closed-loop property; ``robustness(tr)`` < 0 exactly when the run ``tr`` violates it.

    Attributes
    ----------
    t_final : float
        The horizon (for ``convergence``: the deadline).
    contact_tol : float
        The simulator's contact tolerance (runs stop below it).
    samples_per_step : int
        Sub-intervals per step of the dense output sampled before the exact refinement (16).
    """

    t_final: float = 20.0
    contact_tol: float = DEFAULT_CONTACT_TOL
    samples_per_step: int = _SAMPLES_PER_STEP
    name = "property"
    description = ""

    def __post_init__(self):
        for f in ("t_final", "contact_tol"):
            v = getattr(self, f)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"{self.name}: {f} must be a positive finite number, got {v!r}")
        v = self.samples_per_step
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ParameterError(f"{self.name}: samples_per_step must be a positive integer, got {v!r}")

    def simulate_options(self) -> dict[str, Any]:
        """Keyword arguments of :func:`navsym.simulate` for a run that decides this property."""
        return dict(t_final=float(self.t_final), contact_tol=float(self.contact_tol), stop_when_converged=True)

    def robustness(self, tr: Trajectory) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **dataclasses.asdict(self)}


def _event_distance(tr: Trajectory, kinds: tuple[str, ...]) -> float | None:
    """The distance below the tolerance on the step into the stop event, if it is one of ``kinds``."""
    c = tr.contact
    if c is None or c.get("kind") not in kinds:
        return None
    return 0.0 if c.get("u_undefined") else float(c["distance"])


@dataclasses.dataclass(frozen=True)
class Collision(Property):
    """No agent-agent or agent-obstacle contact on [0, t_final]."""

    name = "collision"
    description = "no collision: smallest agent-agent / agent-obstacle distance minus contact_tol"

    def robustness(self, tr: Trajectory) -> float:
        sc = tr.scenario
        v, _ = _min_along(tr, lambda X: _distance_terms(sc, X), "distance", per_step=self.samples_per_step)
        ev = _event_distance(tr, ("agent-agent", "agent-obstacle"))
        if ev is not None:
            v = min(v, ev)
        return float(v - self.contact_tol)


@dataclasses.dataclass(frozen=True)
class Workspace(Property):
    """Every agent stays inside the workspace (farther than contact_tol from the boundary)."""

    name = "workspace"
    description = "stays in the workspace: smallest R - ||q_i|| minus contact_tol"

    def robustness(self, tr: Trajectory) -> float:
        R = tr.scenario.R
        v, _ = _min_along(tr, lambda X: R - np.linalg.norm(X, axis=-1), "boundary",
                          per_step=self.samples_per_step)
        ev = _event_distance(tr, ("agent-boundary",))
        if ev is not None:
            v = min(v, ev)
        return float(v - self.contact_tol)


@dataclasses.dataclass(frozen=True)
class Convergence(Property):
    """Every edge error below formation_tol at the deadline t_final."""

    formation_tol: float = DEFAULT_FORMATION_TOL
    name = "convergence"
    description = "convergence: formation_tol minus the largest edge error at the deadline"

    def __post_init__(self):
        super().__post_init__()
        v = self.formation_tol
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
            raise ParameterError(f"convergence: formation_tol must be a positive finite number, got {v!r}")

    def simulate_options(self) -> dict[str, Any]:
        return {**super().simulate_options(), "stop_when_converged": False}

    def robustness(self, tr: Trajectory) -> float:
        err = float(tr.edge_errors[-1].max()) if tr.edge_errors.size else 0.0
        rho = self.formation_tol - err
        if tr.t_end < self.t_final * (1 - 1e-12):  # ended early: never reached the deadline
            rho = min(rho, -self.formation_tol)
        return float(rho)


@dataclasses.dataclass(frozen=True)
class Monotone(Property):
    """phi(t) never rises by more than ``tol`` (default 1e-8 max phi) along the run."""

    tol: float | None = None
    name = "monotone"
    description = "phi non-increasing: tol minus the largest rise of phi along the run"

    def rise(self, tr: Trajectory, model: NavModel | None = None) -> tuple[float, float]:
        """(largest rise of phi along the dense output, max phi)."""
        dense = _dense(tr)
        if dense.shape[0] == 0:
            return 0.0, float(tr.phi[0])
        _, X = dense_states(tr, self.samples_per_step)
        Q = X.reshape(-1, X.shape[-1])
        if _sparse_phi(tr, model) is not None:
            phi = np.array([_sparse_phi(tr, model).phi(q) for q in Q])
            phi = phi[np.isfinite(phi)]
            rise = float(np.max(phi - np.minimum.accumulate(phi))) if phi.size else 0.0
            return rise, float(np.max(phi)) if phi.size else 0.0
        f = model.functions["phi"] if model is not None else _phi_function(tr)
        p = np.array([tr.scenario.k, tr.scenario.K])
        phi = np.asarray(f.map(Q.shape[0])(Q.T, p)).reshape(-1)
        phi = phi[np.isfinite(phi)]
        rise = float(np.max(phi - np.minimum.accumulate(phi))) if phi.size else 0.0
        return rise, float(np.max(phi)) if phi.size else 0.0

    def robustness(self, tr: Trajectory, model: NavModel | None = None) -> float:
        rise, top = self.rise(tr, model)
        tol = 1e-8 * top if self.tol is None else self.tol
        return float(tol - rise)


_PHI_CACHE: dict[str, ca.Function] = {}


def _sparse_phi(tr: Trajectory, model):
    """The sparse model that evaluates phi along a run (None for the dense form)."""
    from .sparse import SparseModel

    if isinstance(model, SparseModel):
        return model if model.scenario.k == tr.scenario.k else model.with_k(tr.scenario.k)
    if model is None and tr.info.get("model") == "sparse":
        key = ("sparse", tr.scenario.content_hash())
        if key not in _PHI_CACHE:
            _PHI_CACHE[key] = SparseModel(tr.scenario)
        return _PHI_CACHE[key]
    return None


def _phi_function(tr: Trajectory) -> ca.Function:
    from .model import symbolic_functions

    key = tr.scenario.content_hash()
    if key not in _PHI_CACHE:
        _PHI_CACHE[key] = symbolic_functions(tr.scenario)["phi"]
    return _PHI_CACHE[key]


PROPERTIES: dict[str, type[Property]] = {c.name: c for c in (Collision, Convergence, Monotone, Workspace)}


def make_property(name: str, **options: Any) -> Property:
    """The property called ``name`` (collision, convergence, monotone, workspace) with ``options``.

    Parameters
    ----------
    name : {"collision", "convergence", "monotone", "workspace"}
        The property.
    **options
        Its fields (e.g. ``t_final``, ``contact_tol``), as keywords.

    Returns
    -------
    Property

    Raises
    ------
    ParameterError
        For an unknown name or a bad option.

    Example
    -------
    >>> make_property("convergence", t_final=30.0).t_final
    30.0
    """
    if name not in PROPERTIES:
        raise ParameterError(f"unknown property {name!r}; choose one of {', '.join(PROPERTIES)}")
    try:
        return PROPERTIES[name](**options)
    except TypeError as exc:
        raise ParameterError(f"property {name}: {exc}") from None


def evaluate(model: NavModel, prop: Property, q0: np.ndarray | None = None, **simulate_options: Any
             ) -> tuple[float, Trajectory]:
    """Simulate from q0 (shape (N, n); default the scenario's start) and return (robustness, trajectory).

    Example
    -------
    >>> import navsym
    >>> m = navsym.build_model(navsym.load_scenario("triangle"))
    >>> rho, tr = evaluate(m, make_property("collision"))
    >>> isinstance(rho, float) and tr.scenario is m.scenario
    True
    """
    opts = {**prop.simulate_options(), **simulate_options}
    tr = simulate(model, q0, **opts)
    if isinstance(prop, Monotone):
        return prop.robustness(tr, model), tr
    return prop.robustness(tr), tr


# -- fixed-step sensitivities ------------------------------------------------------------------------------

def _sym(model: NavModel, name: str) -> ca.Function:
    sym = getattr(model, "symbolic", None) or {}
    return sym.get(name) or model.functions[name]


def fixed_step_robustness(model: NavModel, prop: Property, n_steps: int = 400) -> ca.Function:
    """f(q0, k) -> (rho, d rho / d q0, d rho / d k) of a fixed-step RK4 run of ``n_steps`` steps on [0, T].

    The robustness of the discretised run is evaluated at every step (the time-quantified terms
    as a running min / max carried through ``mapaccum``); its derivatives are exact derivatives of
    that number (reverse-mode AD through the scheme).  ``q0`` is flat (N n,); ``k`` a scalar.
    NaN where the scheme reaches an exact contact (u undefined for k > 1).

    Example
    -------
    >>> import navsym
    >>> m = navsym.build_model(navsym.load_scenario("triangle_k1.2"))
    >>> f = fixed_step_robustness(m, make_property("collision"))
    >>> rho, g, dk = f(m.scenario.positions.ravel(), 1.2)
    >>> g.shape == (m.scenario.positions.size, 1)   # casadi DM column: d rho / d q0
    True
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ParameterError(f"n_steps must be a positive integer, got {n_steps!r}")
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    nx = N * n
    u = _sym(model, "u")
    h = float(prop.t_final) / n_steps
    q = ca.SX.sym("q", nx)
    p = ca.SX.sym("p", 2)
    k1 = u(q, p)
    k2 = u(q + 0.5 * h * k1, p)
    k3 = u(q + 0.5 * h * k2, p)
    k4 = u(q + h * k3, p)
    q_next = q + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    Q = ca.reshape(q, n, N).T  # rows = agents (q is row-major (N, n))

    def dmin(Qm) -> ca.SX:
        terms = [ca.norm_2(Qm[i, :] - Qm[j, :]) for i in range(N) for j in range(i + 1, N)]
        terms += [ca.norm_2(Qm[i, :] - ca.DM(o).T) for i in range(N) for o in sc.obstacles]
        return ca.mmin(ca.vertcat(*terms)) if terms else ca.SX(1e300)

    def bmin(Qm) -> ca.SX:
        return ca.mmin(ca.vertcat(*[sc.R - ca.norm_2(Qm[i, :]) for i in range(N)]))

    def at(expr_of_Q):
        return ca.Function("g", [q], [expr_of_Q(Q)])

    if isinstance(prop, Convergence):
        step = ca.Function("step", [ca.vertcat(q), p], [q_next])
        final = lambda xq: _max_edge_error(sc, xq, N, n)  # noqa: E731
    else:
        a = ca.SX.sym("a", 2)
        if isinstance(prop, Collision):
            g = at(dmin)
            new = ca.vertcat(ca.fmin(a[0], g(q_next)), 0)
        elif isinstance(prop, Workspace):
            g = at(bmin)
            new = ca.vertcat(ca.fmin(a[0], g(q_next)), 0)
        elif isinstance(prop, Monotone):
            phi = _sym(model, "phi")
            ph = phi(q_next, p)
            m_new = ca.fmin(a[0], ph)
            new = ca.vertcat(m_new, ca.fmax(a[1], ph - m_new))
        else:  # pragma: no cover
            raise ParameterError(f"no fixed-step robustness for {prop.name}")
        acc = a
        step = ca.Function("step", [ca.vertcat(q, acc), p], [ca.vertcat(q_next, new)])
    run = step.mapaccum("run", n_steps)
    q0 = ca.MX.sym("q0", nx)
    kk = ca.MX.sym("k")
    pm = ca.vertcat(kk, sc.K)
    if isinstance(prop, Convergence):
        X = run(q0, pm)
        rho = prop.formation_tol - final(X[:, -1])
    else:
        if isinstance(prop, Monotone):
            ph0 = _sym(model, "phi")(q0, pm)
            x0 = ca.vertcat(q0, ph0, 0)
        elif isinstance(prop, Collision):
            x0 = ca.vertcat(q0, ca.Function("g0", [q], [dmin(Q)])(q0), 0)
        else:
            x0 = ca.vertcat(q0, ca.Function("g0", [q], [bmin(Q)])(q0), 0)
        X = run(x0, pm)
        xf = X[:, -1]
        if isinstance(prop, Monotone):
            rise = xf[nx + 1]
            tol = 0.0 if prop.tol is None else prop.tol
            rho = tol - rise
        else:
            rho = xf[nx] - prop.contact_tol
    grad_q, grad_k = ca.gradient(rho, q0), ca.gradient(rho, kk)
    return ca.Function("fixed_step_robustness", [q0, kk], [rho, grad_q, grad_k], ["q0", "k"],
                       ["rho", "grad_q0", "grad_k"])


def _max_edge_error(sc, xq, N: int, n: int):
    terms = [ca.norm_2(xq[i * n:(i + 1) * n] - xq[j * n:(j + 1) * n] - ca.DM(c)) for i, j, c in sc.edges]
    return ca.mmax(ca.vertcat(*terms)) if terms else ca.MX(0)
