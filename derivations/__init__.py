"""Symbolic re-derivation of every claim of the paper (sympy only, no CasADi); definitions: docs/maths.md.

One module per claim; each exposes ``verdicts() -> list[Verdict]`` computed on call (and
cached), the paper's expressions and the derived ones.  :mod:`derivations.report` collects
them for ``navsym audit``.  Tests (``test_*.py`` here) assert every verdict and expression.
"""

from .verdict import STATUSES, Verdict

__all__ = ["STATUSES", "Verdict"]
