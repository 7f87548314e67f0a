"""``navsym certify SCENARIO --safe-set [--level C] [--start | --starts-file FILE] [--find-k]``.

The safe-set part of ``navsym certify`` (docs/maths.md section 10): certify a level, search the
largest one, decide whether starts are covered (proved in arb), or bracket the smallest k that
covers a start.  Exit status: 0 certified (and every start given covered), 3 undecided or a start
not covered, 2 bad input.  ``certify.py`` adds the flags with :func:`add_arguments` and calls
:func:`run` when any of them is given.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..scenario import Scenario
from . import _common

FILES = ("certificate.npz", "certify.json")


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("safe sets (docs/maths.md section 10)")
    g.add_argument("--safe-set", action="store_true",
                   help="certify a set of starts from which every run reaches the formation without contact")
    g.add_argument("--level", type=float, default=None, metavar="C",
                   help="--safe-set: the level c of {phi < c} (default: the largest found by bisection)")
    g.add_argument("--alpha", type=float, default=None, metavar="A",
                   help="--safe-set: the rate of S >= A gamma_d (default 3 lambda_2 / e^2, at most 4 lambda_2 / e^2)")
    g.add_argument("--start", action="store_true", help="decide whether the scenario's own start is covered")
    g.add_argument("--starts-file", default=None, metavar="FILE",
                   help="decide whether the starts of FILE are covered (TOML: starts = [[[x, y], ...], ...] and/or "
                        "[[box]] lo/hi per agent; CSV: one start per row, N*n numbers)")


def wanted(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "safe_set", False) or getattr(args, "start", False)
                or getattr(args, "starts_file", None) is not None or getattr(args, "level", None) is not None)


def read_starts(path: str | Path, sc: Scenario) -> list[tuple[np.ndarray, np.ndarray]]:
    """Starts of a TOML or CSV file as (lo, hi) pairs of (N, n) arrays (lo = hi for a point)."""
    path = Path(path)
    N, n = sc.n_agents, sc.dim
    if not path.is_file():
        raise ParameterError(f"argument --starts-file: no such file {str(path)!r}")
    out: list[tuple[np.ndarray, np.ndarray]] = []

    def arr(v: Any, where: str) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ParameterError(f"argument --starts-file: {str(path)!r}: {where}: not numbers") from None
        if a.shape != (N, n) or not np.all(np.isfinite(a)):
            raise ParameterError(f"argument --starts-file: {str(path)!r}: {where}: expected {N} agents x {n} finite "
                                 f"coordinates, got shape {a.shape}")
        return a

    if path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ParameterError(f"argument --starts-file: {str(path)!r}: not TOML ({exc})") from None
        unknown = set(data) - {"starts", "box"}
        if unknown:
            raise ParameterError(f"argument --starts-file: {str(path)!r}: unknown key(s) {', '.join(sorted(unknown))} "
                                 "(expected 'starts' and/or [[box]])")
        for s, v in enumerate(data.get("starts", [])):
            a = arr(v, f"starts[{s}]")
            out.append((a, a))
        for b, box in enumerate(data.get("box", [])):
            if not isinstance(box, dict) or set(box) != {"lo", "hi"}:
                raise ParameterError(f"argument --starts-file: {str(path)!r}: box[{b}]: needs exactly 'lo' and 'hi'")
            lo, hi = arr(box["lo"], f"box[{b}].lo"), arr(box["hi"], f"box[{b}].hi")
            if not np.all(lo <= hi):
                raise ParameterError(f"argument --starts-file: {str(path)!r}: box[{b}]: lo > hi somewhere")
            out.append((lo, hi))
    elif path.suffix.lower() == ".csv":
        with path.open(newline="") as fh:
            for r, row in enumerate(csv.reader(fh)):
                cells = [c.strip() for c in row if c.strip()]
                if not cells or cells[0].startswith("#"):
                    continue
                try:
                    vals = [float(c) for c in cells]
                except ValueError:
                    if r == 0:
                        continue  # a header line
                    raise ParameterError(f"argument --starts-file: {str(path)!r}: row {r + 1}: not numbers") from None
                if len(vals) != N * n:
                    raise ParameterError(f"argument --starts-file: {str(path)!r}: row {r + 1}: {len(vals)} numbers, "
                                         f"expected N*n = {N * n}")
                a = arr(np.reshape(vals, (N, n)), f"row {r + 1}")
                out.append((a, a))
    else:
        raise ParameterError(f"argument --starts-file: {str(path)!r}: expected a .toml or .csv file")
    if not out:
        raise ParameterError(f"argument --starts-file: {str(path)!r}: no starts in the file")
    return out


def phi_inner_upper(sc: Scenario, lo: np.ndarray, hi: np.ndarray, k: float) -> float:
    """An arb upper end of phi~ over the box of starts (the level a start needs to be inside)."""
    from ..certify import arb_safeset

    return arb_safeset.phi_inner_box(sc, lo, hi, k)


def run(args: argparse.Namespace, sc: Scenario) -> int:
    from ..certify.safeset import certify_safe_set, graph_constants

    if args.level is not None and not (math.isfinite(args.level) and args.level > 0):
        raise ParameterError(f"argument --level: a finite number > 0, got {args.level:g}")
    if args.alpha is not None and not (math.isfinite(args.alpha) and args.alpha > 0):
        raise ParameterError(f"argument --alpha: a finite number > 0, got {args.alpha:g}")
    if args.all_k_above is not None or args.per_agent:
        raise ParameterError("arguments --safe-set/--start: not with --all-k-above or --per-agent")
    starts: list[tuple[np.ndarray, np.ndarray]] = []
    if args.start:
        starts.append((sc.positions.copy(), sc.positions.copy()))
    if args.starts_file is not None:
        starts.extend(read_starts(args.starts_file, sc))
    gc = graph_constants(sc)
    c_max = float(gc.g_min) / math.e * (1 - 1e-9)
    out = Path(args.out) if args.out is not None else Path("certificates") / f"{sc.name}_safe_set"
    out_dir = _common.prepare_out_dir(out, FILES, args.force)
    from ..executor import get_executor

    executor = get_executor(args.workers, args.scheduler)
    progress = not args.quiet
    try:
        if args.find_k:
            if not starts:
                raise ParameterError("argument --find-k with --safe-set: give --start or --starts-file (the smallest k "
                                     "covering them)")
            data = _find_k(sc, starts, c_max, args, executor, out_dir, progress)
        else:
            k = float(sc.k if args.k is None else args.k)
            level = args.level
            if level is None and starts:
                # the smallest set containing the starts: just above their largest phi~
                need = max(phi_inner_upper(sc, lo, hi, k) for lo, hi in starts)
                level = need * (1 + 1e-9) + 1e-300 if need < c_max else None
                if level is None:
                    data = _not_coverable(sc, k, starts, need, c_max)
                    return _finish(args, sc, data, out_dir)
            res = certify_safe_set(sc, k=k, level=level, alpha=args.alpha, time_limit=args.time_limit,
                                   max_boxes=args.max_boxes, executor=executor, out=out_dir, progress=progress)
            data = res.to_dict()
            data["starts"] = []
            if starts:
                if res.verdict == "certified":
                    data["starts"] = [_start_entry(ch, lo, hi) for (lo, hi), ch in
                                      zip(starts, [check_starts_box(res.header, lo, hi) for lo, hi in starts])]
                else:
                    data["starts"] = [{"covered": False, "reason": "not covered: no safe set certified at this "
                                       "level within the budget"} for _ in starts]
    finally:
        executor.close()
    return _finish(args, sc, data, out_dir)


def check_starts_box(header: dict, lo: np.ndarray, hi: np.ndarray) -> dict[str, Any]:
    from ..certify.arb_safeset import start_in_safe_set

    return start_in_safe_set(header, lo, hi)


def _start_entry(ch: dict, lo: np.ndarray, hi: np.ndarray) -> dict[str, Any]:
    e = dict(ch)
    e["start"] = lo.tolist() if np.array_equal(lo, hi) else {"lo": lo.tolist(), "hi": hi.tolist()}
    return e


def _not_coverable(sc: Scenario, k: float, starts, need: float, c_max: float) -> dict[str, Any]:
    why = (f"not covered: phi at the start(s) is >= {need:.4g}, above every certifiable level (min g_ij / e = "
           f"{c_max:.4g}: a set {{phi < c}} with e c >= min g_ij would contain contact points)")
    g = max(sum(float(np.sum((hi[i] - hi[j] - np.asarray(c)) ** 2)) for i, j, c in sc.edges) for _, hi in starts)
    if g / math.e >= c_max:
        why += (f"; gamma_d at the start is {g:.4g} and phi >= gamma_d / e = {g / math.e:.4g} for every k, so no k "
                "makes this start covered by a safe set")
    return {"verdict": "undecided", "statement": "safe_set", "scenario": sc.name, "level": None, "k": k,
            "excludes": {}, "certificate": None, "kind": "undecided", "level_max": c_max,
            "starts": [{"covered": False, "phi_upper": need, "reason": "see reason"} for _ in starts], "reason": why}


def _find_k(sc: Scenario, starts, c_max: float, args, executor, out_dir: Path, progress: bool) -> dict[str, Any]:
    """The smallest k (of a doubling grid, then bisection) whose safe set covers every start."""
    from ..certify.safeset import certify_safe_set

    tried: list[dict[str, Any]] = []
    best = None

    def attempt(k: float):
        need = max(phi_inner_upper(sc, lo, hi, k) for lo, hi in starts)
        if not need < c_max:
            tried.append({"k": k, "covered": False, "reason": f"phi at the start {need:.4g} >= min g_ij / e"})
            return None
        res = certify_safe_set(sc, k=k, level=need * (1 + 1e-9) + 1e-300, alpha=args.alpha,
                               time_limit=args.time_limit / 8, max_boxes=args.max_boxes, executor=executor,
                               out=None, progress=progress)
        ok = res.verdict == "certified" and all(
            check_starts_box(res.header, lo, hi)["covered"] for lo, hi in starts)
        tried.append({"k": k, "covered": ok, "level": res.level, "verdict": res.verdict})
        return res if ok else None

    ks = [0.5 * 2 ** j for j in range(10)]
    lo_k, hi_k = None, None
    for k in ks:
        r = attempt(k)
        if r is not None:
            best, hi_k = r, k
            break
        lo_k = k
    if best is not None and lo_k is not None:
        for _ in range(4):
            mid = math.sqrt(lo_k * hi_k)
            r = attempt(mid)
            if r is not None:
                best, hi_k = r, mid
            else:
                lo_k = mid
    if best is None:
        return {"verdict": "undecided", "statement": "safe_set", "scenario": sc.name, "level": None, "k": None,
                "excludes": {}, "certificate": None, "kind": "undecided", "tried": tried,
                "starts": [{"covered": False, "reason": "not covered at any k tried"} for _ in starts],
                "k_bracket": None}
    # write the certificate of the smallest covering k
    res = certify_safe_set(sc, k=hi_k, level=best.level, alpha=args.alpha, time_limit=args.time_limit,
                           executor=executor, out=out_dir)
    data = res.to_dict()
    data["tried"] = tried
    data["k_bracket"] = {"not_covered": lo_k, "covered": hi_k}
    data["starts"] = [_start_entry(check_starts_box(res.header, lo, hi), lo, hi) for lo, hi in starts] \
        if res.verdict == "certified" else []
    return data


def _finish(args, sc: Scenario, data: dict[str, Any], out_dir: Path) -> int:
    (out_dir / "certify.json").write_text(json.dumps(data, indent=1, allow_nan=False, default=float) + "\n")
    ok = data["verdict"] == "certified" and all(s.get("covered") for s in data.get("starts", []))
    if args.json:
        _common.print_json(data)
    else:
        c = _common.console()
        if data.get("level") is not None and data["verdict"] == "certified":
            c.print(f"[bold]{sc.name}[/bold]: safe set certified (proof) at k = {data['k']:g}: level "
                    f"{data['level']:.6g} (max possible {data.get('level_max', float('nan')):.6g}), drift D = "
                    f"{data.get('drift', float('nan')):.4g}")
            for kind, why in data.get("excludes", {}).items():
                c.print(f"  excludes {kind}: {why}")
        else:
            c.print(f"[bold]{sc.name}[/bold]: {data.get('reason') or 'undecided: no safe set certified'}")
        if data.get("k_bracket"):
            b = data["k_bracket"]
            c.print(f"  smallest k tried covering the start(s): {b['covered']:g} (not covered at {b['not_covered']})")
        for s_, st in enumerate(data.get("starts", [])):
            c.print(f"  start {s_ + 1}: {'covered' if st.get('covered') else 'NOT covered'}: {st.get('reason', '')}")
        if data.get("certificate"):
            c.print(f"certificate: {data['certificate']} (re-check: navsym certify --recheck {data['certificate']})")
        c.print(f"wrote {out_dir / 'certify.json'}")
    return 0 if ok else 3
