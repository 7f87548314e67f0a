"""Sampling + IPOPT extremes of one scalar SX expression over a region (shared by the checks)."""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from navsym.check import IPOPT_OPTIONS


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
    order = np.argsort(sign * np.where(np.isfinite(vals), vals, -sign * np.inf))
    best_j = int(order[0])
    best, arg = float(vals[best_j]), samples[best_j].copy()
    sampled = best
    solver = ca.nlpsol("extreme", "ipopt", {"x": x, "f": sign * expr, "g": g},
                       {"print_time": False, "show_eval_warnings": False, "calc_lam_p": False, "calc_lam_x": False,
                 "ipopt": dict(IPOPT_OPTIONS)})
    n_ipopt = 0
    for j in _spread(order, samples, n_starts):
        r = solver(x0=samples[j], lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx)
        xo = np.array(r["x"], dtype=float).ravel()
        if not inside(xo):
            continue
        v = float(f(xo))
        n_ipopt += 1
        if np.isfinite(v) and sign * v < sign * best:
            best, arg = v, xo
    return best, arg, {"sampled": sampled, "samples": len(samples), "ipopt_runs": n_ipopt}


def _spread(order: np.ndarray, pts: np.ndarray, n: int) -> Sequence[int]:
    out: list[int] = []
    for j in order:
        if all(np.linalg.norm(pts[j] - pts[i]) > 1e-3 for i in out):
            out.append(int(j))
            if len(out) == n:
                break
    return out
