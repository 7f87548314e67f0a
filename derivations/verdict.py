"""The Verdict type: what one claim of the paper says, what is true, and the evidence."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

Status = Literal["holds", "holds_with_correction", "false", "unclear"]
STATUSES: tuple[str, ...] = ("holds", "holds_with_correction", "false", "unclear")


@dataclass(frozen=True)
class Verdict:
    """The decision on one claim.

    Attributes
    ----------
    claim : str
        Short name of the claim (e.g. "Lemma IV.2: bound (18)").
    equation : str
        The paper's equation number(s), e.g. "(18)".
    status : {"holds", "holds_with_correction", "false", "unclear"}
    paper : str
        The paper's statement or expression, as printed.
    correct : str
        The correct statement or expression (equal to ``paper`` when it holds).
    counterexample : dict or None
        Concrete numbers that refute the paper's version (None when it holds).
    explanation : str
        One paragraph: how the decision was computed.
    module : str
        The derivations module that earned it.
    """

    claim: str
    equation: str
    status: Status
    paper: str
    correct: str
    counterexample: dict[str, Any] | None = None
    explanation: str = ""
    module: str = ""
    evidence: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict with the keys of the audit report."""
        return {
            "claim": self.claim, "equation": self.equation, "verdict": self.status,
            "paper": self.paper, "correct": self.correct,
            "counterexample": _plain(self.counterexample), "explanation": self.explanation,
            "module": self.module, "evidence": _plain(self.evidence),
        }


def _plain(obj: Any) -> Any:
    """Convert sympy/numpy numbers in nested containers to float/int/str."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else str(obj)
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    try:
        import sympy as sp

        if isinstance(obj, sp.Basic):
            if obj.is_Integer:
                return int(obj)
            if obj.is_number:
                try:
                    return _plain(float(obj))
                except TypeError:
                    return str(obj)
            return str(obj)
    except ImportError:  # pragma: no cover
        pass
    if hasattr(obj, "tolist"):
        return _plain(obj.tolist())
    if hasattr(obj, "item"):
        return _plain(obj.item())
    return str(obj)
