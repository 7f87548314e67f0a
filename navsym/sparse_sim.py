"""Closed-loop simulation on a :class:`~navsym.sparse.SparseModel` (large formations).

:func:`navsym.simulate` dispatches here for a sparse model; the arguments and the
:class:`~navsym.trajectory.Trajectory` it returns are the same, computed differently:

* the integrators are written in numpy around ``model.u`` (neighbour search + per-agent
  kernel per evaluation): Dormand-Prince 5(4) with scipy's error norm and FSAL, or classical
  RK4 with exactly ``round(t_final / dt)`` steps;
* stop events are checked after every accepted step on *straight chords* between the step's
  end points: for every agent pair closer than d at either end (no other pair can come within
  contact_tol, because no agent moves more than ``max_displacement`` = d/4 in one adaptive
  step), the minimum distance along the linear relative motion; likewise agent-obstacle, and
  the boundary at the ends (the norm is convex along a chord).  This is evidence about the
  path, weaker than the dense simulator's certified bound on the integrator's own interpolant;
  the Trajectory's ``info["events"]`` says ``"chord"``;
* ``tr.dense`` holds the integrator's continuous solution as :func:`navsym.simulate` does (the
  Dormand-Prince quartic of each accepted step, or the cubic Hermite of RK4), so the robustness of
  :mod:`navsym.properties` is computed along the whole run;
* ``pair_distances`` covers only the pairs that were closer than d at some recorded state
  (``pairs`` lists them); every other pair stayed at least d apart at every recorded state.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import cKDTree

from .errors import ParameterError
from .trajectory import Trajectory

__all__ = ["simulate_sparse"]

from .simulate import _A, _DEG, _E, _P, _hermite  # the one Dormand-Prince 5(4) tableau and its dense output


def _segment_min(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """min over s in [0, 1] of ||r0 + s (r1 - r0)|| for rows of r0, r1 (P, n)."""
    dr = r1 - r0
    a = np.einsum("ij,ij->i", dr, dr)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(a > 0, np.clip(-np.einsum("ij,ij->i", r0, dr) / np.where(a > 0, a, 1.0), 0.0, 1.0), 0.0)
    p = r0 + s[:, None] * dr
    return np.sqrt(np.einsum("ij,ij->i", p, p))


class _Events:
    def __init__(self, model, contact_tol: float):
        self.m = model
        sc = model.scenario
        self.sc = sc
        self.tol = contact_tol
        self.d = sc.d
        self.obs = np.asarray(sc.obstacles, dtype=float)
        self.otree = cKDTree(self.obs) if len(self.obs) else None
        self.pairs_seen: set[tuple[int, int]] = set()

    def near(self, Q: np.ndarray):
        tree = cKDTree(Q)
        pairs = tree.query_pairs(self.d, output_type="ndarray")
        if self.otree is not None:
            sdm = tree.sparse_distance_matrix(self.otree, self.d, output_type="ndarray")
            obs = np.c_[sdm["i"], sdm["j"]].astype(np.intp)
        else:
            obs = np.zeros((0, 2), dtype=np.intp)
        return pairs, obs

    def record(self, pairs: np.ndarray) -> None:
        self.pairs_seen.update(map(tuple, pairs.tolist()))

    def check(self, Q0: np.ndarray, Q1: np.ndarray, near0, near1) -> dict | None:
        """The first event along the chord Q0 -> Q1, or None."""
        sc, tol = self.sc, self.tol
        names = sc.agent_names
        pairs = np.unique(np.vstack([near0[0], near1[0]]), axis=0) if len(near0[0]) + len(near1[0]) else \
            np.zeros((0, 2), dtype=np.intp)
        best = None
        if len(pairs):
            dmin = _segment_min(Q0[pairs[:, 0]] - Q0[pairs[:, 1]], Q1[pairs[:, 0]] - Q1[pairs[:, 1]])
            t = int(np.argmin(dmin))
            if dmin[t] < tol:
                a, b = (int(v) for v in pairs[t])
                best = {"kind": "agent-agent", "agents": [a, b], "obstacle": None, "obstacle_name": None,
                        "distance": float(dmin[t]), "label": f"agents {names[a]} and {names[b]}"}
        ob = np.unique(np.vstack([near0[1], near1[1]]), axis=0) if len(near0[1]) + len(near1[1]) else \
            np.zeros((0, 2), dtype=np.intp)
        if best is None and len(ob):
            p = self.obs[ob[:, 1]]
            dmin = _segment_min(Q0[ob[:, 0]] - p, Q1[ob[:, 0]] - p)
            t = int(np.argmin(dmin))
            if dmin[t] < tol:
                a, o = int(ob[t, 0]), int(ob[t, 1])
                nm = sc.obstacle_names[o]
                best = {"kind": "agent-obstacle", "agents": [a], "obstacle": o, "obstacle_name": nm,
                        "distance": float(dmin[t]), "label": f"agent {names[a]} and obstacle {nm}"}
        if best is None:
            rb = sc.R - np.linalg.norm(Q1, axis=1)
            a = int(np.argmin(rb))
            if rb[a] < tol:
                best = {"kind": "agent-boundary", "agents": [a], "obstacle": None, "obstacle_name": None,
                        "distance": float(rb[a]), "label": f"agent {names[a]} and the workspace boundary"}
        if best is not None:
            best["u_undefined"] = False
        return best


def _converged(sc, EI, EJ, EC, Q: np.ndarray, U: np.ndarray, formation_tol: float, speed_tol: float) -> bool:
    if len(EI):
        e = Q[EI] - Q[EJ] - EC
        if np.max(np.einsum("ij,ij->i", e, e)) >= formation_tol ** 2:
            return False
    return float(np.max(np.einsum("ij,ij->i", U, U))) < speed_tol ** 2


def simulate_sparse(model, q_start: np.ndarray, t_final: float, *, method: str, dt: float | None,
                    n_rk4: int | None, rtol: float, atol: float, stop_when_converged: bool,
                    contact_tol: float, formation_tol: float, speed_tol: float, max_step: float | None,
                    max_displacement: float | None, max_steps: int, progress) -> Trajectory:
    """Run the closed loop of a SparseModel (arguments checked by :func:`navsym.simulate`)."""
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    Q0 = np.array(sc.positions if q_start is None else q_start, dtype=float)
    if Q0.shape not in ((N, n), (N * n,)):
        raise ParameterError(f"q0 must have shape ({N}, {n}), got {Q0.shape}")
    if not np.all(np.isfinite(Q0)):
        raise ParameterError("q0 contains non-finite numbers")
    Q0 = Q0.reshape(N, n)
    ev = _Events(model, contact_tol)
    near = ev.near(Q0)
    first = ev.check(Q0, Q0, near, near)
    if first is not None:
        raise ParameterError(f"q0 is already within the contact tolerance: {first['label']} at distance "
                             f"{first['distance']:.3g} < contact_tol = {contact_tol:g}")
    EI, EJ, EC = model._EI, model._EJ, model._EC
    cap = sc.d / 4 if max_displacement is None else float(max_displacement)
    max_step = float(t_final) if max_step is None else float(max_step)
    u = model.u
    t0_wall = time.perf_counter()
    last_progress = t0_wall
    times, states = [0.0], [Q0.copy()]
    dense: list[np.ndarray] = []  # per accepted step: q(theta) = sum_j C[j] theta^j (as navsym.simulate)
    ev.record(near[0])
    reason, contact, message = "time_limit", None, ""
    n_steps = n_rej = 0
    k1 = u(Q0)
    n_evals = 1
    t = 0.0
    Q = Q0
    if stop_when_converged and _converged(sc, EI, EJ, EC, Q, k1, formation_tol, speed_tol):
        reason = "converged"
    elif method == "rk4":
        h = float(dt)
        for step in range(n_rk4):
            a = k1
            b = u(Q + 0.5 * h * a)
            c = u(Q + 0.5 * h * b)
            dd = u(Q + h * c)
            Qn = Q + h / 6 * (a + 2 * b + 2 * c + dd)
            k1n = u(Qn)
            n_evals += 4
            near_n = ev.near(Qn)
            hit = ev.check(Q, Qn, near, near_n)
            if hit is not None:
                reason, contact = ("left_workspace" if hit["kind"] == "agent-boundary" else "contact"), hit
                break
            t = (step + 1) * h
            dense.append(_hermite(Q.ravel(), k1.ravel(), Qn.ravel(), k1n.ravel(), h))
            Q, k1, near = Qn, k1n, near_n
            n_steps += 1
            times.append(t)
            states.append(Q.copy())
            ev.record(near[0])
            if stop_when_converged and _converged(sc, EI, EJ, EC, Q, k1, formation_tol, speed_tol):
                reason = "converged"
                break
            if progress is not None and time.perf_counter() - last_progress > 0.05:
                progress(t, t_final)
                last_progress = time.perf_counter()
    else:
        scale0 = atol + rtol * np.abs(Q)
        d0 = math.sqrt(np.mean((Q / scale0) ** 2))
        d1 = math.sqrt(np.mean((k1 / scale0) ** 2))
        h = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h = min(h, max_step)
        attempts = 0
        while t < t_final:
            attempts += 1
            if attempts > max_steps:
                reason, message = "integration_failed", f"max_steps = {max_steps} attempted steps reached"
                break
            speed = math.sqrt(float(np.max(np.einsum("ij,ij->i", k1, k1))))
            h = min(h, t_final - t, max_step, cap / speed if speed > 0 else max_step)
            if h < 1e-14 * max(1.0, t):
                reason, message = "integration_failed", f"step size underflow at t = {t:.6g}"
                break
            ks = [k1]
            for row in _A[:-1]:
                ks.append(u(Q + h * sum(a * kk for a, kk in zip(row, ks) if a)))
            Qn = Q + h * sum(b * kk for b, kk in zip(_A[-1], ks) if b)
            k7 = u(Qn)
            ks.append(k7)
            n_evals += 6
            err = h * sum(e * kk for e, kk in zip(_E, ks) if e)
            scale = atol + rtol * np.maximum(np.abs(Q), np.abs(Qn))
            en = math.sqrt(float(np.mean((err / scale) ** 2)))
            if not math.isfinite(en) or en > 1.0:
                n_rej += 1
                h *= max(0.2, 0.9 * en ** -0.2) if math.isfinite(en) else 0.2
                continue
            near_n = ev.near(Qn)
            hit = ev.check(Q, Qn, near, near_n)
            if hit is not None:
                reason, contact = ("left_workspace" if hit["kind"] == "agent-boundary" else "contact"), hit
                break
            t += h
            C = np.empty((_DEG + 1, N * n))
            C[0] = Q.ravel()
            for j in range(_DEG):
                C[j + 1] = h * sum(_P[s][j] * ks[s] for s in range(7) if _P[s][j] != 0.0).ravel()
            dense.append(C)
            Q, k1, near = Qn, k7, near_n
            n_steps += 1
            times.append(t)
            states.append(Q.copy())
            ev.record(near[0])
            h *= min(10.0, 0.9 * en ** -0.2) if en > 0 else 10.0
            if stop_when_converged and _converged(sc, EI, EJ, EC, Q, k1, formation_tol, speed_tol):
                reason = "converged"
                break
            if progress is not None and time.perf_counter() - last_progress > 0.05:
                progress(t, t_final)
                last_progress = time.perf_counter()
    wall = time.perf_counter() - t0_wall
    info = dict(method=method, rtol=rtol, atol=atol, dt=dt, t_final=float(t_final),
                stop_when_converged=bool(stop_when_converged), contact_tol=contact_tol,
                formation_tol=formation_tol, speed_tol=speed_tol, n_steps=n_steps, n_rejected=n_rej,
                n_u_evals=n_evals, wall_seconds=wall, backend=model.backend, message=message,
                model="sparse", events="chord")
    tr = _trajectory(model, np.array(times), np.array(states), reason, contact, info, ev)
    # The integrator's continuous solution (Dormand-Prince dense output, or RK4's cubic Hermite), the
    # layout of navsym.simulate's: step s covers [times[s], times[s + 1]], flat positions.
    tr.dense = np.array(dense).reshape(len(dense), _DEG + 1, N * n)
    return tr


def _trajectory(model, times, X, reason, contact, info, ev: _Events) -> Trajectory:
    sc = model.scenario
    T, N, n = X.shape
    phi, gam, beta, S = (np.zeros(T) for _ in range(4))
    phi_i, speeds = np.zeros((T, N)), np.zeros((T, N))
    for t in range(T):
        q = X[t]
        try:
            phi[t], gam[t], beta[t], S[t] = model.phi(q), model.gamma_d(q), model.beta(q), model.S(q)
        except ArithmeticError:
            phi[t] = gam[t] = beta[t] = S[t] = np.nan
        phi_i[t] = model.call("phi_i", q)
        U = model.u(q)
        speeds[t] = np.sqrt(np.einsum("ij,ij->i", U, U))
    EI, EJ, EC = model._EI, model._EJ, model._EC
    edge_errors = np.linalg.norm(X[:, EI] - X[:, EJ] - EC, axis=2) if len(EI) else np.zeros((T, 0))
    pairs = np.array(sorted(ev.pairs_seen), dtype=int).reshape(-1, 2)
    pair_d = np.linalg.norm(X[:, pairs[:, 0]] - X[:, pairs[:, 1]], axis=2) if len(pairs) else np.zeros((T, 0))
    obs = np.asarray(sc.obstacles)
    obs_d = np.linalg.norm(X[:, :, None, :] - obs[None, None], axis=3) if len(obs) else np.zeros((T, N, 0))
    arrays = dict(times=times, positions=X, phi=phi, gamma_d=gam, beta=beta, S=S, phi_i=phi_i, speeds=speeds,
                  edge_errors=edge_errors, pairs=pairs, pair_distances=pair_d, obstacle_distances=obs_d,
                  boundary_distances=sc.R - np.linalg.norm(X, axis=2))
    return Trajectory(sc, arrays, reason, contact, info)
