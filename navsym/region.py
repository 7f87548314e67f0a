"""Regions of configurations on which a condition is checked.

A :class:`Region` is an explicit set of configurations q (N agents in R^n):

* every agent inside the workspace with clearance ``boundary_clearance`` (default
  ``epsilon``) from the boundary: ``||q_i|| <= R - boundary_clearance``;
* clearance ``epsilon`` between every pair of agents and between every agent
  and every obstacle: ``||q_i - q_j|| >= epsilon``, ``||q_i - p_t|| >= epsilon``;
* optionally a floor ``delta^2`` on every edge label, ``gamma_ij >= delta^2``
  (the premise of Lemma IV.1 for every agent at once);
* optionally a floor on gamma_d, ``gamma_d >= gamma_floor``;
* optionally a floor on the goal gradient of every agent with edges,
  ``||grad_i gamma_di|| >= grad_floor`` (the assumption the corrected bound
  needs where Lemma IV.1 gives none);
* optionally a box ``lo <= q_i <= hi`` (every agent, every coordinate).

The same description yields numpy margins (for samples), CasADi constraints
(for IPOPT) and quasi-random or random samples, so a sampled point and an
optimised point are judged by one definition of the region.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any, Literal

import casadi as ca
import numpy as np

from .errors import ParameterError
from .scenario import Scenario

__all__ = ["Region", "RegionError", "clearance", "default_region", "edge_labels", "goal_gradients",
           "tightest_clearance", "DEFAULT_EPSILON_DIVISOR"]

#: The default clearance is the sensing radius d divided by this.
DEFAULT_EPSILON_DIVISOR = 10

SampleMethod = Literal["sobol", "random"]


class RegionError(ParameterError):
    """A region is malformed or cannot be sampled (a ParameterError: the CLI exits 2)."""


@dataclasses.dataclass(frozen=True)
class Region:
    """An explicit set of configurations (see the module docstring).

    Parameters
    ----------
    epsilon : float
        Minimum clearance between agents, between agents and obstacles, and to
        the workspace boundary (>= 0).
    delta : float or None
        If given, every edge label satisfies gamma_ij >= delta^2.
    gamma_floor : float or None
        If given, gamma_d >= gamma_floor.
    box : (float, float) or None
        If given, every coordinate of every agent lies in [lo, hi].
    grad_floor : float or None
        If given, ||grad_i gamma_di|| >= grad_floor for every agent with edges.
    boundary_clearance : float or None
        If given, every agent satisfies ||q_i|| <= R - boundary_clearance; None keeps
        ||q_i|| <= R - epsilon.  With boundary_clearance >= d the boundary term beta_i0 is
        identically 1 on the region (used by ``navsym certify``).

    Example
    -------
    >>> from navsym import load_scenario
    >>> r = Region(epsilon=0.02, delta=0.05)
    >>> q = r.sample(load_scenario("triangle"), 4, seed=1)
    >>> q.shape, bool(r.contains(load_scenario("triangle"), q).all())
    ((4, 3, 2), True)
    """

    epsilon: float = 0.02
    delta: float | None = None
    gamma_floor: float | None = None
    box: tuple[float, float] | None = None
    grad_floor: float | None = None
    boundary_clearance: float | None = None

    def __post_init__(self) -> None:
        def number(name: str, v: Any, allow_zero: bool) -> float:
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise RegionError(f"region {name} must be a number, got {v!r}")
            v = float(v)
            if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
                raise RegionError(f"region {name} must be finite and {'>=' if allow_zero else '>'} 0, "
                                  f"got {v!r}")
            return v

        object.__setattr__(self, "epsilon", number("epsilon", self.epsilon, True))
        if self.delta is not None:
            object.__setattr__(self, "delta", number("delta", self.delta, False))
        if self.gamma_floor is not None:
            object.__setattr__(self, "gamma_floor", number("gamma_floor", self.gamma_floor, False))
        if self.grad_floor is not None:
            object.__setattr__(self, "grad_floor", number("grad_floor", self.grad_floor, False))
        if self.boundary_clearance is not None:
            object.__setattr__(self, "boundary_clearance",
                               number("boundary_clearance", self.boundary_clearance, True))
        if self.box is not None:
            try:
                lo, hi = (float(x) for x in self.box)
            except (TypeError, ValueError):
                raise RegionError(f"region box must be (lo, hi), got {self.box!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise RegionError(f"region box needs finite lo < hi, got {self.box!r}")
            object.__setattr__(self, "box", (lo, hi))

    @property
    def boundary_margin(self) -> float:
        """The clearance b from the boundary: every agent has ||q_i|| <= R - b."""
        return self.epsilon if self.boundary_clearance is None else self.boundary_clearance

    # -- description ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The region as plain JSON-ready values."""
        return {"epsilon": self.epsilon, "delta": self.delta, "gamma_floor": self.gamma_floor,
                "box": None if self.box is None else list(self.box), "grad_floor": self.grad_floor,
                "boundary_clearance": self.boundary_clearance}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Region:
        """Inverse of :meth:`to_dict`."""
        box = data.get("box")
        return cls(epsilon=data.get("epsilon", 0.02), delta=data.get("delta"),
                   gamma_floor=data.get("gamma_floor"), box=None if box is None else tuple(box),
                   grad_floor=data.get("grad_floor"),
                   boundary_clearance=data.get("boundary_clearance"))

    def describe(self, scenario: Scenario | None = None) -> str:
        """One line stating every constraint of the region."""
        R = "R" if scenario is None else f"{scenario.R:g}"
        e = f"{self.epsilon:g}"
        parts = [f"||q_i|| <= {R} - {self.boundary_margin:g}", f"||q_i - q_j|| >= {e}",
                 f"||q_i - p_t|| >= {e}"]
        if self.delta is not None:
            parts.append(f"every edge label >= delta^2 = {self.delta:g}^2")
        if self.gamma_floor is not None:
            parts.append(f"gamma_d >= {self.gamma_floor:g}")
        if self.grad_floor is not None:
            parts.append(f"||grad_i gamma_di|| >= {self.grad_floor:g} for every agent with edges")
        if self.box is not None:
            parts.append(f"every coordinate in [{self.box[0]:g}, {self.box[1]:g}]")
        return "; ".join(parts)

    def replace(self, **changes: Any) -> Region:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    # -- membership (numpy) -------------------------------------------------------
    def margins(self, scenario: Scenario, q: np.ndarray) -> np.ndarray:
        """Signed margins of every constraint; q of shape (M, N, n) -> (M, C), >= 0 inside.

        Distances (not squares) so that a margin reads as a length, except for
        the label and gamma_d floors, which are in squared units.
        """
        Q = _as_batch(scenario, q)
        M, N, _ = Q.shape
        cols = [(scenario.R - self.boundary_margin) - np.linalg.norm(Q, axis=2)]
        if N > 1:
            iu, ju = np.triu_indices(N, 1)
            cols.append(np.linalg.norm(Q[:, iu] - Q[:, ju], axis=2) - self.epsilon)
        if scenario.n_obstacles:
            diff = Q[:, :, None, :] - scenario.obstacles[None, None, :, :]
            cols.append(np.linalg.norm(diff, axis=3).reshape(M, -1) - self.epsilon)
        labels = edge_labels(scenario, Q)
        if self.delta is not None and labels.shape[1]:
            cols.append(labels - self.delta**2)
        if self.gamma_floor is not None:
            cols.append(labels.sum(axis=1, keepdims=True) - self.gamma_floor)
        if self.grad_floor is not None:
            G = goal_gradients(scenario, Q)
            active = scenario.degrees > 0
            cols.append(np.linalg.norm(G, axis=2)[:, active] - self.grad_floor)
        if self.box is not None:
            flat = Q.reshape(M, -1)
            cols.append(np.minimum(flat - self.box[0], self.box[1] - flat))
        return np.concatenate(cols, axis=1)

    def contains(self, scenario: Scenario, q: np.ndarray, tol: float = 0.0) -> np.ndarray | bool:
        """Whether q lies in the region (within ``tol``); (N, n) -> bool, (M, N, n) -> (M,) bool."""
        shape = np.shape(q)
        single = shape == (scenario.n_agents, scenario.dim) or len(shape) == 1
        inside = (self.margins(scenario, q) >= -tol).all(axis=1)
        return bool(inside[0]) if single else inside

    # -- constraints (CasADi) -----------------------------------------------------
    def constraints(self, scenario: Scenario, x: ca.SX) -> tuple[ca.SX, np.ndarray, np.ndarray]:
        """The region as smooth constraints ``lbg <= g(x) <= ubg`` on the flat q (N*n SX).

        Squared distances keep every constraint differentiable.
        """
        N, n = scenario.n_agents, scenario.dim
        qs = [x[i * n:(i + 1) * n] for i in range(N)]
        g, lb, ub = [], [], []
        inf = np.inf
        for i in range(N):
            g.append(ca.sumsqr(qs[i]))
            lb.append(0.0)
            ub.append((scenario.R - self.boundary_margin) ** 2)
        e2 = self.epsilon**2
        for i in range(N):
            for j in range(i + 1, N):
                g.append(ca.sumsqr(qs[i] - qs[j]))
                lb.append(e2)
                ub.append(inf)
            for p in scenario.obstacles:
                g.append(ca.sumsqr(qs[i] - ca.DM(p)))
                lb.append(e2)
                ub.append(inf)
        labels = [ca.sumsqr(qs[i] - qs[j] - ca.DM(c)) for i, j, c in scenario.edges]
        if self.delta is not None:
            for lab in labels:
                g.append(lab)
                lb.append(self.delta**2)
                ub.append(inf)
        if self.gamma_floor is not None and labels:
            g.append(sum(labels[1:], labels[0]))
            lb.append(self.gamma_floor)
            ub.append(inf)
        if self.grad_floor is not None:
            for i in range(N):
                if scenario.degrees[i] == 0:
                    continue
                gdi = sum((lab for lab, (a, b, _) in zip(labels, scenario.edges) if i in (a, b)), ca.SX(0))
                g.append(ca.sumsqr(ca.gradient(gdi, qs[i])))
                lb.append(self.grad_floor**2)
                ub.append(inf)
        return ca.vertcat(*g), np.array(lb), np.array(ub)

    def variable_bounds(self, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
        """Simple bounds on the flat q: the box if any, else [-R, R]."""
        size = scenario.n_agents * scenario.dim
        lo, hi = self.box if self.box is not None else (-scenario.R, scenario.R)
        return np.full(size, max(lo, -scenario.R)), np.full(size, min(hi, scenario.R))

    # -- sampling -------------------------------------------------------------------
    def sample(
        self,
        scenario: Scenario,
        n_samples: int,
        method: SampleMethod = "sobol",
        seed: int | None = 0,
        max_draws: int = 200,
    ) -> np.ndarray:
        """``n_samples`` configurations of the region, shape (n_samples, N, n).

        Each agent is drawn uniformly in the ball ||q_i|| <= R - b (b the boundary clearance; or in
        the box, when one is set) from a scrambled Sobol sequence or a seeded
        pseudo-random generator; draws that break another constraint are
        rejected.  The same seed gives the same samples.

        Raises
        ------
        RegionError
            If rejection keeps too few draws (the region is empty or tiny).
        """
        if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 1:
            raise RegionError(f"n_samples must be a positive integer, got {n_samples!r}")
        if method not in ("sobol", "random"):
            raise RegionError(f"sampling method must be 'sobol' or 'random', got {method!r}")
        _check_seed(seed)
        if self.boundary_margin >= scenario.R:
            which = "epsilon" if self.boundary_clearance is None else "boundary_clearance"
            raise RegionError(f"{which} = {self.boundary_margin:g} leaves no room in a workspace of "
                              f"R = {scenario.R:g}")
        N, n = scenario.n_agents, scenario.dim
        dims = N * n
        chunk = 1 << max(10, int(math.ceil(math.log2(max(n_samples, 2)))))
        if method == "sobol":
            from scipy.stats import qmc

            engine = qmc.Sobol(d=dims, scramble=True, seed=seed)
            draw = lambda: _quiet(engine.random, chunk)
        else:
            rng = np.random.default_rng(seed)
            draw = lambda: rng.random((chunk, dims))
        kept: list[np.ndarray] = []
        total = drawn = 0
        for _ in range(max_draws):
            Q = self._transform(scenario, draw())
            drawn += len(Q)
            Q = Q[self.contains(scenario, Q)]
            kept.append(Q)
            total += len(Q)
            if total >= n_samples:
                return np.concatenate(kept)[:n_samples]
        raise RegionError(
            f"only {total} of {drawn} draws fell in the region ({self.describe(scenario)}); "
            "relax epsilon, delta or the box"
        )

    def sample_clustered(self, scenario: Scenario, n_samples: int, seed: int | None = 0,
                         max_draws: int = 200) -> np.ndarray:
        """Configurations of the region with all agents close together, shape (n_samples, N, n).

        Each draw picks a centre uniformly in the workspace and a radius log-uniform in
        [epsilon, 3 d] (or [d / 100, 3 d] for epsilon = 0) and places every agent uniformly in
        that ball; draws outside the region are rejected.  Not a uniform sample of the region:
        probes for where proximity terms of several agents interact (start points, not statistics).
        """
        if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 1:
            raise RegionError(f"n_samples must be a positive integer, got {n_samples!r}")
        _check_seed(seed)
        N, n = scenario.n_agents, scenario.dim
        rng = np.random.default_rng(seed)
        lo = max(self.epsilon, scenario.d / 100)
        hi = max(3.0 * scenario.d, 2 * lo)
        kept, total = [], 0
        for _ in range(max_draws):
            m = max(256, 2 * n_samples)
            radius = lo * (hi / lo) ** rng.random(m)
            centre = _ball(rng, m, n, max(scenario.R - self.boundary_margin - radius.min(), 0.0))
            Q = centre[:, None, :] + radius[:, None, None] * _ball(rng, m * N, n, 1.0).reshape(m, N, n)
            Q = Q[self.contains(scenario, Q)]
            kept.append(Q)
            total += len(Q)
            if total >= n_samples:
                return np.concatenate(kept)[:n_samples]
        raise RegionError(f"only {total} clustered draws fell in the region ({self.describe(scenario)})")

    def _transform(self, scenario: Scenario, U: np.ndarray) -> np.ndarray:
        """Map points of the unit cube (M, N*n) to configurations (M, N, n)."""
        N, n = scenario.n_agents, scenario.dim
        U = U.reshape(len(U), N, n)
        if self.box is not None:
            lo, hi = self.variable_bounds(scenario)
            return lo[0] + (hi[0] - lo[0]) * U
        rmax = scenario.R - self.boundary_margin
        if n == 2:
            r = rmax * np.sqrt(U[..., 0])
            t = 2.0 * np.pi * U[..., 1]
            return np.stack([r * np.cos(t), r * np.sin(t)], axis=-1)
        r = rmax * np.cbrt(U[..., 0])
        c = 1.0 - 2.0 * U[..., 1]
        s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
        a = 2.0 * np.pi * U[..., 2]
        return np.stack([r * s * np.cos(a), r * s * np.sin(a), r * c], axis=-1)


def _check_seed(seed: Any) -> None:
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer or None, got {seed!r}")


def _ball(rng: np.random.Generator, m: int, n: int, radius: float) -> np.ndarray:
    """m points uniform in the n-ball of the given radius."""
    u = rng.normal(size=(m, n))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u * (radius * rng.random((m, 1)) ** (1.0 / n))


def default_region(scenario: Scenario, epsilon: float | None = None, delta: float | None = None,
                   **kwargs: Any) -> Region:
    """The default region: clearance epsilon = d / 10 unless given."""
    eps = scenario.d / DEFAULT_EPSILON_DIVISOR if epsilon is None else epsilon
    return Region(epsilon=eps, delta=delta, **kwargs)


def edge_labels(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """Every edge label gamma_ij, q of shape (M, N, n) -> (M, |E|)."""
    Q = _as_batch(scenario, q)
    if not scenario.edges:
        return np.zeros((len(Q), 0))
    i = np.array([e[0] for e in scenario.edges])
    j = np.array([e[1] for e in scenario.edges])
    c = np.array([e[2] for e in scenario.edges])
    return np.sum((Q[:, i] - Q[:, j] - c[None]) ** 2, axis=2)


def goal_gradients(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """grad_i gamma_di for every agent, q of shape (M, N, n) -> (M, N, n) (eq. (13))."""
    Q = _as_batch(scenario, q)
    G = np.zeros_like(Q)
    for i, j, c in scenario.edges:
        e = 2.0 * (Q[:, i] - Q[:, j] - c)  # d/dq_i of ||q_i - q_j - c||^2, and minus it for q_j
        G[:, i] += e
        G[:, j] -= e
    return G


def _as_batch(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    N, n = scenario.n_agents, scenario.dim
    a = np.asarray(q, dtype=float)
    if a.ndim == 1 and a.size == N * n or a.shape == (N, n):
        return a.reshape(1, N, n)
    if a.ndim == 2 and a.shape[1] == N * n:
        return a.reshape(len(a), N, n)
    if a.ndim == 3 and a.shape[1:] == (N, n):
        return a
    raise RegionError(f"configurations must have shape (N, n) = ({N}, {n}) or (M, {N}, {n}), got {a.shape}")


def _quiet(f, m: int) -> np.ndarray:
    with warnings.catch_warnings():  # Sobol balance warnings for non-powers of two
        warnings.simplefilter("ignore")
        return f(m)


def tightest_clearance(scenario: Scenario, q: np.ndarray) -> tuple[float, str]:
    """The smallest clearance of one configuration (N, n) and what attains it, in display names.

    Returns
    -------
    (float, str)
        The clearance (as :func:`clearance`) and e.g. ``"agent 2 and obstacle p1"``,
        ``"agents 1 and 3"`` or ``"agent 1 and the boundary"`` (agents "1".."N",
        obstacles "p1".."ps", the paper's numbering).
    """
    Q = _as_batch(scenario, q)[0]
    names, obs = scenario.agent_names, scenario.obstacle_names
    best = [(scenario.R - float(np.linalg.norm(Q[i])), f"agent {names[i]} and the boundary")
            for i in range(scenario.n_agents)]
    for i in range(scenario.n_agents):
        best += [(float(np.linalg.norm(Q[i] - Q[j])), f"agents {names[i]} and {names[j]}")
                 for j in range(i + 1, scenario.n_agents)]
        best += [(float(np.linalg.norm(Q[i] - p)), f"agent {names[i]} and obstacle {obs[t]}")
                 for t, p in enumerate(scenario.obstacles)]
    return min(best, key=lambda b: b[0])


def clearance(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """The smallest geometric clearance of each configuration, (M, N, n) -> (M,).

    The minimum over agent-agent distances, agent-obstacle distances and
    distances to the boundary (R - ||q_i||).
    """
    Q = _as_batch(scenario, q)
    M, N, _ = Q.shape
    cols = [scenario.R - np.linalg.norm(Q, axis=2)]
    if N > 1:
        iu, ju = np.triu_indices(N, 1)
        cols.append(np.linalg.norm(Q[:, iu] - Q[:, ju], axis=2))
    if scenario.n_obstacles:
        diff = Q[:, :, None, :] - scenario.obstacles[None, None, :, :]
        cols.append(np.linalg.norm(diff, axis=3).reshape(M, -1))
    return np.concatenate(cols, axis=1).min(axis=1)
