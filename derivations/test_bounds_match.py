"""navsym.bounds (numpy) equals the sympy/mpmath expressions of derivations at random parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

import navsym
from derivations import corrected_bound, lemma_iv2, prop_iv3
from derivations._sym import LAMBDA_PAPER, d, lam
from navsym import bounds


@pytest.fixture
def rng():
    return np.random.default_rng(4)


def test_paper_bound_equals_sympy(rng):
    for _ in range(5):
        sc = navsym.load_scenario(str(rng.choice(["triangle", "diamond"])))
        sc = sc.replace(d=float(rng.uniform(0.1, 1.5)), R=float(rng.uniform(1.0, 3.0)))
        delta = float(rng.uniform(0.01, 1.0))
        for i in range(sc.n_agents):
            ref = prop_iv3.PAPER_23.subs({prop_iv3.N_: sc.n_agents, prop_iv3.R_: sc.R, prop_iv3.s_: sc.n_obstacles,
                                          prop_iv3.d_: sc.d, prop_iv3.n_i: len(sc.neighbours(i)),
                                          prop_iv3.delta: delta})
            assert bounds.paper_k_bound(sc, delta, i) == pytest.approx(float(ref), rel=1e-13)


def test_gradient_bounds_equal_sympy(rng):
    for dv in rng.uniform(0.05, 3.0, 8):
        dv = float(dv)
        assert bounds.paper_grad_bound(dv) == pytest.approx(float(lemma_iv2.PAPER_18.subs(d, dv)), rel=1e-13)
        assert bounds.max_F(dv) == pytest.approx(float(lemma_iv2.CORRECT_MAX_F.subs(lam, LAMBDA_PAPER).subs(d, dv)),
                                                 rel=1e-13)
        assert bounds.grad_beta_max(dv) == pytest.approx(lemma_iv2.true_max(dv)[1], rel=1e-12)


def test_repulsion_equals_sympy(rng):
    for _ in range(6):
        dv = float(rng.uniform(0.1, 1.0))
        kv = float(rng.choice([rng.uniform(0.6, 2.0), rng.uniform(2.0, 20.0), math.inf]))
        eps = float(rng.uniform(0.002, 0.9) * dv)
        rv = float(rng.uniform(eps, dv))
        ref_h = corrected_bound.L if math.isinf(kv) else corrected_bound.H.subs(sp.Symbol("k", positive=True), kv)
        ref = float(ref_h.subs({d: dv, sp.Symbol("r", nonnegative=True): rv}))
        assert bounds.repulsion(rv, kv, dv) == pytest.approx(ref,
                                                             rel=1e-11)
        assert bounds.repulsion_max(kv, eps, dv) == pytest.approx(corrected_bound.H_max(kv, eps, dv), rel=1e-9)


def test_corrected_k_equals_fixed_point_of_sympy(rng):
    sc = navsym.load_scenario("triangle")
    for _ in range(3):
        eps, g = float(rng.uniform(0.01, 0.15)), float(rng.uniform(0.05, 1.0))
        det = bounds.corrected_k_details(sc, eps, g, floor="gradient")
        ref = corrected_bound.corrected_k(det.gamma_max, det.terms, g, eps, sc.d)
        assert det.k == pytest.approx(ref, rel=1e-8)
