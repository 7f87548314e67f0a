"""``navsym verify [SCENARIO] [--out DIR]``: everything on one scenario, one self-contained report."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..report import REPORT_FILES, VerifySettings, run_verify
from ..textsafe import escape_markup, one_line, slug
from . import _common


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("verify", help="build, simulate, search S > 0, compute k, run the lemma checks; "
                                      "write report.md and report.html")
    _common.add_scenario_argument(p, default="triangle")
    _common.add_region_options(p)
    _common.add_search_options(p)
    _common.add_output_options(p, "report.md, report.html, verify.json and the figures",
                               default="verify-SCENARIO")
    _common.add_json_option(p)
    _common.add_certify_time_option(p, default=20.0)
    p.add_argument("--quick", action="store_true",
                   help="a smoke run in seconds: at most 512 samples, 2 starts, 2 bisection steps, no epsilon table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    from ..errors import ParameterError
    from ..sparse import SPARSE_ABOVE

    if sc.n_agents > SPARSE_ABOVE:
        # The report's lemma checks (proofs_check) and certifier work on the dense model's symbolic
        # functions, whose build grows like N^3: refuse before anything is built or written.
        raise ParameterError(f"verify: {args.scenario}: {sc.n_agents} agents; the report's lemma checks and "
                             f"certifier need the dense model (built up to {SPARSE_ABOVE} agents); use navsym "
                             "check, kbound and falsify, which run on the sparse model")
    region = _common.region_from_args(args, sc)
    _common.check_search_budget(args, sc)  # before anything is built or written
    out_ctx = _common.output_dir(args.out or f"verify-{slug(sc.name)}", REPORT_FILES, args.force)
    if args.quick:
        settings = VerifySettings(samples=min(args.samples, 512), seed=args.seed, n_starts=min(args.starts, 2),
                                  bisection_steps=2, epsilons=(), lemma_samples=256,
                                  certify_time=min(args.certify_time, 5.0), equilibria_starts=8,
                                  safe_set_time=0.0)
    else:
        settings = VerifySettings(samples=args.samples, seed=args.seed, n_starts=args.starts,
                                  certify_time=args.certify_time)
    from ..paperchecks import load

    proofs_check = load("proofs_check", "navsym verify")  # installed as navsym.proofs_check

    with out_ctx as staged, _common.progress(f"verify {escape_markup(sc.name)}") as update:
        data = run_verify(sc, staged.path, settings, step=update, lemma_checks=proofs_check.run_all, region=region)
    html = (staged.final / Path(data["report"]["html"]).name).resolve()
    if args.json:
        _common.print_json({**data, "report": {**data["report"], "html": str(html),
                                               "markdown": str(staged.final / Path(data["report"]["markdown"]).name),
                                               "json": str(staged.final / Path(data["report"]["json"]).name)}})
        return 0
    print(summary_line(one_line(sc.name), data))
    print(html)
    return 0


def _certified(c: dict | None) -> str:
    if not c:
        return ""
    parts = []
    if c.get("k_refuted") is not None:
        parts.append(f"refuted {c['k_refuted']:.4g} (refutation)")
    if c.get("k_certified") is not None:
        parts.append(f"certified {c['k_certified']:.4g} (proof)")
    if not parts:
        parts.append("undecided")
    return ", certifier " + " / ".join(parts)


def summary_line(name: str, data: dict) -> str:
    """The one-line summary of a verify run (plain text: never wrapped by the console)."""
    chk, kb, sim = data["check"], data["kbound"], data["simulation"]

    def k(v) -> str:
        return "none" if v is None else format(v, ".4g")

    verdict = "VIOLATED" if chk["violated"] else f"no violation found ({chk['evidence']} evidence)"
    parts = [f"simulation {sim['stop_reason']}, phi monotone: {'yes' if sim['phi_monotone'] else 'no'}",
             f"S > 0 at k = {k(chk['k'])}: {verdict}",
             f"k: paper (23) {k(kb['paper_bound'])} (formula), aggregate {k(kb.get('aggregate_bound'))} (proof), "
             f"empirical {k(kb['empirical_k'])} (evidence)" + _certified(kb.get("certified")),
             f"lemma checks holding: {sum(r['holds'] for r in data['lemmas'])}/{len(data['lemmas'])}",
             f"{sum(data['seconds'].values()):.1f} s"]
    warn = data["kbound"].get("warnings") or []
    return f"{name}: " + "; ".join(parts) + ("; WARNING: " + warn[0] if warn else "")
