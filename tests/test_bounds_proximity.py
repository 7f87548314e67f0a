"""navsym.proximity: one definition of beta and beta' for SX, numpy, mpmath and sympy."""

from __future__ import annotations

import casadi as ca
import mpmath as mp
import numpy as np
import pytest
import sympy as sp

from navsym import bounds, proximity
from navsym import potentials as pot


@pytest.mark.parametrize("lam", [None, 300.0])
def test_backends_agree_with_the_paper_formula(lam):
    d = 0.2
    lam_v = (1 + d**4) / d**4 if lam is None else lam
    r = np.linspace(0.0, 0.3, 61)
    paper = np.where(r < d, 1 - lam_v * (r * r - d * d) ** 2 / ((r * r - d * d) ** 2 + 1), 1.0)  # (4) by hand
    x = ca.SX.sym("r2")
    f = ca.Function("f", [x], [pot.proximity(x, d, lam_v, lam is None)])
    sx = np.array([float(f(v * v)) for v in r])
    npv = bounds.proximity_value(r, d, lam)
    with mp.workdps(40):
        mpv = np.array([float(proximity.value(mp.mpf(v) ** 2, mp.mpf(d), None if lam is None else mp.mpf(lam)))
                        for v in r])
    for got in (sx, npv, mpv):
        np.testing.assert_allclose(got, paper, rtol=0, atol=1e-13)
    # slope: central differences of the independent formula
    h = 1e-7
    fd = lambda v: 1 - lam_v * (v * v - d * d) ** 2 / ((v * v - d * d) ** 2 + 1)
    inner = r[(r > 1e-3) & (r < d - 1e-3)]
    np.testing.assert_allclose(bounds.proximity_slope(inner, d, lam), (fd(inner + h) - fd(inner - h)) / (2 * h),
                               rtol=1e-6)
    assert np.all(bounds.proximity_slope(r[r >= d], d, lam) == 0.0)


def test_sympy_inside_branch_is_the_paper_expression():
    r, d = sp.symbols("r d", positive=True)
    lam = (1 + d**4) / d**4
    z = r**2 - d**2
    paper = 1 - lam * z**2 / (z**2 + 1)
    assert sp.simplify(proximity.inside_value(r**2, d) - paper) == 0          # the w (2 - w) form
    assert sp.simplify(proximity.inside_value(r**2, d, lam) - paper) == 0
    assert sp.simplify(proximity.inside_slope(r, d) - sp.diff(paper, r)) == 0


def test_scalar_branches_and_exact_zero_at_contact():
    assert proximity.value(0.0, 0.2) == 0.0 and proximity.value(0.05, 0.2) == 1.0
    assert proximity.slope(0.25, 0.2) == 0.0
    assert float(bounds.proximity_value(1e-12, 0.2)) > 0.0


def test_curvature_is_the_sympy_second_derivative_and_works_on_arb_balls():
    from flint import arb

    r, d, lam = sp.symbols("r d lam", positive=True)
    z = r**2 - d**2
    paper = 1 - lam * z**2 / (z**2 + 1)                                   # (4), typed independently
    assert sp.simplify(proximity.inside_curvature(r, d, lam) - sp.diff(paper, r, 2)) == 0
    assert sp.simplify(proximity.inside_curvature(r, d) - sp.diff(paper.subs(lam, (1 + d**4) / d**4), r, 2)) == 0
    # on a ball of python-flint: the enclosure contains the float values of the sympy expression at points inside
    f = sp.lambdify((r, d, lam), sp.diff(paper, r, 2))
    ball = arb(0.1).union(arb(0.11))
    enc = proximity.inside_curvature(ball, arb(0.2), arb(300.0))
    for x in np.linspace(0.1, 0.11, 11):
        v = float(f(x, 0.2, 300.0))
        assert float(enc.lower()) - 1e-9 * abs(v) <= v <= float(enc.upper()) + 1e-9 * abs(v)
