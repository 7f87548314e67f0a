"""Lemma IV.2, (18): max ||grad_i beta_it|| <= 8 (1 + d^4) / (3 sqrt(3) d^7)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from navsym import bounds
from navsym import potentials as pot
from navsym.model import NavModel

from ._optimise import extreme


def check(model: NavModel, samples: int = 2048, seed: int = 0, n_starts: int = 6) -> list[dict]:
    """The optimised maximum of ||grad_i beta_it|| (one proximity term) against (18).

    One agent q_i around a point obstacle at the origin (every beta_it, b_ij and, with
    r = R - ||q_i||, beta_i0 is this function of the distance), q_i in the ball of radius d.
    Also reported: the closed-form true maximum of navsym.bounds.grad_beta_max.
    """
    sc = model.scenario
    n, d = sc.dim, sc.d
    x = ca.SX.sym("qi", n)
    expr = ca.norm_2(ca.gradient(pot.beta_it(x, np.zeros(n), sc), x))
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(samples, n))
    pts = u / np.linalg.norm(u, axis=1, keepdims=True) * (d * rng.random((samples, 1)) ** (1.0 / n))
    g = ca.sumsqr(x)
    value, arg, info = extreme(x, expr, pts, g, np.array([0.0]), np.array([d * d]),
                               np.full(n, -d), np.full(n, d), lambda q: float(q @ q) <= d * d * (1 + 1e-9),
                               maximise=True, n_starts=n_starts)
    bound = bounds.paper_grad_bound(d)
    true_max = bounds.grad_beta_max(d, sc.lam)
    return [{
        "claim": "Lemma IV.2: ||grad_i beta_it|| <= 8 (1 + d^4) / (3 sqrt(3) d^7)",
        "equation": "(18)", "kind": "maximum", "agent": None,
        "value": value, "bound": bound, "holds": bool(value <= bound),
        "configuration": arg.tolist(), "distance": float(np.linalg.norm(arg)),
        "region": {"description": f"one agent within d = {d:g} of a point obstacle"},
        "details": {**info, "closed_form_max": true_max, "bound_over_value": bound / value},
    }]
