"""NavModel: the named CasADi Functions of one scenario, interpreted or compiled.

Every function takes the same two inputs:

* ``q`` -- the configuration, shape (N*n,), the (N, n) positions flattened row-major;
* ``p`` -- the parameters ``[k, K]`` (so a sweep over k needs no rebuild).

=============  ========  ============================================================
name           output    meaning (docs/maths.md)
=============  ========  ============================================================
gamma_d        1         sum over edges of ||q_i - q_j - c_ij||^2            (3)
beta           1         centralized obstacle function                        (3)
phi            1         gamma_d exp(-beta^(1/k))                             (2)
grad_phi       N*n       full gradient of phi (CasADi AD)
gamma_di       N         [gamma_di]_i                                         (8)
beta_i         N         [beta_i]_i                                           (9)
phi_i          N         [gamma_di exp(-beta_i^(1/k))]_i                      (7)
grad_phi_i     N*n       [grad_i phi_i]_i, each w.r.t. q_i only (CasADi AD)   (10)
u              N*n       -K [grad_i phi_i]_i                                  (1)
P              N         [<grad_i phi, grad_i phi_i>]_i, from (12) and (10)  (*)
S              1         sum_i P_i  (phi' = -K S along the closed loop)  (*)
jac_u          N*n x N*n Jacobian du/dq (decentralization map, implicit integrators)
=============  ========  ============================================================

(*) P and S are built by :func:`navsym.potentials.local_gradients`: the chain rule
through gamma exp(-beta^(1/k)) written out with grad_i beta = bar_beta_i grad_i beta_i,
the inner gradients by AD (about 1670 instead of 2420 SX instructions for S of
``diamond``).  They equal <grad_phi[i], grad_phi_i[i]> of the two AD outputs to round-off.

Singularity.  beta vanishes exactly at contact (an agent on an obstacle, on
another agent, or on the boundary).  There phi = gamma_d is finite, but for
k > 1 the gradients contain beta^(1/k - 1) grad beta = inf * 0, which CasADi
evaluates to NaN.  (The limit of that term as the distance r -> 0 behaves like
r^(2/k - 1): it vanishes for k < 2, is bounded but direction-dependent for
k = 2 and unbounded for k > 2, so no single value is right for every k; see
``navsym audit``.)  The raw ``casadi.Function``s return the NaN; every numpy
method of :class:`NavModel` checks its result and raises
:class:`~navsym.errors.SingularityError` naming the contact instead.  For
k <= 1 the gradients are finite at contact and are returned.  Near (not at)
contact everything is finite: the proximity function is evaluated without
cancellation (see :mod:`navsym.potentials`).

Range.  A result can also be non-finite without any contact: beta is a product of
many proximity factors and underflows to 0 when they are all tiny (d much larger than
R, extreme length scales), beta_i^(1/k - 1) or K * grad_i phi_i can overflow.  The
numpy methods then raise :class:`~navsym.errors.NumericalRangeError` naming the
quantity (found by evaluating beta, beta_i, gamma_d, gamma_di and grad_i phi_i at q),
never a SingularityError blaming a contact that is not there.  SingularityError is
raised only where an exact contact exists (two equal positions, or sqrt(q_i . q_i) >= R
as the model computes it) and k > 1 for a gradient-type output.  No numpy warning is
emitted while diagnosing.  (exp(-beta^(1/k)) itself cannot overflow: beta is in [0, 1].)

Domain.  phi is defined on the workspace ||q_i|| < R.  On or beyond the
boundary beta_i0 = 0 (on it, ||q_i|| = R, a contact: a singularity exactly like agent
contact, SingularityError from the gradient-type methods for k > 1), so phi_i = gamma_di there;
the functions are not meant to be used outside (the simulator stops when an
agent leaves, the checker's regions stay inside), and the numpy methods do not
spend time checking it on every call.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable
from typing import Literal

import casadi as ca
import numpy as np

from . import potentials as pot
from .build import BuildInfo, compile_functions
from .errors import NavsymError, NumericalRangeError, SingularityError
from .scenario import Scenario
from .textsafe import one_line

__all__ = ["NavModel", "build_model", "FUNCTION_NAMES", "COMPILED_BY_DEFAULT"]

FUNCTION_NAMES = (
    "gamma_d", "beta", "phi", "grad_phi", "gamma_di", "beta_i", "phi_i", "grad_phi_i",
    "u", "P", "S", "jac_u",
)
# jac_u's code grows like (N n)^2 (74k instructions, 2.5 MB of C at N = 8 in 3-D), so it is
# compiled only on request; otherwise the compiled model evaluates it with the SX VM.
COMPILED_BY_DEFAULT = tuple(n for n in FUNCTION_NAMES if n != "jac_u")

Backend = Literal["compiled", "interpreted"]
_F64 = np.dtype(np.float64)
# Outputs that contain beta^(1/k - 1) grad beta: undefined at contact for k > 1.
_GRADIENT_OUTPUTS = frozenset({"grad_phi", "grad_phi_i", "u", "P", "S", "jac_u"})
_isfinite = math.isfinite


def symbolic_functions(sc: Scenario) -> dict[str, ca.Function]:
    """Build the SX ``casadi.Function``s of ``sc`` (see the module docstring)."""
    N, n = sc.n_agents, sc.dim
    q = ca.SX.sym("q", N * n)
    p = ca.SX.sym("p", 2)
    k, K = p[0], p[1]
    qs = pot.agent_columns(q, N, n)

    g = pot.gamma_d(qs, sc)
    b = pot.beta(qs, sc)
    phi = pot.nav(g, b, k)
    grad_phi = ca.gradient(phi, q)
    gdi = [pot.gamma_di(qs, sc, i) for i in range(N)]
    bi = [pot.beta_i(qs, sc, i) for i in range(N)]
    phii = [pot.nav(gdi[i], bi[i], k) for i in range(N)]
    grad_i = [ca.gradient(phii[i], qs[i]) for i in range(N)]
    grad_phi_i = ca.vertcat(*grad_i)
    u = -K * grad_phi_i
    # P_i from (12) and (10) with grad_i beta = bar_beta_i grad_i beta_i (fewer instructions than
    # the dot product of the two AD gradients above; equal to it to round-off, tested).
    gl, gli = pot.local_gradients(qs, sc, k)
    P = ca.vertcat(*[ca.dot(gl[i], gli[i]) for i in range(N)])
    S = ca.sum1(P)
    outs = {
        "gamma_d": g, "beta": b, "phi": phi, "grad_phi": grad_phi,
        "gamma_di": ca.vertcat(*gdi), "beta_i": ca.vertcat(*bi), "phi_i": ca.vertcat(*phii),
        "grad_phi_i": grad_phi_i, "u": u, "P": P, "S": S, "jac_u": ca.jacobian(u, q),
    }
    opts = {"cse": True}
    return {
        name: ca.Function(name, [q, p], [expr], ["q", "p"], [name], opts)
        for name, expr in outs.items()
    }


class _BufferedCall:
    """Call a casadi.Function through ``Function.buffer()``: ~0.2 us instead of ~15 us.

    The input and output arrays are bound once; a call copies q in, triggers
    the evaluation and leaves the result in ``out``.  Not reentrant: one buffer
    per function per model.
    """

    __slots__ = ("q", "q2", "p", "out", "out2", "trigger", "_buf")

    def __init__(self, f: ca.Function, p: np.ndarray, shape: tuple[int, int]):
        self.q = np.zeros(f.nnz_in(0))
        self.q2 = self.q.reshape(shape)
        self.p = np.array(p, dtype=float)
        self.out = np.zeros(f.nnz_out(0))
        self.out2 = self.out.reshape(shape) if self.out.size == shape[0] * shape[1] else self.out
        self._buf, self.trigger = f.buffer()
        self._buf.set_arg(0, memoryview(self.q))
        self._buf.set_arg(1, memoryview(self.p))
        self._buf.set_res(0, memoryview(self.out))


class NavModel:
    """The navigation functions of one scenario with numpy methods.

    Use :func:`build_model` to create one.  ``functions`` holds the backend's
    ``casadi.Function``s (SX virtual machine or compiled C), ``symbolic`` the SX
    ones.  numpy methods take positions of shape (N, n) (or flat (N*n,)), use
    the scenario's k and K, and raise :class:`SingularityError` rather than
    return NaN.

    Attributes
    ----------
    scenario : Scenario
    backend : {"compiled", "interpreted"}
    functions, symbolic : dict of name -> casadi.Function
        ``functions`` has every name of :data:`FUNCTION_NAMES`; those not in
        ``compiled_names`` are the SX functions.
    compiled_names : tuple of str
    build_info : BuildInfo or None
        For the compiled backend: cache path and whether the build was reused.
    """

    def __init__(
        self,
        scenario: Scenario,
        backend: Backend,
        functions: dict[str, ca.Function],
        symbolic: dict[str, ca.Function],
        build_info: BuildInfo | None = None,
    ):
        self.scenario = scenario
        self.backend = backend
        self.functions = functions
        self.symbolic = symbolic
        self.build_info = build_info
        self.compiled_names = tuple(n for n, f in functions.items() if f is not symbolic.get(n))
        self.params = np.array([scenario.k, scenario.K], dtype=float)
        self._calls: dict[str, _BufferedCall] = {}
        self._shape = (scenario.n_agents, scenario.dim)

    def __repr__(self) -> str:
        return f"NavModel({self.scenario.name!r}, backend={self.backend!r}, k={self.scenario.k})"

    @property
    def n_agents(self) -> int:
        return self.scenario.n_agents

    @property
    def dim(self) -> int:
        return self.scenario.dim

    def with_k(self, k: float) -> NavModel:
        """The same compiled functions with another k (k is a runtime parameter)."""
        return NavModel(self.scenario.replace(k=k), self.backend, self.functions,
                        self.symbolic, self.build_info)

    # -- evaluation -------------------------------------------------------------
    def flat(self, q: np.ndarray) -> np.ndarray:
        """Validate positions of shape (N, n) or (N*n,) and return them flat, float64."""
        a = np.asarray(q, dtype=float)
        N, n = self.n_agents, self.dim
        if a.shape not in ((N, n), (N * n,)):
            raise NavsymError(f"positions must have shape ({N}, {n}) or ({N * n},), got {a.shape}")
        return a.reshape(-1)

    def call(self, name: str, q: np.ndarray) -> np.ndarray:
        """Evaluate function ``name`` at q (shape (N, n)); returns a fresh flat array.

        Raises
        ------
        SingularityError
            If the result is not finite (exact contact, see the module docstring).
        """
        return self._eval(name, q).out.copy()

    def _eval(self, name: str, q: np.ndarray) -> _BufferedCall:
        """Evaluate ``name`` at q into its bound buffer (checked for NaN); return the buffer."""
        c = self._calls.get(name)
        if c is None:
            c = self._bind(name)
        # Fast path for the documented input (an (N, n) float64 array): no validation copy.
        if q.__class__ is np.ndarray and q.dtype == _F64 and q.shape == c.q2.shape:
            c.q2[...] = q
        else:
            c.q[:] = self.flat(q)
        c.trigger()
        out = c.out
        # A finite sum means every entry is finite (NaN and inf propagate); the exact
        # check runs only when the sum is not finite (which overflow alone can cause).
        if not _isfinite(sum(out.tolist())) and not np.isfinite(out).all():
            raise self._nonfinite_error(name, q)
        return c

    def _bind(self, name: str) -> _BufferedCall:
        if name not in self.functions:
            raise NavsymError(f"no function {name!r}; available: {', '.join(self.functions)}")
        c = self._calls[name] = _BufferedCall(self.functions[name], self.params,
                                              self._shape)
        return c

    def _closest_contact(self, Q: np.ndarray) -> tuple[float, str]:
        """The smallest clearance at Q and between what: (distance, description).

        Agent-agent and agent-obstacle distances are exactly 0 only for equal coordinates (a
        difference of distinct doubles is never 0), so 0 means a true contact.  The boundary
        clearance is R - sqrt(sum q^2) computed as the model computes it, so 0 means the model
        sees the agent on the boundary; negative means outside.
        """
        sc = self.scenario
        names = [one_line(nm, 40) for nm in sc.agent_names]
        worst = (math.inf, "")
        for i in range(sc.n_agents):
            for j in range(i + 1, sc.n_agents):
                r = 0.0 if np.array_equal(Q[i], Q[j]) else float(np.linalg.norm(Q[i] - Q[j]))
                worst = min(worst, (r, f"agents {names[i]} and {names[j]}"))
            for t, pt in enumerate(sc.obstacles):
                r = 0.0 if np.array_equal(Q[i], pt) else float(np.linalg.norm(Q[i] - pt))
                worst = min(worst, (r, f"agent {names[i]} and obstacle {sc.obstacle_names[t]}"))
            sq = 0.0
            for x in Q[i].tolist():
                sq += x * x
            norm = math.sqrt(sq) if math.isfinite(sq) else float(np.linalg.norm(Q[i]))
            worst = min(worst, (sc.R - norm, f"agent {names[i]} and the workspace boundary"))
        return worst

    def _singularity_message(self, name: str, q: np.ndarray) -> str:
        """The message of the SingularityError raised at a true contact (see _nonfinite_error)."""
        with np.errstate(all="ignore"):
            Q = self.flat(q).reshape(self.n_agents, self.dim)
            if not np.isfinite(Q).all():
                bad = sorted({int(i) for i in np.argwhere(~np.isfinite(Q))[:, 0]})
                return (f"{name}: the positions of agent(s) "
                        f"{', '.join(one_line(self.scenario.agent_names[i], 40) for i in bad)} are not finite")
            sc = self.scenario
            worst = self._closest_contact(Q)
        if worst[0] < 0:
            return (f"{name} is not finite at this configuration: {worst[1].split(' and ')[0]} is outside the "
                    f"workspace (||q|| = {sc.R - worst[0]:.6g} > R = {sc.R:g}), where beta_i0 = 0 (contact)")
        return (
            f"{name} is not finite at this configuration: beta = 0 (contact of {worst[1]}, "
            f"distance {worst[0]:.3g}); for k = {sc.k:g} > 1 the gradient of beta^(1/k) is "
            "undefined there"
        )

    def _nonfinite_error(self, name: str, q: np.ndarray) -> NavsymError:
        """Why ``name`` is not finite at q: a true contact (SingularityError) or a range problem.

        A contact explains a non-finite result only for a gradient-type output and k > 1 (phi,
        gamma and beta are finite at contact; for k <= 1 so are the gradients).  Anything else
        is an over- or underflow: the quantity at fault is found by evaluating the model's
        building blocks at q and returned as NumericalRangeError naming it, never as a contact.
        """
        sc = self.scenario
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            Q = self.flat(q).reshape(self.n_agents, self.dim)
            if not np.isfinite(Q).all():
                return SingularityError(self._singularity_message(name, q))
            dist, between = self._closest_contact(Q)
            if dist <= 0.0 and sc.k > 1.0 and name in _GRADIENT_OUTPUTS:
                return SingularityError(self._singularity_message(name, q))
            where = f"at a configuration without contact (smallest clearance {dist:.3g}, {between})"
            flat = Q.reshape(-1)

            def value(fn: str) -> np.ndarray:
                return np.asarray(self.symbolic[fn](flat, self.params).full(), dtype=float).ravel()

            for fn in ("gamma_d", "gamma_di"):
                v = value(fn)
                if not np.isfinite(v).all():
                    return NumericalRangeError(fn, f"overflowed double precision {where}")
            b_i = value("beta_i")
            b = float(value("beta")[0])
            if dist > 0.0 and (b == 0.0 or (b_i == 0.0).any()):
                which = "beta" if b == 0.0 else f"beta_i of agent {one_line(sc.agent_names[int(np.argmin(b_i))], 40)}"
                return NumericalRangeError(
                    which, f"underflowed to 0 {where}: the product of the proximity factors is below the "
                    "smallest double (~4.9e-324), and for k > 1 the gradient of beta^(1/k) would divide by it; "
                    f"the scenario's lengths (R = {sc.R:g}, d = {sc.d:g}) make the factors tiny")
            if sc.k > 1.0 and name in _GRADIENT_OUTPUTS:
                e1 = 1.0 / sc.k - 1.0
                pw = np.power(b_i[b_i > 0], e1)
                if not np.isfinite(pw).all():
                    return NumericalRangeError(
                        "beta_i^(1/k - 1)", f"overflowed double precision {where} (min beta_i = "
                        f"{float(b_i[b_i > 0].min()):.3g}, k = {sc.k:g})")
            if name in ("u", "jac_u"):
                g = value("grad_phi_i")
                if np.isfinite(g).all():
                    return NumericalRangeError(
                        "K * grad_i phi_i", f"overflowed double precision {where}: K = {sc.K:g}, "
                        f"max |grad_i phi_i| = {float(np.abs(g).max()):.3g}")
            if dist <= 0.0:
                return NumericalRangeError(
                    name, f"is not finite at this configuration ({between} touch, distance {dist:.3g}) "
                    f"although k = {sc.k:g} <= 1 or {name} is finite at contact: an intermediate value over- or "
                    "underflowed double precision")
            return NumericalRangeError(
                name, f"is not finite {where}: an intermediate value over- or underflowed double precision")

    def phi(self, q: np.ndarray) -> float:
        """phi(q) = gamma_d exp(-beta^(1/k)) (2); q of shape (N, n)."""
        return float(self._eval("phi", q).out[0])

    def gamma_d(self, q: np.ndarray) -> float:
        """gamma_d(q) (3); q of shape (N, n)."""
        return float(self.call("gamma_d", q)[0])

    def beta(self, q: np.ndarray) -> float:
        """The centralized beta(q); q of shape (N, n)."""
        return float(self.call("beta", q)[0])

    def grad_phi(self, q: np.ndarray) -> np.ndarray:
        """grad phi(q), shape (N, n)."""
        return self._eval("grad_phi", q).out2.copy()

    def _agent(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.n_agents:
            raise NavsymError(f"agent index must be an integer in 0..{self.n_agents - 1}, got {i!r}")
        return int(i)

    def phi_i(self, q: np.ndarray, i: int) -> float:
        """phi_i(q) = gamma_di exp(-beta_i^(1/k)) (7) of agent i (0-based)."""
        return float(self.call("phi_i", q)[self._agent(i)])

    def gamma_di(self, q: np.ndarray, i: int) -> float:
        """gamma_di(q) (8) of agent i."""
        return float(self.call("gamma_di", q)[self._agent(i)])

    def beta_i(self, q: np.ndarray, i: int) -> float:
        """beta_i(q) (9) of agent i."""
        return float(self.call("beta_i", q)[self._agent(i)])

    def grad_phi_i(self, q: np.ndarray, i: int) -> np.ndarray:
        """grad_i phi_i(q), shape (n,)."""
        i = self._agent(i)
        n = self.dim
        return self.call("grad_phi_i", q)[i * n:(i + 1) * n].copy()

    def u(self, q: np.ndarray) -> np.ndarray:
        """The stacked controller u = -K [grad_i phi_i]_i, shape (N, n)."""
        return self._eval("u", q).out2.copy()

    def P(self, q: np.ndarray) -> np.ndarray:
        """P_i = <grad_i phi, grad_i phi_i> for every agent, shape (N,)."""
        return self.call("P", q)

    def S(self, q: np.ndarray) -> float:
        """S = sum_i P_i; phi' = -K S along the closed loop."""
        return float(self._eval("S", q).out[0])

    def jac_u(self, q: np.ndarray) -> np.ndarray:
        """du/dq, shape (N*n, N*n) (rows and columns in row-major agent order)."""
        # The output is sparse (column-major nonzeros); scatter it into a dense array.
        sp = self.functions["jac_u"].sparsity_out(0)
        vals = self.call("jac_u", q)
        out = np.zeros(sp.shape)
        rows, cols = sp.get_triplet()
        out[rows, cols] = vals
        return out

    # -- decentralization ----------------------------------------------------------
    def allowed_dependencies(self, q: np.ndarray) -> list[set[int]]:
        """For each agent i: {i} | N_i | {j : ||q_i - q_j|| < d} (what docs/maths.md lets u_i use)."""
        Q = self.flat(q).reshape(self.n_agents, self.dim)
        sc = self.scenario
        out = []
        for i in range(sc.n_agents):
            near = {j for j in range(sc.n_agents) if np.linalg.norm(Q[i] - Q[j]) < sc.d}
            out.append({i} | set(sc.neighbours(i)) | near)
        return out

    def dependencies(self, q: np.ndarray) -> list[set[int]]:
        """For each agent i, the agents j whose position u_i actually depends on at q.

        Read off the Jacobian du_i/dq_j evaluated at q: j is listed when its
        (n, n) block has a nonzero entry.
        """
        J = self.jac_u(q)
        n = self.dim
        sc = self.scenario
        out = []
        for i in range(sc.n_agents):
            rows = J[i * n:(i + 1) * n]
            deps = {j for j in range(sc.n_agents) if np.any(rows[:, j * n:(j + 1) * n] != 0.0)}
            out.append(deps)
        return out


def build_model(
    scenario: Scenario,
    backend: Backend = "compiled",
    cache: str | os.PathLike | None = None,
    names: Iterable[str] = COMPILED_BY_DEFAULT,
    form: Literal["auto", "dense", "sparse"] = "auto",
) -> NavModel:
    """Build the CasADi model of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    backend : {"compiled", "interpreted"}
        ``compiled`` generates C, compiles it once (cached by content) and loads
        it with ``casadi.external``; ``interpreted`` uses CasADi's SX virtual machine.
    cache : path, optional
        Cache root for the compiled backend (default: $NAVSYM_CACHE_DIR or ~/.cache/navsym).
    names : iterable of str
        Which functions to compile (default :data:`COMPILED_BY_DEFAULT`: all but
        ``jac_u``); the others are evaluated by the SX VM.
    form : {"auto", "dense", "sparse"}
        ``dense``: this module's whole-scenario functions.  ``sparse``: a
        :class:`navsym.sparse.SparseModel` (one per-agent kernel on neighbour lists, the same
        numpy methods, no whole-model ``casadi.Function``s).  ``auto`` (default): sparse for
        more than ``navsym.sparse.SPARSE_ABOVE`` agents (``benchmarks/bench_crossover.py``), else dense.

    Returns
    -------
    NavModel (or SparseModel)

    Raises
    ------
    BuildError
        If the compiled backend fails to compile (carries the compiler's stderr).

    Example
    -------
    >>> from navsym import load_scenario, build_model
    >>> m = build_model(load_scenario("triangle"), backend="interpreted")
    >>> m.u(m.scenario.positions).shape
    (3, 2)
    """
    if not isinstance(scenario, Scenario):
        raise NavsymError(f"build_model needs a Scenario, got {type(scenario).__name__}")
    if form not in ("auto", "dense", "sparse"):
        raise NavsymError(f"form must be 'auto', 'dense' or 'sparse', got {form!r}")
    from .sparse import SPARSE_ABOVE, SparseModel  # the two forms agree to 1e-12 (tests/test_sparse.py)

    if form == "sparse" or (form == "auto" and scenario.n_agents > SPARSE_ABOVE):
        return SparseModel(scenario, backend, cache)
    sym = symbolic_functions(scenario)
    names = list(names)
    unknown = [n for n in names if n not in sym]
    if unknown:
        raise NavsymError(f"unknown function(s) {unknown}; available: {', '.join(sym)}")
    if backend == "interpreted":
        return NavModel(scenario, backend, dict(sym), sym)
    if backend == "compiled":
        funcs, info = compile_functions([sym[n] for n in names], cache,
                                        name="navsym_model")
        return NavModel(scenario, backend, {**sym, **funcs}, sym, info)
    raise NavsymError(f"backend must be 'compiled' or 'interpreted', got {backend!r}")
