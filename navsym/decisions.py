"""Decisions at the right precision: a computed value against a bound, with a stated tolerance.

docs/maths.md, "Deciding a row at the right precision".  A lemma check compares a
floating-point extreme (sampling + IPOPT) with a bound; the comparison is decided with an
explicit tolerance relative to the quantity's scale, never with a bare ``<=``:

* ``holds``: the value is on the right side of the bound;
* ``holds (rounding)``: it is on the wrong side by at most ``rel_tol`` (default 1e-12, about
  4500 ulp) times the scale max(|value|, |bound|): a shortfall of that size is round-off of the
  double computation (e.g. 7.999999999999998 against the proved bound 8), not a violation;
* ``zero at the formation set``: a strict positivity claim (bound 0) whose value lies within
  round-off of 0 at a configuration on the formation set (gamma_d below 1e-10 d^2), where the
  quantity vanishes identically and the claim does not apply;
* ``fails``: a genuine violation (beyond the tolerance).

:func:`audit_statuses` gives the audit's verdict on the general statement behind an equation
(computed by the derivations modules that judge it), so verify's rows can say when the
statement they check at one scenario is refuted in general.
"""

from __future__ import annotations

import importlib
import math
from typing import Any

__all__ = ["decide", "decide_row", "audit_statuses", "REL_TOL", "AUDIT_MODULES", "FAILING"]

REL_TOL = 1e-12
FAILING = ("fails",)
#: The derivations module that judges each equation the lemma checks test (import name).
AUDIT_MODULES = {"(14)": "lemma_iv1", "(18)": "lemma_iv2", "(20)": "eq19_21_product", "(21)": "eq19_21_product",
                 "(22)-(23)": "prop_iv3", "(23)": "prop_iv3"}
_ORDER = {"false": 0, "holds_with_correction": 1, "unclear": 2, "holds": 3}


def decide(value: float, bound: float, sense: str, *, rel_tol: float = REL_TOL, scale: float | None = None,
           gamma_d: float | None = None, d: float | None = None) -> str:
    """The decision of ``value`` against ``bound`` (module docstring).

    Parameters
    ----------
    sense : {"maximum", "minimum"}
        "maximum": the claim is value <= bound; "minimum": value >= bound.
    scale : float, optional
        The quantity's scale (default max(|value|, |bound|)).
    gamma_d, d : float, optional
        gamma_d at the configuration attaining the value and the sensing radius: a bound of 0
        met within round-off on the formation set is "zero at the formation set".

    Example
    -------
    >>> decide(7.999999999999998, 8.0, "minimum")
    'holds (rounding)'
    >>> decide(7.9, 8.0, "minimum")
    'fails'
    """
    if sense not in ("maximum", "minimum"):
        raise ValueError(f"sense must be 'maximum' or 'minimum', got {sense!r}")
    if value is None or bound is None or not (math.isfinite(value) and math.isfinite(bound)):
        return "undecided"
    short = value - bound if sense == "maximum" else bound - value      # > 0: on the wrong side
    if short <= 0:
        return "holds"
    s = max(abs(value), abs(bound)) if scale is None else float(scale)
    if short <= rel_tol * s:
        return "holds (rounding)"
    if bound == 0 and gamma_d is not None and d is not None and gamma_d < 1e-10 * d * d \
            and abs(value) <= 1e3 * gamma_d + 1e-15:
        return "zero at the formation set"
    return "fails"


def decide_row(row: dict[str, Any], d: float | None = None) -> str:
    """:func:`decide` for a proofs_check row (value, bound, kind; optional gamma_d).

    A row without ``kind`` (which side of the bound the claim is on) keeps its own ``holds``."""
    if row.get("kind") not in ("maximum", "minimum"):
        return "holds" if row.get("holds", False) else "fails"
    return decide(row.get("value"), row.get("bound"), row["kind"], gamma_d=row.get("gamma_d"), d=d)


def audit_statuses(equations) -> dict[str, tuple[str, str]]:
    """For each equation: (the least favourable audit status of its claims, that claim's name).

    Computed by the derivations modules of :data:`AUDIT_MODULES` (lazily imported; a few seconds);
    an equation without a module, or without the derivations package, is left out.
    """
    out: dict[str, tuple[str, str]] = {}
    for eq in sorted(set(equations)):
        mod = AUDIT_MODULES.get(eq)
        if mod is None:
            continue
        try:
            verdicts = importlib.import_module(f"derivations.{mod}").verdicts()
        except ImportError:
            continue
        key = eq.split("-")[-1] if eq.startswith("(22)") else eq
        mine = [v for v in verdicts if v.equation == key or key in v.equation.split("-")]
        if mine:
            worst = min(mine, key=lambda v: _ORDER.get(v.status, 2))
            out[eq] = (worst.status, worst.claim)
    return out
