"""CasADi SX builders, one per term of docs/maths.md.

Every function here takes SX expressions and plain scenario numbers and returns
an SX expression; nothing is evaluated.  Agent positions are a list of (n, 1)
SX columns ``qs[i]``.

The proximity function (4)/(6) is evaluated in a form that is algebraically
identical to the paper's ``1 - lambda z^2 / (z^2 + 1)`` but free of cancellation
near contact when lambda = (1 + d^4)/d^4:  with w = r^2 / d^2,

    1 - lambda z^2 / (z^2 + 1) = (1 - (lambda - 1) z^2) / (1 + z^2)
                               = w (2 - w) / (1 + z^2)        (lambda default)

so beta_it is exactly 0 only at exact contact (r = 0) and positive otherwise,
instead of suffering round-off to negative values for r below ~1e-8.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from . import proximity as _proximity
from .scenario import Scenario

__all__ = [
    "proximity", "proximity_inside", "edge_label", "gamma_d", "gamma_di", "beta_it", "beta_boundary",
    "b_ij", "beta", "beta_i", "nav", "agent_columns", "local_gradients",
]


def agent_columns(q: ca.SX, n_agents: int, dim: int) -> list[ca.SX]:
    """Split the row-major flat q (N*n) into N columns of length n."""
    return [q[i * dim:(i + 1) * dim] for i in range(n_agents)]


def proximity_inside(r2: ca.SX, d: float, lam: float, lam_is_default: bool) -> ca.SX:
    """1 - lam z^2/(z^2+1) with z = r^2 - d^2, given r2 = r^2 (the r < d branch; navsym.proximity)."""
    return _proximity.inside_value(r2, d, None if lam_is_default else lam)


def proximity(r2: ca.SX, d: float, lam: float, lam_is_default: bool) -> ca.SX:
    """beta(r) of (4)/(6): the inside branch for r < d, else exactly 1."""
    return ca.if_else(r2 < d * d, proximity_inside(r2, d, lam, lam_is_default), 1.0)


def _const(c) -> ca.SX | ca.DM:
    """Numbers become a DM column; symbolic values (e.g. an offset input) pass through."""
    return c if isinstance(c, (ca.SX, ca.MX)) else ca.DM(np.asarray(c, dtype=float))


def edge_label(qi: ca.SX, qj: ca.SX, c) -> ca.SX:
    """gamma_ij = ||q_i - q_j - c_ij||^2 (c numeric or symbolic)."""
    e = qi - qj - _const(c)
    return ca.dot(e, e)


def gamma_d(qs: Sequence[ca.SX], sc: Scenario) -> ca.SX:
    """gamma_d = sum over (i, j) in E of gamma_ij (3)."""
    total = ca.SX(0)
    for i, j, c in sc.edges:
        total += edge_label(qs[i], qs[j], c)
    return total


def gamma_di(qs: Sequence[ca.SX], sc: Scenario, i: int) -> ca.SX:
    """gamma_di = sum over l in N_i of gamma_il, each stored edge at i counted once (8)."""
    total = ca.SX(0)
    for a, b, c in sc.edges:
        if i in (a, b):
            total += edge_label(qs[a], qs[b], c)
    return total


def beta_it(qi: ca.SX, p, sc: Scenario) -> ca.SX:
    """Agent-obstacle proximity (4), r = ||q_i - p_t|| (p numeric or symbolic)."""
    e = qi - _const(p)
    return proximity(ca.dot(e, e), sc.d, sc.lam, sc.lam_is_default)


def beta_boundary(qi: ca.SX, sc: Scenario) -> ca.SX:
    """beta_i0: the same formula with r = R - ||q_i|| (docs/maths.md decision).

    The branch condition is on the signed distance, so an agent beyond the
    boundary is never mistaken for one far from it; on or beyond the boundary
    (r <= 0) beta_i0 = 0, a contact, instead of the formula's mirror image
    (which would grow again outside and push the agent further out).

    Contact with the boundary (r = 0 exactly) is a singularity exactly like contact between
    agents: there the zero is written as ``inside * (r > 0)``, a product, not as an ``if_else``
    branch.  An ``if_else`` would mask the adjoint of beta^(1/k) (inf at beta = 0 for k > 1)
    with an exact zero, and grad phi and u would come out finite at ||q_i|| = R; the product
    keeps the 0 * inf = NaN that the numpy methods turn into SingularityError (for k <= 1 the
    gradient stays finite, as at agent contact).  Strictly beyond the boundary beta_i0 is 0 on
    an open set, so beta^(1/k) is constant there and its gradient is truly 0: that branch stays
    an ``if_else`` (finite gradients, as before).
    """
    r = sc.R - ca.sqrt(ca.dot(qi, qi))
    inside = proximity_inside(r * r, sc.d, sc.lam, sc.lam_is_default)
    return ca.if_else(r < sc.d, ca.if_else(r < 0, 0.0, inside * (r > 0)), 1.0)


def b_ij(qi: ca.SX, qj: ca.SX, sc: Scenario) -> ca.SX:
    """Agent-agent proximity (6), r = ||q_i - q_j||."""
    e = qi - qj
    return proximity(ca.dot(e, e), sc.d, sc.lam, sc.lam_is_default)


def _agent_env(qs: Sequence[ca.SX], sc: Scenario, i: int) -> ca.SX:
    """prod over t = 0..s of beta_it for agent i (boundary and obstacles)."""
    out = beta_boundary(qs[i], sc)
    for p in sc.obstacles:
        out *= beta_it(qs[i], p, sc)
    return out


def beta(qs: Sequence[ca.SX], sc: Scenario) -> ca.SX:
    """Centralized obstacle function: prod_{i, t=0..s} beta_it * prod_{i<j} b_ij (docs/maths.md)."""
    out = ca.SX(1)
    for i in range(sc.n_agents):
        out *= _agent_env(qs, sc, i)
    for i in range(sc.n_agents):
        for j in range(i + 1, sc.n_agents):
            out *= b_ij(qs[i], qs[j], sc)
    return out


def beta_i(qs: Sequence[ca.SX], sc: Scenario, i: int) -> ca.SX:
    """Local obstacle function (9): prod_{t=0..s} beta_it * prod_{j != i} b_ij."""
    out = _agent_env(qs, sc, i)
    for j in range(sc.n_agents):
        if j != i:
            out *= b_ij(qs[i], qs[j], sc)
    return out


def nav(gamma: ca.SX, beta_: ca.SX, k: ca.SX) -> ca.SX:
    """gamma * exp(-beta^(1/k)): the form of both phi (2) and phi_i (7)."""
    return gamma * ca.exp(-(beta_ ** (1.0 / k)))


def local_gradients(qs: Sequence[ca.SX], sc: Scenario, k: ca.SX) -> tuple[list[ca.SX], list[ca.SX]]:
    """grad_i phi and grad_i phi_i of every agent i, each an (n, 1) SX column, as in (12) and (10).

    Written with beta = beta_i bar_beta_i, where bar_beta_i is the product of every factor
    of beta that does not involve q_i (so grad_i beta = bar_beta_i grad_i beta_i)::

        grad_i phi   = e^(-beta^(1/k))   [x_i - (gamma_d  / k) beta^(1/k - 1)   bar_beta_i grad_i beta_i]
        grad_i phi_i = e^(-beta_i^(1/k)) [x_i - (gamma_di / k) beta_i^(1/k - 1) grad_i beta_i]

    with x_i = grad_i gamma_di (= grad_i gamma_d, (11)).  Only the chain rule through
    gamma exp(-beta^(1/k)) is written out; x_i and grad_i beta_i come from CasADi's AD, which
    then differentiates the N local products beta_i instead of beta and every phi_i as a
    whole (for ``diamond`` S costs about 1670 instead of 2420 SX instructions).  The
    model's P and S are built from this; its tests compare it with the AD gradients.

    Contact.  bar_beta_i is a product, never beta / beta_i, and beta^(1/k) is computed as
    beta * beta^(1/k - 1), so at exact contact (beta = 0) the result is finite for k <= 1
    (0^(1/k - 1) is 0, or 1 for k = 1) and NaN for k > 1 (0 * inf), like the AD gradients.
    """
    N = sc.n_agents
    env = [_agent_env(qs, sc, i) for i in range(N)]
    pair = {(i, j): b_ij(qs[i], qs[j], sc) for i in range(N) for j in range(i + 1, N)}
    gamma = gamma_d(qs, sc)
    e1 = 1.0 / k - 1.0
    grad_phi, grad_phi_i = [], []
    for i in range(N):
        b_i = env[i]
        for j in range(N):
            if j != i:
                b_i = b_i * pair[(min(i, j), max(i, j))]
        bar = ca.SX(1)
        for j in range(N):
            if j != i:
                bar = bar * env[j]
        for (a, b), v in pair.items():
            if i not in (a, b):
                bar = bar * v
        b = b_i * bar
        g_i = gamma_di(qs, sc, i)
        x = ca.gradient(g_i, qs[i])
        grad_bi = ca.gradient(b_i, qs[i])
        t, t_i = b ** e1, b_i ** e1  # beta^(1/k - 1), beta_i^(1/k - 1): one pow each
        grad_phi.append(ca.exp(-(b * t)) * (x - gamma / k * t * bar * grad_bi))
        grad_phi_i.append(ca.exp(-(b_i * t_i)) * (x - g_i / k * t_i * grad_bi))
    return grad_phi, grad_phi_i
