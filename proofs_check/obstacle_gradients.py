"""(20)-(21): max ||grad_i beta_i|| and max ||grad_i beta|| <= (s + 1) 8 (1 + d^4) / (3 sqrt(3) d^7)."""

from __future__ import annotations

import casadi as ca

from navsym import bounds
from navsym.model import NavModel
from navsym.region import Region

from ._optimise import extreme


def check(model: NavModel, samples: int = 2048, seed: int = 0, n_starts: int = 6) -> list[dict]:
    """Optimised maxima of ||grad_i beta_i|| (20) and ||grad_i beta|| (21) per agent.

    Region: every agent in the workspace (beta_i and beta are polynomial-rational, smooth
    even at contact, so no clearance is needed).  The bound's (s + 1) counts the boundary
    and the obstacles only; the agent-agent terms b_ij are not counted.
    """
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    region = Region(epsilon=0.0)
    x = ca.SX.sym("q", N * n)
    g, lbg, ubg = region.constraints(sc, x)
    lbx, ubx = region.variable_bounds(sc)
    Q = region.sample(sc, samples, seed=seed).reshape(samples, -1)
    bound = (sc.n_obstacles + 1) * bounds.paper_grad_bound(sc.d)
    beta_i = model.symbolic["beta_i"](x, model.params)
    beta = model.symbolic["beta"](x, model.params)
    out = []
    inside = lambda q: region.contains(sc, q.reshape(N, n), tol=1e-9)
    for eq, label, fun in (("(20)", "beta_i", lambda i: beta_i[i]), ("(21)", "beta", lambda i: beta)):
        for i in range(N):
            expr = ca.norm_2(ca.gradient(fun(i), x[i * n:(i + 1) * n]))
            value, arg, info = extreme(x, expr, Q, g, lbg, ubg, lbx, ubx, inside, maximise=True,
                                       n_starts=n_starts)
            out.append({
                "claim": f"{eq} for agent {sc.agent_names[i]}: ||grad_i {label}|| <= (s + 1) "
                         "8 (1 + d^4) / (3 sqrt(3) d^7)",
                "equation": eq, "kind": "maximum", "agent": sc.agent_names[i],
                "value": value, "bound": bound, "holds": bool(value <= bound),
                "configuration": arg.reshape(N, n).tolist(),
                "region": {**region.to_dict(), "description": region.describe(sc)},
                "details": {**info, "bound_over_value": bound / value if value > 0 else None,
                            "closed_form_single_term_max": bounds.grad_beta_max(sc.d, sc.lam)},
            })
    return out
