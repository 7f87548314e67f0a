"""proofs_check.sdp: SDP bounds turned into exact proofs; perturbed certificates are rejected."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

import navsym
from navsym import bounds
from proofs_check import sdp


def test_is_psd_exact_on_hand_matrices():
    assert bounds.is_psd_exact([[2, -1], [-1, 2]]) and bounds.is_psd_exact([[0, 0], [0, 1]])
    assert not bounds.is_psd_exact([[0, 1], [1, 5]]) and not bounds.is_psd_exact([[1, 1], [1, Fraction(999, 1000)]])
    # the P3 Laplacian: L^2 - L is PSD (lambda_2 = 1), L^2 - (1 + 1e-12) L is not
    L = np.array([[2, -1, -1], [-1, 1, 0], [-1, 0, 1]], dtype=object)
    assert bounds.is_psd_exact((L @ L - L).tolist())
    assert not bounds.is_psd_exact((L @ L - Fraction(10**12 + 1, 10**12) * L).tolist())


def test_lemma_iv1_single_edge_is_certified_tight_and_a_perturbation_is_rejected():
    sc = navsym.load_scenario("triangle")
    cert = sdp.lemma_iv1_certificate(sc, 1, 0.05)
    # by hand: f = 4 |w|^2 with |w| >= delta on the premise, min = 4 delta^2 (float delta taken exactly)
    exact = 4 * Fraction(0.05) ** 2
    assert cert["verified"] and cert["t"] <= exact and cert["certified"] == pytest.approx(float(exact), rel=1e-9)
    f, cons, _ = sdp.lemma_iv1_problem(sc, 1, 0.05)
    assert sdp.verify_quadratic_certificate(f, cons, cert["t"], cert["multipliers"])
    assert not sdp.verify_quadratic_certificate(f, cons, exact + Fraction(1, 10**9), cert["multipliers"])
    bad = list(cert["multipliers"])
    bad[0] += Fraction(1, 10**6)
    assert not sdp.verify_quadratic_certificate(f, cons, cert["t"], bad)
    assert not sdp.verify_quadratic_certificate(f, cons, cert["t"], [-m - 1 for m in cert["multipliers"]])


def test_lemma_iv1_two_stored_edges_to_one_neighbour_matches_the_hand_minimum():
    # offsets seen from agent 0: (0.6, 0) and -(0.2, 0); rho = 0.4; min ||grad||^2 = 16 (delta^2 - rho^2)
    sc = navsym.Scenario(positions=[[0.3, 0.0], [-0.3, 0.0], [0.0, 0.5]],
                         edges=[(0, 1, (0.6, 0.0)), (1, 0, (0.2, 0.0)), (1, 2, (0.3, -0.3))],
                         R=1.0, d=0.2, k=2.0, allow_inconsistent_offsets=True)
    cert = sdp.lemma_iv1_certificate(sc, 0, 0.5)
    assert cert["verified"]
    assert cert["certified"] == pytest.approx(16 * (0.25 - 0.16), rel=1e-6)
    assert cert["certified"] <= 16 * (0.25 - 0.16) * (1 + 1e-12)


def test_lemma_iv2_certificate_bounds_the_dense_maximum_and_rejects_perturbations():
    d = 0.2
    cert = sdp.lemma_iv2_certificate(d)
    r = np.linspace(0.0, d, 200001)
    dense = float(bounds.proximity_slope(r, d).max())          # independent of the SDP
    assert cert["verified"] and cert["certified"] >= dense and cert["certified"] <= dense * (1 + 1e-6)
    D, N, t, G0, G1 = cert["D"], cert["N"], cert["t"], cert["G0"], cert["G1"]
    assert sdp.verify_univariate_certificate(D, N, t, G0, G1)
    G0b = [row[:] for row in G0]
    G0b[1][1] += Fraction(1, 10**15)
    assert not sdp.verify_univariate_certificate(D, N, t, G0b, G1)       # identity broken
    assert not sdp.verify_univariate_certificate(D, N, t - Fraction(1, 10**9), G0, G1)
    # the maximiser from the moments against the closed form's (root of 5z^3 + 6d^2 z^2 - 3z - 2d^2)
    roots = [x.real for x in np.roots([5, 6 * d * d, -3, -2 * d * d]) if abs(x.imag) < 1e-12 and -d * d < x.real < 0]
    r_star = math.sqrt(roots[0] + d * d)
    assert cert["r_star"] == pytest.approx(r_star, rel=1e-3)


def test_a_false_upper_bound_cannot_be_certified():
    # t below the true maximum: t D - N < 0 somewhere on [0, 1], so no exact certificate exists
    D, N = sdp.lemma_iv2_polys(0.2, None)
    true_max = bounds.grad_beta_max(0.2)
    t = Fraction(true_max * (1 - 1e-6))
    h0, h1 = 5, 4
    G0 = [[Fraction(0)] * h0 for _ in range(h0)]
    G1 = [[Fraction(0)] * h1 for _ in range(h1)]
    assert not sdp.verify_univariate_certificate(D, N, t, G0, G1)


@pytest.mark.parametrize("name, lam2, fiedler", [("triangle", 1, [0, 1, -1]), ("triangle_complete", 3, None)])
def test_aggregate_certificate(name, lam2, fiedler):
    cert = sdp.aggregate_certificate(navsym.load_scenario(name))
    assert cert["verified"] and cert["lambda"] <= lam2 and float(cert["lambda"]) == pytest.approx(lam2, rel=1e-9)
    if fiedler is not None:   # simple lambda_2: the moment matrix has rank 1 and gives the Fiedler vector
        v = np.array(fiedler) / np.linalg.norm(fiedler)
        assert cert["moment_rank"] == 1 and abs(abs(np.dot(cert["direction"], v)) - 1) < 1e-6


@pytest.mark.slow
def test_certified_bounds_are_on_the_right_side_of_the_ipopt_optima():
    for name in ("triangle", "diamond"):
        for r in sdp.rows(name, samples=256):
            assert r["verified"], r
            if r["sense"] == "lower":
                assert r["certified"] <= r["optimised"] * (1 + 1e-9) + 1e-12, r
            else:
                assert r["certified"] >= r["optimised"] * (1 - 1e-9), r
            assert r["gap"] >= 0
            if r["equation"] == "(18)":   # the maximiser read from the moments against IPOPT's
                assert r["details"]["r_star_from_moments"] == pytest.approx(r["details"]["r_star_ipopt"], rel=1e-3)
        agg = [r for r in sdp.rows(name, samples=128) if r["equation"] == "aggregate"][0]
        assert agg["optimised"] == pytest.approx(agg["certified"], rel=1e-6)   # tight: the infimum 4 lambda_2


def test_repulsion_supremum_certificate_bounds_the_mpmath_supremum():
    from derivations.corrected_bound import H_max

    for eps in (0.02, 0.07):
        cert = sdp.repulsion_inf_certificate(eps, 0.2)
        exact = H_max(float("inf"), eps, 0.2, dps=30)                  # mpmath, independent
        assert cert["verified"] and exact <= cert["certified"] <= exact * (1 + 1e-6)
        assert bounds.repulsion_max(math.inf, eps, 0.2) <= cert["certified"]
        D, N, t = cert["D"], cert["N"], cert["t"]
        assert sdp.verify_univariate_certificate(D, N, t, cert["G0"], cert["G1"], cert["interval"])
        # the same Gram matrices on a wider interval are not a certificate (the identity changes)
        assert not sdp.verify_univariate_certificate(D, N, t, cert["G0"], cert["G1"], (0, 1))


def test_lemma_iv1_witness_is_checked_exactly():
    # agent 1 of the triangle (two neighbours): at q_1 = the mean of its two targets the gradient is 0
    sc = navsym.load_scenario("triangle")
    f, cons, agents = sdp.lemma_iv1_problem(sc, 0, 0.05)
    assert agents == [0, 1, 2]
    q1, q2 = np.array([0.0, 0.0]), np.array([-0.4, 0.1])
    c12, c13 = np.array(sc.edges[0][2]), np.array(sc.edges[1][2])
    q3 = 2 * q1 - q2 - c12 - c13                 # (q1 - q2 - c12) + (q1 - q3 - c13) = 0
    w = np.concatenate([q1, q2, q3])
    assert sdp.verify_witness(f, cons, w, Fraction(1, 10**4))
    # moved so that a label drops below delta^2: no longer a witness
    w_bad = np.concatenate([q1, q1 - c12 - [0.01, 0.0], q3])
    assert not sdp.verify_witness(f, cons, w_bad, Fraction(1, 10**4))
    # a bound below the value: not a witness either
    assert not sdp.verify_witness(f, cons, w + 1e-3, Fraction(0))
