"""The k-bounds of Proposition IV.3: the paper's (23) as printed, and a corrected, sound one.

numpy/math only (no sympy, no CasADi): the symbolic derivation of everything here lives in
``derivations/`` (``derivations/corrected_bound.py``), and ``derivations/test_bounds_match.py``
checks that these numbers equal the sympy expressions at random parameters.

The paper's bound (23), exactly as printed
-------------------------------------------
    k > 1/2 + 2 N^2 R^4 (s + 1)^2 G(d) / (n_i^2 delta^4),   G(d) = 8 (1 + d^4) / (3 sqrt(3) d^7)

(``G`` appears to the first power in print although the proof squares it.)

The corrected sufficient condition
----------------------------------
Write x_i = grad_i gamma_di, b_i = gamma_di beta_i^(1/k-1) grad_i beta_i and
a_i = gamma_d beta^(1/k-1) grad_i beta.  Because beta = beta_i * bar_beta_i with bar_beta_i
independent of q_i, a_i = mu_i b_i exactly, with mu_i = (gamma_d / gamma_di) bar_beta_i^(1/k) >= 0,
and therefore (derivations/prop_iv3.py)

    P_i exp(beta^(1/k) + beta_i^(1/k)) = <x_i - a_i/k, x_i - b_i/k>
                                       >= (|x_i| - |b_i|/k)(|x_i| - |a_i|/k),

which is positive whenever k |x_i| > max(|a_i|, |b_i|).  Each proximity term tau of agent i
(the boundary, every obstacle, every other agent) with distance r_tau contributes at most
h_k(r_tau) = beta(r_tau)^(1/k - 1) |beta'(r_tau)| (zero for r_tau >= d), so

    max(|a_i|, |b_i|) <= gamma_d * sum_tau h_k(r_tau).

**Assumptions of the region** (all must hold for the bound to be sound):

1. Clearance: every distance agent-agent, agent-obstacle and agent-boundary (R - |q_i|) is
   at least ``epsilon > 0``; in particular every agent lies in the closed ball of radius R - epsilon.
2. A floor on the goal gradient of agent i: |grad_i gamma_di| >= g_i > 0.  With
   ``floor="gradient"`` the caller gives g directly.  With ``floor="edge"`` the caller gives delta
   with every edge label of agent i >= delta^2 (the paper's premise).  A floor follows from it
   only when every *stored* edge at i (n_s of them, counted with multiplicity: (i, l) and (l, i)
   are two) joins i to the same neighbour l.  Writing y = q_i - q_l and c_t the offsets seen from
   i (c_il for (i, l), -c_li for (l, i)), grad_i gamma_di = 2 n_s (y - m) with m the mean of the
   c_t, and |y - c_t| >= delta gives |y - m| >= delta - rho, rho = min_t |c_t - m|, so

       g_i = 2 n_s (delta - rho)   when delta > rho,

   which is 2 delta for a single stored edge.  Otherwise (delta <= rho, or edges to two or more
   neighbours) no gradient floor follows from edge labels (grad_i gamma_di vanishes at
   y = m, resp. at the centroid of the targets, with every label large; Lemma IV.1 is false)
   and the bound is ``inf``: no k can be certified.
3. gamma_d <= gamma_max, by default sum over edges of (2 (R - epsilon) + |c_ij|)^2, which the
   clearance to the boundary implies.
4. At most ``terms`` proximity terms are active for agent i, by default s + N
   (boundary, s obstacles, N - 1 agents).
5. lambda <= (1 + d^4)/d^4 (the scenario validates it), so every beta term lies in (0, 1].

With C_i(k) = gamma_max * terms * H_k(epsilon) / g_i, H_k(epsilon) = sup_{epsilon <= r < d} h_k(r),
P_i > 0 on the region whenever k > C_i(k).  H_k increases with k (beta <= 1), so the set of
such k is an interval (k*, inf): ``corrected_k_bound`` returns k*, the largest fixed point
of C_i, found by the monotone iteration k <- C_i(k) from C_i(inf).  Agents without edges have
P_i = 0 identically and are skipped (for ``i`` given, such an agent gives ``inf``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import proximity as _proximity
from .errors import ParameterError
from .scenario import Scenario, default_lambda

__all__ = [
    "paper_grad_bound", "max_F", "grad_beta_max", "proximity_value", "proximity_slope",
    "repulsion", "repulsion_max", "paper_k_bound", "corrected_k_bound", "corrected_k_details",
    "CorrectedBound", "default_gamma_max", "edge_gradient_floor",
]

_SQRT3 = math.sqrt(3.0)
_ROUND_UP = 1e-12  # relative upward rounding of repulsion_max (F3)


def paper_grad_bound(d: float) -> float:
    """The paper's (18) as printed: 8 (1 + d^4) / (3 sqrt(3) d^7)."""
    return 8.0 * (1.0 + d**4) / (3.0 * _SQRT3 * d**7)


def max_F(d: float, lam: float | None = None) -> float:
    """The true maximum of F(z) = (1 + z^2)^2 |grad beta_it|: 8 lambda d^3 / (3 sqrt(3)).

    It is attained at z = -2 d^2 / 3 and bounds |grad beta_it| for every d > 0 (the
    paper prints 8 lambda / (3 sqrt(3) d^3), a factor d^6 off).
    """
    lam = default_lambda(d) if lam is None else lam
    return 8.0 * lam * d**3 / (3.0 * _SQRT3)


def grad_beta_max(d: float, lam: float | None = None) -> float:
    """The true max over q_i of |grad_i beta_it| = |d beta / d r| for r in [0, d].

    The maximiser z = r^2 - d^2 is the root in (-d^2, 0) of 5 z^3 + 6 d^2 z^2 - 3 z - 2 d^2
    (derivations/lemma_iv2.py).
    """
    lam = default_lambda(d) if lam is None else lam
    roots = np.roots([5.0, 6.0 * d * d, -3.0, -2.0 * d * d])
    zs = [float(x.real) for x in roots if abs(x.imag) < 1e-12 and -d * d < x.real < 0.0]
    if not zs:  # pragma: no cover - the cubic always has one such root (sign change)
        raise ArithmeticError(f"no critical point of |grad beta| for d = {d!r}")
    return max(4.0 * lam * (-z) * math.sqrt(z + d * d) / (1.0 + z * z) ** 2 for z in zs)


def proximity_value(r: np.ndarray | float, d: float, lam: float | None = None) -> np.ndarray:
    """beta(r) of (4)/(6): 1 - lam z^2 / (1 + z^2) for r < d (z = r^2 - d^2), else 1 (navsym.proximity)."""
    r = np.asarray(r, dtype=float)
    paper = lam is None or lam == default_lambda(d)  # the cancellation-free form, exact 0 at r = 0
    return np.asarray(_proximity.value(r * r, d, None if paper else lam), dtype=float)


def proximity_slope(r: np.ndarray | float, d: float, lam: float | None = None) -> np.ndarray:
    """|d beta / d r| = 4 lam r |z| / (1 + z^2)^2 for r < d, else 0 (= |grad_i beta_it|; navsym.proximity)."""
    lam = default_lambda(d) if lam is None else lam
    return np.asarray(_proximity.slope(np.asarray(r, dtype=float), d, lam), dtype=float)


def repulsion(r: np.ndarray | float, k: float, d: float, lam: float | None = None) -> np.ndarray:
    """h_k(r) = beta(r)^(1/k - 1) |beta'(r)|: one term's share of |b_i| / gamma_di.

    ``k = inf`` gives |beta'| / beta.  inf at contact for k > 2 (and for k = 2 with r = 0
    the limit is finite; see derivations/safety.py).
    """
    b = proximity_value(r, d, lam)
    s = proximity_slope(r, d, lam)
    e = -1.0 if math.isinf(k) else 1.0 / k - 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(s > 0.0, np.exp(e * np.log(b) + np.log(np.where(s > 0, s, 1.0))), 0.0)
    return out


def repulsion_max(k: float, epsilon: float, d: float, lam: float | None = None) -> float:
    """H_k(epsilon) = sup over epsilon <= r < d of h_k(r) (0 when epsilon >= d).

    A dense grid (geometric near epsilon, uniform elsewhere) locates the maximiser; a
    golden-section search on the bracketing cells refines it.  The result is rounded up by
    the relative margin ``_ROUND_UP`` (1e-12): the refined maximum can fall short of the true
    supremum by the evaluation error of h_k (measured up to 1.04e-15 relative against the
    40-digit mpmath maximum of derivations/corrected_bound.py), and an underestimate would
    make the bound insufficient.
    """
    if epsilon <= 0.0:
        raise ParameterError(f"epsilon must be > 0, got {epsilon!r}")
    if epsilon >= d:
        return 0.0
    g1 = epsilon * np.geomspace(1.0, d / epsilon, 1500)
    g2 = np.linspace(epsilon, d, 2500)
    grid = np.unique(np.concatenate([g1, g2]))
    grid = grid[grid < d]
    vals = repulsion(grid, k, d, lam)
    j = int(np.argmax(vals))
    best = float(vals[j])
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
    f = lambda x: float(repulsion(x, k, d, lam))
    inv = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, e = b - inv * (b - a), a + inv * (b - a)
    fc, fe = f(c), f(e)
    for _ in range(80):
        if fc > fe:
            b, e, fe = e, c, fc
            c = b - inv * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, e, fe
            e = a + inv * (b - a)
            fe = f(e)
    return max(best, fc, fe, f(lo), f(hi) if hi < d else 0.0) * (1.0 + _ROUND_UP)


def paper_k_bound(scenario: Scenario, delta: float, i: int | None = None) -> float:
    """The paper's bound (23) as printed.

    k > 1/2 + 2 N^2 R^4 (s + 1)^2 {8 (1 + d^4) / (3 sqrt(3) d^7)} / (n_i^2 delta^4)

    Parameters
    ----------
    scenario : Scenario
    delta : float
        The edge-label floor of Lemma IV.1 (labels > delta^2), > 0.
    i : int, optional
        Agent (0-based).  Default: the maximum over agents with n_i >= 1 (the smallest
        degree gives the largest bound).  An agent with n_i = 0 gives ``inf``.

    Returns
    -------
    float

    Example
    -------
    >>> from navsym import load_scenario
    >>> f"{paper_k_bound(load_scenario('triangle'), 0.1):.4g}"
    '2.169e+10'
    """
    if not delta > 0.0:
        raise ParameterError(f"delta must be > 0, got {delta!r}")
    sc = scenario
    N, R, s, d = sc.n_agents, sc.R, sc.n_obstacles, sc.d
    degrees = _degrees(sc)
    if i is None:
        ns = [n for n in degrees if n >= 1]
        if not ns:
            return math.inf
        n_i = min(ns)
    else:
        n_i = degrees[_agent(sc, i)]
        if n_i == 0:
            return math.inf
    return 0.5 + 2.0 * N**2 * R**4 * (s + 1) ** 2 * paper_grad_bound(d) / (n_i**2 * delta**4)


def default_gamma_max(scenario: Scenario, epsilon: float) -> float:
    """sum over edges of (2 (R - epsilon) + |c_ij|)^2: gamma_d on the clearance region."""
    reach = 2.0 * (scenario.R - epsilon)
    return float(sum((reach + float(np.linalg.norm(c))) ** 2 for _, _, c in scenario.edges))


@dataclass(frozen=True)
class CorrectedBound:
    """The corrected bound and its ingredients (see the module docstring).

    Attributes
    ----------
    k : float
        max over the agents considered of k*_i (``inf`` when some agent has no gradient floor).
    per_agent : tuple of float
        k*_i for every agent (``nan`` for agents skipped: no edges, or not requested).
    gradient_floor : tuple of float
        g_i used (``nan`` when none follows from the assumptions).
    gamma_max, terms, epsilon : float, int, float
        The assumptions used.
    C_inf : tuple of float
        The k-free sufficient bound C_i(inf) = gamma_max terms sup(|beta'|/beta) / g_i >= k*_i.
    reasons : tuple of str
        For each agent, why it is skipped or uncertified ("" when certified or not requested).
    """

    k: float
    per_agent: tuple[float, ...]
    gradient_floor: tuple[float, ...]
    gamma_max: float
    terms: int
    epsilon: float
    C_inf: tuple[float, ...]
    reasons: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {
            "k": self.k, "per_agent": list(self.per_agent), "gradient_floor": list(self.gradient_floor),
            "gamma_max": self.gamma_max, "terms": self.terms, "epsilon": self.epsilon,
            "C_inf": list(self.C_inf), "reasons": list(self.reasons),
        }


def corrected_k_details(
    scenario: Scenario,
    epsilon: float,
    delta_or_floor: float,
    *,
    floor: Literal["edge", "gradient"] = "edge",
    i: int | None = None,
    gamma_max: float | None = None,
    terms: int | None = None,
) -> CorrectedBound:
    """The corrected sufficient bound with its ingredients; see :func:`corrected_k_bound`."""
    sc = scenario
    if not 0.0 < epsilon < scenario.R:
        raise ParameterError(f"epsilon must be in (0, R = {scenario.R:g}), got {epsilon!r} (no configuration has "
                             "a larger clearance to the boundary)")
    if not (delta_or_floor > 0.0 and math.isfinite(delta_or_floor)):
        raise ParameterError(f"delta_or_floor must be a positive finite number, got {delta_or_floor!r}")
    if floor not in ("edge", "gradient"):
        raise ParameterError(f"floor must be 'edge' or 'gradient', got {floor!r}")
    if gamma_max is not None and not float(gamma_max) > 0.0:
        raise ParameterError(f"gamma_max must be > 0, got {gamma_max!r}")
    if terms is not None and (isinstance(terms, bool) or not isinstance(terms, (int, np.integer)) or terms < 1):
        raise ParameterError(f"terms must be an integer >= 1, got {terms!r}")
    gmax = default_gamma_max(sc, epsilon) if gamma_max is None else float(gamma_max)
    m = sc.n_obstacles + sc.n_agents if terms is None else int(terms)
    agents = range(sc.n_agents) if i is None else [_agent(sc, i)]
    h_inf = repulsion_max(math.inf, epsilon, sc.d, sc.lam)
    nan = math.nan
    per, floors, cinf = [nan] * sc.n_agents, [nan] * sc.n_agents, [nan] * sc.n_agents
    reasons = [""] * sc.n_agents
    for a in agents:
        if not _stored_edges(sc, a):
            reasons[a] = "no edges: P_i = 0 identically"
            if i is not None:
                per[a] = math.inf
            continue
        if floor == "gradient":
            g = float(delta_or_floor)
        else:
            g, reasons[a] = edge_gradient_floor(sc, a, float(delta_or_floor))
            if not g > 0.0:
                per[a] = math.inf
                continue
        floors[a] = g
        coef = gmax * m / g
        cinf[a] = coef * h_inf
        per[a] = _largest_fixed_point(lambda k: coef * repulsion_max(k, epsilon, sc.d, sc.lam), cinf[a])
    finite = [v for v in per if not math.isnan(v)]
    k_all = max(finite) if finite else math.inf
    return CorrectedBound(k_all, tuple(per), tuple(floors), gmax, m, float(epsilon), tuple(cinf), tuple(reasons))


def corrected_k_bound(
    scenario: Scenario,
    epsilon: float,
    delta_or_floor: float,
    *,
    floor: Literal["edge", "gradient"] = "edge",
    i: int | None = None,
    gamma_max: float | None = None,
    terms: int | None = None,
) -> float:
    """The corrected sufficient bound on k for P_i > 0 on the clearance region.

    Every k above the returned value makes P_i > 0 at every configuration satisfying the
    assumptions 1-5 of the module docstring.

    Parameters
    ----------
    scenario : Scenario
    epsilon : float
        Minimum clearance (agent-agent, agent-obstacle, agent-boundary), > 0.
    delta_or_floor : float
        ``floor="edge"``: delta, every edge label of agent i >= delta^2 (certifies only
        agents whose stored edges all join one neighbour, see :func:`edge_gradient_floor`;
        others give ``inf``).  ``floor="gradient"``: g, a floor on
        |grad_i gamma_di|.
    floor : {"edge", "gradient"}
    i : int, optional
        One agent (0-based); default the maximum over agents with edges.
    gamma_max : float, optional
        An upper bound of gamma_d on the region (default :func:`default_gamma_max`).
    terms : int, optional
        The number of simultaneously active proximity terms (default s + N).

    Returns
    -------
    float
        k*, or ``inf`` when no k can be certified.

    Example
    -------
    >>> from navsym import load_scenario
    >>> sc = load_scenario("triangle")
    >>> k = corrected_k_bound(sc, 0.05, 0.1, floor="gradient")
    >>> f"{k:.5g}"
    '12287'
    """
    return corrected_k_details(scenario, epsilon, delta_or_floor, floor=floor, i=i,
                               gamma_max=gamma_max, terms=terms).k


def _largest_fixed_point(C, k_hi: float, rtol: float = 1e-10, max_iter: int = 500) -> float:
    """Largest k <= k_hi with k = C(k), for increasing C with C(k_hi) <= k_hi.

    The iteration k <- C(k) from k_hi decreases monotonically to it; every iterate is an
    upper bound, so stopping early stays sound.
    """
    k = k_hi
    for _ in range(max_iter):
        if k <= 0.0:
            return 0.0
        k_new = C(k)
        if k - k_new <= rtol * k:
            return k
        k = k_new
    return k


def _degrees(sc: Scenario) -> list[int]:
    return [len(sc.neighbours(a)) for a in range(sc.n_agents)]


def _stored_edges(sc: Scenario, i: int) -> list[tuple[int, np.ndarray]]:
    """Every stored edge at agent i as (other agent, offset seen from i: c_il or -c_li)."""
    out = []
    for a, b, c in sc.edges:
        if a == i:
            out.append((int(b), np.asarray(c, dtype=float)))
        elif b == i:
            out.append((int(a), -np.asarray(c, dtype=float)))
    return out


def edge_gradient_floor(scenario: Scenario, i: int, delta: float) -> tuple[float, str]:
    """The floor on |grad_i gamma_di| implied by "every label of agent i >= delta^2".

    Parameters
    ----------
    scenario : Scenario
    i : int
        Agent (0-based).
    delta : float
        The edge-label floor, > 0.

    Returns
    -------
    (float, str)
        g_i = 2 n_s (delta - rho) when every stored edge at i (n_s of them) joins the same
        neighbour and delta > rho = min_t |c_t - mean c| (module docstring, assumption 2);
        otherwise ``nan`` with the reason no floor follows.

    Example
    -------
    >>> from navsym import load_scenario
    >>> edge_gradient_floor(load_scenario("triangle"), 1, 0.1)
    (0.2, '')
    """
    if not delta > 0.0:
        raise ParameterError(f"delta must be > 0, got {delta!r}")
    sc = scenario
    stored = _stored_edges(sc, _agent(sc, i))
    if not stored:
        return math.nan, "no edges: P_i = 0 identically"
    others = {o for o, _ in stored}
    if len(others) > 1:
        return math.nan, (f"{len(others)} neighbours: an edge-label floor gives no floor on |grad_i gamma_di| "
                          "(it vanishes at the centroid of the targets; Lemma IV.1 fails)")
    offsets = np.array([c for _, c in stored])
    mean = offsets.mean(axis=0)
    rho = float(np.min(np.linalg.norm(offsets - mean, axis=1)))
    if len(stored) == 1:
        return 2.0 * delta, ""
    if delta > rho:
        return 2.0 * len(stored) * (delta - rho), ""
    return math.nan, (f"{len(stored)} stored edges to one neighbour with offsets {rho:.6g} from their mean >= "
                      f"delta = {delta:.6g}: grad_i gamma_di vanishes with every label >= delta^2")


def _agent(sc: Scenario, i: int) -> int:
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= int(i) < sc.n_agents:
        raise ParameterError(f"agent index must be an integer in 0..{sc.n_agents - 1}, got {i!r}")
    return int(i)
