"""The proximity function (4)/(6), value and slope, written once for every number type.

One definition serves the CasADi potentials (SX), the numpy bounds (arrays) and the
high-precision evaluator (mpmath), and sympy expressions too: the inside branches use only
``+ - * /`` and powers, and :func:`value` / :func:`slope` pick the branch with the backend's
own select (``casadi.if_else``, ``numpy.where``, a Python ``if`` for scalars).

For a distance r with z = r^2 - d^2 (docs/maths.md, "Building blocks")::

    beta(r)  = 1 - lam z^2 / (1 + z^2)          r < d,   1 otherwise
    beta'(r) = 4 lam r (d^2 - r^2) / (1 + z^2)^2   r < d,   0 otherwise   (>= 0: beta increases)

With the paper's lambda (5), lam = (1 + d^4) / d^4, the value is evaluated as the algebraically
identical w (2 - w) / (1 + z^2), w = r^2 / d^2: free of cancellation near contact, exactly 0 only
at r = 0 (the general form rounds to negative values for r below ~1e-8).  ``lam=None`` selects
the paper's lambda and that form.

Example
-------
>>> import numpy as np
>>> from navsym import proximity
>>> float(proximity.value(np.array(0.1) ** 2, 0.2))
0.43710660...
>>> round(float(proximity.slope(0.1, 0.2)), 6)
7.498497
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["paper_lambda", "inside_value", "inside_slope", "inside_curvature", "value", "slope"]


def paper_lambda(d: Any) -> Any:
    """lambda = (1 + d^4) / d^4 of (5), in d's own number type."""
    d4 = d * d * d * d
    return (1 + d4) / d4


def inside_value(r2: Any, d: Any, lam: Any = None) -> Any:
    """The r < d branch of beta, given r2 = r^2; ``lam=None`` is the paper's lambda (5).

    Pure arithmetic: works on CasADi SX/MX, numpy arrays, mpmath and sympy numbers.
    """
    z = r2 - d * d
    if lam is None:
        w = r2 / (d * d)
        return w * (2 - w) / (1 + z * z)
    return (1 - (lam - 1) * z * z) / (1 + z * z)


def inside_slope(r: Any, d: Any, lam: Any = None) -> Any:
    """The r < d branch of d beta / d r = 4 lam r (d^2 - r^2) / (1 + z^2)^2 (>= 0 for r <= d)."""
    lam = paper_lambda(d) if lam is None else lam
    z = r * r - d * d
    return 4 * lam * r * (-z) / ((1 + z * z) * (1 + z * z))


def inside_curvature(r: Any, d: Any, lam: Any = None) -> Any:
    """The r < d branch of d^2 beta / d r^2 = -4 lam ((z + 2 r^2)(1 + z^2) - 8 r^2 z^2) / (1 + z^2)^3.

    Pure arithmetic like :func:`inside_slope` (used on python-flint ``arb`` balls by the rigorous
    enclosure of h_k' in navsym.bounds; tests/test_bounds_proximity.py checks it against sympy).

    Example
    -------
    >>> round(float(inside_curvature(0.1, 0.2)), 4)
    25.1748
    """
    lam = paper_lambda(d) if lam is None else lam
    r2 = r * r
    z = r2 - d * d
    q = 1 + z * z
    return -4 * lam * ((z + 2 * r2) * q - 8 * r2 * z * z) / (q * q * q)


def _select(cond: Any, a: Any, b: Any) -> Any:
    """The backend's select: casadi.if_else for symbolic CasADi, numpy.where for arrays, else ``if``."""
    if isinstance(cond, (ca.SX, ca.MX)):
        return ca.if_else(cond, a, b)
    if isinstance(cond, np.ndarray) and cond.ndim > 0:
        return np.where(cond, a, b)
    return a if bool(cond) else b


def value(r2: Any, d: Any, lam: Any = None) -> Any:
    """beta of (4)/(6) from r2 = r^2: the inside branch for r < d, else exactly 1.

    Parameters
    ----------
    r2 : SX, ndarray, float or mpf
        The squared distance.
    d : float or mpf
        Sensing radius.
    lam : float, optional
        lambda; ``None`` for the paper's (5) (and the cancellation-free form).

    Example
    -------
    >>> float(value(0.04, 0.2)), float(value(0.0, 0.2))
    (1.0, 0.0)
    """
    inside = inside_value(r2, d, lam)
    if isinstance(r2, np.ndarray) and r2.ndim > 0:
        return np.where(r2 < d * d, inside, 1.0)
    return _select(r2 < d * d, inside, 1.0)


def slope(r: Any, d: Any, lam: Any = None) -> Any:
    """d beta / d r = |grad beta| for the distance r: the inside branch for r < d, else 0.

    Example
    -------
    >>> float(slope(0.2, 0.2)), float(slope(0.0, 0.2))
    (0.0, 0.0)
    """
    inside = inside_slope(r, d, lam)
    if isinstance(r, np.ndarray) and r.ndim > 0:
        return np.where(r < d, inside, 0.0)
    return _select(r < d, inside, 0.0)
