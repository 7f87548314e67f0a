"""Closed-loop simulation q' = u(q) with the model's own functions.

Two integrators, both driven by the model's ``u`` (compiled C or the SX
virtual machine, whichever the model holds; the dynamics exist once):

* ``method="adaptive"``: the Dormand-Prince 5(4) pair with error control
  (scipy's norm: RMS of ``err / (atol + rtol max(|q|, |q_new|))``; FSAL).
  One attempted step is one call of a CasADi MX function that evaluates the
  six new stages by calling ``model.functions["u"]``, the error norm and the
  stop indicators, through ``Function.buffer()`` (see :mod:`navsym.model`).
  It was chosen by measurement: on ``diamond`` (t in [0, 20], rtol 1e-6) it
  takes ~3 ms against ~9 ms for scipy ``solve_ivp`` fed through
  ``model.call('u', q)`` (``benchmarks/bench_simulate.py`` prints both), and
  CasADi's own integrators (``erk``, ``cvodes``) refuse the model's compiled
  ``u`` (an external without Jacobian sparsity) and would need a second
  compiled copy of the dynamics.  Owning the loop also gives exact stop events.
* ``method="rk4"``: exactly ``round(t_final / dt)`` classical RK4 steps of
  ``q' = u(q)`` with ``model.call('u', q)``, every step recorded (the reference
  the embedded C controller is compared with).

Stop events, checked after every accepted step; the first one ends the run:

* ``contact``: an agent-agent or agent-obstacle distance below ``contact_tol``
  (or the controller undefined, which happens only at exact contact).  The
  step into contact is shortened by bisection so that the last recorded state
  lies just outside the tolerance; the pair is named in ``Trajectory.contact``.
  A collision is reported, never integrated through.
* ``left_workspace``: an agent within ``contact_tol`` of the boundary sphere
  ``||q|| = R`` or beyond it (located the same way).
* ``converged`` (only if ``stop_when_converged``): every edge error
  ``||q_i - q_j - c_ij||`` below ``formation_tol`` and every ``|u_i|`` below
  ``speed_tol``.
* ``time_limit``: ``t_final`` reached.
* ``integration_failed``: the adaptive step size underflowed or ``max_steps``
  were taken (never seen on the built-ins; the message says why).
"""

from __future__ import annotations

import math
import time
import weakref
from collections.abc import Callable
from typing import Literal

import casadi as ca
import numpy as np

from .errors import ParameterError, SingularityError
from .model import NavModel
from .scenario import Scenario
from .trajectory import Trajectory, _recorder

__all__ = ["simulate", "check_arguments", "Trajectory", "DEFAULT_CONTACT_TOL", "DEFAULT_FORMATION_TOL",
           "DEFAULT_SPEED_TOL"]

DEFAULT_CONTACT_TOL = 1e-3
"""Distance (agent-agent, agent-obstacle, agent-boundary) below which a run stops with a contact."""
DEFAULT_FORMATION_TOL = 1e-4
"""Largest edge error ||q_i - q_j - c_ij|| accepted as converged."""
DEFAULT_SPEED_TOL = 1e-4
"""Largest agent speed |u_i| accepted as converged."""

# Dormand-Prince 5(4): Butcher tableau rows a_s (stages 2..7) and the error weights b - b*.
_A = (
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0

ProgressCallback = Callable[[float, float], None]


def _indicator_function(model: NavModel) -> ca.Function:
    """g(q_old, q_new, tol): the stop indicators of a step from q_old to q_new; g < 0 means an event.

    For each agent pair and each agent-obstacle pair: the smallest distance along the straight
    segment from the old to the new relative position, minus tol (so two agents that swap places
    within one step are caught, not only ones that end a step close).  For each agent: R minus
    ||q_i|| at the new state, minus tol (the ball is convex, so the end points decide).  Order:
    pairs (i < j) row by row, then agent-obstacle (i, t) row by row, then the agents' boundary terms.
    Called with q_old = q_new it gives the distances of one state.
    """
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    q0 = ca.SX.sym("q_old", N * n)
    q1 = ca.SX.sym("q_new", N * n)
    tol = ca.SX.sym("tol")
    a = [q0[i * n:(i + 1) * n] for i in range(N)]
    b = [q1[i * n:(i + 1) * n] for i in range(N)]

    def segment_min(e0, e1):
        de = e1 - e0
        s = ca.fmin(1.0, ca.fmax(0.0, -ca.dot(e0, de) / ca.fmax(ca.dot(de, de), 1e-300)))
        return ca.norm_2(e0 + s * de)

    g = [segment_min(a[i] - a[j], b[i] - b[j]) for i in range(N) for j in range(i + 1, N)]
    g += [segment_min(a[i] - ca.DM(p), b[i] - ca.DM(p)) for i in range(N) for p in sc.obstacles]
    g += [sc.R - ca.norm_2(b[i]) for i in range(N)]
    return ca.Function("indicators", [q0, q1, tol], [ca.vertcat(*g) - tol], ["q_old", "q_new", "tol"], ["g"])


def _convergence_function(model: NavModel) -> ca.Function:
    """c([q; u], tols) = max(max edge error / formation_tol, max |u_i| / speed_tol); converged if c < 1."""
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    qu = ca.SX.sym("qu", 2 * N * n)
    q, u = qu[:N * n], qu[N * n:]
    tols = ca.SX.sym("tols", 2)
    terms = [ca.norm_2(q[i * n:(i + 1) * n] - q[j * n:(j + 1) * n] - ca.DM(c)) / tols[0]
             for i, j, c in sc.edges]
    terms += [ca.norm_2(u[i * n:(i + 1) * n]) / tols[1] for i in range(N)]
    return ca.Function("convergence", [qu, tols], [ca.mmax(ca.vertcat(*terms))], ["qu", "tols"], ["c"])


# cfg input of the step function: [rtol, atol, contact_tol, formation_tol, speed_tol, max_displacement]
_N_CFG = 6


def _step_function(model: NavModel, indicators: ca.Function, convergence: ca.Function) -> ca.Function:
    """One attempted Dormand-Prince step as an MX function calling the model's ``u``.

    Inputs q, k1 = u(q), h, p = [k, K], cfg (see ``_N_CFG``); outputs q_new,
    k7 = u(q_new) (FSAL), the error norm (accept when <= 1), min g(q_new), the
    convergence measure at q_new and the step cap max_displacement / max speed at q_new.
    """
    f = model.functions["u"]
    N, n = model.n_agents, model.dim
    nx = N * n
    q = ca.MX.sym("q", nx)
    k1 = ca.MX.sym("k1", nx)
    h = ca.MX.sym("h")
    p = ca.MX.sym("p", 2)
    cfg = ca.MX.sym("cfg", _N_CFG)
    ks = [k1]
    for row in _A:
        y = q
        for j, a in enumerate(row):
            if a != 0.0:
                y = y + (h * a) * ks[j]
        ks.append(f(y, p))
    q_new = y  # the last row of _A is the 5th-order solution (FSAL)
    err = 0
    for j, e in enumerate(_E):
        if e != 0.0:
            err = err + (h * e) * ks[j]
    scale = cfg[1] + cfg[0] * ca.fmax(ca.fabs(q), ca.fabs(q_new))
    err_norm = ca.sqrt(ca.sumsqr(err / scale) / nx)
    g_min = ca.mmin(indicators(q, q_new, cfg[2]))
    conv = convergence(ca.vertcat(q_new, ks[6]), cfg[3:5])
    k_new = ks[6]
    speed = ca.sqrt(ca.mmax(ca.vertcat(*[ca.sumsqr(k_new[i * n:(i + 1) * n]) for i in range(N)])))
    h_cap = cfg[5] / speed
    return ca.Function(
        "dopri54_step", [q, k1, h, p, cfg], [q_new, k_new, err_norm, g_min, conv, h_cap],
        ["q", "k1", "h", "p", "cfg"], ["q_new", "k_new", "err", "g_min", "conv", "h_cap"],
    )


_FUNCTIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _functions(model: NavModel) -> dict[str, ca.Function]:
    """The simulator's CasADi functions of ``model``, built once per model (a few ms)."""
    cached = _FUNCTIONS.get(model)
    if cached is None or cached["u"] is not model.functions["u"]:
        ind = _indicator_function(model)
        conv = _convergence_function(model)
        cached = {"u": model.functions["u"], "indicators": ind, "convergence": conv,
                  "step": _step_function(model, ind, conv), "record": _recorder(model)}
        _FUNCTIONS[model] = cached
    return cached


class _Stepper:
    """The step function bound to numpy buffers (one trigger per attempted step)."""

    def __init__(self, f: ca.Function, nx: int, params: np.ndarray, cfg: np.ndarray):
        self.q = np.zeros(nx)
        self.k1 = np.zeros(nx)
        self.h = np.zeros(1)
        self.p = np.array(params, dtype=float)
        self.cfg = np.array(cfg, dtype=float)
        self.q_new = np.zeros(nx)
        self.k_new = np.zeros(nx)
        self.err = np.zeros(1)
        self.g_min = np.zeros(1)
        self.conv = np.zeros(1)
        self.h_cap = np.zeros(1)
        self._buf, self.trigger = f.buffer()
        for i, a in enumerate((self.q, self.k1, self.h, self.p, self.cfg)):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self.q_new, self.k_new, self.err, self.g_min, self.conv, self.h_cap)):
            self._buf.set_res(i, memoryview(a))


class _Indicators:
    """The indicator function bound to buffers: ``g = ind(q_old, q_new)`` (q_new defaults to q_old)."""

    def __init__(self, f: ca.Function, nx: int, tol: float):
        self.q_old = np.zeros(nx)
        self.q_new = np.zeros(nx)
        self._tol = np.array([tol], dtype=float)
        self.out = np.zeros(f.nnz_out(0))
        self._buf, self._trigger = f.buffer()
        for i, a in enumerate((self.q_old, self.q_new, self._tol)):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self.out))

    def __call__(self, q_old: np.ndarray, q_new: np.ndarray | None = None) -> np.ndarray:
        self.q_old[:] = np.reshape(q_old, -1)
        self.q_new[:] = self.q_old if q_new is None else np.reshape(q_new, -1)
        self._trigger()
        return self.out


class _Convergence:
    """The convergence measure bound to buffers: ``c = conv(q, u)``; converged when c < 1."""

    def __init__(self, f: ca.Function, nx: int, formation_tol: float, speed_tol: float):
        self.qu = np.zeros(2 * nx)
        self._nx = nx
        self._tols = np.array([formation_tol, speed_tol], dtype=float)
        self.out = np.zeros(1)
        self._buf, self._trigger = f.buffer()
        self._buf.set_arg(0, memoryview(self.qu))
        self._buf.set_arg(1, memoryview(self._tols))
        self._buf.set_res(0, memoryview(self.out))

    def __call__(self, q: np.ndarray, u: np.ndarray) -> float:
        self.qu[:self._nx] = q
        self.qu[self._nx:] = u
        self._trigger()
        return float(self.out[0])


def _check_positive(name: str, value: float | None, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"{name} must be a positive finite number, got {value!r}")


def check_arguments(
    t_final: float = 20.0,
    *,
    method: str = "adaptive",
    dt: float | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    contact_tol: float = DEFAULT_CONTACT_TOL,
    formation_tol: float = DEFAULT_FORMATION_TOL,
    speed_tol: float = DEFAULT_SPEED_TOL,
    max_step: float | None = None,
    max_displacement: float | None = None,
    max_steps: int = 200_000,
) -> int | None:
    """Validate the scalar arguments of :func:`simulate` without a model (the CLI calls it first).

    Parameters
    ----------
    t_final, method, dt, rtol, atol, contact_tol, formation_tol, speed_tol, max_step, \
max_displacement, max_steps
        As in :func:`simulate`.

    Returns
    -------
    int or None
        For ``method="rk4"`` the number of steps ``round(t_final / dt)``, else None.

    Raises
    ------
    ParameterError
        Naming the first argument out of range: a tolerance, time or step that is not a
        positive finite number, a ``dt`` with the adaptive method (or none with RK4), an RK4
        run of zero steps or of more than ``max_steps`` steps (each step is recorded: the
        guard keeps ``dt = 1e-9, t_final = 1e3`` from trying to allocate terabytes).
    """
    if method not in ("adaptive", "rk4"):
        raise ParameterError(f"method must be 'adaptive' or 'rk4', got {method!r}")
    _check_positive("t_final", t_final)
    for name, v in (("rtol", rtol), ("atol", atol), ("contact_tol", contact_tol),
                    ("formation_tol", formation_tol), ("speed_tol", speed_tol)):
        _check_positive(name, v)
    _check_positive("max_step", max_step, allow_none=True)
    _check_positive("max_displacement", max_displacement, allow_none=True)
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ParameterError(f"max_steps must be a positive integer, got {max_steps!r}")
    if method == "adaptive":
        if dt is not None:
            raise ParameterError("dt is for method='rk4'; the adaptive method chooses its own steps")
        return None
    if dt is None:
        raise ParameterError("method='rk4' needs dt")
    _check_positive("dt", dt)
    ratio = float(t_final) / float(dt)
    if not ratio < 2.0 ** 62:
        raise ParameterError(f"t_final / dt = {ratio:.3g} RK4 steps: more than max_steps = {max_steps}")
    n_total = int(round(ratio))
    if n_total < 1:
        raise ParameterError(f"dt = {dt!r} > 2 t_final = {2 * float(t_final):g}: t_final / dt = {ratio:.3g} "
                             "rounds to zero RK4 steps")
    if n_total > max_steps:
        raise ParameterError(f"t_final / dt = {ratio:.3g} RK4 steps: more than max_steps = {max_steps} "
                             "(every step is recorded); use a larger dt or raise max_steps")
    return n_total


def _initial_step(f0: np.ndarray, q0: np.ndarray, rtol: float, atol: float, call_u) -> float:
    """Hairer, Norsett & Wanner's starting step for an order-5 method."""
    scale = atol + np.abs(q0) * rtol
    d0 = float(np.sqrt(np.mean((q0 / scale) ** 2)))
    d1 = float(np.sqrt(np.mean((f0 / scale) ** 2)))
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    try:
        f1 = call_u(q0 + h0 * f0)
    except SingularityError:
        return h0
    d2 = float(np.sqrt(np.mean(((f1 - f0) / scale) ** 2))) / h0
    h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** 0.2
    return min(100 * h0, h1)


def simulate(
    model: NavModel,
    q0: np.ndarray | None = None,
    t_final: float = 20.0,
    *,
    method: Literal["adaptive", "rk4"] = "adaptive",
    dt: float | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    stop_when_converged: bool = True,
    contact_tol: float = DEFAULT_CONTACT_TOL,
    formation_tol: float = DEFAULT_FORMATION_TOL,
    speed_tol: float = DEFAULT_SPEED_TOL,
    max_step: float | None = None,
    max_displacement: float | None = None,
    max_steps: int = 200_000,
    progress: ProgressCallback | None = None,
) -> Trajectory:
    """Integrate the closed loop q_i' = u_i(q) = -K grad_i phi_i(q) from q0.

    Parameters
    ----------
    model : NavModel
        From :func:`navsym.build_model`; its ``u`` (and k, K) define the dynamics.
    q0 : array_like, shape (N, n), optional
        Initial positions (default: the scenario's).
    t_final : float
        End of the time span [0, t_final].
    method : {"adaptive", "rk4"}
        Dormand-Prince 5(4) with error control, or fixed-step classical RK4.
    dt : float, optional
        RK4 step (required for ``method="rk4"``); the run takes exactly
        ``round(t_final / dt)`` steps of size ``dt``.
    rtol, atol : float
        Adaptive error control: a step is accepted when the RMS of
        ``err / (atol + rtol max(|q|, |q_new|))`` is at most 1.
    stop_when_converged : bool
        Stop at the first recorded state where every edge error is below
        ``formation_tol`` and every speed below ``speed_tol``.  Contact and
        leaving the workspace always stop the run.
    contact_tol : float
        Agent-agent / agent-obstacle distance (and agent-boundary distance)
        below which the run stops with a contact (default 1e-3 = d / 200 for the
        paper's d = 0.2).
    formation_tol, speed_tol : float
        The convergence tolerances (defaults 1e-4 each).
    max_step : float, optional
        Largest adaptive step (default t_final).
    max_displacement : float, optional
        Largest distance an agent may move in one adaptive step, estimated
        from its speed at the start of the step (default d / 4), so no step
        can jump across a sensing disc or an obstacle.
    max_steps : int
        Attempted steps after which the adaptive run gives up; for RK4, the largest
        ``round(t_final / dt)`` accepted (every RK4 step is recorded, so this bounds memory).
    progress : callable(t, t_final), optional
        Called after accepted steps (at most every ~0.05 s of wall time).

    Returns
    -------
    Trajectory

    Raises
    ------
    ParameterError
        On bad arguments, before any integration (see :func:`check_arguments`; also ``q0`` of
        the wrong shape or already within ``contact_tol`` of a contact).
    SingularityError
        If ``u`` is undefined at ``q0`` (an agent exactly on another or on an obstacle).

    Example
    -------
    >>> import navsym
    >>> m = navsym.build_model(navsym.load_scenario("triangle"))
    >>> tr = navsym.simulate(m, t_final=30.0)
    >>> tr.stop_reason
    'converged'
    """
    n_rk4 = check_arguments(t_final, method=method, dt=dt, rtol=rtol, atol=atol, contact_tol=contact_tol,
                            formation_tol=formation_tol, speed_tol=speed_tol, max_step=max_step,
                            max_displacement=max_displacement, max_steps=max_steps)
    if not isinstance(model, NavModel):
        raise ParameterError(f"simulate needs a NavModel (navsym.build_model), got {type(model).__name__}")
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    q_start = sc.positions if q0 is None else np.asarray(q0, dtype=float)
    if q_start.shape not in ((N, n), (N * n,)):
        raise ParameterError(f"q0 must have shape ({N}, {n}), got {q_start.shape}")
    if not np.all(np.isfinite(q_start)):
        raise ParameterError("q0 contains non-finite numbers")
    q_start = np.array(q_start, dtype=float).reshape(N * n)
    if "u" not in model.functions:
        raise ParameterError("the model has no 'u' function (build it with names including 'u')")

    funcs = _functions(model)
    nx = N * n
    indicators = _Indicators(funcs["indicators"], nx, contact_tol)
    g0 = indicators(q_start).copy()
    if np.any(g0 < 0):
        raise ParameterError(
            "q0 is already within the contact tolerance: " + _describe_event(sc, g0, contact_tol)
        )
    convergence = _Convergence(funcs["convergence"], nx, formation_tol, speed_tol)
    t0 = time.perf_counter()
    if method == "adaptive":
        cfg = [rtol, atol, contact_tol, formation_tol, speed_tol,
               sc.d / 4 if max_displacement is None else max_displacement]
        rec = _run_adaptive(model, funcs["step"], cfg, q_start, float(t_final), stop_when_converged,
                            indicators, max_step or float(t_final), max_steps, progress)
    else:
        rec = _run_rk4(model, q_start, float(t_final), float(dt), n_rk4, stop_when_converged, indicators,
                       convergence, progress)
    wall = time.perf_counter() - t0

    contact = None
    if rec["reason"] in ("contact", "left_workspace"):
        contact = _contact_info(sc, rec["g_event"], contact_tol)
    info = dict(
        method=method, rtol=rtol, atol=atol, dt=dt, t_final=float(t_final),
        stop_when_converged=bool(stop_when_converged), contact_tol=contact_tol,
        formation_tol=formation_tol, speed_tol=speed_tol, n_steps=rec["n_steps"],
        n_rejected=rec["n_rejected"], n_u_evals=rec["n_evals"], wall_seconds=wall,
        backend=model.backend, message=rec.get("message", ""),
    )
    return Trajectory.from_run(model, rec["times"], rec["positions"], rec["reason"], contact, info,
                               recorder=funcs["record"])


# -- adaptive --------------------------------------------------------------------------------------

def _run_adaptive(model, step_fn, cfg, q0, t_final, stop_when_converged, indicators, max_step,
                  max_steps, progress) -> dict:
    nx = q0.size
    step = _Stepper(step_fn, nx, model.params, cfg)
    rtol, atol = cfg[0], cfg[1]
    k1 = model.call("u", q0)
    h = min(_initial_step(k1, q0, rtol, atol, lambda q: model.call("u", q)), max_step)
    n_evals = 2
    speed = float(np.sqrt(np.max(np.sum(k1.reshape(-1, model.dim) ** 2, axis=1))))
    h_cap = cfg[5] / speed if speed > 0 else max_step
    times = [0.0]
    states = [q0.copy()]
    t = 0.0
    n_steps = n_rejected = attempts = 0
    reason, message, g_event = "time_limit", "", None
    sq, sk1, sh = step.q, step.k1, step.h
    sq[:] = q0
    sk1[:] = k1
    q_new, k_new, err, g_min, conv, cap = step.q_new, step.k_new, step.err, step.g_min, step.conv, step.h_cap
    trigger = step.trigger
    end_tol = 1e-13 * max(1.0, t_final)
    last_report = time.perf_counter()
    while True:
        remaining = t_final - t
        if remaining <= end_tol:
            reason = "time_limit"
            break
        if attempts >= max_steps:
            reason, message = "integration_failed", f"gave up after {max_steps} attempted steps at t = {t:.6g}"
            break
        if h > h_cap:
            h = h_cap
        if h > max_step:
            h = max_step
        last = h >= remaining
        if last:
            h = remaining
        sh[0] = h
        trigger()
        attempts += 1
        n_evals += 6
        e = err[0]
        if not e <= 1.0:  # also catches NaN: u undefined inside the step (exact contact)
            n_rejected += 1
            h *= _MIN_FACTOR if e != e or e == math.inf else max(_MIN_FACTOR, _SAFETY * e ** -0.2)
            if h < 1e-14 * max(1.0, t):
                reason = "integration_failed"
                message = f"step size underflow at t = {t:.6g} (h = {h:.3g})"
                break
            continue
        if g_min[0] < 0.0:
            h_ok, evals = _locate_event(step, h)
            n_evals += evals
            if h_ok > 0.0:
                sh[0] = h_ok
                trigger()
                n_evals += 6
                t += h_ok
                times.append(t)
                states.append(q_new.copy())
                n_steps += 1
            g_event = _event_indicators(step, h, indicators)
            reason = "event"
            break
        n_steps += 1
        t = t_final if last else t + h
        sq[:] = q_new
        sk1[:] = k_new
        states.append(sq.copy())
        times.append(t)
        if stop_when_converged and conv[0] < 1.0:
            reason = "converged"
            break
        h_cap = cap[0]
        h *= _MAX_FACTOR if e == 0.0 else min(_MAX_FACTOR, max(_MIN_FACTOR, _SAFETY * e ** -0.2))
        if progress is not None:
            now = time.perf_counter()
            if now - last_report > 0.05:
                progress(t, t_final)
                last_report = now
    if progress is not None:
        progress(t, t_final)
    positions = np.array(states).reshape(len(states), model.n_agents, model.dim)
    if reason == "event":
        reason = _event_reason(model.scenario, g_event)
    return dict(times=np.array(times), positions=positions, reason=reason, message=message,
                n_steps=n_steps, n_rejected=n_rejected, n_evals=n_evals, g_event=g_event)


def _locate_event(step: _Stepper, h_bad: float) -> tuple[float, int]:
    """Largest step h in [0, h_bad) whose end state has every indicator >= 0 (bisection).

    The step's start state is in ``step.q``; ``h_bad`` ends past the event.
    """
    lo, hi = 0.0, h_bad
    evals = 0
    while hi - lo > 1e-12 * h_bad:
        mid = 0.5 * (lo + hi)
        step.h[0] = mid
        step.trigger()
        evals += 6
        if step.g_min[0] >= 0.0 and step.err[0] <= 1.0:
            lo = mid
        else:
            hi = mid
    return lo, evals


def _event_indicators(step: _Stepper, h: float, indicators: _Indicators) -> np.ndarray:
    """The indicators just past the event: the step of length h from step.q (the first event end)."""
    step.h[0] = h
    step.trigger()
    if np.all(np.isfinite(step.q_new)):
        g = indicators(step.q, step.q_new).copy()
        if np.all(np.isfinite(g)) and g.min() < 0:
            return g
    # u undefined past the event (exact contact): the closest pair at the last good state decides.
    return indicators(step.q).copy()


def _event_reason(sc: Scenario, g_event: np.ndarray) -> str:
    i = int(np.argmin(g_event))
    n_pair = sc.n_agents * (sc.n_agents - 1) // 2
    return "left_workspace" if i >= n_pair + sc.n_agents * sc.n_obstacles else "contact"


# -- RK4 -------------------------------------------------------------------------------------------

def _run_rk4(model, q0, t_final, dt, n_total, stop_when_converged, indicators, convergence, progress) -> dict:
    """Exactly n_total = round(t_final / dt) classical RK4 steps (fewer only if an event stops the run)."""
    call_u = model.call
    half, sixth = 0.5 * dt, dt / 6.0

    def rk4(qq: np.ndarray, k1: np.ndarray, h: float) -> np.ndarray:
        b = call_u("u", qq + (0.5 * h) * k1)
        c = call_u("u", qq + (0.5 * h) * b)
        e = call_u("u", qq + h * c)
        return qq + (h / 6.0) * (k1 + 2.0 * b + 2.0 * c + e)

    def outside(qq: np.ndarray, q_from: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(qq))) and float(indicators(q_from, qq).min()) >= 0.0

    times = np.arange(n_total + 1) * dt
    states = np.empty((n_total + 1, q0.size))
    states[0] = q0
    q = q0.copy()
    k1 = call_u("u", q)
    n_evals = 1
    reason, g_event, done = "time_limit", None, n_total
    last_report = time.perf_counter()
    for s in range(n_total):
        try:
            k2 = call_u("u", q + half * k1)
            k3 = call_u("u", q + half * k2)
            k4 = call_u("u", q + dt * k3)
            q_next = q + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            ok = outside(q_next, q)
            k_next = call_u("u", q_next) if ok else None
        except SingularityError:
            ok = False
        n_evals += 4
        if not ok:
            # Shorten the last step by bisection so the recorded state stays outside the tolerance.
            lo, hi = 0.0, dt
            while hi - lo > 1e-12 * dt:
                mid = 0.5 * (lo + hi)
                try:
                    good = outside(rk4(q, k1, mid), q)
                except SingularityError:
                    good = False
                n_evals += 3
                lo, hi = (mid, hi) if good else (lo, mid)
            done = s
            if lo > 0.0:
                states[s + 1] = rk4(q, k1, lo)
                times[s + 1] = times[s] + lo
                done = s + 1
            try:
                q_bad = rk4(q, k1, hi)
                g_event = indicators(q, q_bad).copy() if np.all(np.isfinite(q_bad)) else None
            except SingularityError:
                g_event = None
            if g_event is None or not g_event.min() < 0:
                g_event = indicators(states[done]).copy()
            reason = "event"
            break
        q, k1 = q_next, k_next
        states[s + 1] = q
        if stop_when_converged:
            if convergence(q, k1) < 1.0:
                done = s + 1
                reason = "converged"
                break
        if progress is not None and time.perf_counter() - last_report > 0.05:
            progress(float(times[s + 1]), t_final)
            last_report = time.perf_counter()
    if progress is not None:
        progress(float(times[done]), t_final)
    positions = states[:done + 1].reshape(done + 1, model.n_agents, model.dim)
    if reason == "event":
        reason = _event_reason(model.scenario, g_event)
    return dict(times=times[:done + 1].copy(), positions=positions, reason=reason, n_steps=done,
                n_rejected=0, n_evals=n_evals, g_event=g_event)



# -- reporting the event ---------------------------------------------------------------------------

def _contact_info(sc, g: np.ndarray | None, contact_tol: float) -> dict | None:
    """Which pair (or agent and boundary) triggered the stop: the smallest indicator."""
    if g is None:
        return None
    N, s = sc.n_agents, sc.n_obstacles
    i = int(np.argmin(g))
    distance = float(g[i]) + contact_tol
    n_pair = N * (N - 1) // 2
    names = sc.agent_names
    if i < n_pair:
        a, b = _pair_from_index(N, i)
        return {"kind": "agent-agent", "agents": [a, b], "obstacle": None, "distance": distance,
                "label": f"agents {names[a]} and {names[b]}"}
    i -= n_pair
    if i < N * s:
        a, t = divmod(i, s)
        return {"kind": "agent-obstacle", "agents": [a], "obstacle": t, "distance": distance,
                "label": f"agent {names[a]} and obstacle {t}"}
    a = i - N * s
    return {"kind": "agent-boundary", "agents": [a], "obstacle": None, "distance": distance,
            "label": f"agent {names[a]} and the workspace boundary"}


def _pair_from_index(N: int, k: int) -> tuple[int, int]:
    for i in range(N):
        row = N - 1 - i
        if k < row:
            return i, i + 1 + k
        k -= row
    raise IndexError(k)


def _describe_event(sc, g: np.ndarray, contact_tol: float) -> str:
    info = _contact_info(sc, g, contact_tol)
    return f"{info['label']} at distance {info['distance']:.3g} < contact_tol = {contact_tol:g}"
