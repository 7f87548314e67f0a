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
P_i > 0 on the region whenever k > C_i(k).  H_k increases with k (beta <= 1), so the set of
such k is an interval (k*, inf): ``corrected_k_bound`` returns k*, the largest fixed point
of C_i, found by the monotone iteration k <- C_i(k) from C_i(inf).  Agents without edges have
P_i = 0 identically and are skipped (for ``i`` given, such an agent gives ``inf``).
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
    "CorrectedBound", "default_gamma_max", "edge_gradient_floor", "incidence_matrix", "formation_laplacian",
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


# -- the aggregate bound: a finite k for every formation graph with consistent offsets ------------------

_CONSISTENT_GAMMA_RTOL = 1e-18  # min gamma_d below this (relative to sum |c|^2 + 1) counts as rounding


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
        exp(1 - beta(epsilon)^(terms / k)): the ratio of the largest to the smallest agent weight
        exp(-beta_i^(1/k)) at k.
    C_inf : float
        The k-free sufficient bound e sqrt(gamma_max agents / lambda) terms sup |beta'| / beta >= k.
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

    Parameters
    ----------
    scenario : Scenario
    region_or_epsilon : Region or float
        The clearance epsilon, or a Region (its epsilon; further constraints of the region only
        shrink the set, and its ``gamma_floor``, if given, admits inconsistent offsets with
        min gamma_d < gamma_floor, using c = 4 lambda (1 - gamma_min / gamma_floor)).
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
        epsilon = float(region.epsilon)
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
        from .region import edge_labels

        gamma_min = float(edge_labels(sc, sc.formation()[None]).sum()) * (1.0 + 1e-12)  # >= min gamma_d
    details: dict[str, Any] = {"laplacian_numeric": lap.get("numeric"), "laplacian_rational": lap.get("rational"),
                               "connected": lap.get("connected"), "statement": AGGREGATE_STATEMENT}
    reason = ""
    lam_eff = lam
    if not sc.edges:
        reason = "no formation edges: S = 0 identically"
    elif gamma_min > _CONSISTENT_GAMMA_RTOL * scale:
        if gamma_floor is not None and gamma_floor > gamma_min:
            lam_eff = lam * (1.0 - gamma_min / gamma_floor)
            assumptions.append(f"gamma_d >= gamma_floor = {gamma_floor:g} > min gamma_d (<= {gamma_min:.6g}; "
                               "inconsistent offsets): c = 4 lambda (1 - gamma_min / gamma_floor)")
        else:
            reason = (f"inconsistent offsets (min gamma_d <= {gamma_min:.6g} > 0): grad gamma_d vanishes where "
                      "gamma_d is minimal; give a region gamma_floor above it")
    else:
        assumptions.append(f"offsets consistent: some configuration has every label 0 (the stored floats satisfy "
                           f"this up to rounding: min gamma_d <= {gamma_min:.3g})")
        gamma_min = 0.0
    if lap.get("connected") is False and sc.edges:
        assumptions.append("the graph is disconnected: lambda is the smallest nonzero Laplacian eigenvalue")
    assumptions = tuple(assumptions)
    c = 4.0 * lam_eff
    if reason:
        return AggregateBound(math.inf, epsilon, lam, c, gmax, m, n_e, gamma_min, math.nan, math.inf,
                              assumptions, reason, details)
    coef = math.sqrt(gmax * n_e / lam_eff) * m * (1.0 + _ROUND_UP)
    beta_eps = float(proximity_value(epsilon, sc.d, sc.lam)) ** m   # beta_i >= this on the region
    rho = lambda k0: math.e if k0 <= 0.0 else math.exp(1.0 - beta_eps ** (1.0 / k0))
    h_inf = repulsion_max(math.inf, epsilon, sc.d, sc.lam)
    c_inf = math.e * coef * h_inf

    def k_of(k0: float) -> float:
        # largest fixed point of k = rho(k0) coef H_k (increasing in k); sound for k >= k0 (rho decreases)
        r0 = rho(k0)
        return _largest_fixed_point(lambda k: r0 * coef * repulsion_max(k, epsilon, sc.d, sc.lam), r0 * coef * h_inf)

    hi = k_of(0.0)  # rho <= e everywhere: every k > hi is certified
    if hi > 0.0:
        lo = 0.0
        # the least k0 with k_of(k0) <= k0 (k_of decreases in k0): every k > k0 satisfies the condition
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if k_of(mid) <= mid:
                hi = mid
            else:
                lo = mid
            if hi - lo <= 1e-10 * hi:
                break
    k_star = hi
    details.update({"H_k(epsilon)": repulsion_max(k_star, epsilon, sc.d, sc.lam) if k_star > 0 else 0.0,
                    "coefficient sqrt(gamma_max n_e / lambda) m": coef, "beta(epsilon)^m": beta_eps})
    return AggregateBound(k_star, epsilon, lam, c, gmax, m, n_e, gamma_min, rho(k_star), c_inf, assumptions, "",
                          details)
