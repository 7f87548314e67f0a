"""Batch evaluation of the model on many configurations (one compiled CasADi ``map``).

:class:`BatchEvaluator` evaluates P_i, S, |grad phi|, gamma_d and the round-off yardsticks at
thousands of configurations per call through fixed-size chunks of one compiled, mapped function;
:func:`classify` turns S values into kinds (violation, critical, positive, undefined).  The
search (:mod:`navsym.search`) and every consumer of samples use these two.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import casadi as ca
import numpy as np

from . import potentials as pot
from .build import compile_functions
from .errors import ParameterError
from .model import NavModel
from .region import goal_gradients

__all__ = ["DEFAULT_CHUNK", "BatchEvaluator", "Kind", "classify", "formation_tolerance"]

#: Default chunk (columns of one compiled map call).
DEFAULT_CHUNK = 1 << 14
Kind = Literal["violation", "critical", "positive", "undefined"]

_EVALUATORS: dict[tuple, ca.Function] = {}


# ---------------------------------------------------------------------------------------------
def _model_key(model: NavModel) -> tuple:
    # The symbolic functions do not depend on k or K (runtime parameters).
    return (model.scenario.replace(k=1.0, K=1.0).content_hash(), model.backend)


def _cache_root(model: NavModel) -> Path | None:
    info = model.build_info
    return None if info is None else Path(info.path).parent.parent


class BatchEvaluator:
    """Evaluate the model on many configurations through one compiled, mapped function.

    The per-sample function returns, stacked, for ``outputs="all"``::

        [P_1..P_N, scale_1..scale_N, S, |grad phi|, gamma_d, scale]    (2N + 4 values)

    with ``scale_i = |grad_i phi| |grad_i phi_i|`` (the round-off yardstick of
    P_i) and ``scale = sum_i scale_i``; for ``outputs="S"``
    only S.  It is mapped over ``chunk`` columns (``Function.map``, serial),
    compiled once through :func:`navsym.build.compile_functions` (content-hash
    cached) and called through ``Function.buffer()`` on zero-copy views of
    the caller's arrays: no per-sample Python call, no numpy-to-DM conversion.

    P, S and gamma_d are the model's symbolic functions; the scales and |grad phi|
    come from the blocks grad_i phi, grad_i phi_i of
    :func:`navsym.potentials.local_gradients`, the builder of the model's P, so
    CasADi's CSE shares every operation with P (for ``diamond`` 1724 SX
    instructions per sample for ``"all"``, 1667 for ``"S"``).

    Parameters
    ----------
    model : NavModel
        Its backend decides: compiled C, or the SX virtual machine.
    chunk : int
        Columns per call (2^14 by default).
    outputs : {"all", "S"}

    Example
    -------
    >>> from navsym import load_scenario, build_model
    >>> m = build_model(load_scenario("triangle"), backend="interpreted")
    >>> ev = BatchEvaluator(m, chunk=64)
    >>> ev(m.scenario.positions[None]).shape
    (1, 10)
    """

    def __init__(self, model: NavModel, chunk: int = DEFAULT_CHUNK, outputs: Literal["all", "S"] = "all"):
        if outputs not in ("all", "S"):
            raise ParameterError(f"outputs must be 'all' or 'S', got {outputs!r}")
        if int(chunk) != chunk or chunk < 1:
            raise ParameterError(f"chunk must be a positive integer, got {chunk!r}")
        self.model = model
        self.chunk = int(chunk)
        self.outputs = outputs
        sc = model.scenario
        self.n_in = sc.n_agents * sc.dim
        self.width = 2 * sc.n_agents + 4 if outputs == "all" else 1
        key = (*_model_key(model), self.chunk, outputs)
        fn = _EVALUATORS.get(key)
        if fn is None:
            fn = _EVALUATORS[key] = self._build(model, outputs)
        self.function = fn
        self._buf, self._trigger = fn.buffer()
        self._p = np.array(model.params, dtype=float)
        self._buf.set_arg(1, memoryview(self._p))
        self._qpad = np.zeros((self.chunk, self.n_in))
        self._opad = np.zeros((self.chunk, self.width))

    def _build(self, model: NavModel, outputs: str) -> ca.Function:
        sc = model.scenario
        N, n = sc.n_agents, sc.dim
        q = ca.SX.sym("q", N * n)
        p = ca.SX.sym("p", 2)
        sym = model.symbolic
        if outputs == "S":
            out = sym["S"](q, p)
        else:
            gphi, gphii = pot.local_gradients(pot.agent_columns(q, N, n), sc, p[0])
            scales = ca.vertcat(*[ca.norm_2(a) * ca.norm_2(b) for a, b in zip(gphi, gphii)])
            out = ca.vertcat(sym["P"](q, p), scales, sym["S"](q, p), ca.norm_2(ca.vertcat(*gphi)),
                             sym["gamma_d"](q, p), ca.sum1(scales))
        base = ca.Function(f"navsym_point_{outputs}", [q, p], [out], ["q", "p"], ["v"], {"cse": True})
        name = f"navsym_batch_{outputs}_{self.chunk}"
        mapped = base.map(name, "serial", self.chunk, [1], [])
        if model.backend != "compiled":
            return mapped
        funcs, _ = compile_functions([mapped], cache=_cache_root(model), name=name)
        return funcs[name]

    def __call__(self, q: np.ndarray, k: float | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """Evaluate at every configuration of q, shape (M, N, n) or (M, N*n) -> (M, width).

        ``k`` overrides the model's k (K stays).  Rows where the model is
        undefined (exact contact) are NaN; nothing is raised.
        """
        Q = np.ascontiguousarray(np.asarray(q, dtype=float).reshape(-1, self.n_in))
        M = len(Q)
        res = np.empty((M, self.width)) if out is None else out
        if res.shape != (M, self.width) or not res.flags.c_contiguous:
            raise ParameterError(f"out must be a C-contiguous array of shape {(M, self.width)}")
        self._p[0] = self.model.params[0] if k is None else float(k)
        buf, trig, C = self._buf, self._trigger, self.chunk
        full = M - M % C
        for a in range(0, full, C):  # zero-copy: column-major (n_in x C) == row-major (C, n_in)
            buf.set_arg(0, memoryview(Q[a:a + C]))
            buf.set_res(0, memoryview(res[a:a + C]))
            trig()
        if full < M:
            rest = M - full
            self._qpad[:rest] = Q[full:]
            self._qpad[rest:] = Q[full]  # a valid point: no NaN in the padding
            buf.set_arg(0, memoryview(self._qpad))
            buf.set_res(0, memoryview(self._opad))
            trig()
            res[full:] = self._opad[:rest]
        return res

    def fields(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """Name the columns of an ``outputs="all"`` result."""
        N = self.model.scenario.n_agents
        return {"P": values[:, :N], "P_scale": values[:, N:2 * N], "S": values[:, 2 * N],
                "grad_norm": values[:, 2 * N + 1], "gamma_d": values[:, 2 * N + 2],
                "scale": values[:, 2 * N + 3]}

    def evaluate(self, q: np.ndarray, k: float | None = None, out: np.ndarray | None = None
                 ) -> dict[str, np.ndarray]:
        """The named columns at q (M, N, n), plus the margin away from the formation set.

        Adds ``goal_grad_sq`` = ||grad gamma_d||^2 (numpy, exact: gamma_d is a quadratic) and
        ``margin`` = S / ||grad gamma_d||^2, NaN on the formation set (gamma_d below
        :func:`formation_tolerance`), where S = 0 trivially.
        """
        Q = np.asarray(q, dtype=float).reshape(-1, self.model.scenario.n_agents, self.model.scenario.dim)
        f = self.fields(self(Q, k=k, out=out))
        f["goal_grad_sq"] = goal_grad_sq = np.sum(goal_gradients(self.model.scenario, Q) ** 2, axis=(1, 2))
        on = f["gamma_d"] <= formation_tolerance(self.model.scenario)
        with np.errstate(divide="ignore", invalid="ignore"):
            f["margin"] = np.where(on, np.nan, f["S"] / goal_grad_sq)
        f["on_formation"] = on
        return f


def formation_tolerance(scenario) -> float:
    """gamma_d below this counts as "on the formation set": every edge off by < 1e-6 R.

    There S = 0 and grad phi = 0 trivially (phi = 0 is its minimum), so a small S there says
    nothing about the decrease condition and is never reported as a margin.
    """
    return max(len(scenario.edges), 1) * (1e-6 * scenario.R) ** 2



def classify(S: np.ndarray, grad_norm: np.ndarray, scale: np.ndarray, rtol: float,
             grad_tol: float) -> np.ndarray:
    """Kinds of S values: 'violation', 'critical', 'positive' or 'undefined' (NaN: exact contact)."""
    S, g, sc = (np.asarray(a, dtype=float) for a in (S, grad_norm, scale))
    negative = S < -rtol * sc
    out = np.full(S.shape, "positive", dtype=object)
    out[negative & (g < grad_tol)] = "critical"
    out[negative & ~(g < grad_tol)] = "violation"
    out[~np.isfinite(S)] = "undefined"  # exact contact: a singularity, not a verdict
    return out

