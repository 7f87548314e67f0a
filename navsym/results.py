"""Result types of the decrease-condition search: what was found, and what kind of evidence it is.

:class:`WorstCase` is one evaluated configuration; :class:`CheckResult` the outcome of one search
at one k.  Both print a short human summary (``str``) and convert to JSON-ready dicts
(``to_dict``).  Wording follows what the computation is: a violation is a refutation by a
configuration (its sign checked by the compiled model and, in the tests, by an independent
evaluation); "no violation found" is evidence (``evidence`` = "sampling" or "optimised"), never
proof.  Proofs come from the certifier (``navsym certify``), whose results carry
``evidence = "certified"``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np

from .region import Region

__all__ = ["CheckResult", "Evidence", "WorstCase", "fmt", "jsonable"]

Evidence = Literal["sampling", "optimised", "certified"]


def fmt(v: Any, digits: int = 4) -> str:
    """A number for display: ``digits`` significant digits, "none" for None, "nan"/"inf" as such."""
    if v is None:
        return "none"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return f"{v:.{digits}g}" if math.isfinite(v) else str(v)
    return str(v)


def fmt_config(q: Any, digits: int = 3) -> str:
    """A configuration (N, n) as "(x, y) (x, y) ..." with ``digits`` decimals."""
    return " ".join("(" + ", ".join(f"{x:.{digits}f}" for x in row) + ")" for row in np.asarray(q))


@dataclasses.dataclass
class WorstCase:
    """One candidate worst configuration, re-evaluated by the compiled model.

    Attributes
    ----------
    objective : str
        ``"S"`` or ``"P_<agent name>"``.
    value : float
        The objective at ``configuration``.
    S, grad_norm, normalised : float
        S there, ||grad phi|| there, S / sum_i ||grad_i phi|| ||grad_i phi_i|| (in [-1, 1]).
    kind : {"violation", "critical", "positive", "undefined"}
        Classification of S ("undefined": NaN at exact contact).
    configuration : ndarray, shape (N, n)
    source : {"sample", "probe", "ipopt", "carried"}
        "probe": a member of a start family (not part of the sample statistics);
        "carried": a configuration passed in ``extra_starts`` (found at another k, or elsewhere).
    start_value : float
        The objective at the start point (= value for samples, probes, carried points).
    status : str
        IPOPT's return status ("" for samples).
    iterations : int
    end_value : float
        The objective at IPOPT's end point (NaN for non-IPOPT cases).
    note : str
        Why IPOPT's end point was discarded in favour of its start ("" otherwise).
    gamma_d : float
        The formation error there.
    margin : float
        S / ||grad gamma_d||^2: the decrease relative to the distance from the formation set
        (NaN on the formation set, where S = 0 trivially).
    family : str
        The start family of a probe or of an IPOPT start ("" for samples).
    """

    objective: str
    value: float
    S: float
    grad_norm: float
    normalised: float
    kind: str
    configuration: np.ndarray
    source: str
    start_value: float
    status: str = ""
    iterations: int = 0
    end_value: float = math.nan
    note: str = ""
    gamma_d: float = math.nan
    margin: float = math.nan
    family: str = ""

    @property
    def climbed(self) -> bool:
        """IPOPT ended worse than (or outside the region from) its start, which was kept."""
        return bool(self.note)

    @property
    def on_formation(self) -> bool:
        """At the formation set (gamma_d below the formation tolerance): S = 0 trivially there."""
        return not math.isfinite(self.margin) and math.isfinite(self.S)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["configuration"] = np.asarray(self.configuration).tolist()
        d["on_formation"] = self.on_formation
        return d

    def describe(self) -> str:
        """One line: S, kind, where it came from."""
        where = "on the formation set" if self.on_formation else f"margin S/||grad gamma_d||^2 = {fmt(self.margin, 3)}"
        src = self.source + (f" ({self.family})" if self.family else "")
        return f"S = {fmt(self.S, 4)} ({self.kind}; {where}; from {src})"

    def __str__(self) -> str:
        return f"WorstCase: {self.describe()} at {fmt_config(self.configuration)}"

    __repr__ = __str__


@dataclasses.dataclass
class CheckResult:
    """The outcome of one search of S(q) > 0 on a region at one k.

    Attributes
    ----------
    holds : bool
        True when no violation was found (S < 0 beyond round-off away from critical points, at
        any evaluated configuration).  Evidence, not proof: read it with ``evidence``.
    evidence : {"sampling", "optimised"}
        What the search did: sampling and start families only, or also IPOPT local searches.
    worst_value : float
        The smallest S found over every evaluated configuration.
    worst_configuration : ndarray, shape (N, n)
    worst : WorstCase
        The case attaining ``worst_value``.
    tightest : WorstCase or None
        The case off the formation set with the smallest margin S / ||grad gamma_d||^2: where
        the condition comes closest to failing relative to the distance from the formation
        (the number to read when no violation is found; the worst S then often sits on the
        formation set, where S = 0 trivially).
    n_samples, n_violating : int
        Samples evaluated; samples that violate.
    violating_fraction : float
    n_critical : int
        Samples with S < 0 beyond round-off but ||grad phi|| < grad_tol.
    sampled_min : float
    worst_cases : list of WorstCase
        Distinct optimised cases for S, lowest first.
    agents : list of dict
        Per agent: name, min_P, configuration, source, P_negative, S there and its kind.
    k, K : float
    region : Region
    scenario : str
    settings : dict
    seconds : float
    samples : dict or None
    n_undefined, n_probes, n_probe_violating, n_climbed : int
    n_local_searches : int
        IPOPT runs (0 for ``evidence = "sampling"``).
    """

    holds: bool
    worst_value: float
    worst_configuration: np.ndarray
    worst: WorstCase
    n_samples: int
    n_violating: int
    violating_fraction: float
    n_critical: int
    sampled_min: float
    worst_cases: list[WorstCase]
    agents: list[dict[str, Any]]
    k: float
    K: float
    region: Region
    scenario: str
    settings: dict[str, Any]
    seconds: float
    samples: dict[str, np.ndarray] | None = None
    n_undefined: int = 0
    n_probes: int = 0
    n_probe_violating: int = 0
    n_climbed: int = 0
    evidence: str = "optimised"
    n_local_searches: int = 0
    tightest: WorstCase | None = None

    @property
    def violated(self) -> bool:
        """A violation was found (a refutation: the configuration is in ``worst``)."""
        return not self.holds

    @property
    def verdict(self) -> str:
        """"violated" or "no violation found" (never "holds": the search is not a proof)."""
        return "violated" if not self.holds else "no violation found"

    def searched(self) -> str:
        """What was searched: "N samples, M start-family probes and L local searches"."""
        s = f"{self.n_samples} samples, {self.n_probes} start-family probes"
        return s + (f" and {self.n_local_searches} local searches (IPOPT)" if self.evidence == "optimised"
                    else " (sampling only, no local search)")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: verdict, evidence, worst_value, worst_configuration (N lists of n), k, region, ..."""
        t = self.tightest
        return jsonable({
            "scenario": self.scenario, "holds": self.holds, "violated": self.violated, "verdict": self.verdict,
            "evidence": self.evidence, "searched": self.searched(),
            "condition": "S(q) = sum_i <grad_i phi, grad_i phi_i> > 0",
            "worst_value": self.worst_value,
            "worst_configuration": np.asarray(self.worst_configuration).tolist(),
            "worst_kind": self.worst.kind, "worst_source": self.worst.source,
            "worst_grad_norm": self.worst.grad_norm, "worst_normalised": self.worst.normalised,
            "worst_on_formation": self.worst.on_formation, "worst_margin": self.worst.margin,
            "tightest_margin": None if t is None else t.margin,
            "tightest": None if t is None else t.to_dict(),
            "k": self.k, "K": self.K, "region": self.region.to_dict(),
            "n_samples": self.n_samples, "n_violating": self.n_violating,
            "violating_fraction": self.violating_fraction, "n_critical": self.n_critical,
            "n_undefined": self.n_undefined, "n_probes": self.n_probes,
            "n_probe_violating": self.n_probe_violating, "n_climbed": self.n_climbed,
            "n_local_searches": self.n_local_searches,
            "sampled_min": self.sampled_min,
            "worst_cases": [w.to_dict() for w in self.worst_cases],
            "agents": [{**a, "configuration": np.asarray(a["configuration"]).tolist()} for a in self.agents],
            "settings": self.settings, "seconds": self.seconds,
        })

    def summary(self) -> str:
        """Two or three lines a user reads first: the verdict, what it rests on, the number that matters."""
        head = f"{self.scenario}, k = {fmt(self.k)}: S > 0 {self.verdict.upper() if self.violated else self.verdict}"
        lines = [f"{head} ({self.evidence} evidence: {self.searched()})"]
        if self.violated:
            w = self.worst
            lines.append(f"counterexample: S = {fmt(w.S, 4)} < 0 (||grad phi|| = {fmt(w.grad_norm, 3)}, phi "
                         f"increases there) at {fmt_config(w.configuration)}")
        else:
            t = self.tightest
            if t is not None:
                lines.append(f"closest approach off the formation set: margin S/||grad gamma_d||^2 = "
                             f"{fmt(t.margin, 3)} (S = {fmt(t.S, 3)}, gamma_d = {fmt(t.gamma_d, 3)})")
            if self.worst.on_formation:
                lines.append("the smallest S found is on the formation set (S = 0 there trivially), not a margin")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()

    def __repr__(self) -> str:
        return (f"CheckResult({self.scenario!r}, k={fmt(self.k)}, verdict={self.verdict!r}, "
                f"evidence={self.evidence!r}, worst S={fmt(self.worst_value, 3)})")

    def plot(self, model=None, ax=None):
        """Draw the worst configuration (see :func:`navsym.plot.plot_configuration`); returns the Axes."""
        from .plot import plot_configuration

        if model is None:
            from .model import build_model
            from .scenario import load_scenario

            model = build_model(load_scenario(self.scenario), backend="interpreted")
        case = self.worst if self.violated or self.tightest is None else self.tightest
        what = "counterexample" if self.violated else "closest approach"
        title = f"{what} at k = {fmt(self.k)}: S = {fmt(case.S, 3)} ({case.kind})"
        return plot_configuration(model.with_k(self.k), case.configuration, ax=ax, title=title)


def jsonable(o: Any) -> Any:
    """Plain JSON values: arrays to lists, numpy scalars to Python, non-finite floats to None."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if math.isfinite(v) else None
    if isinstance(o, Region):
        return o.to_dict()
    if dataclasses.is_dataclass(o) and not isinstance(o, type) and hasattr(o, "to_dict"):
        return jsonable(o.to_dict())
    return o
