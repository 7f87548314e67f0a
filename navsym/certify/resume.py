"""Checkpoints of a certifier run: ``navsym certify --resume DIR``.

The branch and bound of :func:`navsym.certify.certify` is deterministic: the boxes it processes
depend only on the pending stack and the results.  A checkpoint is the whole state between two
rounds -- the pending stack (blocks of boxes, in order), the boxes too narrow to split, the tree
built so far (per node its split coordinate and first child, per closed leaf its rule data) and
the counters -- so a run resumed from it processes the same boxes in the same order as an
uninterrupted one and ends with the same verdict and the same tree: the same certificate, up to the informational
header fields ``seconds`` and ``created``.

The file ``DIR/state.npz`` is written to a temporary name and renamed (atomic on POSIX), so an
interruption during a save leaves the previous checkpoint intact.  Its ``meta`` names the problem
(the :class:`~navsym.certify.problem.Spec` key, the k range, the domain); a checkpoint of another
problem is refused with a clear error, never silently continued.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = ["Checkpoint", "STATE_FILE"]

STATE_FILE = "state.npz"
STATE_FORMAT = "navsym.certify-state/1"


def _cat(blocks: list, col: int, shape_tail: tuple, dtype) -> np.ndarray:
    arrs = [b[col] for b in blocks]
    if not arrs:
        return np.zeros((0,) + shape_tail, dtype)
    return np.concatenate(arrs).astype(dtype, copy=False)


class Checkpoint:
    """Save and load the state of one run in ``directory`` (created if missing)."""

    def __init__(self, directory: str | Path, problem: dict[str, Any], every: float = 30.0):
        self.dir = Path(directory)
        if self.dir.exists() and not self.dir.is_dir():
            raise ParameterError(f"argument --resume: {str(self.dir)!r} is not a directory")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / STATE_FILE
        self.problem = json.loads(json.dumps(problem, sort_keys=True))
        self.every = float(every)
        self.last = time.monotonic()
        self.saves = 0
        self.save_seconds = 0.0

    # -- load --------------------------------------------------------------------------------
    def load(self) -> dict[str, Any] | None:
        """The saved state, or None when there is none (a fresh run).  A state of another problem
        or a damaged file is a ParameterError naming the file."""
        if not self.path.exists():
            return None
        try:
            with np.load(self.path, allow_pickle=False) as z:
                a = {k: z[k] for k in z.files}
            meta = json.loads(str(a["meta"][()]))
        except (OSError, ValueError, KeyError) as exc:
            raise ParameterError(f"argument --resume: {str(self.path)!r} is not a readable checkpoint "
                                 f"({exc})") from None
        if meta.get("format") != STATE_FORMAT:
            raise ParameterError(f"argument --resume: {str(self.path)!r}: format {meta.get('format')!r}, "
                                 f"expected {STATE_FORMAT!r}")
        if meta.get("problem") != self.problem:
            diff = sorted(k for k in set(meta.get("problem", {})) | set(self.problem)
                          if meta.get("problem", {}).get(k) != self.problem.get(k))
            raise ParameterError(f"argument --resume: {str(self.path)!r} is the checkpoint of another problem "
                                 f"(differs in {', '.join(diff) or 'its fields'}); use another directory")

        def blocks(prefix: str) -> list[tuple]:
            n = a[prefix + "_len"]
            lo, hi, ids, plb = a[prefix + "_lo"], a[prefix + "_hi"], a[prefix + "_ids"], a[prefix + "_plb"]
            out, s = [], 0
            for m in n.tolist():
                out.append((lo[s:s + m].copy(), hi[s:s + m].copy(), ids[s:s + m].copy(), plb[s:s + m].copy()))
                s += m
            return out

        return {
            "stack": blocks("stack"), "stuck": blocks("stuck"),
            "node_of": [a["node_of"]], "split_of": [a["split_of"]], "child_of": [a["child_of"]],
            "leaf_ids": [a["leaf_ids"]], "leaf_rule": [a["leaf_rule"]], "leaf_bound": [a["leaf_bound"]],
            "leaf_info": [a["leaf_info"]],
            "next_id": int(meta["next_id"]), "boxes": int(meta["boxes"]), "decided": float(meta["decided"]),
            "best_upper": (np.inf if meta["best_upper"] >= 1e308 else float(meta["best_upper"])),
            "rule_counts": dict(meta["rule_counts"]),
            "seconds": float(meta["seconds"]), "sessions": int(meta.get("sessions", 1)),
            "history": list(meta.get("history", [])),
        }

    # -- save --------------------------------------------------------------------------------
    def due(self) -> bool:
        # at most every `every` seconds, and never more than ~10 % of the time spent saving
        gap = max(self.every, 10.0 * (self.save_seconds / max(self.saves, 1)))
        return time.monotonic() - self.last >= gap

    def save(self, state: dict[str, Any]) -> None:
        """Write ``state`` (the engine's lists and counters) atomically."""
        t0 = time.monotonic()
        D = state["dim"]
        arrays: dict[str, np.ndarray] = {}
        for prefix in ("stack", "stuck"):
            bl = state[prefix]
            arrays[prefix + "_len"] = np.array([len(b[0]) for b in bl], np.int64)
            arrays[prefix + "_lo"] = _cat(bl, 0, (D,), np.float64)
            arrays[prefix + "_hi"] = _cat(bl, 1, (D,), np.float64)
            arrays[prefix + "_ids"] = _cat(bl, 2, (), np.int64)
            arrays[prefix + "_plb"] = _cat(bl, 3, (), np.float64)
        for key, dt, tail in (("node_of", np.int64, ()), ("split_of", np.int16, ()), ("child_of", np.int64, ()),
                              ("leaf_ids", np.int64, ()), ("leaf_rule", np.int8, ()),
                              ("leaf_bound", np.float64, ()), ("leaf_info", np.int32, (3,))):
            lst = state[key]
            arrays[key] = np.concatenate(lst).astype(dt) if lst else np.zeros((0,) + tail, dt)
            # keep the concatenation: the engine's lists become one block (cheaper next time)
            state[key][:] = [arrays[key]]
        bu = state["best_upper"]
        meta = {"format": STATE_FORMAT, "problem": self.problem, "next_id": int(state["next_id"]),
                "boxes": int(state["boxes"]), "decided": float(state["decided"]),
                "best_upper": float(bu) if np.isfinite(bu) else 1e308,
                "rule_counts": state["rule_counts"], "seconds": float(state["seconds"]),
                "sessions": int(state.get("sessions", 1)), "history": state.get("history", []),
                "saved": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        arrays["meta"] = np.array(json.dumps(meta, allow_nan=False))
        tmp = self.path.with_name(self.path.name + f".tmp{os.getpid()}.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, self.path)
        self.saves += 1
        self.save_seconds += time.monotonic() - t0
        self.last = time.monotonic()

    def finish(self, verdict: str) -> None:
        """A decided run leaves a small marker instead of the state (nothing left to resume)."""
        if self.path.exists():
            self.path.unlink()
        (self.dir / "finished.json").write_text(json.dumps({"verdict": verdict, "problem": self.problem}) + "\n")
