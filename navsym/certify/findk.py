"""The certified k of a scenario: a bracket [largest refuted k, smallest certified k].

:func:`find_k` walks a geometric grid of k upwards until a k is certified, then bisects
(geometrically) between the largest refuted and the smallest certified k until their ratio is at
most ``1 + rel_width``.  Each end is backed by its own evidence of proof strength: the refuted end
by a witness whose sign is proved, the certified end by a certificate.  :func:`certified_k` is the
budgeted form used by ``navsym kbound`` and ``navsym verify``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any

from ..errors import ParameterError
from ..executor import Executor, get_executor
from ..region import Region
from ..scenario import Scenario
from .engine import CertifyResult, certify

__all__ = ["CertifiedK", "find_k", "certified_k", "DEFAULT_K_GRID"]

#: The geometric grid tried first (ascending).
DEFAULT_K_GRID = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0, 1024.0, 4096.0, 16384.0)


@dataclasses.dataclass
class CertifiedK:
    """The outcome of :func:`find_k` / :func:`certified_k`.

    Attributes
    ----------
    k_refuted : float or None
        The largest k with a proved witness (S < 0 at a configuration of the region).
    k_certified : float or None
        The smallest k with a certificate (S > 0 proved on the region).
    witness : dict or None
        The witness at ``k_refuted`` (configuration, S_upper, k).
    certificate : str or None
        The certificate file of ``k_certified`` (when an output directory was given).
    undecided : dict or None
        The first k the budget did not decide: ``{"k", "fraction"}`` (share of the domain left).
    monotone : bool or None
        False when a k above a certified one was refuted (the answer is not monotone in k);
        None when nothing was tested above the smallest certified k.
    runs : list of dict
        Every k tried, in order: k, verdict, boxes, seconds, undecided_fraction.
    """

    k_refuted: float | None
    k_certified: float | None
    witness: dict[str, Any] | None
    certificate: str | None
    undecided: dict[str, Any] | None
    monotone: bool | None
    runs: list[dict[str, Any]]
    seconds: float
    region: Region
    rel_width: float
    statement: str = "S"

    @property
    def status(self) -> str:
        """``bracket`` (both ends), ``certified`` (no refuted k below), ``refuted`` (no certified k),
        or ``undecided`` (neither)."""
        if self.k_refuted is not None and self.k_certified is not None:
            return "bracket"
        if self.k_certified is not None:
            return "certified"
        if self.k_refuted is not None:
            return "refuted"
        return "undecided"

    @property
    def relative_width(self) -> float | None:
        if self.k_refuted is None or self.k_certified is None:
            return None
        return self.k_certified / self.k_refuted - 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        w = None
        if self.witness is not None:
            import numpy as np

            w = {"configuration": np.asarray(self.witness["configuration"]).tolist(),
                 "S_upper": self.witness["S_upper"], "k": self.witness["k"],
                 "arb": self.witness.get("arb")}
        return {"status": self.status, "k_refuted": self.k_refuted, "k_certified": self.k_certified,
                "relative_width": self.relative_width, "target_relative_width": self.rel_width,
                "witness": w, "certificate": self.certificate, "undecided": self.undecided,
                "monotone": self.monotone, "runs": self.runs, "seconds": round(self.seconds, 3),
                "region": self.region.to_dict(), "statement": self.statement,
                "kind": {"bracket": "proof and refutation", "certified": "proof", "refuted": "refutation",
                         "undecided": "undecided"}[self.status]}

    def summary(self) -> str:
        """One line: the certified k with what each end is (proof / refutation / undecided)."""
        parts = []
        if self.k_certified is not None:
            parts.append(f"S > 0 proved for k = {self.k_certified:.4g} (proof, certificate)")
        if self.k_refuted is not None:
            parts.append(f"refuted at k = {self.k_refuted:.4g} (witness, S < 0 proved)")
        if self.undecided is not None:
            held = self.undecided.get("held_by")
            parts.append(f"undecided at k = {self.undecided['k']:.4g} ({self.undecided['fraction']:.2g} of the "
                         "domain left" + (f"; {held}" if held else "") + ")")
        if not parts:
            parts.append("nothing decided")
        head = "certified k"
        if self.status == "bracket":
            head += f" in ({self.k_refuted:.4g}, {self.k_certified:.4g}]"
        if self.monotone is False:
            parts.append("NOT monotone in k")
        return f"{head}: " + "; ".join(parts) + f" [{self.seconds:.1f} s]"

    def runs_table(self) -> str:
        """Every k tried, in order, with its verdict (one line each)."""
        kinds = {"refuted": "refuted (witness)", "certified": "certified (proof)", "undecided": "undecided"}
        lines = []
        for r in self.runs:
            how = "witness search" if r.get("witness_only") else "branch and bound"
            extra = f", {r['undecided_fraction']:.3g} of the domain left" if r["verdict"] == "undecided" else ""
            held = f"; {r['held_by']}" if r.get("held_by") else ""
            lines.append(f"  k = {r['k']:.6g}: {kinds.get(r['verdict'], r['verdict'])} by {how}, {r['boxes']} boxes, "
                         f"{r['seconds']:.1f} s{extra}{held}")
        return "\n".join(lines)


def find_k(
    scenario: Scenario,
    region: Region,
    *,
    rel_width: float = 0.15,
    k_grid: tuple[float, ...] = DEFAULT_K_GRID,
    time_limit: float | None = None,
    max_boxes: int | None = None,
    statement: str = "S",
    executor: Executor | None = None,
    workers: int | None = 1,
    out: str | Path | None = None,
    progress: bool = False,
    clock: str = "wall",
    resume: str | Path | None = None,
) -> CertifiedK:
    """Bracket the threshold k on ``region``: largest refuted and smallest certified k.

    Refutations are cheap (a witness search proposes, the interval walk proves) and certificates
    near the threshold are not, so: (1) the grid is walked with witness searches only until a k
    without a witness; (2) the refuted end is raised by witness searches (geometric bisection
    towards that k) until the gap is within ``rel_width``; (3) one certification at the refuted
    end times (1 + rel_width) (a refutation by the branch and bound moves the refuted end; an
    undecided k is doubled, at most four times); (4) geometric bisection with full runs if the
    bracket is still wider than asked.  Every end is backed by its witness or certificate.

    Parameters
    ----------
    scenario : Scenario
    region : Region
        Only the clearances (``epsilon``, ``boundary_clearance``), as in :func:`~navsym.certify.certify`.
    rel_width : float
        Stop when k_certified / k_refuted - 1 <= rel_width.
    k_grid : tuple of float
        Ascending grid tried first.
    time_limit : float, optional
        Total budget in seconds (each certify call gets what is left).
    max_boxes : int, optional
        Box budget of each certify call.
    statement : {"S", "P"}
        S > 0, or every P_i > 0 (see :func:`~navsym.certify.certify`).
    executor : Executor, optional
        Where the batches run (default: ``get_executor(workers)``).
    workers : int, optional
        Local processes when no ``executor`` is given.
    progress : bool
        A status line on stderr.
    out : path, optional
        Directory for the certificate of the smallest certified k (``certificate.npz``).
    clock : {"wall", "cpu"}
        What ``time_limit`` counts (see :func:`~navsym.certify.certify`).
    resume : path, optional
        Checkpoint directory: each full run at a k keeps its state in ``resume/k=<k>`` (see
        :func:`~navsym.certify.certify`), so a repeated ``find_k`` continues where it stopped.

    Example
    -------
    >>> from navsym import load_scenario, Region
    >>> r = find_k(load_scenario("triangle_complete"), Region(epsilon=0.02, boundary_clearance=0.2),
    ...            time_limit=5)  # doctest: +SKIP
    """
    if not (isinstance(rel_width, (int, float)) and 0 < rel_width < 10):
        raise ParameterError(f"argument --rel-width: a number in (0, 10), got {rel_width!r}")
    grid = sorted(float(k) for k in k_grid)
    if not grid or grid[0] <= 0:
        raise ParameterError("k grid: positive values needed")
    now = time.monotonic if clock == "wall" else time.process_time
    t0 = now()
    own = executor is None
    ex = get_executor(workers) if own else executor
    runs: list[dict[str, Any]] = []
    best_ref: CertifyResult | None = None
    best_cert: CertifyResult | None = None
    cert_path: str | None = None
    undecided: dict[str, Any] | None = None
    monotone: bool | None = None

    def left() -> float | None:
        return None if time_limit is None else max(time_limit - (now() - t0), 1e-3)

    def run(k: float, share: float = 1.0, witness_only: bool = False) -> CertifyResult:
        target = None
        if out is not None:
            target = Path(out) / f"certificate_k{len(runs)}.npz"
        budget = left()
        if budget is not None:
            budget = max(budget * share, 1e-3)
        try:
            r = certify(scenario, region, k=k, statement=statement, time_limit=budget, max_boxes=max_boxes,
                        executor=ex, out=target, progress=progress, clock=clock, witness_search="optimise",
                        witness_only=witness_only,
                        resume=None if resume is None or witness_only else Path(resume) / f"k={k!r}")
        except KeyboardInterrupt:  # between the certifier's own handlers: this k is undecided
            r = CertifyResult("undecided", statement=statement, k_lo=k, k_hi=k, region=region, scenario=scenario,
                              coordinates="absolute", boxes=0, seconds=0.0, undecided_fraction=1.0,
                              interrupted=True, reason="interrupted")
        if r.interrupted:  # Ctrl-C / SIGTERM: no further k is tried
            stopped.append(k)
        runs.append({"k": k, "verdict": r.verdict, "boxes": r.boxes, "seconds": round(r.seconds, 3),
                     "undecided_fraction": r.undecided_fraction, "witness_only": witness_only,
                     "held_by": None if not r.held_by else r.held_by["summary"]})
        return r

    stopped: list[float] = []

    def out_of_time() -> bool:
        return bool(stopped) or (time_limit is not None and now() - t0 >= time_limit)

    def wide() -> bool:
        return best_cert.k_lo / best_ref.k_lo - 1.0 > rel_width

    # Refutations are cheap (a witness search, seconds) and certificates near the threshold are
    # not (the branch and bound's cost grows as S's margin shrinks): climb with witness searches
    # first, then certify once, at the largest refuted k times (1 + rel_width).
    no_witness: float | None = None  # the smallest k tried where the witness search found nothing
    try:
        for k in grid:  # 1. the grid, witness search only
            if out_of_time():
                break
            r = run(k, 0.25, witness_only=True)
            if r.verdict == "refuted":
                best_ref = r
                continue
            if r.verdict == "certified":
                best_cert = r
            else:
                no_witness = k
            break
        # 2. raise the refuted end by witness searches between it and the first k without a witness
        while (best_cert is None and best_ref is not None and no_witness is not None
               and no_witness / best_ref.k_lo - 1.0 > rel_width and not out_of_time()):
            k = math.sqrt(best_ref.k_lo * no_witness)
            r = run(k, 0.25, witness_only=True)
            if r.verdict == "refuted":
                best_ref = r
            elif r.verdict == "certified":
                best_cert = r
            else:
                no_witness = k
        # 3. certify: at the refuted end times (1 + rel_width), else at the first k without a witness;
        # a refutation by the branch and bound moves the refuted end, an undecided k is doubled
        if best_cert is None and no_witness is not None:
            k = no_witness if best_ref is None else best_ref.k_lo * (1.0 + rel_width) * (1.0 - 1e-12)
            doublings = 0
            while not out_of_time() and doublings <= 4:
                r = run(k, 1.0 if best_ref is None else 0.6)
                if r.verdict == "certified":
                    best_cert = r
                    break
                if r.verdict == "refuted":
                    best_ref = r
                    k = best_ref.k_lo * (1.0 + rel_width) * (1.0 - 1e-12)
                    continue
                if undecided is None:
                    undecided = {"k": k, "fraction": r.undecided_fraction, "reason": r.reason,
                                 "held_by": runs[-1]["held_by"]}
                k *= 2.0
                doublings += 1
        # 4. bisection with full runs where the bracket is still wider than asked
        while best_ref is not None and best_cert is not None and wide() and not out_of_time():
            k = math.sqrt(best_ref.k_lo * best_cert.k_lo)
            r = run(k)
            if r.verdict == "refuted":
                best_ref = r
            elif r.verdict == "certified":
                best_cert = r
            else:
                undecided = {"k": k, "fraction": r.undecided_fraction, "reason": r.reason,
                             "held_by": runs[-1]["held_by"]}
                break
        if best_cert is not None and best_ref is not None and undecided is not None \
                and undecided["k"] < best_cert.k_lo:
            undecided = None  # superseded: a larger k was certified after it
        if best_cert is None and undecided is None:
            if no_witness is not None:
                undecided = {"k": no_witness, "fraction": 1.0,
                             "reason": "no witness found there and no certificate within the budget"}
            else:  # every k tried was refuted: the next one was not decided
                above = [k for k in grid if best_ref is None or k > best_ref.k_lo]
                undecided = {"k": above[0] if above else 2.0 * best_ref.k_lo, "fraction": 1.0,
                             "reason": "not tried within the budget" if above else "above the k grid"}
    finally:
        if own:
            ex.close()
    if best_cert is not None and best_cert.certificate is not None:
        final = Path(out) / "certificate.npz"
        Path(best_cert.certificate).replace(final)
        cert_path = str(final)
        for p in Path(out).glob("certificate_k*.npz"):  # certificates of larger k are superseded
            p.unlink()
    if best_ref is not None and best_cert is not None and best_ref.k_lo > best_cert.k_lo:
        monotone = False
    return CertifiedK(
        k_refuted=None if best_ref is None else best_ref.k_lo,
        k_certified=None if best_cert is None else best_cert.k_lo,
        witness=None if best_ref is None else best_ref.witness,
        certificate=cert_path, undecided=undecided, monotone=monotone, runs=runs,
        seconds=now() - t0, region=region, rel_width=rel_width, statement=statement)


def certified_k(model: Any, region: Region, time_limit: float = 20.0, executor: Executor | None = None,
                rel_width: float = 0.15, out: str | Path | None = None) -> CertifiedK:
    """The certified k of a model's scenario within ``time_limit`` seconds (for kbound / verify).

    Parameters
    ----------
    model : NavModel or Scenario
    region : Region
        Only the clearances are used: ``epsilon`` and ``boundary_clearance`` (other options of the
        region, such as delta, are dropped, and the returned ``region`` says so by its value).
    time_limit : float
        Total budget; what is not decided in it is reported as undecided with the fraction left.
    executor : Executor, optional
        Default: this process.
    rel_width : float
        Target relative width of the bracket, as in :func:`find_k`.
    out : path, optional
        Directory for the certificate of the smallest certified k, as in :func:`find_k`.

    Returns
    -------
    CertifiedK
        ``.summary()`` is one line for reports; ``.to_dict()`` for JSON.

    Example
    -------
    >>> from navsym import load_scenario, Region
    >>> ck = certified_k(load_scenario("triangle_complete"), Region(epsilon=0.02, boundary_clearance=0.2),
    ...                  time_limit=10)  # doctest: +SKIP
    >>> ck.summary()  # doctest: +SKIP
    """
    sc = model if isinstance(model, Scenario) else model.scenario
    reg = Region(epsilon=region.epsilon, boundary_clearance=region.boundary_clearance)
    return find_k(sc, reg, rel_width=rel_width, time_limit=time_limit, executor=executor, workers=1, out=out)
