"""Sampling + IPOPT extremes of one scalar SX expression over a region (shared by the checks)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from navsym.check import distinct_indices, inner_bounds, ipopt_solver


def extreme(
    x: ca.SX,
    expr: ca.SX,
    samples: np.ndarray,
    g: ca.SX,
    lbg: np.ndarray,
    ubg: np.ndarray,
    lbx: np.ndarray,
    ubx: np.ndarray,
    inside,
    maximise: bool,
    n_starts: int = 6,
) -> tuple[float, np.ndarray, dict]:
    """The extreme of ``expr(x)`` over samples (rows of x), refined by IPOPT from the best ones.

    ``inside(x) -> bool`` decides whether an IPOPT end point lies in the region; end points
    outside are discarded.  Returns (value, x at the extreme, details).
    """
    f = ca.Function("f", [x], [expr])
    vals = np.array(f.map(len(samples))(samples.T)).ravel()
    sign = -1.0 if maximise else 1.0
    finite = np.isfinite(vals)
    if not finite.any():
        raise ValueError("the quantity is undefined at every sample")
    # Undefined samples (exact contact) sort last: they are neither extremes nor IPOPT starts.
    order = np.argsort(np.where(finite, sign * vals, np.inf))
    order = order[: int(finite.sum())]
    best_j = int(order[0])
    best, arg = float(vals[best_j]), samples[best_j].copy()
    sampled = best
    solver = ipopt_solver("extreme", {"x": x, "f": sign * expr, "g": g})
    lbg_in, ubg_in = inner_bounds(lbg, ubg)  # converged end points then lie in the region itself
    n_ipopt = 0
    for j in distinct_indices(order, samples, n_starts):
        r = solver(x0=samples[j], lbg=lbg_in, ubg=ubg_in, lbx=lbx, ubx=ubx)
        xo = np.array(r["x"], dtype=float).ravel()
        if not inside(xo):
            continue
        v = float(f(xo))
        n_ipopt += 1
        if np.isfinite(v) and sign * v < sign * best:
            best, arg = v, xo
    return best, arg, {"sampled": sampled, "samples": len(samples), "undefined_samples": int((~finite).sum()),
                       "ipopt_runs": n_ipopt}

