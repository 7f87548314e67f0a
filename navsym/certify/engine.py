"""Branch and bound over boxes: :func:`certify` decides S > 0 (or every P_i > 0) on a region.

The domain box (docs/certificate.md) is bisected; every box is closed by a rule of
:mod:`navsym.certify.problem` or split at its midpoint.  Boxes go to the workers of a
:mod:`navsym.executor` in batches and the results are folded in task order, so the verdict and
the witness are the same on every executor (serial, local processes, Dask): the boxes processed
depend only on the results, never on which worker finished first.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..executor import Executor, get_executor
from ..region import Region
from ..scenario import Scenario
from .problem import (
    RULES,
    Spec,
    check_region,
    choose_coordinates,
    classify_batch,
    domain_of,
    gamma_min_of,
)

__all__ = ["CertifyResult", "certify", "CERTIFICATE_FORMAT"]

CERTIFICATE_FORMAT = "navsym.certificate/1"
_LAST_PENDING: list = []  # the undecided boxes of the last undecided run (for diagnostics)
#: Boxes per worker task (one vectorised interval evaluation).
BATCH = 4096
#: Boxes narrower than this (relative to the domain, every coordinate) are not split further.
MIN_WIDTH = 2.0**-36
#: Boxes taken from the stack per round (split into BATCH-sized tasks).
CHUNK = 4 * BATCH
#: Default chain subdivision per coordinate choice (measured, docs in certify()).
SUBDIVIDE = {"relative": 4, "absolute": 4}


@dataclasses.dataclass
class CertifyResult:
    """The outcome of :func:`certify`.

    Attributes
    ----------
    verdict : {"certified", "refuted", "undecided"}
        certified is a proof (every leaf closed by a rigorous rule, see ``certificate``);
        refuted comes with a witness whose sign is proved (interval upper end < 0);
        undecided means the budget ran out (``undecided_fraction`` of the domain left).
    statement : {"S", "P"}
    k_lo, k_hi : float, float or None
        The k covered: [k_lo, k_hi] (k_hi None = +inf).
    witness : dict or None
        ``configuration`` (N lists of n), ``S_upper`` (proved upper end), ``k``.
    certificate : str or None
        Path of the certificate file (certified and ``out`` given).
    """

    verdict: str
    statement: str
    k_lo: float
    k_hi: float | None
    region: Region
    scenario: Scenario
    coordinates: str
    boxes: int
    seconds: float
    leaves: int = 0
    rule_counts: dict[str, int] = dataclasses.field(default_factory=dict)
    witness: dict[str, Any] | None = None
    certificate: str | None = None
    undecided_fraction: float = 0.0
    undecided_boxes: int = 0
    best_lower: float | None = None
    best_upper: float | None = None
    interrupted: bool = False
    reason: str = ""
    executor: str = "this process"
    gamma_min: float = 0.0
    interior: dict[str, Any] | None = None
    held_by: dict[str, Any] | None = None

    @property
    def k(self) -> float:
        return self.k_lo

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (the issue's --json fields and more)."""
        return {
            "verdict": self.verdict,
            "statement": self.statement,
            "k": self.k_lo if self.k_hi == self.k_lo else {"lo": self.k_lo, "hi": self.k_hi},
            "region": self.region.to_dict(),
            "coordinates": self.coordinates,
            "boxes": self.boxes,
            "leaves": self.leaves,
            "rule_counts": dict(self.rule_counts),
            "seconds": round(self.seconds, 3),
            "witness": None if self.witness is None else {
                "configuration": np.asarray(self.witness["configuration"]).tolist(),
                "S_upper": self.witness["S_upper"], "k": self.witness["k"],
                "arb": self.witness.get("arb")},
            "certificate": self.certificate,
            "undecided_fraction": self.undecided_fraction,
            "undecided_boxes": self.undecided_boxes,
            "best_lower": _finite(self.best_lower),
            "best_upper": _finite(self.best_upper),
            "interrupted": self.interrupted,
            "reason": self.reason,
            "executor": self.executor,
            "gamma_min": self.gamma_min,
            "interior": self.interior,
            "held_by": self.held_by,
            "kind": {"certified": "proof", "refuted": "refutation", "undecided": "undecided"}[self.verdict],
        }

    def summary(self) -> str:
        """One line: what was decided and what kind of result it is."""
        what = "S > 0" if self.statement == "S" else "every P_i > 0"
        ks = f"k = {self.k_lo:g}" if self.k_hi == self.k_lo else (
            f"every k >= {self.k_lo:g}" if self.k_hi is None else f"k in [{self.k_lo:g}, {self.k_hi:g}]")
        if self.verdict == "certified":
            return (f"certified (proof): {what} on the region for {ks}; {self.leaves} leaf boxes, "
                    f"{self.boxes} boxes, {self.seconds:.1f} s")
        if self.verdict == "refuted":
            return (f"refuted (witness): {what} fails for {ks}: S upper end {self.witness['S_upper']:.4g} < 0 "
                    f"at k = {self.witness['k']:.6g}; {self.boxes} boxes, {self.seconds:.1f} s")
        held = "" if not self.held_by else f"; {self.held_by['summary']}"
        return (f"undecided for {ks}: {self.undecided_fraction:.3g} of the domain volume left "
                f"({self.undecided_boxes} boxes) after {self.boxes} boxes, {self.seconds:.1f} s ({self.reason}){held}")


def _arb_witness_check(scenario: Scenario, region: Region, w: dict[str, Any], statement: str) -> dict[str, Any] | None:
    """The second evaluator's verdict on a witness: :func:`navsym.certify.arb.verify_witness`
    (python-flint arb on the definitions), ``{"ok", "S_upper", "in_region", "message"}``; None
    when python-flint is not installed.  A refutation is reported only with the interval walk's
    proof; this records whether arb agrees (it should: a disagreement is a bug in one of them)."""
    try:
        from . import arb
    except ImportError:
        return None
    chk = arb.verify_witness(scenario, region.to_dict(), np.asarray(w["configuration"]), float(w["k"]),
                             statement)
    return {"ok": bool(chk.ok), "S_upper": float(chk.S_upper), "in_region": bool(chk.in_region),
            "message": chk.message}


def _finite(x):
    return None if x is None or not np.isfinite(x) else float(x)


class _Progress:
    """One status line on stderr, at most every ``every`` seconds."""

    def __init__(self, enabled: bool, label: str, every: float | None = None):
        self.enabled, self.label = enabled, label
        self.tty = sys.stderr.isatty()
        # a terminal gets one line rewritten every second; a log file a new line every 10 s
        self.every = every if every is not None else (1.0 if self.tty else 10.0)
        self.last = time.monotonic()

    def __call__(self, boxes, rate, decided, queue, lower, upper, final=False):
        now = time.monotonic()
        if not self.enabled or (not final and now - self.last < self.every):
            return
        self.last = now
        lo = "-" if not np.isfinite(lower) else f"{lower:.3g}"
        up = "-" if not np.isfinite(upper) else f"{upper:.3g}"
        cr = "\r" if self.tty else ""
        sys.stderr.write(f"{cr}{self.label}: {boxes} boxes, {rate:,.0f} boxes/s, decided {100 * decided:.2f}% "
                         f"of the volume, queue {queue}, bounds on undecided boxes: lower {lo}, "
                         f"smallest point value {up}   ")
        if final or not self.tty:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _check_k(k_lo, k_hi):
    for v in (k_lo, k_hi):
        if v is None:
            continue
        number = isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool)
        if not number or not np.isfinite(v) or v <= 0:
            raise ParameterError(f"argument --k: k must be a finite number > 0, got {v!r}")
    if k_hi is not None and k_hi < k_lo:
        raise ParameterError(f"argument --k: empty k range [{k_lo}, {k_hi}]")


def certify(
    scenario: Scenario,
    region: Region,
    k: float | None = None,
    *,
    k_all_above: float | None = None,
    statement: str = "S",
    time_limit: float | None = None,
    max_boxes: int | None = None,
    executor: Executor | None = None,
    workers: int | None = 1,
    out: str | Path | None = None,
    progress: bool | Callable = False,
    mean_value: bool = False,
    monotone: bool = True,
    coordinates: str | None = None,
    witness_samples: int = 4096,
    seed: int = 0,
    clock: str = "wall",
    formation_rule: bool = True,
    witness_search: str = "sample",
    witness_only: bool = False,
    resume: str | Path | None = None,
    checkpoint_every: float = 30.0,
    interior_rule: bool = True,
    subdivide: int | None = None,
) -> CertifyResult:
    """Decide S(q) > 0 (``statement="S"``) or every P_i(q) > 0 (``"P"``) on ``region``.

    Parameters
    ----------
    scenario : Scenario
    region : Region
        Only the clearances (``epsilon``, ``boundary_clearance``) are supported.
    k : float, optional
        One k (default: the scenario's).  Exclusive with ``k_all_above``.
    k_all_above : float, optional
        Certify every k >= this at once (t = 1/k in [0, 1/k_all_above] is a coordinate).
    statement : {"S", "P"}
        What is decided: S > 0, or every P_i > 0.
    time_limit, max_boxes : optional
        Budget; when exhausted the verdict is ``undecided``.
    executor : Executor, optional
        Where the batches run (default: ``get_executor(workers)``).
    workers : int, optional
        Local processes when no ``executor`` is given (1: this process).
    out : path, optional
        Write ``certificate.npz`` here when certified (a directory, or a file path ending .npz).
    progress : bool
        A status line on stderr.
    mean_value : bool
        Intersect the natural extension with the mean-value form (and split by gradient-width).
        Off by default: with the clamp and the log-derivative form it costs more CPU than it saves
        boxes (triangle_complete, k = 100: certified in 43 CPU s without it, 0.02 % of the domain
        left after 60 CPU s with it; benchmarks/bench_certify.py).
    monotone : bool
        Monotone enclosures of univariate chains of the graph (the proximity terms and their
        derivatives in the squared distance), intersected with the natural ones.
    coordinates : {"relative", "absolute"}, optional
        Default: relative whenever allowed (no obstacles, boundary clearance >= d).
    witness_samples : int
        Before the search, this many configurations of the region (half uniform, half
        clustered, seeded) are evaluated with the model's S and the most negative ones are
        tried as witnesses (each sign proved by the interval walk).  0 skips this.
    seed : int
        Seed of that sampling.
    clock : {"wall", "cpu"}
        What ``time_limit`` counts: wall-clock seconds, or CPU seconds of this process (for
        single-process benchmarks on a shared machine).
    formation_rule : bool
        Use rule 3 (formation, docs/certificate.md) where it applies (statement "S", exactly
        consistent offsets); off, every box away from contact is closed by rules 0 and 2.
    witness_search : {"sample", "optimise"}
        "optimise": when sampling finds no witness, also run navsym's worst-case search
        (:class:`navsym.search.ConditionChecker`: start families and IPOPT, about a second for
        three agents) and try its violations as witnesses (each sign proved by the interval
        walk).  Worth it near the threshold k, where the branch and bound finds a witness late;
        ``find_k`` uses it.  The search only proposes: a witness is always proved.
    witness_only : bool
        Stop after the witness search: ``refuted`` or ``undecided`` (no branch and bound; the
        whole domain is left).  ``find_k`` climbs the refuted end this way.
    resume : path, optional
        A checkpoint directory (navsym.certify.resume): the pending boxes and the tree are saved
        there atomically while the run goes on and on an undecided stop; a later call with the same
        problem and directory continues where it stopped (the same boxes in the same order).
    checkpoint_every : float
        Seconds between checkpoints (with ``resume``).
    interior_rule : bool
        In absolute coordinates, close boxes on which every agent is >= d from the wall and the
        obstacles by an embedded relative certificate of the obstacle-free problem (rule 4,
        docs/certificate.md).
    subdivide : int, optional
        Sub-intervals of the univariate chains whose derivative has no sign (default per
        coordinates; the arb re-check must follow it, see docs/certificate.md).

    Returns
    -------
    CertifyResult

    Example
    -------
    >>> from navsym import load_scenario, Region
    >>> r = certify(load_scenario("triangle"), Region(epsilon=0.02, boundary_clearance=0.2), k=2)
    >>> r.verdict
    'refuted'
    """
    if clock not in ("wall", "cpu"):
        raise ParameterError(f"clock must be 'wall' or 'cpu', got {clock!r}")
    now = time.monotonic if clock == "wall" else time.process_time
    t0 = now()
    if statement not in ("S", "P"):
        raise ParameterError(f"statement must be 'S' or 'P', got {statement!r}")
    if k is not None and k_all_above is not None:
        raise ParameterError("arguments --k and --all-k-above: give one, not both")
    check_region(region, scenario)
    if k_all_above is not None:
        k_lo, k_hi, tcoord = float(k_all_above), None, True
    else:
        k_lo = float(scenario.k if k is None else k)
        k_hi, tcoord = k_lo, False
    _check_k(k_lo, k_hi)
    if time_limit is not None and not (time_limit > 0):
        raise ParameterError(f"argument --time-limit: must be > 0, got {time_limit!r}")
    if max_boxes is not None and (isinstance(max_boxes, bool) or int(max_boxes) != max_boxes or max_boxes < 1):
        raise ParameterError(f"argument --max-boxes: a positive integer, got {max_boxes!r}")
    allowed = choose_coordinates(scenario, region)
    if coordinates is None:
        coordinates = allowed
    elif coordinates not in ("relative", "absolute") or (coordinates == "relative" and allowed != "relative"):
        raise ParameterError(f"coordinates {coordinates!r} not allowed here (relative needs no obstacles and "
                             "boundary clearance >= d)")
    if subdivide is None:
        subdivide = SUBDIVIDE[coordinates]
    if isinstance(subdivide, bool) or not isinstance(subdivide, (int, np.integer)) or not 1 <= subdivide <= 256:
        raise ParameterError(f"subdivide must be an integer in 1..256, got {subdivide!r}")
    spec = Spec(json.dumps(scenario.to_dict(), sort_keys=True), json.dumps(region.to_dict(), sort_keys=True),
                statement, coordinates, tcoord, mean_value, monotone, formation_rule=formation_rule,
                subdivide=int(subdivide))
    dom_lo, dom_hi = domain_of(scenario, region, coordinates, k_lo, k_hi, tcoord)
    dom_w = dom_hi - dom_lo
    gamma_min = gamma_min_of(scenario)
    if witness_search not in ("sample", "optimise"):
        raise ParameterError(f"witness_search must be 'sample' or 'optimise', got {witness_search!r}")
    ckpt = saved = None
    if resume is not None and not witness_only:
        from .resume import Checkpoint

        ckpt = Checkpoint(resume, {"spec": list(spec.key), "k_lo": k_lo, "k_hi": k_hi,
                                   "domain": [dom_lo.tolist(), dom_hi.tolist()],
                                   "witness_samples": witness_samples, "seed": seed,
                                   "witness_search": witness_search}, every=checkpoint_every)
    # a checkpoint is only written after this search found nothing
    if witness_samples and (ckpt is None or not ckpt.path.exists()):
        try:
            w = search_witness(spec, k_lo, witness_samples, seed, optimise=witness_search == "optimise")
        except KeyboardInterrupt:  # Ctrl-C / SIGTERM in the witness search: undecided, nothing proved
            return CertifyResult("undecided", statement=statement, k_lo=k_lo, k_hi=k_hi, region=region,
                                 scenario=scenario, coordinates=coordinates, boxes=0, seconds=now() - t0,
                                 gamma_min=gamma_min, undecided_fraction=1.0, undecided_boxes=1,
                                 interrupted=True, reason="interrupted", executor="this process")
        if w is not None:
            w["arb"] = _arb_witness_check(scenario, region, w, statement)
            return CertifyResult("refuted", statement=statement, k_lo=k_lo, k_hi=k_hi, region=region,
                                 scenario=scenario, coordinates=coordinates, boxes=0,
                                 seconds=now() - t0, witness=w, gamma_min=gamma_min,
                                 best_upper=w["S_upper"], reason="witness found by sampling, sign proved",
                                 executor="this process")
    interior = None
    interior_arrays = None
    if witness_only:
        return CertifyResult("undecided", statement=statement, k_lo=k_lo, k_hi=k_hi, region=region,
                             scenario=scenario, coordinates=coordinates, boxes=0, seconds=now() - t0,
                             gamma_min=gamma_min, undecided_fraction=1.0, undecided_boxes=1,
                             reason="witness search only: no witness found", executor="this process")
    own = executor is None
    ex = get_executor(workers) if own else executor
    from . import interior as _interior

    if interior_rule and _interior.applies(scenario, region, statement, coordinates):
        sub_budget = None if time_limit is None else time_limit / 5.0
        interior_arrays, interior = _interior.interior_certificate(
            scenario, region, None if tcoord else k_lo, k_lo if tcoord else None, time_limit=sub_budget,
            max_boxes=max_boxes, executor=ex, progress=False, witness_samples=witness_samples, seed=seed,
            clock=clock, formation_rule=formation_rule,
            resume=None if resume is None else Path(resume) / "interior")
        if interior_arrays is not None:
            spec = dataclasses.replace(spec, interior=True)
        if interior.get("interrupted"):  # Ctrl-C / SIGTERM inside the embedded proof: stop here, undecided
            if own:
                ex.close()
            return CertifyResult("undecided", statement=statement, k_lo=k_lo, k_hi=k_hi, region=region,
                                 scenario=scenario, coordinates=coordinates, boxes=int(interior.get("boxes", 0)),
                                 seconds=now() - t0, gamma_min=gamma_min, undecided_fraction=1.0,
                                 undecided_boxes=1, interrupted=True, reason="interrupted",
                                 executor=ex.describe(), interior=interior)
    if ckpt is not None:  # the problem as it is run (with or without rule 4)
        ckpt.problem["spec"] = json.loads(json.dumps(list(spec.key)))
        saved = ckpt.load()
    show = progress if callable(progress) else _Progress(bool(progress), f"certify {scenario.name} k={k_lo:g}"
                                                         + ("+" if tcoord else ""))
    # the tree: per node its split coordinate (-1 leaf) and first child; per leaf its rule data
    split_of: list[np.ndarray] = []
    node_of: list[np.ndarray] = []
    child_of: list[np.ndarray] = []
    leaf_ids: list[np.ndarray] = []
    leaf_rule: list[np.ndarray] = []
    leaf_bound: list[np.ndarray] = []
    leaf_info: list[np.ndarray] = []
    rule_counts = {name: 0 for name in RULES.values()}
    # pending boxes: a stack of blocks (lo, hi, ids, parent lower bound)
    stack = [(dom_lo[None].copy(), dom_hi[None].copy(), np.zeros(1, np.int64), np.full(1, -np.inf))]
    stuck: list[tuple] = []
    current = None
    next_id = 1
    boxes = 0
    decided = 0.0
    best_upper = np.inf
    witness = None
    reason = ""
    interrupted = False
    chunk = CHUNK  # independent of the executor: the same boxes in the same order everywhere
    prior_seconds = 0.0
    sessions = 1
    if saved is not None:
        stack, stuck = saved["stack"], saved["stuck"]
        node_of, split_of, child_of = saved["node_of"], saved["split_of"], saved["child_of"]
        leaf_ids, leaf_rule, leaf_bound, leaf_info = (saved["leaf_ids"], saved["leaf_rule"], saved["leaf_bound"],
                                                      saved["leaf_info"])
        next_id, boxes, decided = saved["next_id"], saved["boxes"], saved["decided"]
        best_upper, prior_seconds, sessions = saved["best_upper"], saved["seconds"], saved["sessions"] + 1
        rule_counts.update(saved["rule_counts"])
    boxes0 = boxes  # the budget counts this session's boxes

    def state() -> dict:
        return {"dim": len(dom_lo), "stack": stack, "stuck": stuck, "node_of": node_of, "split_of": split_of,
                "child_of": child_of, "leaf_ids": leaf_ids, "leaf_rule": leaf_rule, "leaf_bound": leaf_bound,
                "leaf_info": leaf_info, "next_id": next_id, "boxes": boxes, "decided": decided,
                "best_upper": best_upper, "rule_counts": rule_counts, "seconds": prior_seconds + now() - t0,
                "sessions": sessions}

    try:
        while stack:
            if time_limit is not None and now() - t0 > time_limit:
                reason = f"time limit {time_limit:g} s"
                break
            if max_boxes is not None and boxes - boxes0 >= max_boxes:
                reason = f"box limit {max_boxes}"
                break
            lo, hi, ids, plb = current = stack.pop()
            if len(lo) > chunk:
                stack.append((lo[:-chunk], hi[:-chunk], ids[:-chunk], plb[:-chunk]))
                lo, hi, ids, plb = lo[-chunk:], hi[-chunk:], ids[-chunk:], plb[-chunk:]
            if max_boxes is not None and boxes - boxes0 + len(lo) > max_boxes:
                take = max(1, max_boxes - (boxes - boxes0))
                stack.append((lo[:-take], hi[:-take], ids[:-take], plb[:-take]))
                lo, hi, ids, plb = lo[-take:], hi[-take:], ids[-take:], plb[-take:]
            current = (lo, hi, ids, plb)
            # undo record: an interruption while this round is folded in restores the state before it
            undo = (len(stack), len(stuck), len(node_of), next_id, boxes, decided, dict(rule_counts), best_upper)
            tasks = [(spec, lo[s:s + BATCH], hi[s:s + BATCH], k_lo, k_hi, dom_w)
                     for s in range(0, len(lo), BATCH)]
            results = list(ex.imap(classify_batch, tasks))
            rule = np.concatenate([r["rule"] for r in results])
            bound = np.concatenate([r["bound"] for r in results])
            info = np.concatenate([r["info"] for r in results])
            split = np.concatenate([r["split"] for r in results])
            flo = np.concatenate([r["flo"] for r in results])
            best_upper = min([best_upper] + [r["point_min"] for r in results])
            boxes += len(lo)
            for s, r in zip(range(0, len(lo), BATCH), results):
                if r["witness"] is not None:
                    witness = dict(r["witness"])
                    witness["box"] += s
                    break
            if witness is not None:
                break
            leaf = rule >= 0
            vol = np.prod((hi - lo) / dom_w, axis=1)
            decided += float(vol[leaf].sum())
            for code, name in RULES.items():
                rule_counts[name] += int(np.count_nonzero(rule == code))
            node_of.append(ids)
            split_of.append(np.where(leaf, -1, split).astype(np.int16))
            leaf_ids.append(ids[leaf])
            leaf_rule.append(rule[leaf])
            leaf_bound.append(bound[leaf])
            leaf_info.append(info[leaf])
            sp = np.flatnonzero(~leaf)
            # boxes too small to split further (a zero of S, e.g. a critical point) stay undecided
            tiny = ((hi[sp] - lo[sp]) / dom_w).max(axis=1) < MIN_WIDTH
            if tiny.any():
                stuck.append((lo[sp[tiny]], hi[sp[tiny]], ids[sp[tiny]], np.maximum(flo[sp[tiny]], plb[sp[tiny]])))
                sp = sp[~tiny]
            m = len(sp)
            first = next_id + 2 * np.arange(m, dtype=np.int64)
            ch = np.full(len(ids), -1, np.int64)
            ch[sp] = first
            child_of.append(ch)
            next_id += 2 * m
            if m:
                j = split[sp].astype(np.intp)
                l, h = lo[sp], hi[sp]
                r_ = np.arange(m)
                mid = 0.5 * (l[r_, j] + h[r_, j])
                l2, h1 = l.copy(), h.copy()
                h1[r_, j] = mid
                l2[r_, j] = mid
                f = np.maximum(flo[sp], plb[sp])
                # second children below the first ones: the first child is processed first
                stack.append((np.concatenate([l2, l]), np.concatenate([h, h1]),
                              np.concatenate([first + 1, first]), np.concatenate([f, f])))
            current = None
            el = now() - t0
            queue = sum(len(b[0]) for b in stack)
            lower = min((float(b[3].min()) for b in stack if len(b[3])), default=np.inf)
            show(boxes, boxes / max(el, 1e-9), decided, queue, lower, best_upper)
            if ckpt is not None and ckpt.due():
                ckpt.save(state())
    except KeyboardInterrupt:
        interrupted = True
        reason = "interrupted"
        if current is not None:  # the boxes in flight are still undecided
            n_st, n_stuck, n_tree, next_id, boxes, decided, rule_counts, best_upper = undo
            del stack[n_st:], stuck[n_stuck:]
            for lst in (node_of, split_of, child_of, leaf_ids, leaf_rule, leaf_bound, leaf_info):
                del lst[n_tree:]
            stack.append(current)
    finally:
        if own:
            ex.close()
    seconds = now() - t0
    queue = sum(len(b[0]) for b in stack)
    lower = min((float(b[3].min()) for b in stack if len(b[3])), default=np.inf)
    show(boxes, boxes / max(seconds, 1e-9), decided, queue, lower, best_upper, final=True)
    if ckpt is not None:
        if witness is None and stack and (interrupted or reason):
            ckpt.save(state())
        elif witness is not None or not stack:
            ckpt.finish("refuted" if witness is not None else ("certified" if not stuck else "undecided"))
    seconds += prior_seconds
    common = dict(statement=statement, k_lo=k_lo, k_hi=k_hi, region=region, scenario=scenario,
                  coordinates=coordinates, boxes=boxes, rule_counts=rule_counts,
                  executor=ex.describe(), gamma_min=gamma_min, best_upper=best_upper, interior=interior)
    if witness is not None:
        w = {"configuration": witness["configuration"], "S_upper": witness["upper"], "k": witness["k"]}
        w["arb"] = _arb_witness_check(scenario, region, w, statement)
        return CertifyResult("refuted", seconds=seconds, best_lower=None, witness=w, **common)
    if stuck and not stack and not reason:
        reason = f"{sum(len(b[0]) for b in stuck)} boxes narrower than {MIN_WIDTH:g} of the domain not decided"
    stack = stack + stuck
    queue = sum(len(b[0]) for b in stack)
    lower = min((float(b[3].min()) for b in stack if len(b[3])), default=np.inf)
    if stack and (interrupted or reason):
        vol = sum(float(np.prod((b[1] - b[0]) / dom_w, axis=1).sum()) for b in stack)
        global _LAST_PENDING
        _LAST_PENDING = stack
        held = None
        try:  # which constraints hold the pending boxes (a sampled diagnosis, evidence only)
            from .diagnose import describe_pending, pending_report

            rep = pending_report(scenario, region, coordinates, stack, dom_lo, dom_hi, k_lo, samples=4,
                                 max_boxes=1000, seed=seed)
            held = {"summary": describe_pending(rep), "categories": rep.get("categories"), "top": rep.get("top")}
        except (ArithmeticError, RuntimeError, ValueError):
            held = None
        return CertifyResult("undecided", seconds=seconds, undecided_fraction=vol, undecided_boxes=queue,
                             best_lower=lower, interrupted=interrupted, reason=reason, held_by=held, **common)
    # certified: serialise the tree in preorder
    nodes = np.concatenate(node_of)
    n_nodes = next_id
    split_arr = np.full(n_nodes, -2, np.int16)
    split_arr[nodes] = np.concatenate(split_of)
    child_arr = np.full(n_nodes, -1, np.int64)
    child_arr[nodes] = np.concatenate(child_of)
    lid = np.concatenate(leaf_ids)
    rule_arr = np.zeros(n_nodes, np.int8)
    bound_arr = np.full(n_nodes, np.nan)
    info_arr = np.zeros((n_nodes, 3), np.int32)
    rule_arr[lid] = np.concatenate(leaf_rule)
    bound_arr[lid] = np.concatenate(leaf_bound)
    info_arr[lid] = np.concatenate(leaf_info)
    order = _preorder(split_arr, child_arr)
    pre_split = split_arr[order]
    assert (pre_split >= -1).all()
    leaves = order[pre_split == -1]
    res = CertifyResult("certified", seconds=seconds, leaves=int(len(leaves)), best_lower=None, **common)
    if out is not None:
        path = Path(out)
        if path.suffix != ".npz":
            path = path / "certificate.npz"
        header = {
            "format": CERTIFICATE_FORMAT, "statement": statement,
            "scenario": scenario.to_dict(), "scenario_hash": scenario.content_hash(),
            "region": region.to_dict(), "coordinates": coordinates,
            "k": {"lo": k_lo, "hi": k_hi}, "k_coordinate": "t" if tcoord else None,
            "domain": {"lo": dom_lo.tolist(), "hi": dom_hi.tolist()},
            "gamma_min": gamma_min, "laplacian_floor": _laplacian_floor(spec, scenario, gamma_min),
            "verdict": "certified", "seconds": seconds, "boxes": boxes,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "navsym_version": _version(), "rules": {str(c): n for c, n in RULES.items()},
        }
        if interior is not None:
            header["interior"] = interior
        write_certificate(path, header, pre_split, rule_arr[leaves], bound_arr[leaves], info_arr[leaves],
                          extra=interior_arrays if rule_counts.get("interior") else None)
        res.certificate = str(path)
    return res


def _laplacian_floor(spec: Spec, scenario: Scenario, gamma_min: float) -> float | None:
    """The lambda of rule 3 (the same value the workers' Problem uses), None where it does not apply."""
    if not (spec.formation_rule and spec.statement == "S" and scenario.edges and gamma_min == 0.0):
        return None
    from ..bounds import laplacian_floor

    lam = laplacian_floor(scenario)[0]
    return lam if lam > 0 else None


def _preorder(split: np.ndarray, child: np.ndarray) -> np.ndarray:
    """Node ids in preorder (first child before second)."""
    out = np.empty(len(split), np.int64)
    n = 0
    st = [0]
    sp = split.tolist()
    chl = child.tolist()
    while st:
        v = st.pop()
        out[n] = v
        n += 1
        if sp[v] >= 0:
            c = chl[v]
            st.append(c + 1)
            st.append(c)
    return out[:n]


def write_certificate(path: Path, header: dict, split: np.ndarray, rule: np.ndarray, bound: np.ndarray,
                      info: np.ndarray, extra: dict[str, np.ndarray] | None = None) -> None:
    """Write the npz of docs/certificate.md (written to a temporary name, then renamed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    from .statement import seal

    arrays = {"split": split.astype(np.int16), "rule": rule.astype(np.int8), "bound": bound.astype(np.float64),
              "info": info.astype(np.int32), **(extra or {})}
    sealed = seal(header, arrays)  # payload_sha256: the re-check detects any later change of the file
    np.savez_compressed(tmp, header=np.array(json.dumps(sealed, allow_nan=False)), **arrays)
    tmp.replace(path)


def _version() -> str:
    from .. import __version__

    return __version__


def search_witness(spec: Spec, k: float, samples: int, seed: int = 0, tries: int = 16,
                   optimise: bool = False) -> dict[str, Any] | None:
    """Sample the region, evaluate S (or P) with CasADi, prove the sign of the most negative points.

    Sampling (and, with ``optimise``, navsym's worst-case search) only proposes; a configuration is
    returned only when it lies in the region and the outward-rounded interval enclosure of S (or
    of some P_i) at it has an upper end < 0.
    """
    w = _sampled_witness(spec, k, samples, seed, tries)
    if w is None and optimise and spec.statement == "S":
        w = _optimised_witness(spec, k, samples, seed, tries)
    return w


def _optimised_witness(spec: Spec, k: float, samples: int, seed: int, tries: int) -> dict[str, Any] | None:
    """Witness candidates from :class:`navsym.search.ConditionChecker` (sampling, start families,
    IPOPT) at k, most negative S first, each proved by the interval walk."""
    from ..model import build_model
    from ..search import ConditionChecker
    from .problem import problem_for

    pb = problem_for(spec)
    try:
        model = build_model(pb.scenario.replace(k=float(k)), backend="interpreted")
        res = ConditionChecker(model, pb.region, samples=max(64, samples // 2), seed=seed).run(k=float(k))
    except (ParameterError, ArithmeticError, RuntimeError):
        return None
    cases = sorted((c for c in res.worst_cases if c.S < 0), key=lambda c: c.S)
    for c in cases[:tries]:
        q = np.asarray(c.configuration, dtype=float)
        ok, upper, inside = pb.prove_witness(q, k)
        if ok:
            return {"configuration": q.copy(), "S_upper": upper, "k": float(k)}
    return None


def _sampled_witness(spec: Spec, k: float, samples: int, seed: int, tries: int) -> dict[str, Any] | None:
    from .problem import problem_for

    pb = problem_for(spec)
    sc, region = pb.scenario, pb.region
    try:
        Q = np.concatenate([region.sample(sc, max(1, samples // 2), method="random", seed=seed),
                            region.sample_clustered(sc, max(1, samples - samples // 2), seed=seed)])
    except ParameterError:
        return None
    from ..model import symbolic_functions

    f = symbolic_functions(sc)["S" if spec.statement == "S" else "P"]
    X = Q.reshape(len(Q), -1)
    vals = np.asarray(f.map(len(Q))(X.T, np.tile([[k], [sc.K]], (1, len(Q)))))
    v = vals.min(axis=0)
    v = np.where(np.isnan(v), np.inf, v)
    for m in np.argsort(v, kind="stable")[:tries]:
        if not v[m] < 0:
            break
        ok, upper, inside = pb.prove_witness(Q[m], k)
        if ok:
            return {"configuration": Q[m].copy(), "S_upper": upper, "k": float(k)}
    return None
