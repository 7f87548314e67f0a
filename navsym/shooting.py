"""Near-miss shooting: drive a run's closest approach to an exact contact with AD sensitivities.

Used by the local stage of :mod:`navsym.falsify` (docs/maths.md, "Falsification: near-miss
shooting").  For a run from q0, let t* be its closest approach and e(t*) the vector whose norm is
the closest distance (q_i - q_j for a pair, q_i - p_o for an obstacle; for the boundary the
scalar ||q_i|| - R).  A contact is e = 0.  With the state sensitivity Phi(t) = dq(t)/dq0, from
the variational equation Phi' = J_u(q(t)) Phi along the run (J_u = du/dq, the model's CasADi AD
Jacobian; classical RK4 on the run's own accepted steps, the midpoints from its dense output),

    e(t* + dt; q0 + dq0) ~ e + E dq0 + v dt,     E = d e(t*) / d q0,  v = de/dt (t*),

and the minimum-norm solution of E dq0 + v dt = -e (Gauss-Newton with the time shift free) is
the step.  Near a thin contact set (a symmetric configuration and its neighbourhood) the
closest distance is ~linear in the offset from it, so the iteration converges in a few runs
where a global search needs thousands.
"""

from __future__ import annotations

import numpy as np

from .trajectory import Trajectory

__all__ = ["sensitivity", "newton_step"]


def _jacobians(model, Q: np.ndarray) -> np.ndarray:
    """J_u at the rows of Q (M, N n): (M, N n, N n), one batched CasADi call."""
    f = model.functions["jac_u"]
    M, nx = Q.shape
    out = f.map(M)(Q.T, np.asarray(model.params, dtype=float))   # (nx, nx M): the M blocks side by side
    return np.asarray(out.full() if hasattr(out, "full") else out).reshape(nx, M, nx).transpose(1, 0, 2)


def sensitivity(model, tr: Trajectory, step: int, theta: float) -> np.ndarray:
    """Phi = dq(t)/dq0 at t = times[step] + theta h_step (variational equation, RK4 on the run's steps).

    Returns an (N n, N n) array; NaN entries where J_u is undefined (exact contact).
    """
    times = tr.times
    nx = tr.positions.shape[1] * tr.positions.shape[2] if tr.positions.ndim == 3 else tr.positions.shape[1]
    P = tr.positions.reshape(len(times), nx)
    dense = tr.dense
    hs = np.diff(times)[:step + 1].copy()
    hs[step] *= theta
    # states at each step's start, middle and end (the last step ends at theta)
    starts = P[:step + 1]
    th_mid = np.full(step + 1, 0.5)
    th_mid[step] = 0.5 * theta
    th_end = np.ones(step + 1)
    th_end[step] = theta
    deg = dense.shape[1]
    pw = np.arange(deg)
    mids = np.einsum("sj,sjx->sx", th_mid[:, None] ** pw, dense[:step + 1])
    ends = np.einsum("sj,sjx->sx", th_end[:, None] ** pw, dense[:step + 1])
    # a step's end is the next step's start (the dense output is continuous): one Jacobian for both
    J = _jacobians(model, np.vstack([starts, mids, ends[-1:]]))
    J0, Jm = J[:step + 1], J[step + 1:2 * step + 2]
    J1 = np.concatenate([J0[1:], J[2 * step + 2:]])
    Phi = np.eye(nx)
    for s in range(step + 1):
        h = hs[s]
        K1 = J0[s] @ Phi
        K2 = Jm[s] @ (Phi + 0.5 * h * K1)
        K3 = Jm[s] @ (Phi + 0.5 * h * K2)
        K4 = J1[s] @ (Phi + h * K3)
        Phi = Phi + (h / 6.0) * (K1 + 2 * K2 + 2 * K3 + K4)
    return Phi


def newton_step(model, tr: Trajectory, approach: dict) -> np.ndarray | None:
    """The minimum-norm Gauss-Newton step dq0 (flat, N n) that moves the closest approach to contact.

    ``approach``: :func:`navsym.contact.closest_approach` of ``tr``.  None where the sensitivity
    is undefined.
    """
    sc = tr.scenario
    N, n = sc.n_agents, sc.dim
    s, theta = approach["step"], approach["theta"]
    if tr.dense is None or tr.dense.shape[0] == 0:
        return None
    Phi = sensitivity(model, tr, s, theta)
    if not np.all(np.isfinite(Phi)):
        return None
    deg = tr.dense.shape[1]
    C = tr.dense[s]
    q = (theta ** np.arange(deg)) @ C
    qd = (np.arange(1, deg) * theta ** np.arange(deg - 1)) @ C[1:] / max(np.diff(tr.times)[s], 1e-300)
    Q, V = q.reshape(N, n), qd.reshape(N, n)
    rows = lambda a: Phi[a * n:(a + 1) * n]  # noqa: E731
    kind, ag = approach["kind"], approach["agents"]
    if kind == "agent-agent":
        a, b = ag
        e, v, E = Q[a] - Q[b], V[a] - V[b], rows(a) - rows(b)
    elif kind == "agent-obstacle":
        a = ag[0]
        e, v, E = Q[a] - sc.obstacles[approach["obstacle"]], V[a], rows(a)
    else:  # boundary: the scalar ||q_a|| - R (negative inside) driven to 0
        a = ag[0]
        r = float(np.linalg.norm(Q[a]))
        w = Q[a] / r
        e, v, E = np.array([r - sc.R]), np.array([w @ V[a]]), (w @ rows(a))[None, :]
    A = np.hstack([E, v[:, None]])
    if not np.all(np.isfinite(A)):
        return None
    sol = np.linalg.lstsq(A, -e, rcond=None)[0]
    return sol[:-1]
