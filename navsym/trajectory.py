"""Trajectory: a recorded closed-loop run (states, navigation functions along it, distances, stop reason).

Built by :func:`navsym.simulate`; saved as ``.npz`` (arrays) plus JSON metadata, exported to CSV.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .errors import NavsymError, SingularityError
from .model import NavModel
from .scenario import Scenario

__all__ = ["Trajectory", "geometry"]


# -- the result ------------------------------------------------------------------------------------

_ARRAYS = ("times", "positions", "phi", "phi_i", "S", "gamma_d", "beta", "speeds", "edge_errors",
           "pair_distances", "pairs", "obstacle_distances", "boundary_distances")


def _recorder(model: NavModel) -> ca.Function:
    """r(q) = [phi, gamma_d, beta, S, phi_i (N), |u_i| (N)] from the model's functions."""
    f = model.functions
    N, n = model.n_agents, model.dim
    q = ca.MX.sym("q", N * n)
    p = ca.MX.sym("p", 2)
    u = f["u"](q, p)
    speeds = [ca.norm_2(u[i * n:(i + 1) * n]) for i in range(N)]
    out = ca.vertcat(f["phi"](q, p), f["gamma_d"](q, p), f["beta"](q, p), f["S"](q, p),
                     f["phi_i"](q, p), *speeds)
    return ca.Function("record", [q, p], [out])


def geometry(scenario: Scenario, positions: np.ndarray) -> dict[str, np.ndarray]:
    """Distances along a trajectory (numpy, independent of CasADi).

    Parameters
    ----------
    scenario : Scenario
    positions : ndarray, shape (T, N, n)

    Returns
    -------
    dict with ``edge_errors`` (T, E) = ||q_i - q_j - c_ij||, ``pairs`` (P, 2) the agent pairs i < j,
    ``pair_distances`` (T, P), ``obstacle_distances`` (T, N, s) and ``boundary_distances``
    (T, N) = R - ||q_i||.
    """
    X = np.asarray(positions, dtype=float)
    T, N, n = X.shape
    pairs = np.array([(i, j) for i in range(N) for j in range(i + 1, N)], dtype=int).reshape(-1, 2)
    edge_errors = np.stack(
        [np.linalg.norm(X[:, i] - X[:, j] - c, axis=1) for i, j, c in scenario.edges], axis=1
    ) if scenario.edges else np.zeros((T, 0))
    pair_d = np.linalg.norm(X[:, pairs[:, 0]] - X[:, pairs[:, 1]], axis=2) if len(pairs) else np.zeros((T, 0))
    obs = scenario.obstacles
    obs_d = np.linalg.norm(X[:, :, None, :] - obs[None, None, :, :], axis=3) if len(obs) else np.zeros((T, N, 0))
    bnd = scenario.R - np.linalg.norm(X, axis=2)
    return dict(edge_errors=edge_errors, pairs=pairs, pair_distances=pair_d, obstacle_distances=obs_d,
                boundary_distances=bnd)


class Trajectory:
    """A recorded closed-loop run: states, the navigation functions along it, distances, the stop reason.

    Build one with :func:`simulate` or :meth:`load`.  Arrays (T recorded times):

    Attributes
    ----------
    times : ndarray (T,)
    positions : ndarray (T, N, n)
    phi, gamma_d, beta, S : ndarray (T,)
        The centralized phi, gamma_d, beta and S = sum_i P_i (phi' = -K S) at each recorded state.
    phi_i : ndarray (T, N)
        Each agent's local phi_i.
    speeds : ndarray (T, N)
        |u_i| at each recorded state.
    edge_errors : ndarray (T, E)
        ||q_i - q_j - c_ij|| per formation edge (in ``scenario.edges`` order).
    pairs : ndarray (P, 2) of int
        Agent pairs (i < j, 0-based) in the order of ``pair_distances``'s columns.
    pair_distances : ndarray (T, P)
    obstacle_distances : ndarray (T, N, s)
    boundary_distances : ndarray (T, N)
        R - ||q_i||.
    stop_reason : str
        "converged", "contact", "left_workspace", "time_limit" or "integration_failed".
    contact : dict or None
        For contact / left_workspace: ``kind`` ("agent-agent", "agent-obstacle", "agent-boundary"),
        ``agents`` (0-based), ``obstacle`` (0-based index or None), ``obstacle_name`` ("p1".."ps" or
        None), ``distance`` (on the path into the event, below ``contact_tol``) and ``label``
        (e.g. "agents 2 and 3", "agent 4 and obstacle p5").
    scenario : Scenario
        The scenario the run came from (with the k used).
    info : dict
        Integrator settings and statistics (method, rtol, atol, dt, contact_tol, n_steps, ...).
    """

    # the arrays' types, for type checkers (set from _ARRAYS in __init__)
    times: np.ndarray
    positions: np.ndarray
    phi: np.ndarray
    phi_i: np.ndarray
    S: np.ndarray
    gamma_d: np.ndarray
    beta: np.ndarray
    speeds: np.ndarray
    edge_errors: np.ndarray
    pair_distances: np.ndarray
    pairs: np.ndarray
    obstacle_distances: np.ndarray
    boundary_distances: np.ndarray

    def __init__(self, scenario: Scenario, arrays: dict[str, np.ndarray], stop_reason: str,
                 contact: dict | None, info: dict[str, Any]):
        self.scenario = scenario
        for name in _ARRAYS:
            setattr(self, name, np.asarray(arrays[name]))
        self.stop_reason = stop_reason
        self.contact = contact
        self.info = dict(info)

    @classmethod
    def from_run(cls, model: NavModel, times: np.ndarray, positions: np.ndarray, stop_reason: str,
                 contact: dict | None, info: dict[str, Any],
                 recorder: ca.Function | None = None) -> Trajectory:
        """Evaluate phi, phi_i, S, ... with the model at every recorded state and wrap the run."""
        T = len(times)
        N = model.n_agents
        rec = (recorder or _recorder(model)).map(T)
        vals = np.asarray(rec(ca.DM(positions.reshape(T, -1).T), ca.DM(model.params))).T
        # A non-finite record is a contact (kept as NaN) or an over/underflow, which the model's
        # numpy methods raise as NumericalRangeError naming the quantity (issue 14).
        for t in np.flatnonzero(~np.isfinite(vals).all(axis=1))[:1]:
            for name in ("phi", "gamma_d", "beta", "S", "phi_i", "u"):
                try:
                    model.call(name, np.asarray(positions[t], dtype=float))
                except SingularityError:
                    break
        arrays = dict(times=np.asarray(times, dtype=float), positions=np.asarray(positions, dtype=float),
                      phi=vals[:, 0], gamma_d=vals[:, 1], beta=vals[:, 2], S=vals[:, 3],
                      phi_i=vals[:, 4:4 + N], speeds=vals[:, 4 + N:4 + 2 * N])
        arrays.update(geometry(model.scenario, positions))
        return cls(model.scenario, arrays, stop_reason, contact, info)

    def __repr__(self) -> str:
        return (f"Trajectory({self.scenario.name!r}, k={self.scenario.k:g}, T={len(self.times)}, "
                f"t_end={self.t_end:.4g}, stop_reason={self.stop_reason!r})")

    # -- derived summaries ----------------------------------------------------------------------
    @property
    def t_end(self) -> float:
        """The last recorded time."""
        return float(self.times[-1])

    @property
    def final_positions(self) -> np.ndarray:
        """Positions at the last recorded time, shape (N, n)."""
        return self.positions[-1]

    @property
    def contact_tol(self) -> float:
        return float(self.info["contact_tol"])

    def min_pair_distance(self) -> tuple[float, tuple[int, int] | None, float]:
        """(smallest agent-agent distance, its pair (i, j), its time) over the run."""
        if self.pair_distances.size == 0:
            return math.inf, None, math.nan
        k, p = np.unravel_index(np.argmin(self.pair_distances), self.pair_distances.shape)
        return float(self.pair_distances[k, p]), tuple(int(x) for x in self.pairs[p]), float(self.times[k])

    def min_obstacle_distance(self) -> tuple[float, tuple[int, int] | None, float]:
        """(smallest agent-obstacle distance, (agent, obstacle), its time) over the run."""
        if self.obstacle_distances.size == 0:
            return math.inf, None, math.nan
        k, i, t = np.unravel_index(np.argmin(self.obstacle_distances), self.obstacle_distances.shape)
        return float(self.obstacle_distances[k, i, t]), (int(i), int(t)), float(self.times[k])

    def min_boundary_distance(self) -> float:
        """Smallest R - ||q_i|| over the run."""
        return float(self.boundary_distances.min())

    def converged_time(self) -> float | None:
        """First recorded time with every edge error < formation_tol and every speed < speed_tol."""
        ok = np.all(self.edge_errors < self.info["formation_tol"], axis=1) & np.all(
            self.speeds < self.info["speed_tol"], axis=1)
        idx = np.flatnonzero(ok)
        return float(self.times[idx[0]]) if idx.size else None

    def phi_increases(self, tol: float | None = None) -> list[dict[str, float]]:
        """Episodes where the recorded phi increased, each {t_start, t_end, increase}.

        Parameters
        ----------
        tol : float, optional
            Increases between consecutive samples up to ``tol`` are round-off and ignored
            (default 1e-12 max(phi)).
        """
        phi = self.phi
        if phi.size < 2:
            return []
        tol = 1e-12 * float(np.nanmax(np.abs(phi))) if tol is None else tol
        up = np.diff(phi) > tol
        out = []
        k = 0
        while k < up.size:
            if up[k]:
                start = k
                while k < up.size and up[k]:
                    k += 1
                out.append({"t_start": float(self.times[start]), "t_end": float(self.times[k]),
                            "increase": float(phi[k] - phi[start])})
            k += 1
        return out

    @property
    def phi_monotone(self) -> bool:
        """Whether the recorded phi(t) never increased (beyond round-off; see :meth:`phi_increases`)."""
        return not self.phi_increases()

    def S_negative(self) -> dict[str, Any]:
        """Where S < 0 at a recorded state (there phi' = -K S > 0: phi increases instantaneously)."""
        neg = np.flatnonzero(self.S < 0)
        return {"count": int(neg.size), "min_S": float(np.nanmin(self.S)),
                "t_min_S": float(self.times[int(np.nanargmin(self.S))]),
                "times": self.times[neg].tolist()[:50]}

    def summary(self) -> dict[str, Any]:
        """A JSON-able summary: stop reason, time to converge, minimum distances, monotonicity."""
        sc = self.scenario
        names = sc.agent_names
        dmin, pair, tp = self.min_pair_distance()
        omin, opair, to = self.min_obstacle_distance()
        incs = self.phi_increases()
        return {
            "scenario": sc.name, "k": sc.k, "K": sc.K, "d": sc.d, "method": self.info["method"],
            "stop_reason": self.stop_reason, "t_end": self.t_end,
            "contact": self.contact, "message": self.info.get("message", ""),
            "converged_time": self.converged_time(),
            "min_agent_distance": None if pair is None else
            {"distance": dmin, "agents": [names[pair[0]], names[pair[1]]], "t": tp},
            "min_obstacle_distance": None if opair is None else
            {"distance": omin, "agent": names[opair[0]], "obstacle": opair[1],
             "obstacle_name": sc.obstacle_names[opair[1]], "t": to},
            "min_boundary_distance": self.min_boundary_distance(),
            "contact_tol": self.contact_tol,
            "final_max_edge_error": float(self.edge_errors[-1].max()) if self.edge_errors.size else 0.0,
            "phi_start": float(self.phi[0]), "phi_end": float(self.phi[-1]),
            "phi_monotone": not incs, "phi_increases": incs[:20], "n_phi_increases": len(incs),
            "S_negative": self.S_negative(),
            "n_steps": self.info["n_steps"], "n_rejected": self.info["n_rejected"],
            "wall_seconds": self.info["wall_seconds"],
        }

    def summary_text(self) -> str:
        """The summary as a few human-readable lines."""
        s = self.summary()
        lines = [f"scenario {s['scenario']} (k = {s['k']:g}, K = {s['K']:g}, d = {s['d']:g}), "
                 f"method {s['method']}: {len(self.times)} states, {s['n_steps']} steps "
                 f"({s['n_rejected']} rejected) in {1e3 * s['wall_seconds']:.3g} ms",
                 f"stop reason: {s['stop_reason']} at t = {s['t_end']:.6g}"
                 + (f" ({s['contact']['label']}, distance {s['contact']['distance']:.3g})" if s["contact"] else "")]
        if s["message"]:
            lines.append(f"note: {s['message']}")
        ct = s["converged_time"]
        lines.append("time to converge: " + (f"{ct:.6g}" if ct is not None else "not converged")
                     + f" (edge errors < {self.info['formation_tol']:g}, speeds < {self.info['speed_tol']:g});"
                     f" final max edge error {s['final_max_edge_error']:.3g}")
        if s["min_agent_distance"]:
            m = s["min_agent_distance"]
            lines.append(f"min agent-agent distance: {m['distance']:.6g} (agents {m['agents'][0]} and "
                         f"{m['agents'][1]} at t = {m['t']:.4g}); d = {s['d']:g}, contact_tol = {s['contact_tol']:g}")
        if s["min_obstacle_distance"]:
            m = s["min_obstacle_distance"]
            lines.append(f"min agent-obstacle distance: {m['distance']:.6g} (agent {m['agent']} and obstacle "
                         f"{m['obstacle_name']} at t = {m['t']:.4g})")
        lines.append(f"min distance to the workspace boundary: {s['min_boundary_distance']:.6g}")
        if s["phi_monotone"]:
            lines.append(f"phi monotone non-increasing along the run: yes ({s['phi_start']:.6g} -> {s['phi_end']:.3g})")
        else:
            worst = max(s["phi_increases"], key=lambda e: e["increase"])
            lines.append(f"phi monotone non-increasing along the run: NO, {s['n_phi_increases']} increase(s); "
                         f"largest +{worst['increase']:.3g} over t in [{worst['t_start']:.4g}, {worst['t_end']:.4g}]")
        sn = s["S_negative"]
        lines.append(f"S = -phi'/K: min {sn['min_S']:.3g} at t = {sn['t_min_S']:.4g}; S < 0 at {sn['count']} "
                     "recorded state(s)")
        return "\n".join(lines) + "\n"

    # -- persistence ----------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write every array and the metadata (scenario TOML, stop reason, info) to one ``.npz``.

        Returns
        -------
        Path
            The file written (``.npz`` is appended if missing).
        """
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_name(p.name + ".npz")
        meta = {"format": "navsym-trajectory", "version": 1, "scenario_toml": self.scenario.to_toml(),
                "stop_reason": self.stop_reason, "contact": self.contact, "info": self.info}
        np.savez_compressed(p, meta=np.array(json.dumps(meta, allow_nan=True)),
                            **{name: getattr(self, name) for name in _ARRAYS})
        return p

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by :meth:`save`.

        Raises
        ------
        NavsymError
            If the file is not a navsym trajectory.
        """
        import os
        import stat

        try:  # read back as untrusted: a regular file only (a FIFO or a device could block)
            if not stat.S_ISREG(os.stat(path).st_mode):
                raise NavsymError(f"{str(path)!r} is not a regular file")
            with np.load(Path(path), allow_pickle=False) as data:
                text = str(data["meta"])
                if len(text) > (64 << 20):
                    raise ValueError("metadata above 64 MiB")
                meta = json.loads(text)
                arrays = {name: data[name] for name in _ARRAYS}
        except NavsymError:
            raise
        except Exception as exc:  # BadZipFile, zlib.error, EOFError, RecursionError, ...: one line
            raise NavsymError(f"{str(path)!r} is not a navsym trajectory file: {type(exc).__name__}: "
                              f"{str(exc)[:200]}") from None
        if not isinstance(meta, dict) or meta.get("format") != "navsym-trajectory":
            raise NavsymError(f"{str(path)!r} is not a navsym trajectory file")
        return cls(Scenario.from_toml(meta["scenario_toml"]), arrays, meta["stop_reason"], meta["contact"],
                   meta["info"])

    def to_csv(self, path: str | Path) -> Path:
        """One row per recorded time: t, positions, phi, gamma_d, beta, S, phi_i, distances.

        Column names use the paper's agent and obstacle names (agents "1".."N", obstacles "p1".."ps"),
        e.g. ``x_1, y_1, phi_1, d_1_2, d_1_p1, edge_1_2``.
        """
        sc = self.scenario
        names = sc.agent_names
        axes = "xyz"[:sc.dim]
        cols: list[tuple[str, np.ndarray]] = [("t", self.times)]
        for i, nm in enumerate(names):
            for a, ax in enumerate(axes):
                cols.append((f"{ax}_{nm}", self.positions[:, i, a]))
        cols += [("phi", self.phi), ("gamma_d", self.gamma_d), ("beta", self.beta), ("S", self.S)]
        cols += [(f"phi_{nm}", self.phi_i[:, i]) for i, nm in enumerate(names)]
        cols += [(f"speed_{nm}", self.speeds[:, i]) for i, nm in enumerate(names)]
        cols += [(f"edge_{names[i]}_{names[j]}", self.edge_errors[:, e]) for e, (i, j, _) in enumerate(sc.edges)]
        cols += [(f"d_{names[i]}_{names[j]}", self.pair_distances[:, p]) for p, (i, j) in enumerate(self.pairs)]
        for i, nm in enumerate(names):
            cols += [(f"d_{nm}_{on}", self.obstacle_distances[:, i, t]) for t, on in enumerate(sc.obstacle_names)]
        cols += [(f"boundary_{nm}", self.boundary_distances[:, i]) for i, nm in enumerate(names)]
        p = Path(path)
        table = np.column_stack([c for _, c in cols])
        np.savetxt(p, table, delimiter=",", header=",".join(n for n, _ in cols), comments="", fmt="%.17g")
        return p

    def plot(self, kind: str = "trajectories", ax=None, **kwargs):
        """Shortcut to :mod:`navsym.plot` (``kind`` in trajectories, distances, phi, S)."""
        from . import plot

        return getattr(plot, f"plot_{kind}")(self, ax=ax, **kwargs)
