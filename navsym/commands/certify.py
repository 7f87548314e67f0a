"""``navsym certify SCENARIO``: prove or refute S > 0 on a region (rigorous), or re-check a certificate.

Exit status: 0 certified (for ``--find-k``: a certified k was found), 1 refuted (for ``--find-k``:
every k tried was refuted), 3 undecided (for ``--find-k``: some k refuted, the next undecided), 2 bad
input.  ``--recheck FILE``: 0 accepted, 1 rejected, 2 bad file.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .. import interrupt
from ..errors import ParameterError
from ..executor import get_executor
from ..region import Region
from ..scenario import load_scenario
from ..textsafe import literal, one_line
from . import _common, _safeset

EXIT = {"certified": 0, "refuted": 1, "undecided": 3}
FILES = ("certificate.npz", "certify.json")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("certify", help="prove (certificate) or refute (witness) S > 0 on a region, rigorously")
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", default=None,
                   help="built-in name or path to a .toml file")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--k", type=_common.positive, default=None, help="the k to decide (default: the scenario's)")
    mode.add_argument("--find-k", action="store_true",
                      help="bracket the threshold: largest refuted and smallest certified k")
    mode.add_argument("--all-k-above", type=float, default=None, metavar="K",
                      help="certify every k >= K at once (t = 1/k is a coordinate)")
    mode.add_argument("--recheck", default=None, metavar="FILE",
                      help="re-verify a certificate with the independent arb evaluator")
    p.add_argument("--recheck-engine", choices=("fast", "arb"), default="fast",
                   help="--recheck: 'fast' (C on FLINT's arb, the default) or 'arb' (the python-flint reference)")
    p.add_argument("--expect-k", type=_common.positive, default=None, metavar="K",
                   help="--recheck: also require that the certificate's statement covers this k (else exit 1)")
    p.add_argument("--expect-scenario", default=None, metavar="FILE",
                   help="--recheck: also require that the certificate is about this scenario (built-in name or "
                        ".toml; compared by content hash, the scenario's own k aside; else exit 1)")
    p.add_argument("--epsilon", type=_common.nonnegative, default=None,
                   help="clearance between agents, to obstacles and to the boundary (default d/10)")
    p.add_argument("--delta", type=_common.positive, default=None,
                   help="floor delta^2 on every edge label (not supported by certificate format 1)")
    p.add_argument("--boundary-clearance", type=_common.nonnegative, default=None, metavar="B",
                   help="every agent at least B inside the workspace boundary (default epsilon); "
                        "B >= d with no obstacles lets the search run in relative coordinates")
    p.add_argument("--per-agent", action="store_true", help="decide P_i > 0 for every agent instead of S > 0")
    p.add_argument("--time-limit", type=_common.seconds, default=600.0, metavar="S",
                   help="budget in seconds (default 600; at most a week)")
    p.add_argument("--max-boxes", type=int, default=None, metavar="M", help="budget in boxes")
    p.add_argument("--rel-width", type=float, default=0.15, help="--find-k: relative bracket width (default 0.15)")
    _common.add_executor_options(p)
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write certificate.npz and certify.json here (default certificates/SCENARIO)")
    p.add_argument("--force", action="store_true", help="overwrite files in --out")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="checkpoint directory: the pending boxes and the tree are saved there while the run "
                        "goes; run again with the same DIR to continue an interrupted or budget-stopped run")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout; progress on stderr")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    _safeset.add_arguments(p)
    p.set_defaults(func=run)


def _positive(flag: str, v: float | None, allow_zero: bool = False) -> None:
    if v is None:
        return
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ParameterError(f"argument {flag}: must be a finite number {'>=' if allow_zero else '>'} 0, got {v:g}")


def run(args: argparse.Namespace) -> int:
    if args.recheck is not None:
        return recheck(args)
    if args.scenario is None:
        raise ParameterError("argument SCENARIO: required (or give --recheck FILE)")
    sc = load_scenario(args.scenario)
    from ..certify.statement import MAX_AGENTS
    from ..scenario import K_RANGE

    if sc.n_agents > MAX_AGENTS:  # what a certificate may claim (navsym.certify.statement)
        raise ParameterError(f"argument SCENARIO: {sc.n_agents} agents; navsym certify accepts at most {MAX_AGENTS}")
    for flag, v in (("--k", args.k), ("--all-k-above", args.all_k_above)):
        if v is not None and math.isfinite(v) and not K_RANGE[0] <= v <= K_RANGE[1]:
            raise ParameterError(f"argument {flag}: {v:g} is outside the supported range [{K_RANGE[0]:g}, "
                                 f"{K_RANGE[1]:g}]")
    if _safeset.wanted(args):
        _positive("--k", args.k)
        _positive("--time-limit", args.time_limit)
        return _safeset.run(args, sc)
    _positive("--k", args.k)
    _positive("--all-k-above", args.all_k_above)
    _positive("--epsilon", args.epsilon)
    _positive("--boundary-clearance", args.boundary_clearance, allow_zero=True)
    _positive("--time-limit", args.time_limit)
    _positive("--rel-width", args.rel_width)
    if args.max_boxes is not None and args.max_boxes < 1:
        raise ParameterError(f"argument --max-boxes: a positive integer, got {args.max_boxes}")
    if args.delta is not None:
        raise ParameterError("argument --delta: an edge-label floor is not supported by the certifier "
                             "(certificate format 1 states clearance constraints only)")
    if args.per_agent and args.find_k:
        pass  # allowed: the bracket of the per-agent statement
    eps = sc.d / 10 if args.epsilon is None else args.epsilon
    if eps >= sc.R:
        raise ParameterError(f"argument --epsilon: must be < R = {sc.R:g}, got {eps:g}")
    if args.boundary_clearance is not None and args.boundary_clearance >= sc.R:
        raise ParameterError(f"argument --boundary-clearance: must be < R = {sc.R:g}, got {args.boundary_clearance:g}")
    region = Region(epsilon=eps, boundary_clearance=args.boundary_clearance)
    out = Path(args.out) if args.out is not None else Path("certificates") / sc.name
    statement = "P" if args.per_agent else "S"
    progress = not args.quiet
    # One atomic writer (navsym.fsout): refused before any work, staged, moved into place on success;
    # an interrupt, a full disk or a concurrent run leaves nothing at --out.
    with _common.output_dir(out, FILES, args.force, interrupt_ok=True) as staged:
        data, verdict, line = _certify(args, sc, region, statement, staged.path, progress)
        if interrupt.pending() is not None and verdict != "undecided":
            # interrupted (a find-k after an earlier certified k, or a stop a solver swallowed): the
            # documented answer is undecided, exit 3, no certificate
            for f in staged.path.glob("certificate*.npz"):
                f.unlink()
            data.update(verdict="undecided", certificate=None, interrupted=True)
            verdict, line = "undecided", "undecided: interrupted (SIGINT / SIGTERM) before the run ended"
        if data.get("certificate"):  # the staged file's final place
            data["certificate"] = str(staged.final / Path(data["certificate"]).name)
        (staged.path / "certify.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    out_dir = staged.final
    if args.json:
        _common.print_json(data)
    else:
        out_c = _common.console()
        out_c.print(literal(sc.name, style="bold") + literal(f": region {region.describe(sc)}"), soft_wrap=True)
        out_c.print(line, markup=False, soft_wrap=True)
        if data.get("witness"):
            w = data["witness"]
            out_c.print("witness configuration: " + " ".join(
                "(" + ", ".join(f"{x:.17g}" for x in row) + ")" for row in w["configuration"]),
                markup=False, soft_wrap=True)
        if data.get("certificate"):
            out_c.print(f"certificate: {one_line(data['certificate'], 0)} (re-check: navsym certify --recheck "
                        f"{one_line(data['certificate'], 0)})", markup=False, soft_wrap=True)
        out_c.print(f"wrote {one_line(out_dir / 'certify.json', 0)}", markup=False, soft_wrap=True)
    return EXIT[verdict]


def _certify(args: argparse.Namespace, sc, region: Region, statement: str, out_dir: Path,
             progress: bool) -> tuple[dict, str, str]:
    """Run the certifier (or find-k) into ``out_dir``: (the JSON data, the verdict, the summary line)."""
    executor = get_executor(args.workers, args.scheduler)
    from ..certify import certify, find_k

    try:
        if args.find_k:
            res = find_k(sc, region, rel_width=args.rel_width, time_limit=args.time_limit,
                         max_boxes=args.max_boxes, statement=statement, executor=executor, out=out_dir,
                         progress=progress, resume=args.resume)
            data = res.to_dict()
            # Refutations alone answer "how large must k be?" only if no k was left undecided: a budget
            # that ran out above the refuted k leaves the threshold undecided (exit 3, not 1).
            verdict = {"bracket": "certified", "certified": "certified",
                       "refuted": "refuted" if res.undecided is None else "undecided",
                       "undecided": "undecided"}[res.status]
            und = res.undecided["fraction"] if res.undecided else 0.0
            data.update({"verdict": verdict, "boxes": sum(r["boxes"] for r in res.runs),
                         "undecided_fraction": und, "scenario": sc.name})
            if data["witness"] is not None:
                data["witness"] = {"configuration": data["witness"]["configuration"],
                                   "S_upper": data["witness"]["S_upper"], "k": data["witness"]["k"],
                                   "arb": data["witness"].get("arb")}  # the independent confirmation
            line = res.summary() + "\nevery k tried:\n" + res.runs_table()
        else:
            r = certify(sc, region, k=args.k, k_all_above=args.all_k_above, statement=statement,
                        time_limit=args.time_limit, max_boxes=args.max_boxes, executor=executor,
                        out=out_dir, progress=progress, resume=args.resume)
            data = r.to_dict()
            data["scenario"] = sc.name
            verdict = r.verdict
            line = r.summary()
    finally:
        executor.close()
    return data, verdict, line


def recheck(args: argparse.Namespace) -> int:
    """--recheck FILE: the statement first (read as untrusted input, vacuous ones refused), the
    expectations, then the arb re-check; every line says what was verified."""
    from ..certify import statement as _statement

    path = Path(args.recheck)
    try:
        from ..certify import arb
    except ImportError:
        raise ParameterError("argument --recheck: the arb re-checker (navsym.certify.arb) is not part "
                             "of this build") from None
    shown = repr(one_line(str(path), 200))
    try:
        st = _statement.load_statement(path)
    except _statement.StatementError as exc:
        return _refused(args, path, str(exc), bad_file=not _statement_refusal(exc))
    unmet = _unmet_expectations(args, st)
    if unmet:
        return _refused(args, path, unmet, statement=st)
    executor = get_executor(args.workers, args.scheduler)
    try:
        if args.recheck_engine == "fast":
            from ..certify import fastcheck
            res: arb.RecheckResult = fastcheck.recheck_certificate(path, executor=executor)
        else:
            res = arb.recheck_certificate(path, executor=executor)
    except (ValueError, KeyError, OSError) as exc:
        print(f"navsym: error: --recheck {shown}: {one_line(exc, 300)}", file=sys.stderr)
        return 2
    finally:
        executor.close()
    stated = res.statement or st
    if args.json:
        _common.print_json({"ok": res.ok, "leaves": res.leaves, "failures": list(res.failures),
                            "seconds": res.seconds, "certificate": str(path), "statement": stated.to_dict(),
                            "engine": getattr(res, "engine", "arb")})
    else:
        con = _common.console()
        con.print(res.summary(), markup=False, soft_wrap=True)
        con.print(("verified: " if res.ok else "claimed (NOT verified): ") + stated.describe(), markup=False,
                  soft_wrap=True)
    return 0 if res.ok else 1


def _statement_refusal(exc: Exception) -> bool:
    """A refused statement (exit 1, like a failed re-check) rather than an unreadable file (exit 2)."""
    return str(exc).startswith("header field")


def _unmet_expectations(args: argparse.Namespace, st) -> str:
    if args.expect_k is not None and not st.covers_k(args.expect_k):
        return f"--expect-k {args.expect_k:g}: the certificate states {st.k_text()}, which does not cover it"
    if args.expect_scenario is not None:
        want = load_scenario(args.expect_scenario)
        if want.replace(k=st.scenario.k).content_hash() != st.scenario_hash:
            return (f"--expect-scenario {one_line(args.expect_scenario, 100)!r}: the certificate is about scenario "
                    f"{one_line(st.scenario_name)!r} (sha256 {st.scenario_hash}), not this one")
    return ""


def _refused(args: argparse.Namespace, path: Path, msg: str, statement=None, bad_file: bool = False) -> int:
    shown = repr(one_line(str(path), 200))
    if bad_file:
        print(f"navsym: error: --recheck {shown}: {one_line(msg, 400)}", file=sys.stderr)
        return 2
    if args.json:
        _common.print_json({"ok": False, "leaves": 0, "failures": [msg], "seconds": 0.0, "certificate": str(path),
                            "statement": None if statement is None else statement.to_dict()})
    else:
        _common.console().print(f"re-check FAILED: {one_line(msg, 400)}", markup=False, soft_wrap=True)
    return 1
