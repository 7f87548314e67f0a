"""The Verdict type and the one helper that decides every verdict from what was computed.

Rules (docs/maths.md, "How a verdict is decided"):

* ``holds`` only when every confirming check succeeded;
* ``false`` only when every check that verifies the counterexample succeeded;
* ``holds_with_correction`` only when the paper's version is refuted (or a gap in it is
  stated) *and* the corrected statement is confirmed;
* ``unclear`` otherwise.  A check "succeeds" only if its value is exactly true (Python /
  numpy / sympy true); ``None``, an undecided sympy relation, a number or ``False`` never do,
  so a failed simplification can never turn into ``holds`` or ``false``.

Each check also says what kind of result it is: ``proof`` (exact sympy, an identity, a sign
decided with rigorous interval arithmetic) or ``evidence`` (floating point, sampling, local
optimisation).  The strength of a verdict is the weakest kind among the checks it rests on.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

Status = Literal["holds", "holds_with_correction", "false", "unclear"]
STATUSES: tuple[str, ...] = ("holds", "holds_with_correction", "false", "unclear")
Kind = Literal["proof", "evidence"]
STRENGTHS: tuple[str, ...] = ("proof", "refutation with witness", "refutation with witness; correction proved",
                              "evidence", "undecided")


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
        The strongest correct statement earned (equal to ``paper`` when it holds).
    counterexample : dict or None
        Concrete numbers that refute the paper's version (None when it holds).
    explanation : str
        One paragraph: how the decision was computed.
    module : str
        The derivations module that earned it.
    evidence : dict
        Computed values the decision rests on.
    strength : str
        "proof", "refutation with witness", "refutation with witness; correction proved",
        "evidence" or "undecided" ("" when the verdict was built without :func:`decide`).

    Example
    -------
    >>> Verdict("c", "(1)", "holds", "p", "p").status
    'holds'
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
    strength: str = ""

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if self.strength and self.strength not in STRENGTHS:
            raise ValueError(f"strength must be one of {STRENGTHS}, got {self.strength!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict with the keys of the audit report."""
        return {
            "claim": self.claim, "equation": self.equation, "verdict": self.status,
            "strength": self.strength or _default_strength(self.status),
            "paper": self.paper, "correct": self.correct,
            "counterexample": _plain(self.counterexample), "explanation": self.explanation,
            "module": self.module, "evidence": _plain(self.evidence),
        }


def _default_strength(status: str) -> str:
    return {"holds": "proof", "false": "refutation with witness",
            "holds_with_correction": "refutation with witness; correction proved"}.get(status, "undecided")


# -- checks and the decision ---------------------------------------------------------------------

def is_true(value: Any) -> bool:
    """True only for a value that *is* true: Python/numpy bool True or sympy's ``true``.

    ``None`` (e.g. sympy's ``is_zero`` when undecided), an unevaluated relation, a number,
    a string or anything else is not a success.

    Example
    -------
    >>> is_true(True), is_true(None), is_true(1)
    (True, False, False)
    """
    if value is True:
        return True
    try:
        import numpy as np

        if isinstance(value, np.bool_):
            return bool(value)
    except ImportError:  # pragma: no cover
        pass
    try:
        import sympy as sp

        return value is sp.true
    except ImportError:  # pragma: no cover
        return False


@dataclass(frozen=True)
class Check:
    """One computed fact a verdict rests on.

    Attributes
    ----------
    name : str
        What was checked (shown when it fails).
    ok : bool
        Whether it succeeded (:func:`is_true` of the computed value).
    kind : {"proof", "evidence"}
        Exact / rigorous, or numerical evidence.
    """

    name: str
    ok: bool
    kind: Kind = "proof"


def check(name: str, value: Any, kind: Kind = "proof") -> Check:
    """A :class:`Check` from a computed value (success only if :func:`is_true`).

    Example
    -------
    >>> check("identity", None).ok
    False
    """
    if kind not in ("proof", "evidence"):
        raise ValueError(f"kind must be 'proof' or 'evidence', got {kind!r}")
    return Check(name, is_true(value), kind)


def _checks(items: Mapping[str, Any] | Iterable[Check] | None, kind: Kind) -> list[Check]:
    if items is None:
        return []
    if isinstance(items, Mapping):
        return [v if isinstance(v, Check) else check(k, v, kind) for k, v in items.items()]
    return [c if isinstance(c, Check) else check(str(c), c, kind) for c in items]


@dataclass(frozen=True)
class Decision:
    """What :func:`decide` concluded: status, strength and the checks that failed."""

    status: Status
    strength: str
    failed: tuple[str, ...]


def decide(
    *,
    holds: Mapping[str, Any] | Iterable[Check] | None = None,
    refutes: Mapping[str, Any] | Iterable[Check] | None = None,
    corrects: Mapping[str, Any] | Iterable[Check] | None = None,
    gap: str | None = None,
) -> Decision:
    """Decide a verdict from computed checks (the only place a status is chosen).

    Parameters
    ----------
    holds : mapping name -> computed value, or Checks
        Confirmations of the paper's statement as printed (claim expected to hold).
    refutes : mapping or Checks
        Checks that verify a counterexample to the paper's statement.
    corrects : mapping or Checks
        Confirmations of the corrected statement (with ``refutes`` or ``gap``).
    gap : str, optional
        A stated gap in the paper (e.g. a term it never defines) that the correction fills.

    Returns
    -------
    Decision
        ``holds`` iff every ``holds`` check succeeded; ``false`` iff every ``refutes`` check
        succeeded (and no correction was confirmed); ``holds_with_correction`` iff the
        refutation (or the gap) and every ``corrects`` check succeeded; else ``unclear``.

    Raises
    ------
    ValueError
        When ``holds`` is combined with ``refutes`` (a claim is either confirmed or refuted),
        or nothing at all is given.

    Example
    -------
    >>> decide(holds={"identity": True}).status
    'holds'
    >>> decide(holds={"identity": None}).status
    'unclear'
    >>> decide(refutes={"S < 0 at the witness": True}).status
    'false'
    """
    h, r, c = _checks(holds, "proof"), _checks(refutes, "proof"), _checks(corrects, "proof")
    if h and r:
        raise ValueError("a claim is decided either by confirmations (holds) or by a refutation (refutes)")
    if not (h or r or c):
        raise ValueError("decide needs at least one check")
    failed = tuple(x.name for x in (*h, *r, *c) if not x.ok)
    weakest = lambda xs: "evidence" if any(x.kind == "evidence" for x in xs) else "proof"
    if h:
        if all(x.ok for x in h) and all(x.ok for x in c):
            return Decision("holds", "proof" if weakest(h + c) == "proof" else "evidence", failed)
        return Decision("unclear", "undecided", failed)
    refuted = bool(r) and all(x.ok for x in r)
    if c and all(x.ok for x in c) and (refuted or (gap and not r)):
        if weakest(r + c) == "evidence":
            return Decision("holds_with_correction", "evidence", failed)
        return Decision("holds_with_correction",
                        "refutation with witness; correction proved" if r else "proof", failed)
    if refuted:
        return Decision("false", "refutation with witness" if weakest(r) == "proof" else "evidence", failed)
    return Decision("unclear", "undecided", failed)


def verdict(
    claim: str,
    equation: str,
    *,
    paper: str,
    correct: str,
    holds: Mapping[str, Any] | Iterable[Check] | None = None,
    refutes: Mapping[str, Any] | Iterable[Check] | None = None,
    corrects: Mapping[str, Any] | Iterable[Check] | None = None,
    gap: str | None = None,
    counterexample: dict[str, Any] | None = None,
    explanation: str = "",
    module: str = "",
    evidence: dict[str, Any] | None = None,
) -> Verdict:
    """A :class:`Verdict` whose status and strength come from :func:`decide`.

    When the decision is ``unclear`` the failed checks are appended to the explanation, the
    would-be counterexample is kept only under ``evidence["candidate counterexample"]``, and
    ``correct`` is prefixed with "undecided:".

    Example
    -------
    >>> v = verdict("c", "(1)", paper="x = x", correct="x = x", holds={"identity": False})
    >>> v.status, v.counterexample
    ('unclear', None)
    """
    dec = decide(holds=holds, refutes=refutes, corrects=corrects, gap=gap)
    ev = dict(evidence or {})
    ce = counterexample
    text = explanation
    if gap and dec.status == "holds_with_correction":
        text = f"Gap in the paper: {gap}. " + text
    if dec.status == "unclear":
        if ce is not None:
            ev["candidate counterexample"] = ce
        ce = None
        text = (text + " " if text else "") + "Undecided: these checks did not succeed: " + "; ".join(dec.failed) + "."
        correct = "undecided: " + correct
    elif dec.status == "holds":
        ce = None
    return Verdict(claim, equation, dec.status, paper, correct, counterexample=ce, explanation=text,
                   module=module, evidence=ev, strength=dec.strength)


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
