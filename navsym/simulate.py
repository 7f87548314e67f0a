"""Closed-loop simulation q' = u(q) with the model's own functions.

Two integrators, both driven by the model's ``u`` (compiled C or the SX
virtual machine, whichever the model holds; the dynamics exist once):

* ``method="adaptive"``: the Dormand-Prince 5(4) pair with error control
  (scipy's norm: RMS of ``err / (atol + rtol max(|q|, |q_new|))``; FSAL).
  One attempted step is one call of a CasADi MX function that evaluates the
  six new stages by calling ``model.functions["u"]``, the error norm and the
  stop indicators along the step's dense output, through ``Function.buffer()`` (see :mod:`navsym.model`).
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
  (or the controller undefined, which happens only at exact contact) anywhere
  along a step, not only at its ends.  The path of a step is the integrator's own
  continuous solution: the Dormand-Prince dense output (a quartic in the step
  fraction) or, for RK4, the cubic Hermite interpolant with u at both ends.  Each
  path is sampled at 5 points and a rigorous lower bound of its distances between
  them is computed (chord distance minus Delta^2/8 max|e''|, see
  :func:`_curve_indicator_function`); an undecided path is bisected until the bound
  or a sample decides.  So a step is accepted only if its whole path provably stays
  outside the tolerance.  (This is a statement about the interpolant; the exact
  solution differs from it by the integration error, ~rtol for the adaptive method.)
  The step into contact is shortened by bisection so that the last recorded step
  stays outside the tolerance; the pair is named in ``Trajectory.contact``, with a
  distance below ``contact_tol`` attained on the rejected path.
  A collision is reported, never integrated through.
* ``left_workspace``: an agent within ``contact_tol`` of the boundary sphere
  ``||q|| = R`` or beyond it, along the path (located the same way).
* ``converged`` (only if ``stop_when_converged``): every edge error
  ``||q_i - q_j - c_ij||`` below ``formation_tol`` and every ``|u_i|`` below
  ``speed_tol``.
* ``time_limit``: ``t_final`` reached.
* ``integration_failed``: the adaptive step size underflowed or ``max_steps``
  were taken (never seen on the built-ins; the message says why).
"""

from __future__ import annotations

import functools
import math
import time
import weakref
from collections.abc import Callable
from typing import Literal

import casadi as ca
import numpy as np

from .build import compile_functions, compile_library, generate_source
from .errors import BuildError, ParameterError, SingularityError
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
# Dense output of the pair (Shampine's quartic): over a step of length h from q with stages
# k_1..k_7, q(t + theta h) = q + h sum_j theta^j sum_s k_s _P[s][j - 1], theta in [0, 1]; at
# theta = 1 the rows sum to the 5th-order weights b (the last row of _A).
_P = (
    (1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
    (0.0, 0.0, 0.0, 0.0),
    (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
    (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
    (0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632),
    (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
    (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423),
)
_DEG = 4
"""Degree of the step interpolants whose distances are certified (RK4's cubic Hermite is padded)."""
_SEGMENTS = 4
"""The interpolant is sampled at theta = j / _SEGMENTS; the chords between samples are checked."""
_MAX_SPLITS = 40
"""Bisections of an undecided step interpolant before its (round-off level) margin is ignored."""

ProgressCallback = Callable[[float, float], None]


def _curve_indicator_function(model: NavModel) -> ca.Function:
    """g(C, tol): certified and sampled stop indicators along a polynomial path; g < 0 means an event.

    The path is q(theta) = sum_k C_k theta^k, theta in [0, 1], k = 0.._DEG (C is the flat
    concatenation of the C_k, each of length N n): a step's interpolant, or a constant (C_0 = q,
    the rest 0) for one state.  For each agent pair and agent-obstacle pair the relative position
    e(theta) is a polynomial with coefficients e_k; for each agent its boundary term uses q_i(theta).

    Outputs, in the order pairs (i < j) row by row, agent-obstacle (i, t) row by row, boundary:

    * ``sample``: the smallest distance at theta = j / _SEGMENTS (j = 0.._SEGMENTS) minus tol, and
      R - max_j ||q_i(theta_j)|| - tol: distances actually attained on the path.
    * ``cert``: a lower bound of the distance over the *whole* path minus tol.  Between two samples
      the path deviates from its chord by at most Delta^2 / 8 max ||e''|| (Delta = 1 / _SEGMENTS;
      the linear-interpolation remainder, valid for vector functions), and ||e''(theta)|| <= B =
      sum_k k (k - 1) ||e_k|| on [0, 1].  So the distance is at least min over chords of the
      chord's distance (a closed form) minus Delta^2 B / 8; for the boundary, ||q_i(theta)|| is at
      most the larger end norm of its chord (the ball is convex) plus the same margin.

    ``cert >= 0`` proves that the path stays outside the tolerance; ``sample < 0`` proves it does not.
    """
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    nx = N * n
    C = ca.SX.sym("C", (_DEG + 1) * nx)
    tol = ca.SX.sym("tol")
    thetas = [j / _SEGMENTS for j in range(_SEGMENTS + 1)]
    margin_factor = 1.0 / (8.0 * _SEGMENTS ** 2)

    def coefficients(i: int) -> list:
        return [C[k * nx + i * n:k * nx + (i + 1) * n] for k in range(_DEG + 1)]

    def points(cs: list) -> list:
        return [cs[0] + sum((th ** k) * cs[k] for k in range(1, _DEG + 1)) for th in thetas]

    def bend(cs: list) -> ca.SX:
        return sum(k * (k - 1) * ca.norm_2(cs[k]) for k in range(2, _DEG + 1))

    def segment_min(e0, e1):
        de = e1 - e0
        s = ca.fmin(1.0, ca.fmax(0.0, -ca.dot(e0, de) / ca.fmax(ca.dot(de, de), 1e-300)))
        return ca.norm_2(e0 + s * de)

    def distance(cs: list) -> tuple:
        P = points(cs)
        chords = ca.mmin(ca.vertcat(*[segment_min(P[j], P[j + 1]) for j in range(_SEGMENTS)]))
        return chords - margin_factor * bend(cs), ca.mmin(ca.vertcat(*[ca.norm_2(x) for x in P]))

    def boundary(cs: list) -> tuple:
        far = ca.mmax(ca.vertcat(*[ca.norm_2(x) for x in points(cs)]))
        return sc.R - far - margin_factor * bend(cs), sc.R - far

    agents = [coefficients(i) for i in range(N)]
    terms = [distance([a - b for a, b in zip(agents[i], agents[j])]) for i in range(N) for j in range(i + 1, N)]
    terms += [distance([agents[i][0] - ca.DM(p)] + agents[i][1:]) for i in range(N) for p in sc.obstacles]
    terms += [boundary(agents[i]) for i in range(N)]
    cert = ca.vertcat(*[c for c, _ in terms]) - tol
    sample = ca.vertcat(*[x for _, x in terms]) - tol
    return ca.Function("curve_indicators", [C, tol], [cert, sample], ["C", "tol"], ["cert", "sample"])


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


def _step_function(model: NavModel, curve: ca.Function, convergence: ca.Function,
                   u: ca.Function | None = None, quick: ca.Function | None = None) -> ca.Function:
    """One attempted Dormand-Prince step as an MX function calling the model's ``u``.

    Inputs q, k1 = u(q), h, p = [k, K], cfg (see ``_N_CFG``); outputs q_new,
    k7 = u(q_new) (FSAL), the error norm (accept when <= 1), the smallest certified
    indicator of the step's dense output (see :func:`_curve_indicator_function`), the
    sampled indicators, the dense output's coefficients C, the convergence measure at q_new
    and the step cap max_displacement / max speed at q_new.

    With ``quick`` (the compiled loop): the outputs are q_new, k_new, err, quick(C, tol), C, conv and
    h_cap; the chord indicators are left to a separate call (``curve`` is unused).
    """
    f = model.functions["u"] if u is None else u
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
    dense = [q] + [h * sum(_P[s][j] * ks[s] for s in range(7) if _P[s][j] != 0.0) for j in range(_DEG)]
    C = ca.vertcat(*dense)
    conv = convergence(ca.vertcat(q_new, ks[6]), cfg[3:5])
    k_new = ks[6]
    speed = ca.sqrt(ca.mmax(ca.vertcat(*[ca.sumsqr(k_new[i * n:(i + 1) * n]) for i in range(N)])))
    h_cap = cfg[5] / speed
    if quick is not None:
        return ca.Function("dopri54_step", [q, k1, h, p, cfg],
                           [q_new, k_new, err_norm, quick(C, cfg[2]), C, conv, h_cap],
                           ["q", "k1", "h", "p", "cfg"], ["q_new", "k_new", "err", "quick", "C", "conv", "h_cap"])
    cert, sample = curve(C, cfg[2])
    return ca.Function(
        "dopri54_step", [q, k1, h, p, cfg], [q_new, k_new, err_norm, ca.mmin(cert), sample, C, conv, h_cap],
        ["q", "k1", "h", "p", "cfg"], ["q_new", "k_new", "err", "cert_min", "sample", "C", "conv", "h_cap"],
    )


_FUNCTIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_BY_U: dict[int, dict[str, ca.Function]] = {}


def _functions(model: NavModel) -> dict[str, ca.Function]:
    """The simulator's CasADi functions of ``model``, built once per model (a few ms; for the compiled
    backend the path indicators are compiled C too, cached by content like the model).

    Models that share their ``u`` (``model.with_k``: same geometry, k is a runtime parameter) share
    these functions too, so a sweep over k builds them once.
    """
    cached = _FUNCTIONS.get(model)
    if cached is None:
        shared = _BY_U.get(id(model.functions["u"]))
        if shared is not None and shared["u"] is model.functions["u"]:
            _FUNCTIONS[model] = cached = shared
    if cached is None or cached["u"] is not model.functions["u"]:
        curve = _curve_indicator_function(model)
        if model.backend == "compiled" and model.build_info is not None:
            # Checked at every attempted step: compiled next to the model (same cache root).
            compiled, _ = compile_functions([curve], cache=model.build_info.path.parent.parent,
                                            name="navsym_curve_indicators")
            curve = compiled[curve.name()]
        conv = _convergence_function(model)
        cached = {"u": model.functions["u"], "curve": curve, "convergence": conv,
                  "step": _step_function(model, curve, conv), "record": _recorder(model)}
        _FUNCTIONS[model] = cached
        _BY_U[id(model.functions["u"])] = cached  # holds u, so the id is not reused while cached
    return cached


class _Stepper:
    """The step function bound to numpy buffers (one trigger per attempted step)."""

    def __init__(self, f: ca.Function, nx: int, n_ind: int, params: np.ndarray, cfg: np.ndarray):
        self.q = np.zeros(nx)
        self.k1 = np.zeros(nx)
        self.h = np.zeros(1)
        self.p = np.array(params, dtype=float)
        self.cfg = np.array(cfg, dtype=float)
        self.q_new = np.zeros(nx)
        self.k_new = np.zeros(nx)
        self.err = np.zeros(1)
        self.cert_min = np.zeros(1)
        self.sample = np.zeros(n_ind)
        self.C = np.zeros((_DEG + 1) * nx)
        self.conv = np.zeros(1)
        self.h_cap = np.zeros(1)
        self._buf, self.trigger = f.buffer()
        for i, a in enumerate((self.q, self.k1, self.h, self.p, self.cfg)):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self.q_new, self.k_new, self.err, self.cert_min, self.sample, self.C, self.conv,
                               self.h_cap)):
            self._buf.set_res(i, memoryview(a))


class _Indicators:
    """The curve indicators bound to buffers, with the decision procedure for one path.

    ``state(q)`` gives the sampled indicators of one state; ``path(C)`` decides whether the
    polynomial path with coefficients C (shape (_DEG + 1, N n)) stays outside the tolerance.
    """

    def __init__(self, f: ca.Function, nx: int, tol: float):
        self.nx = nx
        self.C = np.zeros((_DEG + 1, nx))
        self._tol = np.array([tol], dtype=float)
        self.cert = np.zeros(f.nnz_out(0))
        self.sample = np.zeros(f.nnz_out(1))
        self._buf, self._trigger = f.buffer()
        self._buf.set_arg(0, memoryview(self.C.reshape(-1)))
        self._buf.set_arg(1, memoryview(self._tol))
        self._buf.set_res(0, memoryview(self.cert))
        self._buf.set_res(1, memoryview(self.sample))
        self.n_splits = 0

    def state(self, q: np.ndarray) -> np.ndarray:
        """Sampled indicators (distances minus tol) of one state."""
        self.C[:] = 0.0
        self.C[0] = np.reshape(q, -1)
        self._trigger()
        return self.sample.copy()

    def path(self, C: np.ndarray) -> np.ndarray | None:
        """None if the path is certified outside the tolerance, else sampled indicators with an entry < 0
        (for a non-finite path: the start state's indicators).

        The interval is bisected (the polynomial re-expanded on each half, the margin shrinking
        4-fold per split) while neither the certificate nor a sample decides, up to
        ``_MAX_SPLITS`` levels, beyond which the undecided margin is round-off and ignored.
        """
        if not np.all(np.isfinite(C)):
            # u undefined inside the step (exact contact): an event; the start state's closest pair names it.
            return self.state(np.reshape(C, (_DEG + 1, self.nx))[0])
        stack = [(np.array(C, dtype=float).reshape(_DEG + 1, self.nx), 0)]
        while stack:
            coeffs, depth = stack.pop()
            self.C[:] = coeffs
            self._trigger()
            if self.cert.min() >= 0.0:
                continue
            if self.sample.min() < 0.0:
                return self.sample.copy()
            if depth >= _MAX_SPLITS:
                continue
            self.n_splits += 1
            stack.append((_reparametrize(coeffs, 0.5, 1.0), depth + 1))
            stack.append((_reparametrize(coeffs, 0.0, 0.5), depth + 1))
        return None


def _reparametrize(C: np.ndarray, a: float, b: float) -> np.ndarray:
    """Coefficients of s -> q(a + (b - a) s), s in [0, 1], for q(theta) = sum_k C[k] theta^k."""
    deg = C.shape[0] - 1
    w = b - a
    out = np.zeros_like(C)
    for k in range(deg + 1):
        for j in range(k + 1):
            out[j] += math.comb(k, j) * a ** (k - j) * w ** j * C[k]
    return out


def _hermite(q0: np.ndarray, v0: np.ndarray, q1: np.ndarray, v1: np.ndarray, h: float) -> np.ndarray:
    """Coefficients (padded to degree _DEG) of the cubic Hermite path with q, q' = v at both ends of a step h."""
    C = np.zeros((_DEG + 1, q0.size))
    C[0] = q0
    C[1] = h * v0
    C[2] = 3.0 * (q1 - q0) - h * (2.0 * v0 + v1)
    C[3] = 2.0 * (q0 - q1) + h * (v0 + v1)
    return C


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
    native_loop: bool = True,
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
        Called after accepted steps (at most every ~0.05 s of wall time; with the compiled loop,
        every 256 steps and at the end).
    native_loop : bool
        For the compiled backend, run the adaptive loop in C (default; the same steps as the
        Python loop, which ``native_loop=False`` selects and the interpreted backend uses).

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
    # The indicator buffers are bound once per model and tolerance (binding costs ~0.1 ms a run).
    key = ("indicators", float(contact_tol))
    indicators = funcs.get(key)
    if indicators is None:
        indicators = funcs[key] = _Indicators(funcs["curve"], nx, contact_tol)
    g0 = indicators.state(q_start)
    if np.any(g0 < 0):
        raise ParameterError(
            "q0 is already within the contact tolerance: " + _describe_event(sc, g0, contact_tol)
        )
    t0 = time.perf_counter()
    if method == "adaptive":
        cfg = [rtol, atol, contact_tol, formation_tol, speed_tol,
               sc.d / 4 if max_displacement is None else max_displacement]
        native = _native_loop(model) if native_loop else None
        run = _run_adaptive if native is None else functools.partial(_run_native, model, native)
        rec = (run(model, funcs["step"], cfg, q_start, float(t_final), stop_when_converged, indicators,
                   max_step or float(t_final), max_steps, progress) if native is None else
               run(funcs["step"], cfg, q_start, float(t_final), stop_when_converged, indicators,
                   max_step or float(t_final), max_steps, progress))
    else:
        convergence = _Convergence(funcs["convergence"], nx, formation_tol, speed_tol)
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
    if "record" in rec:  # recorded in C along the run: the same quantities as Trajectory.from_run
        N, s, E = model.n_agents, sc.n_obstacles, len(sc.edges)
        P = N * (N - 1) // 2
        vals = rec["record"]
        T = vals.shape[0]
        o = 4 + 2 * N
        arrays = dict(times=rec["times"], positions=rec["positions"], phi=vals[:, 0], gamma_d=vals[:, 1],
                      beta=vals[:, 2], S=vals[:, 3], phi_i=vals[:, 4:4 + N], speeds=vals[:, 4 + N:o],
                      edge_errors=vals[:, o:o + E], pairs=_pairs(N), pair_distances=vals[:, o + E:o + E + P],
                      obstacle_distances=vals[:, o + E + P:o + E + P + N * s].reshape(T, N, s),
                      boundary_distances=vals[:, o + E + P + N * s:o + E + P + N * s + N])
        tr = Trajectory(sc, arrays, rec["reason"], contact, info)
    else:
        tr = Trajectory.from_run(model, rec["times"], rec["positions"], rec["reason"], contact, info,
                                 recorder=funcs["record"])
    # The integrator's continuous solution, for robustness along the whole run (navsym.properties):
    # step s covers [times[s], times[s + 1]] as q(theta) = sum_j dense[s, j] theta^j, theta in [0, 1]
    # (flat positions).  Not part of the saved file (a reloaded Trajectory has no dense output).
    tr.dense = rec["dense"]
    return tr


# -- adaptive --------------------------------------------------------------------------------------

def _run_adaptive(model, step_fn, cfg, q0, t_final, stop_when_converged, indicators, max_step,
                  max_steps, progress) -> dict:
    nx = q0.size
    step = _Stepper(step_fn, nx, indicators.sample.size, model.params, cfg)
    rtol, atol = cfg[0], cfg[1]
    k1 = model.call("u", q0)
    h = min(_initial_step(k1, q0, rtol, atol, lambda q: model.call("u", q)), max_step)
    n_evals = 2
    speed = float(np.sqrt(np.max(np.sum(k1.reshape(-1, model.dim) ** 2, axis=1))))
    h_cap = cfg[5] / speed if speed > 0 else max_step
    times = [0.0]
    states = [q0.copy()]
    dense: list[np.ndarray] = []
    t = 0.0
    n_steps = n_rejected = attempts = 0
    reason, message, g_event = "time_limit", "", None
    sq, sk1, sh = step.q, step.k1, step.h
    sq[:] = q0
    sk1[:] = k1
    q_new, k_new, err, cert_min, conv, cap = step.q_new, step.k_new, step.err, step.cert_min, step.conv, step.h_cap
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
        if cert_min[0] < 0.0 and (g_bad := indicators.path(step.C)) is not None:
            h_ok, evals = _locate_event(step, h, indicators)
            n_evals += evals
            if h_ok > 0.0:
                sh[0] = h_ok
                trigger()
                n_evals += 6
                t += h_ok
                times.append(t)
                states.append(q_new.copy())
                dense.append(step.C.copy())
                n_steps += 1
            g_event = g_bad
            reason = "event"
            break
        n_steps += 1
        t = t_final if last else t + h
        sq[:] = q_new
        sk1[:] = k_new
        states.append(sq.copy())
        dense.append(step.C.copy())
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
                n_steps=n_steps, n_rejected=n_rejected, n_evals=n_evals, g_event=g_event,
                dense=np.array(dense).reshape(len(dense), _DEG + 1, nx))


def _locate_event(step: _Stepper, h_bad: float, indicators: _Indicators) -> tuple[float, int]:
    """Largest step h in [0, h_bad) whose whole dense output is certified outside the tolerance (bisection).

    The step's start state is in ``step.q``; the dense output of ``h_bad`` reaches the event.
    """
    lo, hi = 0.0, h_bad
    evals = 0
    while hi - lo > 1e-12 * h_bad:
        mid = 0.5 * (lo + hi)
        step.h[0] = mid
        step.trigger()
        evals += 6
        if step.err[0] <= 1.0 and (step.cert_min[0] >= 0.0 or indicators.path(step.C) is None):
            lo = mid
        else:
            hi = mid
    return lo, evals


def _event_reason(sc: Scenario, g_event: np.ndarray) -> str:
    i = int(np.argmin(g_event))
    n_pair = sc.n_agents * (sc.n_agents - 1) // 2
    return "left_workspace" if i >= n_pair + sc.n_agents * sc.n_obstacles else "contact"


# -- RK4 -------------------------------------------------------------------------------------------

def _run_rk4(model, q0, t_final, dt, n_total, stop_when_converged, indicators, convergence, progress) -> dict:
    """Exactly n_total = round(t_final / dt) classical RK4 steps (fewer only if an event stops the run).

    Each step's path is the cubic Hermite interpolant through its end states with the slopes
    u at both ends; contact is decided on that path (see :meth:`_Indicators.path`).
    """
    call_u = model.call

    def rk4(qq: np.ndarray, k1: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        b = call_u("u", qq + (0.5 * h) * k1)
        c = call_u("u", qq + (0.5 * h) * b)
        e = call_u("u", qq + h * c)
        q_end = qq + (h / 6.0) * (k1 + 2.0 * b + 2.0 * c + e)
        return q_end, call_u("u", q_end)

    def event(qq: np.ndarray, k1: np.ndarray, h: float) -> np.ndarray | None:
        """None if the step of length h from qq stays outside the tolerance, else indicators past it."""
        try:
            q_end, k_end = rk4(qq, k1, h)
        except SingularityError:
            return indicators.state(qq)
        return indicators.path(_hermite(qq, k1, q_end, k_end, h))

    times = np.arange(n_total + 1) * dt
    states = np.empty((n_total + 1, q0.size))
    states[0] = q0
    slopes = np.empty((n_total + 1, q0.size))
    q = q0.copy()
    k1 = call_u("u", q)
    slopes[0] = k1
    n_evals = 1
    reason, g_event, done = "time_limit", None, n_total
    last_report = time.perf_counter()
    for s in range(n_total):
        try:
            q_next, k_next = rk4(q, k1, dt)
            g_bad = indicators.path(_hermite(q, k1, q_next, k_next, dt))
        except SingularityError:
            g_bad = indicators.state(q)
        n_evals += 4
        if g_bad is not None:
            # Shorten the last step by bisection so the recorded path stays outside the tolerance.
            lo, hi = 0.0, dt
            while hi - lo > 1e-12 * dt:
                mid = 0.5 * (lo + hi)
                n_evals += 4
                lo, hi = (mid, hi) if event(q, k1, mid) is None else (lo, mid)
            done = s
            if lo > 0.0:
                states[s + 1], slopes[s + 1] = rk4(q, k1, lo)
                times[s + 1] = times[s] + lo
                done = s + 1
            g_event = g_bad
            reason = "event"
            break
        q, k1 = q_next, k_next
        states[s + 1] = q
        slopes[s + 1] = k1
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
    steps = np.diff(times[:done + 1])
    dense = np.array([_hermite(states[s], slopes[s], states[s + 1], slopes[s + 1], steps[s]) for s in range(done)])
    return dict(times=times[:done + 1].copy(), positions=positions, reason=reason, n_steps=done,
                n_rejected=0, n_evals=n_evals, g_event=g_event,
                dense=dense.reshape(done, _DEG + 1, q0.size))


# -- reporting the event ---------------------------------------------------------------------------

def _contact_info(sc, g: np.ndarray | None, contact_tol: float) -> dict | None:
    """Which pair (or agent and boundary) triggered the stop: the smallest indicator.

    All indicators >= 0 means the event was u undefined inside the step (exact contact, see
    :meth:`_Indicators.path`): then the pair is the closest one at the step's start and the
    label says so instead of claiming a distance below the tolerance.
    """
    if g is None:
        return None
    info = _closest(sc, g, contact_tol)
    info["u_undefined"] = bool(np.min(g) >= 0.0)
    if info["u_undefined"]:
        info["label"] += " (u undefined inside the step: exact contact; distance at the step's start)"
    return info


def _closest(sc, g: np.ndarray, contact_tol: float) -> dict:
    N, s = sc.n_agents, sc.n_obstacles
    i = int(np.argmin(g))
    distance = float(g[i]) + contact_tol
    n_pair = N * (N - 1) // 2
    names = sc.agent_names
    if i < n_pair:
        a, b = _pair_from_index(N, i)
        return {"kind": "agent-agent", "agents": [a, b], "obstacle": None, "obstacle_name": None,
                "distance": distance,
                "label": f"agents {names[a]} and {names[b]}"}
    i -= n_pair
    if i < N * s:
        a, t = divmod(i, s)
        name = sc.obstacle_names[t]
        return {"kind": "agent-obstacle", "agents": [a], "obstacle": t, "obstacle_name": name,
                "distance": distance, "label": f"agent {names[a]} and obstacle {name}"}
    a = i - N * s
    return {"kind": "agent-boundary", "agents": [a], "obstacle": None, "obstacle_name": None,
            "distance": distance,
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
    rel = ">=" if info["u_undefined"] else "<"
    return f"{info['label']} at distance {info['distance']:.3g} {rel} contact_tol = {contact_tol:g}"


# -- compiled stepping loop --------------------------------------------------------------------------
#
# For the compiled backend the whole adaptive loop (step-size control, error test, FSAL, the
# certified path indicator of every step, the convergence stop and the recording of phi, S, ...)
# runs in C: the step function and the recorder are generated by CasADi from the model's SX
# functions, and a small driver written here (_DRIVER_C) calls them.  The driver returns to Python
# only when a step's certificate is undecided (cert < 0: the path decision and the event location
# below are the same Python code as before), when its output buffers are full, or at the end.
# Same arithmetic as _run_adaptive, so both loops take the same steps (tested to round-off).

_DRIVER_C = r"""
#include <math.h>
#include <string.h>

#define NS_TIME_LIMIT 0
#define NS_CONVERGED 1
#define NS_CANDIDATE 2
#define NS_FULL 3
#define NS_MAX_STEPS 4
#define NS_UNDERFLOW 5
#define NS_SZ 256

/* state: [t, h, h_cap, last, pending, e, q (nx), k1 (nx)]; counters: [attempts, n_steps, n_rejected, n_evals].
   out: q_new, k_new, err, quick, C (5 nx), conv, h_cap (the step function's outputs), then cert (n_ind) and
   sample (n_ind) of the full path indicators (computed only when the quick bound does not decide).
   Accepted steps are appended at row *n_rec of times (cap), states (cap x nx), dense (cap x 5 nx) and
   recs (cap x n_record). */
int navsym_adaptive_loop(int nx, int n_ind, int n_record, double* state, const double* p, const double* cfg,
                         double t_final, double max_step, long max_steps, int stop_conv, long* counters,
                         double* times, double* states, double* dense, double* recs, long cap, long* n_rec,
                         double* out, casadi_int* iw, double* w) {
  const double SAFETY = 0.9, MIN_FACTOR = 0.2, MAX_FACTOR = 10.0;
  double *t = state, *h = state + 1, *h_cap = state + 2, *last = state + 3, *pending = state + 4,
         *e_saved = state + 5, *q = state + 6, *k1 = state + 6 + nx;
  double *q_new = out, *k_new = out + nx, *err = out + 2 * nx, *quick = err + 1, *C = quick + 1,
         *conv = C + 5 * nx, *cap_out = conv + 1, *cert = cap_out + 1, *sample = cert + n_ind;
  double tol[1];
  const double* carg[NS_SZ];
  double* cres[NS_SZ];
  double hh[1];
  /* CasADi's generated functions use arg / res beyond their own inputs as scratch for nested calls:
     NS_SZ entries (checked against sz_arg / sz_res in Python). */
  const double* arg[NS_SZ];
  double* res[NS_SZ];
  const double* rarg[NS_SZ];
  double* rres[NS_SZ];
  double end_tol = 1e-13 * (t_final > 1.0 ? t_final : 1.0);
  arg[0] = q; arg[1] = k1; arg[2] = hh; arg[3] = p; arg[4] = cfg;
  res[0] = q_new; res[1] = k_new; res[2] = err; res[3] = quick; res[4] = C; res[5] = conv; res[6] = cap_out;
  rarg[1] = p;
  tol[0] = cfg[2];
  carg[0] = C; carg[1] = tol; cres[0] = cert; cres[1] = sample;
  while (1) {
    double e;
    if (*pending == 0.0) {
      double remaining = t_final - *t;
      if (remaining <= end_tol) return NS_TIME_LIMIT;
      if (counters[0] >= max_steps) return NS_MAX_STEPS;
      if (*h > *h_cap) *h = *h_cap;
      if (*h > max_step) *h = max_step;
      *last = *h >= remaining ? 1.0 : 0.0;
      if (*last != 0.0) *h = remaining;
      hh[0] = *h;
      if (dopri54_step(arg, res, iw, w, 0)) return -1;
      counters[0] += 1;
      counters[3] += 6;
      e = err[0];
      if (!(e <= 1.0)) {
        counters[2] += 1;
        if (e != e || isinf(e)) *h *= MIN_FACTOR;
        else { double f = SAFETY * pow(e, -0.2); *h *= f > MIN_FACTOR ? f : MIN_FACTOR; }
        if (*h < 1e-14 * (*t > 1.0 ? *t : 1.0)) return NS_UNDERFLOW;
        continue;
      }
      if (quick[0] < 0.0) {
        /* The cheap bound does not certify the path: the chord-deviation indicators decide. */
        double cmin = INFINITY;
        int i;
        if (curve_indicators(carg, cres, iw, w, 0)) return -1;
        for (i = 0; i < n_ind; i++) if (!(cert[i] >= cmin)) cmin = cert[i];
        if (!(cmin >= 0.0)) { *pending = 1.0; *e_saved = e; return NS_CANDIDATE; }
      }
    } else {
      /* Python decided that the pending step's path stays outside the tolerance: accept it. */
      *pending = 0.0;
      e = *e_saved;
    }
    if (*n_rec >= cap) { *pending = 1.0; *e_saved = e; return NS_FULL; }
    counters[1] += 1;
    *t = *last != 0.0 ? t_final : *t + *h;
    memcpy(q, q_new, nx * sizeof(double));
    memcpy(k1, k_new, nx * sizeof(double));
    times[*n_rec] = *t;
    memcpy(states + *n_rec * nx, q, nx * sizeof(double));
    memcpy(dense + *n_rec * 5 * nx, C, 5 * nx * sizeof(double));
    rarg[0] = q; rres[0] = recs + *n_rec * n_record;
    if (navsym_record(rarg, rres, iw, w, 0)) return -1;
    *n_rec += 1;
    if (stop_conv && conv[0] < 1.0) return NS_CONVERGED;
    *h_cap = cap_out[0];
    if (e == 0.0) *h *= MAX_FACTOR;
    else {
      double f = SAFETY * pow(e, -0.2);
      f = f > MAX_FACTOR ? MAX_FACTOR : f;
      *h *= f > MIN_FACTOR ? f : MIN_FACTOR;
    }
  }
}

int navsym_record_one(const double* q, const double* p, double* r, casadi_int* iw, double* w) {
  const double* rarg[NS_SZ];
  double* rres[NS_SZ];
  rarg[0] = q; rarg[1] = p; rres[0] = r;
  return navsym_record(rarg, rres, iw, w, 0);
}
"""
_NS_TIME_LIMIT, _NS_CONVERGED, _NS_CANDIDATE, _NS_FULL, _NS_MAX_STEPS, _NS_UNDERFLOW = range(6)


def _quick_indicator_function(model: NavModel) -> ca.Function:
    """q(C, tol): a cheap lower bound of every stop indicator along the polynomial path, minus tol.

    On theta in [0, 1], ||e(theta)|| >= ||e_0|| - sum_{k >= 1} ||e_k|| (triangle inequality), and
    ||q_i(theta)|| <= sum_k ||q_{i,k}||.  q >= 0 proves the path outside the tolerance (it is weaker
    than the chord bound of :func:`_curve_indicator_function` near an obstacle, much cheaper away
    from one; the compiled loop computes the chord bound only where this one does not decide).
    """
    sc = model.scenario
    N, n = sc.n_agents, sc.dim
    nx = N * n
    C = ca.SX.sym("C", (_DEG + 1) * nx)
    tol = ca.SX.sym("tol")

    def coefficients(i: int) -> list:
        return [C[k * nx + i * n:k * nx + (i + 1) * n] for k in range(_DEG + 1)]

    def spread(cs: list):
        return sum(ca.norm_2(c) for c in cs[1:])

    agents = [coefficients(i) for i in range(N)]
    terms = []
    for i in range(N):
        for j in range(i + 1, N):
            e = [a - b for a, b in zip(agents[i], agents[j])]
            terms.append(ca.norm_2(e[0]) - spread(e))
        for p in sc.obstacles:
            terms.append(ca.norm_2(agents[i][0] - ca.DM(p)) - spread(agents[i]))
        terms.append(sc.R - ca.norm_2(agents[i][0]) - spread(agents[i]))
    return ca.Function("quick_indicators", [C, tol], [ca.mmin(ca.vertcat(*terms)) - tol], ["C", "tol"], ["q"])


def _native_step_function(model: NavModel, convergence: ca.Function) -> ca.Function:
    """The attempted step of the compiled loop: as :func:`_step_function` (from the SX ``u``), with the
    cheap path bound instead of the chord indicators (those are a separate function, called when needed)."""
    return _step_function(model, None, convergence, u=model.symbolic["u"], quick=_quick_indicator_function(model))


def _symbolic_recorder(model: NavModel) -> ca.Function:
    """r(q, p) = [phi, gamma_d, beta, S, phi_i (N), |u_i| (N), edge errors (E), pair distances (P),
    agent-obstacle distances (N s, row by row), R - ||q_i|| (N)] from the SX functions (code-generatable;
    the distances are those of :func:`navsym.trajectory.geometry`)."""
    f = model.symbolic
    sc = model.scenario
    N, n = model.n_agents, model.dim
    q = ca.SX.sym("q", N * n)
    p = ca.SX.sym("p", 2)
    u = f["u"](q, p)
    qi = [q[i * n:(i + 1) * n] for i in range(N)]
    speeds = [ca.norm_2(u[i * n:(i + 1) * n]) for i in range(N)]
    geo = [ca.norm_2(qi[i] - qi[j] - ca.DM(c)) for i, j, c in sc.edges]
    geo += [ca.norm_2(qi[i] - qi[j]) for i in range(N) for j in range(i + 1, N)]
    geo += [ca.norm_2(qi[i] - ca.DM(o)) for i in range(N) for o in sc.obstacles]
    geo += [sc.R - ca.norm_2(qi[i]) for i in range(N)]
    out = ca.vertcat(f["phi"](q, p), f["gamma_d"](q, p), f["beta"](q, p), f["S"](q, p), f["phi_i"](q, p), *speeds,
                     *geo)
    return ca.Function("navsym_record", [q, p], [out], ["q", "p"], ["r"], {"cse": True})


class _NativeLoop:
    """The C driver and the generated step and record functions of one model, loaded with ctypes."""

    def __init__(self, model: NavModel, cache):
        import ctypes

        sym_curve = _curve_indicator_function(model)
        conv = _convergence_function(model)
        step = _native_step_function(model, conv)
        record = _symbolic_recorder(model)
        source = generate_source([step, sym_curve, record], "navsym_native_loop") + _DRIVER_C
        lib_path, _, _ = compile_library(source, cache)
        self.lib = ctypes.CDLL(str(lib_path))
        self.nx = model.n_agents * model.dim
        self.n_ind = sym_curve.nnz_out(0)
        self.n_record = record.nnz_out(0)
        fs = (step, sym_curve, record)
        if max(max(f.sz_arg(), f.sz_res()) for f in fs) > 256:
            raise BuildError("the generated step function needs more than 256 argument slots")
        sizes = [f.sz_iw() for f in fs]
        wsizes = [f.sz_w() for f in fs]
        self.iw = np.zeros(max(sizes) + 1, dtype=np.int64 if ctypes.sizeof(ctypes.c_longlong) == 8 else np.int32)
        self.w = np.zeros(max(wsizes) + 1)
        self.out = np.zeros(2 * self.nx + 2 + 5 * self.nx + 2 + 2 * self.n_ind)
        P = ctypes.POINTER(ctypes.c_double)
        self._dp = lambda a: a.ctypes.data_as(P)
        self._loop = self.lib.navsym_adaptive_loop
        self._loop.restype = ctypes.c_int
        self._ct = ctypes

    def run(self, state, p, cfg, t_final, max_step, max_steps, stop_conv, counters, bufs, n_rec) -> int:
        ct = self._ct
        times, states, dense, recs = bufs
        return self._loop(
            ct.c_int(self.nx), ct.c_int(self.n_ind), ct.c_int(self.n_record), self._dp(state), self._dp(p),
            self._dp(cfg), ct.c_double(t_final), ct.c_double(max_step), ct.c_long(max_steps), ct.c_int(int(stop_conv)),
            counters.ctypes.data_as(ct.POINTER(ct.c_long)), self._dp(times), self._dp(states), self._dp(dense),
            self._dp(recs), ct.c_long(times.size), n_rec.ctypes.data_as(ct.POINTER(ct.c_long)), self._dp(self.out),
            self.iw.ctypes.data_as(ct.c_void_p), self._dp(self.w))

    def record(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        ct = self._ct
        r = np.zeros(self.n_record)
        self.lib.navsym_record_one(self._dp(np.ascontiguousarray(q, dtype=float)), self._dp(p), self._dp(r),
                                   self.iw.ctypes.data_as(ct.c_void_p), self._dp(self.w))
        return r


@functools.lru_cache(maxsize=64)
def _pairs_cached(N: int) -> np.ndarray:
    out = np.array([(i, j) for i in range(N) for j in range(i + 1, N)], dtype=int).reshape(-1, 2)
    out.flags.writeable = False
    return out


def _pairs(N: int) -> np.ndarray:
    """The agent pairs i < j in the order of ``Trajectory.pair_distances`` (as in :func:`geometry`)."""
    return _pairs_cached(N).copy()


def _native_loop(model: NavModel) -> _NativeLoop | None:
    """The compiled loop for a compiled model with SX functions, None if unavailable (then Python runs it)."""
    funcs = _functions(model)
    if "native" not in funcs:
        native = None
        if model.backend == "compiled" and model.build_info is not None and \
                all(k in (getattr(model, "symbolic", None) or {}) for k in ("u", "phi", "gamma_d", "beta", "S",
                                                                            "phi_i")):
            native = _NativeLoop(model, model.build_info.path.parent.parent)
        funcs["native"] = native
    return funcs["native"]


def _run_native(model, native: _NativeLoop, step_fn, cfg, q0, t_final, stop_when_converged, indicators, max_step,
                max_steps, progress) -> dict:
    """_run_adaptive with the loop in C (same steps); returns the record dict plus the recorder rows."""
    nx = q0.size
    rtol, atol = cfg[0], cfg[1]
    k1 = model.call("u", q0)
    h = min(_initial_step(k1, q0, rtol, atol, lambda q: model.call("u", q)), max_step)
    speed = float(np.sqrt(np.max(np.sum(k1.reshape(-1, model.dim) ** 2, axis=1))))
    h_cap = cfg[5] / speed if speed > 0 else max_step
    state = np.concatenate([[0.0, h, h_cap, 0.0, 0.0, 0.0], q0, k1])
    counters = np.array([0, 0, 0, 2], dtype=np.int64)
    p = np.array(model.params, dtype=float)
    cfg_a = np.array(cfg, dtype=float)
    cap = 256
    times, states = np.zeros(cap), np.zeros((cap, nx))
    dense, recs = np.zeros((cap, _DEG + 1, nx)), np.zeros((cap, native.n_record))
    n_rec = np.zeros(1, dtype=np.int64)
    reason, message, g_event = "time_limit", "", None
    out = native.out
    while True:
        code = native.run(state, p, cfg_a, t_final, max_step, max_steps, stop_when_converged, counters,
                          (times, states, dense, recs), n_rec)
        if progress is not None:
            progress(float(state[0]), t_final)
        if code == _NS_FULL:
            cap *= 2
            times, states = np.resize(times, cap), np.vstack([states, np.zeros_like(states)])
            dense, recs = np.concatenate([dense, np.zeros_like(dense)]), np.vstack([recs, np.zeros_like(recs)])
            continue
        if code == _NS_CANDIDATE:
            C = out[2 * nx + 2:2 * nx + 2 + (_DEG + 1) * nx]
            g_bad = indicators.path(C.copy())
            if g_bad is None:
                continue  # pending step certified: the driver accepts it on resumption
            # An event inside the step: locate it with the Python stepper from the current state.
            step = _Stepper(step_fn, nx, indicators.sample.size, model.params, cfg)
            step.q[:] = state[6:6 + nx]
            step.k1[:] = state[6 + nx:6 + 2 * nx]
            h_bad = float(state[1])
            h_ok, evals = _locate_event(step, h_bad, indicators)
            counters[3] += evals
            if h_ok > 0.0:
                step.h[0] = h_ok
                step.trigger()
                counters[3] += 6
                i = int(n_rec[0])
                if i >= cap:
                    cap *= 2
                    times, states = np.resize(times, cap), np.vstack([states, np.zeros_like(states)])
                    dense = np.concatenate([dense, np.zeros_like(dense)])
                    recs = np.vstack([recs, np.zeros_like(recs)])
                times[i] = state[0] + h_ok
                states[i] = step.q_new
                dense[i] = step.C.reshape(_DEG + 1, nx)
                recs[i] = native.record(step.q_new, p)
                n_rec[0] += 1
                counters[1] += 1
            g_event = g_bad
            reason = "event"
            break
        if code == _NS_TIME_LIMIT:
            reason = "time_limit"
        elif code == _NS_CONVERGED:
            reason = "converged"
        elif code == _NS_MAX_STEPS:
            reason, message = "integration_failed", f"gave up after {max_steps} attempted steps at t = {state[0]:.6g}"
        elif code == _NS_UNDERFLOW:
            reason = "integration_failed"
            message = f"step size underflow at t = {state[0]:.6g} (h = {state[1]:.3g})"
        else:
            raise SingularityError("the compiled simulation loop failed (a CasADi function returned an error)")
        break
    m = int(n_rec[0])
    all_times = np.concatenate([[0.0], times[:m]])
    positions = np.vstack([q0[None, :], states[:m]]).reshape(m + 1, model.n_agents, model.dim)
    rec_rows = np.vstack([native.record(q0, p)[None, :], recs[:m]])
    if reason == "event":
        reason = _event_reason(model.scenario, g_event)
    return dict(times=all_times, positions=positions, reason=reason, message=message,
                n_steps=int(counters[1]), n_rejected=int(counters[2]), n_evals=int(counters[3]), g_event=g_event,
                dense=dense[:m].copy(), record=rec_rows)
