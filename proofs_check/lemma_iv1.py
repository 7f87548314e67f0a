"""Lemma IV.1, (14): ||grad_i gamma_di|| >= n_i delta^2 / R where every label of agent i > delta^2."""

from __future__ import annotations

import casadi as ca
import numpy as np

from navsym.model import NavModel
from navsym.region import Region

from ._optimise import extreme


def check(model: NavModel, delta: float, samples: int = 2048, seed: int = 0, n_starts: int = 6) -> list[dict]:
    """The optimised minimum of ||grad_i gamma_di|| against n_i delta^2 / R, per agent with edges.

    The premise region used is every agent in the workspace and every edge label >= delta^2
    (a subset of the lemma's premise, which constrains only agent i's labels): a minimum
    below the bound there is a counterexample to the lemma.
    """
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    region = Region(epsilon=0.0, delta=delta)
    x = ca.SX.sym("q", N * n)
    g, lbg, ubg = region.constraints(sc, x)
    lbx, ubx = region.variable_bounds(sc)
    Q = region.sample(sc, samples, seed=seed).reshape(samples, -1)
    gdi = model.symbolic["gamma_di"](x, model.params)
    out = []
    for i in range(N):
        n_i = int(sc.degrees[i])
        if n_i == 0:
            continue
        grad = ca.gradient(gdi[i], x[i * n:(i + 1) * n])
        # The squared norm is smooth at grad = 0 (the norm is not): minimise it, report its root.
        value2, arg, info = extreme(x, ca.sumsqr(grad), Q, g, lbg, ubg, lbx, ubx,
                                   lambda q: region.contains(sc, q.reshape(N, n), tol=1e-9), maximise=False,
                                   n_starts=n_starts)
        value = float(np.sqrt(max(value2, 0.0)))
        info["sampled"] = float(np.sqrt(max(info["sampled"], 0.0)))
        bound = n_i * delta**2 / sc.R
        out.append({
            "claim": f"Lemma IV.1 for agent {sc.agent_names[i]} (n_i = {n_i}): "
                     "||grad_i gamma_di|| >= n_i delta^2 / R on the premise region",
            "equation": "(14)", "kind": "minimum", "agent": sc.agent_names[i],
            "value": value, "bound": bound, "holds": bool(value >= bound * (1 - 1e-9)),
            "configuration": arg.reshape(N, n).tolist(),
            "region": {**region.to_dict(), "description": region.describe(sc)},
            "details": info,
        })
    return out
