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

import math
import time
import weakref
from collections.abc import Callable
from typing import Literal

import casadi as ca
import numpy as np

from .build import compile_functions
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


def _step_function(model: NavModel, curve: ca.Function, convergence: ca.Function) -> ca.Function:
    """One attempted Dormand-Prince step as an MX function calling the model's ``u``.

    Inputs q, k1 = u(q), h, p = [k, K], cfg (see ``_N_CFG``); outputs q_new,
    k7 = u(q_new) (FSAL), the error norm (accept when <= 1), the smallest certified
    indicator of the step's dense output (see :func:`_curve_indicator_function`), the
    sampled indicators, the dense output's coefficients C, the convergence measure at q_new
    and the step cap max_displacement / max speed at q_new.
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
    dense = [q] + [h * sum(_P[s][j] * ks[s] for s in range(7) if _P[s][j] != 0.0) for j in range(_DEG)]
    C = ca.vertcat(*dense)
    cert, sample = curve(C, cfg[2])
    conv = convergence(ca.vertcat(q_new, ks[6]), cfg[3:5])
    k_new = ks[6]
    speed = ca.sqrt(ca.mmax(ca.vertcat(*[ca.sumsqr(k_new[i * n:(i + 1) * n]) for i in range(N)])))
    h_cap = cfg[5] / speed
    return ca.Function(
        "dopri54_step", [q, k1, h, p, cfg], [q_new, k_new, err_norm, ca.mmin(cert), sample, C, conv, h_cap],
        ["q", "k1", "h", "p", "cfg"], ["q_new", "k_new", "err", "cert_min", "sample", "C", "conv", "h_cap"],
    )


_FUNCTIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _functions(model: NavModel) -> dict[str, ca.Function]:
    """The simulator's CasADi functions of ``model``, built once per model (a few ms; for the compiled
    backend the path indicators are compiled C too, cached by content like the model)."""
    cached = _FUNCTIONS.get(model)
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
    from .sparse import SparseModel  # large formations: neighbour lists (navsym.sparse_sim)

    if isinstance(model, SparseModel):
        from .sparse_sim import simulate_sparse
        return simulate_sparse(model, q0, t_final, method=method, dt=dt, n_rk4=n_rk4, rtol=rtol, atol=atol,
                               stop_when_converged=stop_when_converged, contact_tol=contact_tol,
                               formation_tol=formation_tol, speed_tol=speed_tol, max_step=max_step,
                               max_displacement=max_displacement, max_steps=max_steps, progress=progress)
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
    indicators = _Indicators(funcs["curve"], nx, contact_tol)
    g0 = indicators.state(q_start)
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
    step = _Stepper(step_fn, nx, indicators.sample.size, model.params, cfg)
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
                n_steps += 1
            g_event = g_bad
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
    q = q0.copy()
    k1 = call_u("u", q)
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
                states[s + 1] = rk4(q, k1, lo)[0]
                times[s + 1] = times[s] + lo
                done = s + 1
            g_event = g_bad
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
