"""The certificate of the aggregate k bound (:func:`navsym.bounds.aggregate_k_bound`), and its re-check.

The bound's statement (docs/certificate.md, "The aggregate-bound certificate"): for exactly
consistent offsets, on the clearance region, S > 0 wherever gamma_d > 0 for every k > K with
k > A(k) = rho(k) sqrt(gamma_max n_e / lambda) m H_k(epsilon).  The file stores the constants and
a chain K = k_0 < k_1 < ... < k_n with, per link, an upper bound H_j of H_{k_{j+1}}(epsilon) (H_k
increases in k, rho(k) decreases): A(k) <= rho(k_j) coef H_j < k_j <= k on [k_j, k_{j+1}], and the
tail [k_n, inf) with H_inf.  :func:`recheck_aggregate` recomputes lambda's floor property (exact
rationals), gamma_max, m, n_e, coef and rho in arb from the scenario and verifies every link.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..scenario import Scenario

__all__ = ["write_aggregate_certificate", "recheck_aggregate", "KIND"]

KIND = "aggregate"


def _chain(K: float, bound_on, h_up, max_evals: int = 600) -> tuple[list[tuple[float, float, float]], bool]:
    """Links (k_lo, k_hi, H upper at k_hi) from K, the last one with k_hi = inf (as in
    bounds._certify_above, recording the points)."""
    links: list[tuple[float, float, float]] = []
    k_lo, step, evals = K, 1e-7, 0
    while evals < max_evals:
        strict = bool(links)
        tail = bound_on(k_lo, math.inf)
        evals += 1
        if tail < k_lo or (not strict and tail <= k_lo):
            links.append((k_lo, math.inf, h_up(math.inf)))
            return links, True
        k_hi = k_lo * (1.0 + step) if k_lo > 0 else step
        b = bound_on(k_lo, k_hi)
        evals += 1
        if b < k_lo or (not strict and b <= k_lo):
            links.append((k_lo, k_hi, h_up(k_hi)))
            k_lo, step = k_hi, min(step * 4.0, 1.0)
        else:
            step /= 16.0
            if step < 1e-15:
                break
    return links, False


def write_aggregate_certificate(scenario: Scenario, region_or_epsilon: Any, path: str | Path) -> dict[str, Any]:
    """Compute the aggregate bound and write its certificate (npz: ``header`` and ``links``).

    Returns ``{"k", "certificate", "links"}``; ``certificate`` is None when the bound is not finite
    (nothing is proved, nothing is written).
    """
    from flint import arb

    from .. import bounds

    sc = scenario
    b = bounds.aggregate_k_bound(sc, region_or_epsilon)
    if not math.isfinite(b.k) or b.k <= 0 or b.gamma_min != 0.0:
        return {"k": b.k, "certificate": None, "links": 0,
                "reason": b.reason or "only exactly consistent offsets are written as a certificate"}
    eps, m, n_e, lam, gmax = b.epsilon, b.terms, b.agents, b.laplacian, b.gamma_max
    coef = bounds._arb_up((arb(gmax) * n_e / arb(lam)).sqrt() * m)
    beta_ball = bounds._ArbRepulsion(math.inf, sc.d, sc.lam).beta(arb(eps)) ** m
    e_up = bounds._arb_up(arb(1).exp())

    def rho_up(k0):
        if math.isinf(k0):
            return 1.0
        return min(e_up, bounds._arb_up((1 - beta_ball ** (arb(1) / arb(k0))).exp()))

    cache: dict[float, float] = {}

    def h_up(k):
        if k not in cache:
            cache[k] = bounds.repulsion_upper(k, eps, sc.d, sc.lam)
        return cache[k]

    links, ok = _chain(b.k, lambda lo, hi: bounds._arb_product_up(rho_up(lo), coef, h_up(hi)), h_up)
    if not ok:
        return {"k": b.k, "certificate": None, "links": len(links), "reason": "chain not closed"}
    header = {"format": "navsym.certificate/1", "kind": KIND, "statement": "S",
              "scenario": sc.to_dict(), "scenario_hash": sc.content_hash(),
              "region": {"epsilon": eps}, "k": {"lo": b.k, "hi": None},
              "laplacian_floor": lam, "gamma_max": gmax, "terms": m, "agents": n_e,
              "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    arr = np.array([[lo, hi, h] for lo, hi, h in links], dtype=np.float64)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp.npz")
    from .statement import seal

    np.savez_compressed(tmp, header=np.array(json.dumps(seal(header, {"links": arr}), allow_nan=False)), links=arr)
    tmp.replace(p)
    return {"k": b.k, "certificate": str(p), "links": len(links)}


def recheck_aggregate(h: dict[str, Any], arrays: dict[str, np.ndarray]) -> list[str]:
    """The failures of an aggregate-bound certificate (empty: accepted)."""
    from fractions import Fraction

    from flint import arb, ctx

    from .. import bounds
    from .arb import _laplacian_floor_holds, _min_gamma_d

    fails: list[str] = []
    try:
        sc = Scenario.from_dict(h["scenario"])
    except (ValueError, KeyError, TypeError) as exc:
        return [f"header field 'scenario': {exc}"]
    if h.get("scenario_hash") != sc.content_hash():
        return ["header field 'scenario_hash': does not match the scenario"]
    try:
        eps = float(h["region"]["epsilon"])
        K = float(h["k"]["lo"])
        lam, gmax, m, n_e = float(h["laplacian_floor"]), float(h["gamma_max"]), int(h["terms"]), int(h["agents"])
        links = np.asarray(arrays["links"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        return [f"aggregate certificate: missing or bad field ({exc})"]
    if not (0 < eps < sc.R and eps < sc.d):
        fails.append(f"epsilon {eps!r} not in (0, min(d, R))")
    if _min_gamma_d(sc) != 0:
        fails.append("the offsets are not exactly consistent (min gamma_d > 0)")
    if not (lam > 0 and _laplacian_floor_holds(sc, Fraction(lam))):
        fails.append(f"laplacian_floor {lam!r}: L^2 - lambda L is not positive semidefinite")
    if m < sc.n_obstacles + sc.n_agents:
        fails.append(f"terms {m} < obstacles + agents = {sc.n_obstacles + sc.n_agents}")
    if n_e < int(np.sum(sc.degrees > 0)):
        fails.append(f"agents {n_e} < agents with an edge = {int(np.sum(sc.degrees > 0))}")
    if links.ndim != 2 or links.shape[1] != 3 or not len(links):
        return fails + ["links: expected an (n, 3) array"]
    with ctx.workprec(128):
        reach = 2 * (arb(sc.R) - arb(eps))
        g_true = arb(0)
        for _, _, c in sc.edges:
            nc = sum((arb(float(x)) * arb(float(x)) for x in np.asarray(c, float)), arb(0)).sqrt()
            g_true += (reach + nc) * (reach + nc)
        if not g_true <= arb(gmax):
            fails.append(f"gamma_max {gmax!r} is below sum_e (2 (R - epsilon) + |c_e|)^2")
        coef = (arb(gmax) * n_e / arb(lam)).sqrt() * m
        beta = bounds._ArbRepulsion(math.inf, sc.d, sc.lam).beta(arb(eps)) ** m
        if not links[0, 0] == K:
            fails.append(f"the chain starts at {links[0, 0]!r}, not at k = {K!r}")
        for j, (lo, hi, H) in enumerate(links.tolist()):
            if j + 1 < len(links) and links[j + 1, 0] != hi:
                fails.append(f"link {j}: ends at {hi!r}, the next starts at {links[j + 1, 0]!r}")
            if (j + 1 == len(links)) != math.isinf(hi):
                fails.append(f"link {j}: only the last link is the tail [k_n, inf)")
            if not lo < hi:
                fails.append(f"link {j}: empty")
                continue
            rho = (1 - beta ** (arb(1) / arb(lo))).exp()
            A = rho * coef * arb(H)
            if not (A < arb(lo) or (j == 0 and A <= arb(lo))):
                fails.append(f"link {j} [{lo!r}, {hi!r}]: rho(k_lo) coef H = {float(A.mid()):.12g} is not below k_lo")
            if bounds.check_repulsion_bound(H, hi, eps, sc.d, sc.lam) != "holds":
                fails.append(f"link {j}: H = {H!r} is not proved >= H_k(epsilon) at k = {hi!r}")
            if len(fails) > 20:
                break
    return fails
