"""Honest contact: a run counts as a contact only when a tight re-integration confirms it.

The simulator stops a run when a distance (agent-agent, agent-obstacle or agent-boundary)
comes below its ``contact_tol`` (1e-3 by default).  That is a numerical stop, not a collision:
a run can pass within 1e-3 and then converge.  :func:`confirm` decides what happened
(docs/maths.md, "Confirming a contact"):

1. the run is integrated again from the same start with tight tolerances (``rtol`` 1e-10,
   ``atol`` 1e-13) and a contact tolerance ``confirm_tol`` (1e-9 R) far below the nominal one;
2. the closest approach of every distance is localised on that run's dense output: each step's
   interpolant is a polynomial in the step fraction, sampled, and the best candidates are
   minimised exactly by the real roots in [0, 1] of the derivative of the squared distance
   (root finding on the distance's derivative);
3. the same is done at 100 times looser tolerances; the difference of the two minima is the
   error estimate (the looser run's error dominates it, so it over-estimates the tight run's);
4. verdict ``contact`` when the tight run stops below ``confirm_tol`` and the looser run comes
   within 1e-3 ``nominal_tol`` as well (the distance reaches 0 within the integration error: a
   collision, the event the paper excludes), otherwise
   ``near miss`` with the true minimum distance, its time and error estimate, and how the tight
   run ended (e.g. converged).

Everything here is **evidence** (integration error is estimated, not bounded rigorously).

Example
-------
>>> import navsym
>>> from navsym.contact import confirm
>>> m = navsym.build_model(navsym.load_scenario("triangle_k1.2"))
>>> c = confirm(m, m.scenario.positions, t_final=20.0)       # doctest: +SKIP
>>> c.verdict                                                # doctest: +SKIP
'clear'
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .errors import ParameterError
from .simulate import DEFAULT_CONTACT_TOL, simulate
from .trajectory import Trajectory

__all__ = ["ContactCheck", "closest_approach", "confirm", "TIGHT_RTOL", "TIGHT_ATOL", "CONFIRM_TOL_REL"]

TIGHT_RTOL = 1e-10
TIGHT_ATOL = 1e-13
CONFIRM_TOL_REL = 1e-9
"""The confirming run's contact tolerance, relative to R."""
_PER_STEP = 16
_REFINE = 6


def _terms(sc, X: np.ndarray, kinds: tuple[str, ...]) -> tuple[np.ndarray, list[tuple[str, int, int | None]]]:
    """Distances of X (..., N, n): agent-agent (i < j), agent-obstacle, agent-boundary (R - ||q_i||).

    Returns the values (..., T) and for each term (kind, a, b): the pair (a, b), the agent a and
    obstacle b, or the agent a (boundary).
    """
    N = sc.n_agents
    vals, labels = [], []
    if "agent-agent" in kinds:
        iu, ju = np.triu_indices(N, 1)
        if iu.size:
            vals.append(np.linalg.norm(X[..., iu, :] - X[..., ju, :], axis=-1))
            labels += [("agent-agent", int(a), int(b)) for a, b in zip(iu, ju)]
    if "agent-obstacle" in kinds and sc.n_obstacles:
        od = np.linalg.norm(X[..., :, None, :] - sc.obstacles, axis=-1)
        vals.append(od.reshape(*od.shape[:-2], -1))
        labels += [("agent-obstacle", a, o) for a in range(N) for o in range(sc.n_obstacles)]
    if "agent-boundary" in kinds:
        vals.append(sc.R - np.linalg.norm(X, axis=-1))
        labels += [("agent-boundary", a, None) for a in range(N)]
    return np.concatenate(vals, axis=-1), labels


def _term_vector(sc, C: np.ndarray, label: tuple[str, int, int | None]) -> np.ndarray:
    """Polynomial coefficients (D + 1, n) of the vector whose norm gives the term."""
    N, n = sc.n_agents, sc.dim
    Cq = C.reshape(C.shape[0], N, n)
    kind, a, b = label
    if kind == "agent-agent":
        return Cq[:, a] - Cq[:, b]
    E = Cq[:, a].copy()
    if kind == "agent-obstacle":
        E[0] -= sc.obstacles[b]
    return E


def _extreme(E: np.ndarray, largest: bool) -> tuple[float, float]:
    """(extreme of ||E(theta)|| on [0, 1], its theta): real roots of d/dtheta ||E||^2 and the ends."""
    sq = sum(np.convolve(E[:, d], E[:, d]) for d in range(E.shape[1]))
    der = sq[1:] * np.arange(1, sq.size)
    cand = [0.0, 1.0]
    nz = np.flatnonzero(np.abs(der) > 0)
    if nz.size and nz[-1] > 0:
        r = np.roots(der[:nz[-1] + 1][::-1])
        cand += [float(x.real) for x in r if abs(x.imag) < 1e-7 and 0.0 <= x.real <= 1.0]
    t = np.array(cand)
    vals = np.polyval(sq[::-1], t)
    j = int(np.argmax(vals) if largest else np.argmin(vals))
    return math.sqrt(max(float(vals[j]), 0.0)), float(t[j])


def closest_approach(tr: Trajectory, kinds: tuple[str, ...] = ("agent-agent", "agent-obstacle"),
                     passing: bool = False) -> dict[str, Any]:
    """The smallest distance of the given kinds along the run's continuous solution (dense output).

    Each step is sampled at 17 points; the best sampled (step, term) candidates are minimised
    exactly on their step (roots of the derivative of the squared distance).  With ``passing``
    only local minima in time before the run's end count (a pass, not the final formation
    distance), when there is one.

    Parameters
    ----------
    tr : Trajectory
        The run (its dense output is used when it has one, else the recorded states).
    kinds : tuple of str
        Which distances count: "agent-agent", "agent-obstacle", "agent-boundary".
    passing : bool
        Only local minima in time before the run's end (a pass, not the final distance).

    Returns
    -------
    dict
        ``distance``, ``time``, ``kind``, ``agents``, ``obstacle`` (or None), ``step``, ``theta``.
    """
    sc = tr.scenario
    N, n = sc.n_agents, sc.dim
    dense = getattr(tr, "dense", None)
    if dense is None or dense.shape[0] == 0:
        X = tr.positions.reshape(-1, N, n)
        vals, labels = _terms(sc, X, kinds)
        s, j = np.unravel_index(int(np.argmin(vals)), vals.shape)
        return _entry(sc, float(vals[s, j]), float(tr.times[s]), labels[j], int(s), 0.0)
    th = np.linspace(0.0, 1.0, _PER_STEP + 1)
    V = th[:, None] ** np.arange(dense.shape[1])[None, :]
    X = np.einsum("mj,sjx->smx", V, dense).reshape(dense.shape[0], th.size, N, n)
    vals, labels = _terms(sc, X, kinds)                     # (S, m, T)
    S, m, T = vals.shape
    per = vals.reshape(S, m * T)
    step_best = per.min(axis=1)
    if passing and S > 2:
        series = vals.reshape(S * m, T)
        interior = (series[1:-1] <= series[:-2]) & (series[1:-1] <= series[2:]) & \
            (series[1:-1] < series[-1][None, :] - 1e-12)
        cand = np.where(interior, series[1:-1], np.inf)
        if np.isfinite(cand).any():
            step_best = np.full(S, np.inf)
            rows = np.arange(1, S * m - 1) // m
            np.minimum.at(step_best, rows, cand.min(axis=1))
    order = np.argsort(step_best)[:_REFINE]
    order = order[np.isfinite(step_best[order])]
    h = np.diff(tr.times)[:S]
    best = None
    for s in order:
        # the best terms of this step and of its neighbours (a minimum at a step's end)
        for s2 in {int(s), max(0, int(s) - 1), min(S - 1, int(s) + 1)}:
            terms = np.unique(np.argsort(vals[s2].min(axis=0))[:2])
            for t in terms:
                E = _term_vector(sc, dense[s2], labels[t])
                v, theta = _extreme(E, largest=labels[t][0] == "agent-boundary")
                if labels[t][0] == "agent-boundary":
                    v = sc.R - v
                if best is None or v < best[0]:
                    best = (v, float(tr.times[s2] + theta * h[s2]), labels[t], s2, theta)
    return _entry(sc, *best)


def _entry(sc, v: float, t: float, label, step: int, theta: float) -> dict[str, Any]:
    kind, a, b = label
    agents = [a, b] if kind == "agent-agent" else [a]
    names = sc.agent_names
    if kind == "agent-agent":
        text = f"agents {names[a]} and {names[b]}"
    elif kind == "agent-obstacle":
        text = f"agent {names[a]} and obstacle {sc.obstacle_names[b]}"
    else:
        text = f"agent {names[a]} and the workspace boundary"
    return {"distance": float(v), "time": float(t), "kind": kind, "agents": agents,
            "obstacle": b if kind == "agent-obstacle" else None, "label": text, "step": int(step),
            "theta": float(theta)}


@dataclasses.dataclass
class ContactCheck:
    """The confirmation of one run (see the module docstring).

    Attributes
    ----------
    verdict : {"contact", "near miss", "clear"}
        "contact": the tight run reaches ``confirm_tol``; "near miss": it does not, but its
        closest approach is below the nominal contact tolerance; "clear": above it.
    distance : float
        The true minimum distance (the tight run's, localised on its dense output); for a contact
        an upper bound ``confirm_tol`` (the tight run stops there).
    error : float
        Estimated error of ``distance`` (difference to the run at 100 x looser tolerances).
    """

    verdict: str
    distance: float
    error: float
    time: float
    kind: str
    label: str
    agents: list[int]
    obstacle: int | None
    confirm_tol: float
    nominal_tol: float
    tight_stop: str
    tight_t_end: float
    rtol: float
    atol: float
    trajectory: Trajectory | None = None

    @property
    def confirmed(self) -> bool:
        return self.verdict == "contact"

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "confirmed": self.confirmed, "distance": self.distance,
                "error_estimate": self.error, "time": self.time, "kind": self.kind, "label": self.label,
                "agents": self.agents, "obstacle": self.obstacle, "confirm_tol": self.confirm_tol,
                "nominal_contact_tol": self.nominal_tol, "tight_run_stop": self.tight_stop,
                "tight_run_t_end": self.tight_t_end, "rtol": self.rtol, "atol": self.atol,
                "evidence": "re-integration at tight tolerances (error estimated, not bounded)"}

    def text(self) -> str:
        if self.verdict == "contact":
            return (f"contact confirmed: {self.label} come within {self.confirm_tol:.2g} at t = {self.time:.6g} "
                    f"(tight re-integration, rtol {self.rtol:g})")
        word = "near miss" if self.verdict == "near miss" else "closest approach"
        return (f"{word}: {self.label} at true minimum distance {self.distance:.4g} (error estimate "
                f"{self.error:.1g}) at t = {self.time:.6g}; the tight run then {self.tight_stop}")


def confirm(model, q0: Any, *, t_final: float = 20.0, kinds: tuple[str, ...] = ("agent-agent", "agent-obstacle"),
            nominal_tol: float = DEFAULT_CONTACT_TOL, rtol: float = TIGHT_RTOL, atol: float = TIGHT_ATOL,
            confirm_tol: float | None = None, stop_when_converged: bool = True,
            keep_trajectory: bool = False) -> ContactCheck:
    """Re-integrate the run from ``q0`` tightly and decide contact / near miss (module docstring).

    Parameters
    ----------
    model : NavModel or SparseModel
        The model whose closed loop is integrated.
    q0 : array_like (N, n)
        The start.
    t_final : float
        Integration horizon.
    kinds : tuple of str
        Which distances count: "agent-agent", "agent-obstacle", "agent-boundary".
    nominal_tol : float
        The contact tolerance of the run being confirmed (near miss: below it, not confirmed).
    rtol, atol : float
        Of the tight run (the error estimate uses 100 rtol, 100 atol).
    confirm_tol : float, optional
        Contact tolerance of the tight run (default 1e-9 R).
    stop_when_converged : bool
        End the re-integrations when the run has reached the formation.
    keep_trajectory : bool
        Keep the tight run's Trajectory in the result.

    Raises
    ------
    ParameterError
        For bad tolerances (as :func:`navsym.simulate`).
    """
    sc = model.scenario
    confirm_tol = CONFIRM_TOL_REL * sc.R if confirm_tol is None else float(confirm_tol)
    if not (confirm_tol > 0 and math.isfinite(confirm_tol)):
        raise ParameterError(f"confirm_tol must be a positive number, got {confirm_tol!r}")
    q0 = np.asarray(q0, dtype=float).reshape(sc.n_agents, sc.dim)
    runs = []
    for f in (1.0, 100.0):
        tr = simulate(model, q0, t_final=t_final, rtol=rtol * f, atol=atol * f, contact_tol=confirm_tol,
                      stop_when_converged=stop_when_converged)
        runs.append((tr, closest_approach(tr, kinds)))
    (tr, ca), (_, ca2) = runs
    stopped = tr.contact is not None and tr.contact.get("kind") in kinds
    err = abs(ca["distance"] - ca2["distance"])
    # both runs must agree that the distance collapses (the looser one within 1e-3 nominal_tol)
    stopped = stopped and ca2["distance"] < 1e-3 * nominal_tol
    if stopped:
        verdict, dist = "contact", min(ca["distance"], confirm_tol)
        c = tr.contact
        ca = {**ca, "kind": c["kind"], "agents": list(c["agents"]), "obstacle": c.get("obstacle"),
              "label": c["label"].split(" (")[0], "time": float(tr.t_end)}
    else:
        dist = ca["distance"]
        verdict = "near miss" if dist < nominal_tol else "clear"
    return ContactCheck(verdict=verdict, distance=float(dist), error=float(err), time=ca["time"], kind=ca["kind"],
                        label=ca["label"], agents=ca["agents"], obstacle=ca["obstacle"], confirm_tol=confirm_tol,
                        nominal_tol=float(nominal_tol), tight_stop=tr.stop_reason, tight_t_end=float(tr.t_end),
                        rtol=rtol, atol=atol, trajectory=tr if keep_trajectory else None)
