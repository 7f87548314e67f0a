"""``navsym verify [SCENARIO] [--out DIR]``: everything on one scenario, one self-contained report."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..check import check_int
from ..report import REPORT_FILES, VerifySettings, run_verify
from ..textsafe import escape_markup, one_line, slug
from . import _common
from .check import progress_bar


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("verify", help="build, simulate, check S > 0, compute k, run the lemma checks; "
                                      "write report.md and report.html")
    _common.add_scenario_argument(p, default="triangle")
    p.add_argument("--out", default=None, help="output directory (default verify-<scenario>)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report in --out")
    p.add_argument("--samples", type=int, default=VerifySettings.DEFAULTS["samples"],
                   help="samples for the condition check (default 4096)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument("--quick", action="store_true",
                   help="small sample counts and no epsilon table (a smoke run, seconds)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    check_int("--samples", args.samples, minimum=1)  # before anything is built or written
    check_int("--seed", args.seed, minimum=0)
    out_ctx = _common.output_dir(args.out or f"verify-{slug(sc.name)}", REPORT_FILES, args.force)
    if args.quick:
        settings = VerifySettings(samples=min(args.samples, 512), seed=args.seed, n_starts=3, kbound_samples=256,
                                  kbound_starts=2, bisection_steps=2, epsilons=(), lemma_samples=256)
    else:
        settings = VerifySettings(samples=args.samples, seed=args.seed)
    import proofs_check

    with out_ctx as staged, progress_bar(f"verify {escape_markup(sc.name)}") as update:
        data = run_verify(sc, staged.path, settings, step=update, lemma_checks=proofs_check.run_all)
    print(summary_line(one_line(sc.name), data))
    print((staged.final / Path(data["report"]["html"]).name).resolve())
    return 0


def summary_line(name: str, data: dict) -> str:
    """The one-line summary of a verify run (plain text: never wrapped by the console)."""
    chk, kb, sim = data["check"], data["kbound"], data["simulation"]

    def k(v) -> str:
        return "none" if v is None else format(v, ".4g")

    parts = [f"simulation {sim['stop_reason']}, phi monotone: {'yes' if sim['phi_monotone'] else 'no'}",
             f"S > 0 {'holds' if chk['holds'] else 'VIOLATED'} on the default region (worst S = "
             f"{chk['worst_value']:.4g})",
             f"k: paper {k(kb['paper_bound'])}, corrected {k(kb['corrected_bound'])}, empirical {k(kb['empirical_k'])}",
             f"lemma checks holding: {sum(r['holds'] for r in data['lemmas'])}/{len(data['lemmas'])}",
             f"{sum(data['seconds'].values()):.1f} s"]
    return f"{name}: " + "; ".join(parts)
