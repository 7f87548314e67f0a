"""``navsym verify [SCENARIO] [--out DIR]``: everything on one scenario, one self-contained report."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..report import REPORT_FILES, VerifySettings, run_verify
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
    out = _common.prepare_out_dir(args.out or f"verify-{sc.name}", REPORT_FILES, args.force)
    if args.quick:
        settings = VerifySettings(samples=min(args.samples, 512), seed=args.seed, n_starts=3, kbound_samples=256,
                                  kbound_starts=2, bisection_steps=2, epsilons=(), lemma_samples=256)
    else:
        settings = VerifySettings(samples=args.samples, seed=args.seed)
    import proofs_check

    with progress_bar(f"verify {sc.name}") as update:
        data = run_verify(sc, Path(out), settings, step=update, lemma_checks=proofs_check.run_all)
    con = _common.console()
    chk, kb = data["check"], data["kbound"]
    con.print(f"[bold]{sc.name}[/bold]: simulation {data['simulation']['stop_reason']}, "
              f"phi monotone: {'yes' if data['simulation']['phi_monotone'] else 'no'}; "
              f"S > 0 {'holds' if chk['holds'] else 'VIOLATED'} on the default region (worst S = "
              f"{chk['worst_value']:.4g}); k: paper {kb['paper_bound']:.4g}, corrected "
              f"{'none' if kb['corrected_bound'] is None else format(kb['corrected_bound'], '.4g')}, empirical "
              f"{'none' if kb['empirical_k'] is None else format(kb['empirical_k'], '.4g')}; lemma checks holding: "
              f"{sum(r['holds'] for r in data['lemmas'])}/{len(data['lemmas'])}; "
              f"{sum(data['seconds'].values()):.1f} s")
    print(Path(data["report"]["html"]).resolve())
    return 0
