"""The k-bounds of Proposition IV.3: the paper's (23) as printed, and two corrected, sound ones.

* :func:`aggregate_k_bound` (first statement): finite for every formation graph with edges and
  consistent offsets, on {clearance >= epsilon, gamma_d > 0}, with no label floor and no gradient
  floor.  The missing step of the paper's proof is replaced by ||grad gamma_d||^2 >= 4 lambda gamma_d,
  lambda the smallest nonzero eigenvalue of the stored-edge Laplacian B B^T (lambda_2 when connected;
  proved by derivations/aggregate_bound.py, lambda verified exactly here), and the sum S is bounded
  as a whole instead of each P_i.
* :func:`corrected_k_bound` (second, per-agent statement): P_i > 0 for each agent, which needs a
  floor on |grad_i gamma_di| (given, or derived from edge labels where that is possible); below.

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
P_i > 0 on the region whenever k > C_i(k).  ``corrected_k_bound`` returns a k* for which every
k > k* satisfies k > C_i(k), proved (see "What is proved" below); k* lies within a relative
1e-9 (at most 1e-3) above the largest fixed point of C_i found by the float monotone iteration.
Agents without edges have P_i = 0 identically and are skipped (for ``i`` given, such an agent
gives ``inf``).

What is proved, what is evidence
--------------------------------
Every number a bound relies on is computed in python-flint ``arb`` ball arithmetic (outward
rounding) and rounded to the float on the safe side:

* H_k(epsilon): :func:`repulsion_upper`, a branch and bound over [epsilon, d] with proved
  enclosures of h_k and h_k' (monotonicity of beta, proved from beta' >= 0 on [0, d]; the sign of
  h_k' where it is proved; the mean-value form elsewhere).  :func:`repulsion_max` is the float
  grid + golden-section *estimate* (evidence): it only locates k*.
* k: H_k(epsilon) increases in k pointwise (beta in (0, 1], d/dk beta^(1/k-1) >= 0, a sympy sign
  in derivations/corrected_bound.py) and rho(k) of the aggregate bound decreases, so on a k
  interval [k_lo, k_hi] the right side is at most rho(k_lo) coef H_(k_hi).  ``_certify_above``
  checks a finite chain of such intervals from k* to a tail [k_n, inf) in arb: every k > k* then
  satisfies the condition (no appeal to uniqueness of the fixed point or to continuity).
* gamma_max, the coefficients, rho, beta(epsilon)^m, gamma_min and the edge gradient floor: arb.
* Not numeric: the inequalities of the chain (sympy, derivations/); lambda (exact rationals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from . import proximity as _proximity
from .errors import ParameterError
from .scenario import Scenario, default_lambda

__all__ = [
    "paper_grad_bound", "max_F", "grad_beta_max", "proximity_value", "proximity_slope",
    "repulsion", "repulsion_max", "paper_k_bound", "corrected_k_bound", "corrected_k_details",
    "CorrectedBound", "default_gamma_max", "repulsion_upper", "repulsion_enclosure", "check_repulsion_bound",
    "PROVED_STEPS", "EVIDENCE_STEPS",
    "CORRECTED_PROVED_STEPS", "offsets_exactly_consistent", "edge_gradient_floor", "incidence_matrix",
    "formation_laplacian",
    "is_psd_exact", "laplacian_floor", "AggregateBound", "aggregate_k_bound", "AGGREGATE_STATEMENT",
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
    """An *estimate* (evidence, not proof) of H_k(epsilon) = sup over epsilon <= r < d of h_k(r).

    A dense grid (geometric near epsilon, uniform elsewhere) locates the maximiser; a
    golden-section search on the bracketing cells refines it; the result is multiplied by
    1 + ``_ROUND_UP`` (1e-12), which covers the float evaluation error seen against the 40-digit
    mpmath maximum (up to 1.04e-15 relative) but is not a proof: a narrow peak between grid points
    would be missed.  The bounds use it only to locate k*; the value they rely on is the proved
    :func:`repulsion_upper`.  0 when epsilon >= d.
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
    """sum over edges of (2 (R - epsilon) + |c_ij|)^2: gamma_d on the clearance region (arb, rounded up)."""
    from flint import arb

    reach = 2 * (arb(scenario.R) - arb(epsilon))
    total = arb(0)
    for _, _, c in scenario.edges:
        norm = sum((arb(float(x)) * arb(float(x)) for x in np.asarray(c, dtype=float)), arb(0)).sqrt()
        total += (reach + norm) * (reach + norm)     # x * x: arb's x ** 2 is nan for a negative x
    return _arb_up(total)


def _gamma_at_up(scenario: Scenario, q: np.ndarray) -> float:
    """gamma_d at the float configuration q, evaluated in arb and rounded up (>= min gamma_d)."""
    from flint import arb

    total = arb(0)
    for i, j, c in scenario.edges:
        for a, b, x in zip(q[i], q[j], np.asarray(c, dtype=float)):
            t = arb(float(a)) - arb(float(b)) - arb(float(x))
            total += t * t
    return _arb_up(total)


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
        The k-free sufficient bound C_i(inf) = gamma_max terms sup(|beta'|/beta) / g_i >= k*_i
        (proved upper bounds, arb; every k > C_inf[i] is certified too).
    reasons : tuple of str
        For each agent, why it is skipped or uncertified ("" when certified or not requested).
    details : dict
        ``proved`` / ``evidence only``: which steps are proved and how (module docstring, "What is
        proved, what is evidence").
    """

    k: float
    per_agent: tuple[float, ...]
    gradient_floor: tuple[float, ...]
    gamma_max: float
    terms: int
    epsilon: float
    C_inf: tuple[float, ...]
    reasons: tuple[str, ...] = ()
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "k": self.k, "per_agent": list(self.per_agent), "gradient_floor": list(self.gradient_floor),
            "gamma_max": self.gamma_max, "terms": self.terms, "epsilon": self.epsilon,
            "C_inf": list(self.C_inf), "reasons": list(self.reasons), "details": self.details,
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
    from flint import arb

    h_inf = repulsion_upper(math.inf, epsilon, sc.d, sc.lam)       # proved (arb)
    h_inf_est = repulsion_max(math.inf, epsilon, sc.d, sc.lam)     # the float search (evidence, locates k*)
    cache: dict[float, float] = {math.inf: h_inf}

    def h_up(k: float) -> float:
        if k not in cache:
            cache[k] = repulsion_upper(k, epsilon, sc.d, sc.lam)
        return cache[k]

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
        coef = _arb_up(arb(gmax) * m / arb(g))                        # >= gamma_max m / g_i (arb)
        cinf[a] = _arb_product_up(coef, h_inf)
        # search (heuristic): the monotone iteration k <- coef H_k with the proved upper bounds of H_k
        bound_on = lambda k_lo, k_hi, coef=coef: _arb_product_up(coef, h_up(k_hi))
        est = _largest_fixed_point(lambda k, coef=coef: _arb_product_up(coef, h_up(k)), cinf[a], rtol=1e-11)
        # proved: every k above per[a] has k > coef H_k(epsilon) (H_k increases in k; arb chain)
        per[a], _ = _certified_k(est, bound_on)
        if not math.isfinite(per[a]):      # fallback: the float estimate of the fixed point
            est = _largest_fixed_point(lambda k, coef=coef: coef * repulsion_max(k, epsilon, sc.d, sc.lam),
                                       coef * h_inf_est)
            per[a], _ = _certified_k(est, bound_on)
        per[a] = min(per[a], cinf[a])   # k > C_inf > coef H_k is proved as well (H_k <= H_inf)
    finite = [v for v in per if not math.isnan(v)]
    k_all = max(finite) if finite else math.inf
    details = {"proved": CORRECTED_PROVED_STEPS, "evidence only": EVIDENCE_STEPS[:1]}
    return CorrectedBound(k_all, tuple(per), tuple(floors), gmax, m, float(epsilon), tuple(cinf), tuple(reasons),
                          details)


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
    if len(stored) == 1:
        return 2.0 * delta, ""
    from flint import arb

    # rho = min_t |c_t - mean c| enclosed in arb, g_i rounded down: the floor is proved for the stored floats
    offsets = [[arb(float(x)) for x in c] for _, c in stored]
    mean = [sum(col, arb(0)) / len(offsets) for col in zip(*offsets)]
    dists = [sum(((x - m) * (x - m) for x, m in zip(c, mean)), arb(0)).sqrt() for c in offsets]
    rho_ball = min(dists, key=lambda b: _arb_up(b))
    rho = float(rho_ball.mid())
    if arb(delta) > rho_ball:
        return _arb_down(2 * len(stored) * (arb(delta) - rho_ball)), ""
    return math.nan, (f"{len(stored)} stored edges to one neighbour with offsets {rho:.6g} from their mean >= "
                      f"delta = {delta:.6g}: grad_i gamma_di vanishes with every label >= delta^2")


def _agent(sc: Scenario, i: int) -> int:
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= int(i) < sc.n_agents:
        raise ParameterError(f"agent index must be an integer in 0..{sc.n_agents - 1}, got {i!r}")
    return int(i)


# -- the aggregate bound: a finite k for every formation graph with consistent offsets ------------------

_CONSISTENT_GAMMA_RTOL = 1e-18  # min gamma_d below this (relative to sum |c|^2 + 1) counts as rounding


def offsets_exactly_consistent(scenario: Scenario) -> bool:
    """Whether the stored offsets, as exact rationals, are consistent: some q has q_i - q_j = c_ij on every edge.

    A spanning forest fixes q (exact ``Fraction`` sums of the float offsets); every other stored
    edge is then checked exactly.

    Example
    -------
    >>> from navsym import load_scenario
    >>> offsets_exactly_consistent(load_scenario("triangle"))       # a tree: always consistent
    True
    """
    from fractions import Fraction

    adj: dict[int, list[tuple[int, tuple]]] = {}
    for i, j, c in scenario.edges:
        cf = tuple(Fraction(float(x)) for x in np.asarray(c, dtype=float))
        adj.setdefault(int(i), []).append((int(j), tuple(-x for x in cf)))   # q_j = q_i - c
        adj.setdefault(int(j), []).append((int(i), cf))                      # q_i = q_j + c
    q: dict[int, tuple] = {}
    for root in adj:
        if root in q:
            continue
        q[root] = tuple(Fraction(0) for _ in range(scenario.dim))
        stack = [root]
        while stack:
            a = stack.pop()
            for b, delta in adj[a]:
                target = tuple(x + y for x, y in zip(q[a], delta))
                if b not in q:
                    q[b] = target
                    stack.append(b)
                elif q[b] != target:
                    return False
    return True


def incidence_matrix(scenario: Scenario) -> np.ndarray:
    """B (N x |E|): column e of the stored edge (i, j) has +1 at i and -1 at j.

    Every stored edge is a column, so an edge stored twice, or in both directions, appears twice.

    Example
    -------
    >>> from navsym import load_scenario
    >>> incidence_matrix(load_scenario("triangle")).astype(int).tolist()
    [[1, 1], [-1, 0], [0, -1]]
    """
    B = np.zeros((scenario.n_agents, len(scenario.edges)))
    for e, (i, j, _) in enumerate(scenario.edges):
        B[i, e] += 1.0
        B[j, e] -= 1.0
    return B


def formation_laplacian(scenario: Scenario) -> np.ndarray:
    """L = B B^T: the Laplacian of the formation graph counted with the stored edges.

    L_ij = -w_ij for i != j, w_ij = the number of stored edges between i and j in either
    direction ((i, j) and (j, i) both count), L_ii = sum_j w_ij.  Integer entries.

    Example
    -------
    >>> from navsym import load_scenario
    >>> formation_laplacian(load_scenario("triangle")).astype(int).tolist()
    [[2, -1, -1], [-1, 1, 0], [-1, 0, 1]]
    """
    B = incidence_matrix(scenario)
    return B @ B.T


def _fmpq(x: Any):
    from fractions import Fraction

    import flint

    if isinstance(x, flint.fmpq):
        return x
    f = Fraction(x) if not isinstance(x, Fraction) else x  # floats convert exactly
    return flint.fmpq(f.numerator, f.denominator)


def is_psd_exact(M: Any) -> bool:
    """Whether a symmetric matrix of exact rationals is positive semidefinite, decided exactly.

    Symmetric Gaussian elimination in python-flint ``fmpq``: a negative pivot refutes PSD; a zero
    pivot is allowed only with a zero remaining row (for PSD M, M_pp = 0 forces row p = 0); every
    Schur complement of a PSD matrix is PSD.  Entries may be int, Fraction, fmpq, or float (taken
    exactly).  No rounding anywhere.

    Example
    -------
    >>> is_psd_exact([[1, 1], [1, 1]]), is_psd_exact([[1, 2], [2, 1]])
    (True, False)
    """
    A = [[_fmpq(x) for x in row] for row in np.asarray(M, dtype=object).tolist()]
    n = len(A)
    if any(len(row) != n for row in A):
        raise ParameterError("is_psd_exact needs a square matrix")
    if any(A[i][j] != A[j][i] for i in range(n) for j in range(i)):
        raise ParameterError("is_psd_exact needs a symmetric matrix")
    for p in range(n):
        piv = A[p][p]
        if piv < 0:
            return False
        if piv == 0:
            if any(A[p][j] != 0 for j in range(p + 1, n)):
                return False
            continue
        for i in range(p + 1, n):
            if A[i][p] == 0:
                continue
            f = A[i][p] / piv
            for j in range(p + 1, n):
                A[i][j] -= f * A[p][j]
            A[i][p] = 0
    return True


def laplacian_floor(scenario: Scenario) -> tuple[float, dict]:
    """A proved lower bound lambda of lambda_min^+(L), the smallest nonzero eigenvalue of L = B B^T.

    lambda is a rational just below numpy's eigenvalue for which L^2 - lambda L >= 0 is verified
    exactly (:func:`is_psd_exact`); that matrix inequality holds iff lambda <= every nonzero
    eigenvalue mu of L (its eigenvalues are mu (mu - lambda)).  For a connected graph
    lambda_min^+ = lambda_2(L), the algebraic connectivity.  ``(0.0, info)`` without edges.

    Returns
    -------
    (float, dict)
        lambda (a float exactly equal to the verified rational) and details: ``numeric``
        (numpy's eigenvalue), ``rational`` (p/q as a string), ``components`` with edges,
        ``connected``.

    Example
    -------
    >>> from navsym import load_scenario
    >>> lam, info = laplacian_floor(load_scenario("diamond"))
    >>> round(lam, 9), info["connected"]
    (2.0, True)
    """
    from fractions import Fraction

    if scenario.n_agents > SPARSE_LAPLACIAN_ABOVE and scenario.edges:
        return _laplacian_floor_sparse(scenario)
    L = formation_laplacian(scenario)
    if not scenario.edges:
        return 0.0, {"numeric": 0.0, "rational": "0", "connected": scenario.n_agents == 1, "components": 0}
    ev = np.linalg.eigvalsh(L)
    scale = max(1.0, float(np.max(np.abs(ev))))
    nonzero = ev[ev > 1e-9 * scale]
    n_zero = len(ev) - len(nonzero)
    mu = float(nonzero.min())
    Li = [[int(round(v)) for v in row] for row in L]
    L2 = (np.array(Li, dtype=object) @ np.array(Li, dtype=object))
    for rel in (1e-12, 1e-9, 1e-6, 1e-3):
        # a float just below mu, exactly representable as a rational: verify L^2 - lam L >= 0 exactly
        lam = math.nextafter(mu * (1.0 - rel), 0.0)
        q = Fraction(lam)
        M = [[Fraction(int(L2[i][j])) - q * Li[i][j] for j in range(len(Li))] for i in range(len(Li))]
        if is_psd_exact(M):
            return lam, {"numeric": mu, "rational": f"{q.numerator}/{q.denominator}", "margin": rel,
                         "connected": n_zero == 1, "zero_eigenvalues": n_zero}
    raise ArithmeticError(f"could not verify a lower bound of lambda_min^+ near {mu!r}")  # pragma: no cover


SPARSE_LAPLACIAN_ABOVE = 150
"""Above this many agents :func:`laplacian_floor` works on the sparse Laplacian (eigsh and a sparse exact
elimination): the dense exact check is O(N^3) in Python rationals."""


def _sparse_laplacian(scenario: Scenario):
    import scipy.sparse as sp

    N, E = scenario.n_agents, len(scenario.edges)
    EI = np.fromiter((i for i, _, _ in scenario.edges), dtype=np.int64, count=E)
    EJ = np.fromiter((j for _, j, _ in scenario.edges), dtype=np.int64, count=E)
    B = sp.csr_matrix((np.r_[np.ones(E, dtype=np.int64), -np.ones(E, dtype=np.int64)],
                       (np.r_[EI, EJ], np.r_[np.arange(E), np.arange(E)])), shape=(N, E))
    return (B @ B.T).tocsr()


def _is_psd_exact_sparse(rows: list[dict]) -> bool:
    """:func:`is_psd_exact` on a symmetric matrix given as rows {column: fmpq} (fill kept sparse)."""
    n = len(rows)
    for p in range(n):
        rp = rows[p]
        piv = rp.get(p, 0)
        tail = {j: v for j, v in rp.items() if j > p and v != 0}
        if piv < 0:
            return False
        if piv == 0:
            if tail:
                return False
            continue
        for i, a in tail.items():
            f = a / piv
            ri = rows[i]
            for j, v in tail.items():
                ri[j] = ri.get(j, 0) - f * v
            ri.pop(p, None)
        rows[p] = {}
    return True


def _laplacian_floor_sparse(scenario: Scenario) -> tuple[float, dict]:
    """:func:`laplacian_floor` for large N: eigsh for the number, a sparse exact check of L^2 - lambda L >= 0.

    The check is the dense one's (symmetric elimination in python-flint fmpq, no rounding), on the
    nonzeros of L^2 - lambda L after a reverse Cuthill-McKee ordering (a symmetric permutation: the same
    inertia), so its fill stays near the band.
    """
    from fractions import Fraction

    import flint
    from scipy.sparse.csgraph import connected_components, reverse_cuthill_mckee
    from scipy.sparse.linalg import eigsh

    L = _sparse_laplacian(scenario)
    N = scenario.n_agents
    n_comp, _ = connected_components(L, directed=False)
    # the n_comp zero eigenvalues and the smallest nonzero one: shift-invert around -1 (L + I is definite)
    v0 = np.random.default_rng(0).standard_normal(N)  # a fixed start: the same number every run
    ev = np.sort(eigsh(L.astype(float), k=min(n_comp + 1, N - 1), sigma=-1.0, which="LM", v0=v0,
                       return_eigenvectors=False))
    mu = float(ev[n_comp])
    perm = reverse_cuthill_mckee(L, symmetric_mode=True)
    Lp = L[perm][:, perm].tocsr()
    L2 = (Lp @ Lp).tocsr()
    for rel in (1e-12, 1e-9, 1e-6, 1e-3):
        lam = math.nextafter(mu * (1.0 - rel), 0.0)
        q = Fraction(lam)
        qf = flint.fmpq(q.numerator, q.denominator)
        rows = []
        for i in range(N):
            r = {}
            for j, v in zip(L2.indices[L2.indptr[i]:L2.indptr[i + 1]], L2.data[L2.indptr[i]:L2.indptr[i + 1]]):
                r[int(j)] = flint.fmpq(int(v))
            for j, v in zip(Lp.indices[Lp.indptr[i]:Lp.indptr[i + 1]], Lp.data[Lp.indptr[i]:Lp.indptr[i + 1]]):
                r[int(j)] = r.get(int(j), flint.fmpq(0)) - qf * int(v)
            rows.append(r)
        if _is_psd_exact_sparse(rows):
            return lam, {"numeric": mu, "rational": f"{q.numerator}/{q.denominator}", "margin": rel,
                         "connected": n_comp == 1, "zero_eigenvalues": int(n_comp), "method": "sparse"}
    raise ArithmeticError(f"could not verify a lower bound of lambda_min^+ near {mu!r}")  # pragma: no cover


@dataclass(frozen=True)
class AggregateBound:
    """The aggregate bound on k for S > 0 (see :func:`aggregate_k_bound`).

    Attributes
    ----------
    k : float
        Every k > ``k`` gives S > 0 on the region (``inf``: none certified, see ``reason``).
    epsilon : float
        The clearance.
    laplacian : float
        lambda, a proved lower bound of lambda_min^+(L) (lambda_2 for a connected graph).
    c : float
        The constant of ||grad gamma_d||^2 >= c (gamma_d - gamma_min): 4 lambda.
    gamma_max, terms, agents : float, int, int
        The bound of gamma_d on the region, the proximity terms per agent, the agents with edges.
    gamma_min : float
        An upper bound of min gamma_d (0 in exact arithmetic for consistent offsets).
    rho : float
        A proved upper bound (arb) of exp(1 - beta(epsilon)^(terms / k)), the ratio of the largest to
        the smallest agent weight exp(-beta_i^(1/k)) at k.
    C_inf : float
        The k-free sufficient bound e sqrt(gamma_max agents / lambda) terms sup |beta'| / beta >= k
        (proved upper bound, arb).
    assumptions : tuple of str
        What the region must satisfy for the statement (each checked or stated).
    reason : str
        Why ``k`` is inf ("" when finite).
    details : dict
        Everything else (Laplacian, formulas, per-k iteration).
    """

    k: float
    epsilon: float
    laplacian: float
    c: float
    gamma_max: float
    terms: int
    agents: int
    gamma_min: float
    rho: float
    C_inf: float
    assumptions: tuple[str, ...]
    reason: str = ""
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready values (``inf`` as the string "inf")."""
        fix = lambda v: v if not isinstance(v, float) or math.isfinite(v) else str(v)
        return {"k": fix(self.k), "epsilon": self.epsilon, "laplacian": self.laplacian, "c": self.c,
                "gamma_max": self.gamma_max, "terms": self.terms, "agents": self.agents,
                "gamma_min": self.gamma_min, "rho": fix(self.rho), "C_inf": fix(self.C_inf),
                "assumptions": list(self.assumptions), "reason": self.reason,
                "details": {key: fix(v) for key, v in self.details.items()}, "statement": AGGREGATE_STATEMENT}

    def __str__(self) -> str:
        k = "none" if not math.isfinite(self.k) else f"{self.k:.6g}"
        return (f"aggregate bound k > {k} on clearance >= {self.epsilon:g} (lambda = {self.laplacian:.6g}, "
                f"gamma_max = {self.gamma_max:.4g}, terms = {self.terms})"
                + (f": {self.reason}" if self.reason else ""))


#: The statement proved by derivations/aggregate_bound.py and evaluated by :func:`aggregate_k_bound`.
AGGREGATE_STATEMENT = (
    "On {clearance >= epsilon (agents, obstacles, boundary), gamma_d > 0}, for consistent offsets: "
    "S > 0 whenever k > rho(k) sqrt(gamma_max n_e / lambda) m H_k(epsilon), where lambda <= lambda_min^+(B B^T) "
    "(the smallest nonzero eigenvalue of the Laplacian counted with the stored edges), n_e the agents with "
    "edges, m the proximity terms per agent, H_k(epsilon) = sup_{epsilon <= r < d} beta^(1/k-1) |beta'|, "
    "rho(k) = exp(1 - beta(epsilon)^(m/k)); from ||grad gamma_d||^2 >= 4 lambda gamma_d.")


#: Which steps of the aggregate bound are proved, and how (``AggregateBound.details["proved"]``).
PROVED_STEPS = (
    "||grad gamma_d||^2 >= 4 lambda gamma_d: sympy identities G1-G6 (derivations/aggregate_bound.py); "
    "lambda <= lambda_min^+(L) verified exactly (fmpq elimination of L^2 - lambda L)",
    "the repulsion chain R1-R7: sympy identities and sign facts (derivations/aggregate_bound.py)",
    "H_k(epsilon) <= the value used, for every k used: python-flint arb branch and bound over "
    "[epsilon, d] (navsym.bounds.repulsion_upper)",
    "H_k increases and rho(k) decreases in k (pointwise in r, beta in (0, 1]; sympy signs in "
    "derivations/corrected_bound.py and derivations/aggregate_bound.py)",
    "every k above the returned k satisfies k > rho(k) coef H_k(epsilon): a chain of k intervals "
    "[k_j, k_j+1] with rho(k_j) coef H_(k_j+1) < k_j, each link checked in arb (navsym.bounds._certify_above)",
    "gamma_max, coef = sqrt(gamma_max n_e / lambda) m, rho, beta(epsilon)^m and gamma_min: arb, outward rounding",
)
#: Which steps of the per-agent corrected bound are proved (``CorrectedBound.details["proved"]``).
CORRECTED_PROVED_STEPS = (
    "the chain P_i > 0 <= k g_i > gamma_max m H_k(epsilon): sympy identities and signs, steps 1-7 of "
    "derivations/corrected_bound.py",
    "H_k(epsilon) <= the value used: python-flint arb branch and bound (navsym.bounds.repulsion_upper)",
    "every k above the returned k*_i satisfies k > gamma_max m H_k(epsilon) / g_i: H_k increases in k, and a "
    "chain of k intervals checked in arb (navsym.bounds._certify_above)",
    "gamma_max, gamma_max m / g_i and the edge gradient floor g_i: arb, outward rounding",
)
#: What is evidence only (it chooses numbers or tests them, and no proof above relies on it).
EVIDENCE_STEPS = (
    "the search for k* (fixed-point iteration, or the float grid + golden section with bisection) only picks the "
    "number that is certified",
    "the numeric stress tests of each step (derivations/aggregate_bound.numeric_stress) and the checker at k",
)


def aggregate_k_bound(
    scenario: Scenario,
    region_or_epsilon: Any,
    *,
    gamma_max: float | None = None,
    terms: int | None = None,
) -> AggregateBound:
    """A finite sound k for S > 0 for every formation graph with edges and consistent offsets.

    The statement (proved step by step in ``derivations/aggregate_bound.py``): with e the stacked
    edge errors q_i - q_j - c_ij and B the incidence matrix of the stored edges,
    gamma_d = ||e||^2, grad gamma_d = 2 (B x I) e and, for consistent offsets, e lies in the range
    of B^T x I, so

        ||grad gamma_d||^2 = 4 e^T (B^T B x I) e >= 4 lambda gamma_d,   lambda = lambda_min^+(B B^T).

    With x_i = grad_i gamma_di, a_i, b_i as in the per-agent bound and v_i = exp(-beta_i^(1/k)),
    S exp(beta^(1/k)) = sum_i v_i <x_i - a_i/k, x_i - b_i/k>
                      >= e^-1 X^2 - (v_max/k) sum_i |x_i| (|a_i| + |b_i|)       (a_i = mu_i b_i, mu_i >= 0)
                      >= e^-1 X [X - 2 rho gamma_d sqrt(n_e) m H_k(epsilon) / k] (Cauchy-Schwarz)
    with X = ||grad gamma_d|| >= 2 sqrt(lambda gamma_d), which is > 0 when
    k > rho sqrt(gamma_d n_e / lambda) m H_k(epsilon).  No label floor, no gradient floor.

    What is proved: the inequalities by sympy (derivations/aggregate_bound.py), lambda exactly, and
    every number in arb: H_k(epsilon) (:func:`repulsion_upper`), gamma_max, the coefficient, rho,
    and "every k above the returned ``k`` satisfies k > rho(k) coef H_k(epsilon)" by a chain of k
    intervals (``details["proved"]``, ``details["certificate links"]``).  The search that picks
    the number is evidence only (``details["evidence only"]``); the returned k lies within about
    1e-9 (relative) above it.

    Parameters
    ----------
    scenario : Scenario
    region_or_epsilon : Region or float
        The clearance epsilon, or a Region (min of its epsilon and its boundary clearance; further
        constraints of the region only shrink the set, and its ``gamma_floor``, if given, admits
        inconsistent offsets with min gamma_d < gamma_floor, using c = 4 lambda (1 - gamma_min / gamma_floor)).
    gamma_max : float, optional
        An upper bound of gamma_d on the region (default :func:`default_gamma_max`).
    terms : int, optional
        Proximity terms active at once per agent (default s + N).

    Returns
    -------
    AggregateBound

    Example
    -------
    >>> from navsym import load_scenario
    >>> b = aggregate_k_bound(load_scenario("triangle"), 0.02)
    >>> math.isfinite(b.k) and b.k > 1
    True
    """
    sc = scenario
    if hasattr(region_or_epsilon, "epsilon"):
        region = region_or_epsilon
        # The bound's clearance covers every proximity term, the boundary's included: a boundary
        # clearance below epsilon is the clearance that counts (H_k and gamma_max both grow).
        epsilon = min(float(region.epsilon), float(getattr(region, "boundary_margin", region.epsilon)))
        gamma_floor = getattr(region, "gamma_floor", None)
    else:
        region, gamma_floor = None, None
        try:
            epsilon = float(region_or_epsilon)
        except (TypeError, ValueError):
            raise ParameterError(f"region_or_epsilon must be a Region or a number, got {region_or_epsilon!r}") from None
    if not 0.0 < epsilon < sc.R:
        raise ParameterError(f"epsilon must be in (0, R = {sc.R:g}), got {epsilon!r}")
    if gamma_max is not None and not (float(gamma_max) > 0.0 and math.isfinite(float(gamma_max))):
        raise ParameterError(f"gamma_max must be a positive finite number, got {gamma_max!r}")
    if terms is not None and (isinstance(terms, bool) or not isinstance(terms, (int, np.integer)) or terms < 1):
        raise ParameterError(f"terms must be an integer >= 1, got {terms!r}")
    gmax = default_gamma_max(sc, epsilon) if gamma_max is None else float(gamma_max)
    m = sc.n_obstacles + sc.n_agents if terms is None else int(terms)
    n_e = int(np.sum(sc.degrees > 0))
    lam, lap = laplacian_floor(sc)
    assumptions = [
        f"clearance >= {epsilon:g} between agents, to every obstacle and to the boundary (R - |q_i|)",
        "gamma_d > 0 (on the formation set S = 0)",
        f"gamma_d <= gamma_max = {gmax:.6g}" + (" (implied by the clearance to the boundary)" if gamma_max is None
                                                else " (given)"),
        f"at most m = {m} proximity terms active per agent" + (" (boundary, obstacles, other agents)"
                                                              if terms is None else " (given)"),
        "lambda <= (1 + d^4)/d^4, so every proximity factor lies in (0, 1] (validated by the scenario)",
    ]
    scale = 1.0 + sum(float(np.dot(c, c)) for _, _, c in sc.edges)
    gamma_min = 0.0
    if sc.edges:
        gamma_min = _gamma_at_up(sc, sc.formation())   # gamma_d at one configuration >= min gamma_d
    details: dict[str, Any] = {"laplacian_numeric": lap.get("numeric"), "laplacian_rational": lap.get("rational"),
                               "connected": lap.get("connected"), "statement": AGGREGATE_STATEMENT}
    reason = ""
    lam_eff = lam
    if not sc.edges:
        reason = "no formation edges: S = 0 identically"
    elif gamma_min > _CONSISTENT_GAMMA_RTOL * scale:
        if gamma_floor is not None and gamma_floor > gamma_min:
            from flint import arb

            lam_eff = _arb_down(arb(lam) * (1 - arb(gamma_min) / arb(float(gamma_floor))))
            assumptions.append(f"gamma_d >= gamma_floor = {gamma_floor:g} > min gamma_d (<= {gamma_min:.6g}; "
                               "inconsistent offsets): c = 4 lambda (1 - gamma_min / gamma_floor)")
        else:
            reason = (f"inconsistent offsets (min gamma_d <= {gamma_min:.6g} > 0): grad gamma_d vanishes where "
                      "gamma_d is minimal; give a region gamma_floor above it")
    elif offsets_exactly_consistent(sc):
        assumptions.append("offsets consistent: some configuration has every label 0 (decided exactly in rationals "
                           "for the stored floats)")
        gamma_min = 0.0
    else:
        # consistent only up to rounding: min gamma_d <= gamma_min (tiny, proved); exclude gamma_d below a floor far
        # above it, which costs a factor 1 - 2^-40 on c
        from flint import arb

        floor_ = float(gamma_floor) if gamma_floor is not None and gamma_floor > gamma_min else gamma_min * 2.0**40
        lam_eff = _arb_down(arb(lam) * (1 - arb(gamma_min) / arb(floor_)))
        assumptions.append(f"offsets consistent up to rounding: the stored floats are not exactly consistent "
                           f"(min gamma_d <= {gamma_min:.3g}, proved), so the region also needs gamma_d >= "
                           f"{floor_:.3g}: c = 4 lambda (1 - gamma_min / that floor)")
    if lap.get("connected") is False and sc.edges:
        assumptions.append("the graph is disconnected: lambda is the smallest nonzero Laplacian eigenvalue")
    assumptions = tuple(assumptions)
    c = 4.0 * lam_eff
    if reason:
        return AggregateBound(math.inf, epsilon, lam, c, gmax, m, n_e, gamma_min, math.nan, math.inf,
                              assumptions, reason, details)
    from flint import arb

    # rigorous constants (arb, outward rounding): coef >= sqrt(gamma_max n_e / lambda) m, beta(eps)^m enclosed
    coef = _arb_up((arb(gmax) * n_e / arb(lam_eff)).sqrt() * m)
    beta_ball = _ArbRepulsion(math.inf, sc.d, sc.lam).beta(arb(epsilon)) ** m    # beta_i >= this on the region
    beta_eps = float(beta_ball.mid())
    e_up = _arb_up(arb(1).exp())

    def rho_up(k0: float) -> float:
        # rho(k) = exp(1 - beta(eps)^(m/k)) decreases in k: rho_up(k0) >= rho(k) for every k >= k0; <= e always
        if k0 <= 0.0 or not beta_ball > 0:
            return e_up
        if math.isinf(k0):
            return 1.0
        return min(e_up, _arb_up((1 - beta_ball ** (arb(1) / arb(k0))).exp()))

    rho = lambda k0: math.e if k0 <= 0.0 else math.exp(1.0 - beta_eps ** (1.0 / k0))
    h_inf_est = repulsion_max(math.inf, epsilon, sc.d, sc.lam)
    h_inf = repulsion_upper(math.inf, epsilon, sc.d, sc.lam)
    c_inf = _arb_product_up(e_up, coef, h_inf)

    cache: dict[float, float] = {math.inf: h_inf}

    def h_up(k: float) -> float:
        if k not in cache:
            cache[k] = repulsion_upper(k, epsilon, sc.d, sc.lam)
        return cache[k]

    # for k in [k_lo, k_hi]: rho(k) coef H_k <= rho_up(k_lo) coef H_upper(k_hi)
    # (rho decreases in k, H_k increases in k: both monotonicities proved, see the module docstring)
    bound_on = lambda k_lo, k_hi: _arb_product_up(rho_up(k_lo), coef, h_up(k_hi))

    # 1) locate k*: the iteration k <- rho(k) coef H_k from the k-free bound (a search heuristic: it only
    #    picks the number that step 2 certifies)
    hi, search = c_inf, "iteration"
    for _ in range(300):
        new = bound_on(hi, hi)
        if abs(hi - new) <= 1e-11 * hi or new <= 0.0:
            hi = max(new, 0.0)
            break
        hi = new
    # 2) prove it: the chain of k intervals (_certify_above); if it fails, the older float search
    k_star, cert = _certified_k(hi, bound_on)
    if not math.isfinite(k_star):
        search = "float bisection"

        def k_of(k0: float) -> float:
            # largest fixed point of k = rho(k0) coef H_k (increasing in k); rho(k) <= rho(k0) for k >= k0
            r0 = rho(k0)
            return _largest_fixed_point(lambda k: r0 * coef * repulsion_max(k, epsilon, sc.d, sc.lam),
                                        r0 * coef * h_inf_est)

        hi = k_of(0.0)  # rho <= e everywhere
        if hi > 0.0:
            lo = 0.0
            # the least k0 with k_of(k0) <= k0 (k_of decreases in k0)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if k_of(mid) <= mid:
                    hi = mid
                else:
                    lo = mid
                if hi - lo <= 1e-10 * hi:
                    break
        k_star, cert = _certified_k(hi, bound_on)
    k_star = min(k_star, c_inf)    # k > c_inf is proved too: rho <= e, H_k <= H_inf
    if not math.isfinite(k_star):
        reason = f"the estimated k = {hi:.6g} could not be certified in arb ({cert})"
    details.update({
        "H_k(epsilon)": h_up(k_star) if 0 < k_star < math.inf else (h_inf if k_star == 0 else math.nan),
        "H_k(epsilon) estimate": repulsion_max(k_star, epsilon, sc.d, sc.lam) if 0 < k_star < math.inf else 0.0,
        "k estimate (search)": hi, "search": search,
        "coefficient sqrt(gamma_max n_e / lambda) m": coef, "beta(epsilon)^m": beta_eps,
        "certificate links": cert.get("links"), "certificate H evaluations": cert.get("evaluations"),
        "certificate margin": cert.get("margin"),
        "proved": PROVED_STEPS, "evidence only": EVIDENCE_STEPS,
    })
    return AggregateBound(k_star, epsilon, lam, c, gmax, m, n_e, gamma_min,
                          rho_up(k_star) if math.isfinite(k_star) else math.nan, c_inf, assumptions, reason,
                          details)


# -- rigorous enclosures (python-flint arb): H_k(epsilon) and the certified k -----------------------------

_ARB_PREC = 128          # bits; python-flint arithmetic is dominated by call overhead, so precision is free
_H_RTOL = 1e-12          # branch and bound stops when the proved upper bound is within this of a proved value


def _arb_up(x: Any) -> float:
    """The smallest float >= every point of the arb ball x (``inf`` for a non-finite ball)."""
    from flint import arb

    if not x.is_finite():
        return math.inf
    u = x.upper()
    f = float(u.mid())
    while not arb(f) >= u:   # exact comparison of exact numbers
        f = math.nextafter(f, math.inf)
    return f


def _arb_down(x: Any) -> float:
    """The largest float <= every point of the arb ball x (``-inf`` for a non-finite ball)."""
    from flint import arb

    if not x.is_finite():
        return -math.inf
    lo = x.lower()
    f = float(lo.mid())
    while not arb(f) <= lo:
        f = math.nextafter(f, -math.inf)
    return f


def _hprime_numerator(s: Any, D: Any, lam: Any, e: Any) -> Any:
    """P(s), s = r^2, D = d^2: h_k'(r) = beta^(e-1) (e beta'^2 + beta beta'') = beta^(e-1) 4 lam P(s) / (1 + z^2)^4.

    P(s) = 4 lam e s z^2 - n(s) ((z + 2 s)(1 + z^2) - 8 s z^2), z = s - D, n = (1 + z^2) beta =
    1 - (lam - 1) z^2, which is s (2 D - s) / D^2 for the paper's lambda (``lam=None``; exact zero at
    s = 0).  Pure arithmetic: a python-flint ``arb_poly`` in s (the expanded polynomial, evaluated by
    Horner on a ball, avoids the cancellation of e beta'^2 + beta beta'' near r = 0 when k is near 2),
    or sympy (tests/test_bounds_arb.py checks the identity).
    """
    z = s - D
    n = s * (2 * D - s) * (1 / (D * D)) if lam is None else 1 - (lam - 1) * z * z
    lam_ = (1 + D * D) / (D * D) if lam is None else lam
    return 4 * lam_ * e * s * z * z - n * ((z + 2 * s) * (1 + z * z) - 8 * s * z * z)


class _ArbRepulsion:
    """h_k(r) = beta(r)^e beta'(r), e = 1/k - 1, on arb points and balls (navsym.proximity on arb).

    d and lambda are taken exactly from their floats; ``lam=None`` (or the float of (5)) is the
    exact paper lambda (1 + d^4)/d^4 and its cancellation-free form.
    """

    def __init__(self, k: float, d: float, lam: float | None):
        from flint import arb

        self.arb = arb
        self.d = arb(d)
        self.lam = None if lam is None or lam == default_lambda(d) else arb(lam)
        self.e = arb(-1) if math.isinf(k) else arb(1) / arb(k) - 1
        self.e_sign = -1 if math.isinf(k) or k > 1.0 else (0 if k == 1.0 else 1)

        from flint import arb_poly

        self.four_lam = 4 * (_proximity.paper_lambda(self.d) if self.lam is None else self.lam)
        self.P = _hprime_numerator(arb_poly([0, 1]), self.d * self.d, self.lam, self.e)

    def beta(self, r: Any) -> Any:
        return _proximity.inside_value(r * r, self.d, self.lam)

    def slope(self, r: Any) -> Any:
        return _proximity.inside_slope(r, self.d, self.lam)

    def value(self, r: Any) -> Any:
        """h_k on a point or ball (nan when beta's enclosure is not positive)."""
        b = self.beta(r)
        if not b > 0:
            return self.arb.nan()
        return (b ** self.e) * self.slope(r)

    def upper(self, a: float, b: float) -> tuple[float, float, float]:
        """(proved upper bound of h_k on [a, b], proved lower bound of h_k((a+b)/2), the midpoint).

        The smaller of two enclosures: (i) beta increases on [0, d] (beta' >= 0 there), so beta^e is
        largest at a (e <= 0) or b (e > 0), times the ball enclosure of beta' on [a, b]; (ii) with the
        enclosure of h' = beta^(e-1) 4 lam P(r^2) / (1 + z^2)^4 on [a, b] (:func:`_hprime_numerator`):
        h(b) if h' is proved > 0 there, h(a) if proved < 0 (h monotone), else the mean-value form
        h(m) + h'([a, b]) [a - m, b - m].
        """
        arb = self.arb
        A, B = arb(a), arb(b)
        ball = A.union(B)
        m = 0.5 * (a + b)
        M = arb(m)
        hm = self.value(M)
        bI, sI = self.beta(ball), self.slope(ball)
        ends = self.beta(A if self.e_sign < 0 else B)
        best = math.inf
        if ends > 0:
            best = _arb_up((ends ** self.e) * sI)
        if bI > 0 and hm.is_finite():
            s2 = ball * ball
            z = s2 - self.d * self.d
            q = 1 + z * z
            dh = (bI ** (self.e - 1)) * self.four_lam * self.P(s2) / (q * q * q * q)
            if dh > 0 or dh < 0:          # h_k' has a proved sign on [a, b]: the sup is at one end
                best = min(best, _arb_up(self.value(B if dh > 0 else A)))
            else:
                best = min(best, _arb_up(hm + dh * (ball - M)))     # ball - M encloses x - m exactly
        return best, (_arb_down(hm) if hm.is_finite() else -math.inf), m


def repulsion_enclosure(k: float, epsilon: float, d: float, lam: float | None = None, *,
                        rtol: float = _H_RTOL, max_splits: int = 20000) -> tuple[float, float]:
    """Proved bounds (low, up) of H_k(epsilon) = sup over epsilon <= r < d of beta^(1/k-1) |beta'| (arb).

    Branch and bound over [epsilon, d] in python-flint ``arb`` interval arithmetic (outward
    rounding): every sub-interval carries a proved upper bound of h_k on it (see
    ``_ArbRepulsion.upper``: monotonicity of beta, proved from beta' >= 0 on [0, d], and the
    mean-value form with an enclosure of h_k'), the interval with the largest bound is bisected
    (geometrically while it spans a factor > 1.5), and a proved lower bound L of the supremum comes
    from arb values at midpoints.  An interval is discarded only when its bound is < L, so the
    interval holding the maximiser (h_k is continuous on [epsilon, d], h_k(d) = 0) is never
    discarded and the returned maximum of the remaining bounds, rounded up to a float, is >= the
    supremum.  It stops when that maximum is within ``rtol`` (relative) of L, or after
    ``max_splits`` bisections (then still an upper bound, only looser).  ``inf`` when beta's
    enclosure at epsilon is not positive (e.g. lambda above (1 + d^4)/d^4 and epsilon tiny).
    ``low`` is a proved lower bound (an arb value of h_k at a point of [epsilon, d)).

    Parameters
    ----------
    k : float
        > 0, or ``inf`` (h = |beta'| / beta).
    epsilon, d : float
        0 < epsilon; 0.0 when epsilon >= d.
    lam : float, optional
        lambda (default the paper's (5), exact).

    Example
    -------
    >>> low, up = repulsion_enclosure(3.0, 0.02, 0.2)
    >>> low <= up <= low * (1 + 1e-12)
    True
    """
    import heapq

    from flint import ctx

    if not epsilon > 0.0:
        raise ParameterError(f"epsilon must be > 0, got {epsilon!r}")
    if not (k > 0.0):
        raise ParameterError(f"k must be > 0, got {k!r}")
    if epsilon >= d:
        return 0.0, 0.0
    old = ctx.prec
    ctx.prec = _ARB_PREC
    try:
        h = _ArbRepulsion(k, d, lam)
        h_eps = h.value(h.arb(epsilon))
        if not h_eps.is_finite():
            return -math.inf, math.inf
        low = _arb_down(h_eps)
        pts = [float(x) for x in epsilon * np.geomspace(1.0, d / epsilon, 17)]
        pts[0], pts[-1] = epsilon, d
        heap = []
        for a, b in zip(pts[:-1], pts[1:]):
            if a < b:
                up, lo, _ = h.upper(a, b)
                low = max(low, lo)
                heapq.heappush(heap, (-up, a, b))
        for _ in range(max_splits):
            up = -heap[0][0]
            if up <= low * (1.0 + rtol) or not math.isfinite(up) and len(heap) > 10**5:
                break
            _, a, b = heapq.heappop(heap)
            mid = math.sqrt(a * b) if b > 1.5 * a else 0.5 * (a + b)
            if not a < mid < b:           # no float strictly inside: the interval cannot be split
                heapq.heappush(heap, (-up, a, b))
                break
            for lo_, hi_ in ((a, mid), (mid, b)):
                u, lo, _ = h.upper(lo_, hi_)
                low = max(low, lo)
                if u >= low:              # u < low: this piece cannot hold the supremum
                    heapq.heappush(heap, (-u, lo_, hi_))
        return low, -heap[0][0]
    finally:
        ctx.prec = old


def repulsion_upper(k: float, epsilon: float, d: float, lam: float | None = None) -> float:
    """A proved upper bound of H_k(epsilon) (arb; :func:`repulsion_enclosure`), within ~1e-12 of it.

    Example
    -------
    >>> H = repulsion_upper(3.0, 0.02, 0.2)        # the float estimate agrees to ~1e-12
    >>> abs(H / repulsion_max(3.0, 0.02, 0.2) - 1) < 1e-11
    True
    """
    return repulsion_enclosure(k, epsilon, d, lam)[1]


def check_repulsion_bound(H: float, k: float, epsilon: float, d: float, lam: float | None = None) -> str:
    """Decide "H_k(epsilon) <= H" rigorously: "holds", "false" (a point with h_k > H, proved) or "unclear".

    Example
    -------
    >>> low, up = repulsion_enclosure(3.0, 0.02, 0.2)
    >>> check_repulsion_bound(up, 3.0, 0.02, 0.2), check_repulsion_bound(low * (1 - 1e-9), 3.0, 0.02, 0.2)
    ('holds', 'false')
    """
    low, up = repulsion_enclosure(k, epsilon, d, lam)
    if up <= H:
        return "holds"
    if low > H:
        return "false"
    low, up = repulsion_enclosure(k, epsilon, d, lam, rtol=1e-15, max_splits=200000)
    return "holds" if up <= H else ("false" if low > H else "unclear")


def _certify_above(K: float, bound_on, max_evals: int = 400) -> tuple[bool, dict]:
    """Prove that every k > K satisfies k > A(k), from upper bounds over k intervals.

    ``bound_on(k_lo, k_hi)`` must return a proved upper bound of sup A over [k_lo, k_hi] (``k_hi =
    inf`` allowed).  The certificate is a chain K = k_0 < k_1 < ... < k_n with
    bound_on(k_j, k_{j+1}) < k_j (<= k_0 for j = 0, since there k > k_0 strictly) and
    bound_on(k_n, inf) < k_n: every k > K lies in some [k_j, k_{j+1}] or in [k_n, inf), where
    A(k) <= bound < k.  Step lengths grow geometrically after a success and shrink after a failure.
    """
    k_lo, step, evals, links = K, 1e-7, 0, 0
    tail = bound_on(k_lo, math.inf)
    evals += 1
    while evals < max_evals:
        strict = links > 0
        if tail < k_lo or (not strict and tail <= k_lo):
            return True, {"links": links + 1, "evaluations": evals, "tail_from": k_lo, "tail_bound": tail}
        k_hi = k_lo * (1.0 + step) if k_lo > 0 else step
        b = bound_on(k_lo, k_hi)
        evals += 1
        if b < k_lo or (not strict and b <= k_lo):
            k_lo, links, step = k_hi, links + 1, min(step * 4.0, 1.0)
            tail = bound_on(k_lo, math.inf)
            evals += 1
        else:
            step /= 16.0
            if step < 1e-15:
                break
    return False, {"links": links, "evaluations": evals, "stuck_at": k_lo}


def _certified_k(k_est: float, bound_on) -> tuple[float, dict]:
    """The least of k_est (1 + margin), margin in 1e-9 .. 1e-3, certified by :func:`_certify_above` (inf if none)."""
    info: dict = {}
    for margin in (1e-9, 1e-7, 1e-5, 1e-3):
        K = math.nextafter(k_est * (1.0 + margin), math.inf) if k_est > 0 else 0.0
        ok, info = _certify_above(K, bound_on)
        info["margin"] = margin
        if ok:
            return K, info
    return math.inf, info


def _arb_product_up(*factors: float) -> float:
    """A float >= the exact product of the given non-negative floats (arb, rounded up)."""
    from flint import arb

    if any(math.isinf(f) for f in factors):
        return math.inf
    p = arb(1)
    for f in factors:
        p *= arb(f)
    return _arb_up(p)
