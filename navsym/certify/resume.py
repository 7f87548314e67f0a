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

A checkpoint read back is untrusted input (it may be damaged or edited): a regular file only, at
most :data:`MAX_STATE_BYTES`, only its known members, each within its declared size, no pickles,
the ``meta`` JSON bounded (:func:`navsym.certify.statement.parse_header`), every array's dtype and
shape checked against the others, and the ``payload_sha256`` of the arrays and ``meta`` verified:
any mismatch is one line naming the file, never a resumed run on altered boxes.
"""

from __future__ import annotations

import json
import os
import stat
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = ["Checkpoint", "STATE_FILE"]

STATE_FILE = "state.npz"
STATE_FORMAT = "navsym.certify-state/1"
#: Largest checkpoint read back (bytes, on disk and decompressed): about 40 M pending boxes in 8-D.
MAX_STATE_BYTES = 8 << 30
_BLOCK_KEYS = tuple(f"{p}_{s}" for p in ("stack", "stuck") for s in ("len", "lo", "hi", "ids", "plb"))
_TREE_KEYS = ("node_of", "split_of", "child_of", "leaf_ids", "leaf_rule", "leaf_bound", "leaf_info")
_MEMBERS = frozenset(_BLOCK_KEYS + _TREE_KEYS + ("meta",))


def _bad(path: Path, why: str) -> ParameterError:
    return ParameterError(f"argument --resume: {str(path)!r} is not a usable checkpoint: {why}")


def _read_state(path: Path) -> dict[str, np.ndarray]:
    """The members of a checkpoint file, read as untrusted input (see the module docstring)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise _bad(path, exc.strerror or str(exc)) from None
    if not stat.S_ISREG(st.st_mode):
        raise _bad(path, "not a regular file")
    if st.st_size > MAX_STATE_BYTES:
        raise _bad(path, f"{st.st_size} bytes, above the limit of {MAX_STATE_BYTES}")
    out: dict[str, np.ndarray] = {}
    try:
        with open(path, "rb") as f, zipfile.ZipFile(f) as zf:
            infos = zf.infolist()
            if len(infos) > len(_MEMBERS) or sum(i.file_size for i in infos) > MAX_STATE_BYTES:
                raise _bad(path, f"{len(infos)} members declaring {sum(i.file_size for i in infos)} bytes")
            for info in infos:
                name = info.filename[:-4] if info.filename.endswith(".npy") else None
                if name not in _MEMBERS:
                    raise _bad(path, f"unknown member {info.filename[:60]!r}")
                with zf.open(info) as m:
                    out[name] = np.lib.format.read_array(m, allow_pickle=False)
    except ParameterError:
        raise
    except Exception as exc:  # untrusted bytes: BadZipFile, zlib.error, EOFError, ValueError, ...
        raise _bad(path, f"{type(exc).__name__}: {str(exc)[:200]}") from None
    missing = sorted(_MEMBERS - set(out))
    if missing:
        raise _bad(path, f"missing member(s) {', '.join(missing[:4])}")
    return out


def _check_shapes(path: Path, a: dict[str, np.ndarray], D: int) -> None:
    """Every array's dtype and shape agree with the others (a bounded, linear check)."""
    for prefix in ("stack", "stuck"):
        n = a[prefix + "_len"]
        if n.ndim != 1 or n.dtype.kind not in "iu" or (n.size and int(n.min()) < 0):
            raise _bad(path, f"{prefix}_len: expected non-negative integers")
        m = int(n.sum())
        for key, tail, kinds in (("lo", (D,), "f"), ("hi", (D,), "f"), ("ids", (), "iu"), ("plb", (), "f")):
            x = a[f"{prefix}_{key}"]
            if x.shape != (m, *tail) or x.dtype.kind not in kinds:
                raise _bad(path, f"{prefix}_{key}: shape {x.shape} / dtype {x.dtype}, expected {(m, *tail)}")
        lo, hi = a[prefix + "_lo"], a[prefix + "_hi"]
        if m and not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
            raise _bad(path, f"{prefix}: boxes with non-finite or crossed bounds")
    L = a["leaf_ids"].shape
    for key, tail, kinds in (("leaf_rule", (), "iu"), ("leaf_bound", (), "f"), ("leaf_info", (3,), "iu")):
        x = a[key]
        if x.shape != (*L, *tail) or x.dtype.kind not in kinds:
            raise _bad(path, f"{key}: shape {x.shape} / dtype {x.dtype}, expected {(*L, *tail)}")
    for key in ("node_of", "split_of", "child_of", "leaf_ids"):
        if a[key].ndim != 1 or a[key].dtype.kind not in "iu":
            raise _bad(path, f"{key}: expected a 1-d integer array")
    if a["node_of"].shape != a["split_of"].shape or a["node_of"].shape != a["child_of"].shape:
        raise _bad(path, "node_of / split_of / child_of: different lengths")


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
        if not os.path.lexists(self.path):
            return None
        from .statement import StatementError, parse_header, payload_digest

        a = _read_state(self.path)
        try:
            meta = parse_header(a["meta"])
        except StatementError as exc:
            raise _bad(self.path, f"meta: {exc}") from None
        if not isinstance(meta, dict):
            raise _bad(self.path, "meta: not a JSON object")
        body = {k: v for k, v in a.items() if k != "meta"}
        if meta.get("payload_sha256") != payload_digest(meta, body):
            raise _bad(self.path, "its content does not match its payload_sha256 (damaged or edited)")
        if meta.get("format") != STATE_FORMAT:
            raise ParameterError(f"argument --resume: {str(self.path)!r}: format {meta.get('format')!r}, "
                                 f"expected {STATE_FORMAT!r}")
        if meta.get("problem") != self.problem:
            diff = sorted(k for k in set(meta.get("problem", {})) | set(self.problem)
                          if meta.get("problem", {}).get(k) != self.problem.get(k))
            raise ParameterError(f"argument --resume: {str(self.path)!r} is the checkpoint of another problem "
                                 f"(differs in {', '.join(diff) or 'its fields'}); use another directory")

        dom = self.problem.get("domain")
        D = len(dom[0]) if isinstance(dom, list) and dom and isinstance(dom[0], list) else a["stack_lo"].shape[-1]
        _check_shapes(self.path, a, int(D))
        try:
            counters = (int(meta["next_id"]), int(meta["boxes"]), float(meta["decided"]), float(meta["best_upper"]),
                        float(meta["seconds"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise _bad(self.path, f"meta: a counter is missing or not a number ({exc})") from None
        if counters[0] < 0 or counters[1] < 0 or not 0.0 <= counters[2] <= 1.0 + 1e-9:
            raise _bad(self.path, "meta: counters out of range")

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
        from .statement import seal

        arrays["meta"] = np.array(json.dumps(seal(meta, arrays), allow_nan=False))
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
