"""The arb-proved H_k(epsilon) and the certified k of the aggregate and per-agent bounds.

References are independent of navsym.bounds: the proximity function typed again from (4) and
evaluated by mpmath at 40 digits (dense samples and a golden-section refinement of the best one).
"""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest

import navsym
from navsym import bounds


def _h_mp(r, k, d, lam):
    """beta^(1/k-1) beta' from (4): beta = 1 - lam z^2 / (1 + z^2), z = r^2 - d^2 (mpmath)."""
    z = r * r - d * d
    beta = 1 - lam * z * z / (1 + z * z)
    slope = -4 * lam * r * z / (1 + z * z) ** 2
    e = -1 if k == mp.inf else 1 / k - 1
    return beta**e * slope


def _mp_max(k, eps, d, lam=None, n=400):
    """Dense mpmath samples (geometric and uniform) and golden-section refinement of the best cell."""
    with mp.workdps(40):
        dd, e_ = mp.mpf(d), mp.mpf(eps)
        lam_ = (1 + dd**4) / dd**4 if lam is None else mp.mpf(lam)
        kk = mp.inf if math.isinf(k) else mp.mpf(k)
        f = lambda x: _h_mp(x, kk, dd, lam_)
        pts = sorted({e_ * (dd / e_) ** (mp.mpf(j) / n) for j in range(n)} | {e_ + (dd - e_) * mp.mpf(j) / n
                                                                               for j in range(n)})
        vals = [f(x) for x in pts]
        j = max(range(len(pts)), key=lambda t: vals[t])
        best = vals[j]
        a, b = pts[max(j - 1, 0)], pts[min(j + 1, len(pts) - 1)]
        g = (mp.sqrt(5) - 1) / 2
        for _ in range(90):
            c, e = b - g * (b - a), a + g * (b - a)
            if f(c) > f(e):
                b = e
            else:
                a = c
        return float(max(best, f(a), f(b))), float(best)


_CASES = [(k, eps, d, lam) for k, eps, d, lam in [
    (0.6, 0.01, 0.2, None), (1.0, 0.02, 0.2, None), (1.5, 0.02, 0.2, None), (2.0, 1e-4, 0.5, None),
    (1.99, 1e-3, 0.3, None), (2.01, 1e-3, 0.3, None), (3.0, 0.02, 0.2, None), (20.0, 0.05, 0.3, None),
    (1e4, 0.02, 0.2, None), (math.inf, 0.02, 0.2, None), (math.inf, 0.15, 0.2, None),
    (1.5, 0.02, 0.2, 300.0), (4.0, 0.01, 0.3, 50.0), (0.8, 0.05, 1.0, 1.5), (math.inf, 0.01, 0.3, 100.0),
    (2.0, 0.03, 0.7, 1.2), (7.0, 0.2, 2.0, 1.01),
]]


@pytest.mark.parametrize("k, eps, d, lam", _CASES)
def test_arb_bound_dominates_dense_and_golden_section_maxima(k, eps, d, lam):
    low, up = bounds.repulsion_enclosure(k, eps, d, lam)
    golden, dense = _mp_max(k, eps, d, lam)
    assert up >= golden and up >= dense
    assert low <= golden * (1 + 1e-14)               # the proved lower bound is a value of h_k
    assert up <= golden * (1 + 1e-10)                # and the bound is tight
    r = np.concatenate([np.geomspace(eps, d, 20001)[:-1], np.linspace(eps, d, 20001)[:-1]])
    floats = bounds.repulsion(r, k, d, lam).max()
    assert up >= floats * (1 - 1e-14)                # float samples carry their own rounding error


def test_random_parameters_including_custom_lambda():
    rng = np.random.default_rng(2)
    for _ in range(12):
        d = float(rng.uniform(0.1, 1.5))
        lam_max = (1 + d**4) / d**4
        lam = None if rng.random() < 0.4 else float(rng.uniform(0.05, 1.0) * lam_max)
        k = float(rng.choice([rng.uniform(0.55, 2.5), rng.uniform(2.5, 100.0), math.inf]))
        eps = float(d * rng.uniform(0.003, 0.9))
        up = bounds.repulsion_upper(k, eps, d, lam)
        golden, dense = _mp_max(k, eps, d, lam, n=150)
        assert golden <= up <= golden * (1 + 1e-10), (k, eps, d, lam)


def test_a_lowered_H_is_rejected_and_the_bound_is_accepted():
    for k, eps, d, lam in _CASES[::3]:
        low, up = bounds.repulsion_enclosure(k, eps, d, lam)
        assert bounds.check_repulsion_bound(up, k, eps, d, lam) == "holds"
        assert bounds.check_repulsion_bound(low * (1 - 1e-9), k, eps, d, lam) == "false"
        golden = _mp_max(k, eps, d, lam)[0]
        assert bounds.check_repulsion_bound(golden * (1 - 1e-8), k, eps, d, lam) == "false"


def test_H_increases_in_k_on_a_k_grid():
    """The certificate uses H_k <= H_k' for k <= k' (proved pointwise: (1/k - 1) log beta increases in k
    for beta in (0, 1]); here the proved enclosures at consecutive k of a grid agree with it."""
    for d, eps, lam in ((0.2, 0.02, None), (0.3, 0.005, 100.0)):
        ks = [float(k) for k in np.geomspace(0.6, 1e4, 25)] + [math.inf]
        encl = [bounds.repulsion_enclosure(k, eps, d, lam) for k in ks]
        for (lo1, _), (lo2, up2) in zip(encl, encl[1:]):
            assert up2 >= lo1 and lo2 >= lo1 * (1 - 1e-12)
        assert encl[-1][0] > encl[0][1]


def _condition_mp(sc, agg, k):
    """k - rho(k) sqrt(gamma_max n_e / lambda) m H_k(eps), with the mpmath maximum (independent of bounds)."""
    with mp.workdps(40):
        d = mp.mpf(sc.d)
        lam = (1 + d**4) / d**4 if sc.lam_is_default else mp.mpf(sc.lam)
        z = mp.mpf(agg.epsilon) ** 2 - d * d
        beta_eps = (1 - lam * z * z / (1 + z * z)) ** agg.terms
        rho = mp.e ** (1 - beta_eps ** (1 / mp.mpf(k)))
        H = mp.mpf(_mp_max(k, agg.epsilon, sc.d, None if sc.lam_is_default else sc.lam)[0])
        return mp.mpf(k) - rho * mp.sqrt(mp.mpf(agg.gamma_max) * agg.agents / mp.mpf(agg.laplacian)) * agg.terms * H


def _custom_lambda() -> navsym.Scenario:
    return navsym.Scenario(positions=[[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5]], edges=[(0, 1, (0.25, 0.0)),
                           (1, 2, (0.1, -0.2))], obstacles=[[0.0, -0.4]], R=1.0, d=0.3, k=2.0, lam=40.0)


@pytest.mark.parametrize("name, eps", [("triangle", 0.02), ("diamond", 0.05), ("triangle_complete", 0.1),
                                       ("custom lambda", 0.03)])
def test_aggregate_k_satisfies_every_inequality_and_is_tight(name, eps):
    sc = _custom_lambda() if name == "custom lambda" else navsym.load_scenario(name)
    agg = bounds.aggregate_k_bound(sc, eps)
    assert math.isfinite(agg.k) and agg.reason == ""
    for f in (1 + 1e-12, 1.01, 2.0, 10.0):
        assert _condition_mp(sc, agg, agg.k * f) > 0
    assert _condition_mp(sc, agg, agg.k * (1 - 1e-6)) < 0       # within 1e-6 of the exact threshold
    # gamma_max = sum (2 (R - eps) + |c|)^2 recomputed in mpmath
    with mp.workdps(40):
        gm = sum((2 * (mp.mpf(sc.R) - mp.mpf(eps)) + mp.sqrt(sum(mp.mpf(float(x)) ** 2 for x in c))) ** 2
                 for _, _, c in sc.edges)
    assert agg.gamma_max >= gm and agg.gamma_max <= gm * (1 + 1e-15)
    proved = " ".join(agg.details["proved"])
    assert "arb" in proved and agg.details["certificate links"] >= 1
    assert "search for k" in " ".join(agg.details["evidence only"])
    assert agg.details["H_k(epsilon)"] >= _mp_max(agg.k, eps, sc.d, None if sc.lam_is_default else sc.lam)[0]


def test_the_certificate_rejects_a_k_below_the_threshold():
    sc = navsym.load_scenario("triangle")
    agg = bounds.aggregate_k_bound(sc, 0.02)
    coef = agg.details["coefficient sqrt(gamma_max n_e / lambda) m"]
    beta_m = agg.details["beta(epsilon)^m"]

    def bound_on(k_lo, k_hi):
        rho = math.exp(1 - beta_m ** (1 / k_lo)) * (1 + 1e-12)
        return rho * coef * bounds.repulsion_upper(k_hi, 0.02, sc.d) * (1 + 1e-12)

    ok, _ = bounds._certify_above(agg.k * (1 - 1e-4), bound_on)
    assert not ok
    ok, info = bounds._certify_above(agg.k * (1 + 1e-6), bound_on)
    assert ok and info["links"] >= 1


def test_per_agent_bound_is_certified_and_above_the_mpmath_fixed_point():
    from derivations import corrected_bound

    sc = navsym.load_scenario("diamond")
    det = bounds.corrected_k_details(sc, 0.08, 0.5, floor="gradient")
    exact = corrected_bound.corrected_k(det.gamma_max, det.terms, 0.5, 0.08, sc.d)
    assert exact <= det.k <= exact * (1 + 1e-6)
    assert det.details["proved"] and "arb" in " ".join(det.details["proved"])
    for f in (1 + 1e-12, 1.5, 100.0):
        k = det.k * f
        assert k * 0.5 > det.gamma_max * det.terms * _mp_max(k, 0.08, sc.d)[0]


def test_the_fallback_search_gives_the_same_certified_k(monkeypatch):
    sc = navsym.load_scenario("diamond")
    first = bounds.aggregate_k_bound(sc, 0.05)
    assert first.details["search"] == "iteration"
    real, calls = bounds._certified_k, []

    def fail_once(k_est, bound_on):
        calls.append(k_est)
        return (math.inf, {"links": 0}) if len(calls) == 1 else real(k_est, bound_on)

    monkeypatch.setattr(bounds, "_certified_k", fail_once)
    again = bounds.aggregate_k_bound(sc, 0.05)
    assert again.details["search"] == "float bisection" and len(calls) == 2
    assert again.k == pytest.approx(first.k, rel=1e-8) and _condition_mp(sc, again, again.k * (1 + 1e-12)) > 0


def test_offsets_consistent_only_up_to_rounding_get_a_tiny_gamma_floor():
    pos = [[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5]]
    exact = navsym.Scenario(positions=pos, edges=[(0, 1, (0.25, 0.0)), (1, 2, (0.5, 0.0)), (2, 0, (-0.75, 0.0))],
                            R=1.0, d=0.3, k=2.0)
    rounded = navsym.Scenario(positions=pos, edges=[(0, 1, (0.1, 0.0)), (1, 2, (0.2, 0.0)), (2, 0, (-0.3, 0.0))],
                              R=1.0, d=0.3, k=2.0)
    assert bounds.offsets_exactly_consistent(exact)
    assert not bounds.offsets_exactly_consistent(rounded)          # 0.1 + 0.2 - 0.3 != 0 in binary
    b = bounds.aggregate_k_bound(rounded, 0.05)
    text = " ".join(b.assumptions)
    assert "up to rounding" in text and math.isfinite(b.k)
    # min gamma_d by hand: the cycle residual 0.1 + 0.2 - 0.3 (exact rationals of the floats) spread over 3 edges
    from fractions import Fraction

    res = Fraction(0.1) + Fraction(0.2) - Fraction(0.3)
    assert 0 < res**2 / 3 <= Fraction(b.gamma_min)
    assert b.c < 4 * b.laplacian and b.c == pytest.approx(4 * b.laplacian, rel=1e-11)
