"""The per-agent kernel: one CasADi function per (dimension, slot counts, lambda form, precision).

Agent i's controller, u_i = -K grad_i phi_i, depends only on what docs/maths.md lets it use: its
position, its formation neighbours with their offsets, and the agents and obstacles within d.
This module builds that computation once, on *padded slots*, so that one compiled function
serves every agent of every scenario of the same dimension and slot capacities:

* neighbour slots ``nb``/``off`` (M): one per stored edge at i, with the neighbour's position
  q_l and the signed offset o (label ||q_i - q_l - o||^2: o = c_il for an edge (i, l),
  o = -c_li for (l, i));
* sensed-agent slots ``sa`` (A): other agents; the first ``cnt[3]`` of them are the agents
  j > i (the pairs agent i "owns" in the centralized product, each unordered pair once);
* sensed-obstacle slots ``so`` (B);
* ``cnt`` = (neighbours, sensed agents, sensed obstacles, owned agents) in use;
* ``par`` = (R, d, k, K[, lambda]) at run time (lambda only if not the default).

A slot at or beyond its count contributes exactly nothing (its term is selected away to
exactly 0 in gamma_di and exactly 1 in the products, and its inputs are replaced by 0 so that
nothing read there, not even NaN, reaches the result).  A listed agent or obstacle at distance
>= d contributes exactly 1: the proximity function's own branch ``r^2 < d^2`` decides, so a
caller may list candidates generously (the neighbour search does).

Outputs (per agent): ``u`` = -K g, ``g`` = grad_i phi_i (10), ``x`` = grad_i gamma_di (= grad_i
gamma_d, (11)), ``gb`` = grad_i beta_i, and ``loc`` = (gamma_di, beta_i, phi_i, own_i) where
own_i = beta_i0 prod_t beta_it prod_{owned j} b_ij, so that beta = prod_i own_i exactly (every
environment factor once, every close pair once).  :mod:`navsym.sparse` turns these into phi,
grad phi, P_i and S; :mod:`navsym.embedded` renders the same builder (:func:`agent_terms`) as
standalone C.

Example
-------
>>> f = agent_function(2, 2, 3, 1)
>>> f.name_in()
['q', 'nb', 'off', 'sa', 'so', 'cnt', 'par']
"""

from __future__ import annotations

import functools
import os
from types import SimpleNamespace
from typing import Any, Literal

import casadi as ca

from . import potentials as pot
from .build import BuildInfo, compile_functions
from .errors import NavsymError

__all__ = ["agent_terms", "agent_function", "agent_u_function", "KernelBuild", "compiled_kernel", "CHUNK",
           "OUTPUTS", "chunk_for"]

CHUNK = 512
"""Agents per call of the mapped kernel for N >= CHUNK (one compiled map reused for every such N);
smaller scenarios use the next power of two >= N (at least 8), so padding never dominates."""


def chunk_for(n_agents: int) -> int:
    """The map width used for ``n_agents`` agents (see :data:`CHUNK`)."""
    c = 8
    while c < n_agents and c < CHUNK:
        c *= 2
    return c

OUTPUTS = ("u", "g", "x", "gb", "loc")


def agent_terms(q: ca.SX, nb: ca.SX, off: ca.SX, sa: ca.SX, so: ca.SX, counts: tuple, env: Any,
                k: Any, K: Any, M: int, A: int, B: int, with_own: bool = True) -> dict[str, ca.SX]:
    """SX of agent i's local terms on padded slots (the one definition of the per-agent kernel).

    Parameters
    ----------
    q : SX (n, 1)
        The agent's position.
    nb, off, sa, so : SX
        Slot arrays, row-major (slot, coordinate): M neighbour positions and offsets, A sensed
        agents, B sensed obstacles.
    counts : tuple of SX
        (neighbours, sensed agents, sensed obstacles[, owned agents]) in use.
    env : object with R, d, lam, lam_is_default
        Numbers (baked) or SX (run time), as :mod:`navsym.potentials` takes them.
    k, K : float or SX
    M, A, B : int
        Slot capacities.
    with_own : bool
        Also build own_i (needs ``counts[3]``); the embedded controller does not need it.

    Returns
    -------
    dict of name -> SX
        ``gamma``, ``beta``, ``phi``, ``g``, ``u``, ``x``, ``gb`` and (``with_own``) ``own``.

    Example
    -------
    >>> import casadi as ca
    >>> from types import SimpleNamespace
    >>> s = ca.SX.sym
    >>> t = agent_terms(s("q", 2), s("nb", 2), s("off", 2), s("sa", 0), s("so", 0),
    ...                 (s("c0"), s("c1"), s("c2")), SimpleNamespace(R=1.0, d=0.2, lam=None,
    ...                 lam_is_default=True), 2.0, 1.0, 1, 0, 0, with_own=False)
    >>> sorted(t)
    ['beta', 'g', 'gamma', 'gb', 'phi', 'u', 'x']
    """
    n = q.numel()

    def slot(v: ca.SX, m: int, active: ca.SX) -> ca.SX:
        # Inputs of an unused slot are replaced by 0 so that nothing read there (not even
        # NaN) reaches the result, also through the chain rule.
        return ca.if_else(active, v[m * n:(m + 1) * n], 0.0)

    # gamma_di: the model's edge_label with the offset as an input, in slot order.
    gamma = ca.SX(0)
    for m in range(M):
        active = m < counts[0]
        e = q - slot(nb, m, active) - slot(off, m, active)
        gamma += ca.if_else(active, ca.dot(e, e), 0.0)
    # beta_i in the model's order: boundary, obstacles, then agents.  An obstacle term is the
    # same proximity of ||q_i - p|| as an agent term, so b_ij serves both.
    own = pot.beta_boundary(q, env)
    for m in range(B):
        active = m < counts[2]
        own *= ca.if_else(active, pot.b_ij(q, slot(so, m, active), env), 1.0)
    if with_own:
        rest = ca.SX(1)
        for m in range(A):
            active = m < counts[1]
            f = ca.if_else(active, pot.b_ij(q, slot(sa, m, active), env), 1.0)
            owned = m < counts[3]
            own *= ca.if_else(owned, f, 1.0)
            rest *= ca.if_else(owned, 1.0, f)
        beta = own * rest
    else:
        beta = own
        for m in range(A):
            active = m < counts[1]
            beta *= ca.if_else(active, pot.b_ij(q, slot(sa, m, active), env), 1.0)
    phi = pot.nav(gamma, beta, k)
    g = ca.gradient(phi, q)
    out = {"gamma": gamma, "beta": beta, "phi": phi, "g": g, "u": -K * g,
           "x": ca.gradient(gamma, q), "gb": ca.gradient(beta, q)}
    if with_own:
        out["own"] = own
    return out


def _name(dim: int, M: int, A: int, B: int, lam_is_default: bool) -> str:
    return f"navsym_agent_{dim}d_m{M}_a{A}_b{B}_{'l' if lam_is_default else 'L'}"


@functools.lru_cache(maxsize=32)
def agent_function(dim: int, M: int, A: int, B: int, lam_is_default: bool = True) -> ca.Function:
    """The per-agent kernel as an SX ``casadi.Function`` with run-time parameters.

    ``f(q[n], nb[M n], off[M n], sa[A n], so[B n], cnt[4], par[4 or 5]) -> (u[n], g[n], x[n],
    gb[n], loc[4])``; see the module docstring.  Cached per process.

    Raises
    ------
    NavsymError
        For a dimension other than 2 or 3 or a negative capacity.
    """
    if dim not in (2, 3):
        raise NavsymError(f"the kernel's dimension must be 2 or 3, got {dim!r}")
    for nm, v in (("M", M), ("A", A), ("B", B)):
        if not isinstance(v, int) or v < 0:
            raise NavsymError(f"slot capacity {nm} must be a non-negative integer, got {v!r}")
    s = ca.SX.sym
    q, nb, off, sa, so = s("q", dim), s("nb", M * dim), s("off", M * dim), s("sa", A * dim), s("so", B * dim)
    cnt = s("cnt", 4)
    par = s("par", 4 if lam_is_default else 5)
    env = SimpleNamespace(R=par[0], d=par[1], lam=None if lam_is_default else par[4],
                          lam_is_default=lam_is_default)
    t = agent_terms(q, nb, off, sa, so, (cnt[0], cnt[1], cnt[2], cnt[3]), env, par[2], par[3], M, A, B)
    loc = ca.vertcat(t["gamma"], t["beta"], t["phi"], t["own"])
    return ca.Function(_name(dim, M, A, B, lam_is_default),
                       [q, nb, off, sa, so, cnt, par], [t["u"], t["g"], t["x"], t["gb"], loc],
                       ["q", "nb", "off", "sa", "so", "cnt", "par"], list(OUTPUTS), {"cse": True})


@functools.lru_cache(maxsize=32)
def agent_u_function(dim: int, M: int, A: int, B: int, lam_is_default: bool = True) -> ca.Function:
    """Only the ``u`` output of :func:`agent_function` (the same inputs; the simulator's hot path)."""
    f = agent_function(dim, M, A, B, lam_is_default)
    ins = [ca.SX.sym(nm, f.size1_in(a)) for a, nm in enumerate(f.name_in())]
    return ca.Function(f.name() + "_u", ins, [f(*ins)[0]], f.name_in(), ["u"], {"cse": True})


class KernelBuild:
    """The kernel mapped over :data:`CHUNK` agents, interpreted or compiled (cached by content).

    Attributes
    ----------
    dim, M, A, B : int
    lam_is_default : bool
    function : casadi.Function
        The per-agent SX function (:func:`agent_function`).
    chunk : int
    mapped, mapped_u : casadi.Function
        ``function`` (all outputs) and its ``u`` alone, mapped over ``chunk`` agents (``par``
        shared): compiled C or the SX VM.
    build_info : BuildInfo or None
    """

    def __init__(self, dim: int, M: int, A: int, B: int, lam_is_default: bool,
                 backend: Literal["compiled", "interpreted"], cache: str | os.PathLike | None,
                 chunk: int = CHUNK):
        self.dim, self.M, self.A, self.B = dim, M, A, B
        self.chunk = chunk
        self.lam_is_default = lam_is_default
        self.function = agent_function(dim, M, A, B, lam_is_default)
        self.u_function = agent_u_function(dim, M, A, B, lam_is_default)
        mapped = self.function.map(f"{self.function.name()}_map{chunk}", "serial", chunk, [6], [])
        mapped_u = self.u_function.map(f"{self.u_function.name()}_map{chunk}", "serial", chunk, [6], [])
        self.build_info: BuildInfo | None = None
        if backend == "compiled":
            funcs, self.build_info = compile_functions([mapped, mapped_u], cache, name="navsym_kernel")
            mapped, mapped_u = funcs[mapped.name()], funcs[mapped_u.name()]
        elif backend != "interpreted":
            raise NavsymError(f"backend must be 'compiled' or 'interpreted', got {backend!r}")
        self.mapped = mapped
        self.mapped_u = mapped_u


_KERNELS: dict[tuple, KernelBuild] = {}


def compiled_kernel(dim: int, M: int, A: int, B: int, lam_is_default: bool = True,
                    backend: Literal["compiled", "interpreted"] = "compiled",
                    cache: str | os.PathLike | None = None, chunk: int = CHUNK) -> KernelBuild:
    """The mapped kernel for these capacities, built once per process (and compiled once per cache).

    Example
    -------
    >>> kb = compiled_kernel(2, 2, 4, 0, backend="interpreted")
    >>> kb.mapped.size1_in(0), kb.mapped.size2_in(0)  # (n, chunk)
    (2, 512)
    """
    key = (dim, M, A, B, bool(lam_is_default), backend, None if cache is None else os.fspath(cache), chunk)
    kb = _KERNELS.get(key)
    if kb is None:
        kb = _KERNELS[key] = KernelBuild(dim, M, A, B, bool(lam_is_default), backend, cache, chunk)
    return kb
