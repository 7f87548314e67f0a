"""``navsym kbound SCENARIO``: the paper's k-bound (23), the corrected bound and the empirical k."""

from __future__ import annotations

import argparse
import contextlib
import json

from rich.markup import escape
from rich.table import Table

from ..errors import ParameterError
from ..kbound import DEFAULT_K_GRID, check_k_grid, k_bounds
from ..model import build_model
from ..report import KBOUND_FIGURES
from ..results import fmt
from ..textsafe import escape_markup, literal
from ..validate import LIMITS, check_count, check_number
from . import _common

KBOUND_FILES = ("kbound.json", "aggregate_certificate.npz",
                *(f"kbound_{name}" for name in KBOUND_FIGURES.values()))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("kbound", help="k for a scenario: (23) as printed, the sound bounds, the empirical "
                                      "and the certified k")
    _common.add_scenario_argument(p)
    _common.add_region_options(p)
    _common.add_search_options(p)
    p.add_argument("--k-grid", type=_common.positive, nargs="+", default=list(DEFAULT_K_GRID), metavar="K",
                   help="k values tried before bisection (default " + " ".join(f"{k:g}" for k in DEFAULT_K_GRID) + ")")
    p.add_argument("--bisection", type=_common.count, default=6,
                   help=f"bisection steps (default 6; at most {LIMITS['bisection'].maximum}, "
                        f"{LIMITS['bisection'].why})")
    p.add_argument("--epsilons", nargs="*", default=None, metavar="E",
                   help="clearances for the epsilon table (default d/20 d/10 d/4 d/2); "
                        "'--epsilons none' or '--epsilons' with no value skips the table")
    _common.add_certify_time_option(p, default=20.0)
    _common.add_output_options(p, "kbound.json and the figures (k against epsilon, the violating trail, the worst "
                                  "configurations with their gradients)")
    _common.add_json_option(p)
    p.add_argument("--interpreted", action="store_true", help="CasADi's SX VM instead of compiled C")
    p.set_defaults(func=run)


def parse_epsilons(values: list[str] | None) -> list[float] | None:
    """--epsilons: None (the default table), [] for none / no value, else the numbers."""
    if values is None:
        return None
    if [v.lower() for v in values] in ([], ["none"]):
        return []
    try:
        return [check_number("--epsilons", float(v), minimum=0.0) for v in values]
    except ValueError as exc:
        if isinstance(exc, ParameterError):
            raise
        raise ParameterError(f"argument --epsilons: takes numbers >= 0 or 'none', got {' '.join(values)!r}") from None


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    region = _common.region_from_args(args, sc)
    # Bad arguments fail before anything is built or written (k_bounds checks them too).
    epsilons = parse_epsilons(args.epsilons)
    if epsilons and max(epsilons) >= sc.R:
        raise ParameterError(f"argument --epsilons: must be < R = {sc.R:g}, got {max(epsilons):g}")
    k_grid = check_k_grid(args.k_grid)
    _common.check_search_budget(args, sc)
    check_count("--bisection", args.bisection, LIMITS["bisection"])
    out_ctx = _common.output_dir(args.out, KBOUND_FILES, args.force) if args.out else contextlib.nullcontext()
    with out_ctx as staged:
        with _common.status("building the model", enabled=not args.json):
            model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
        with _common.progress(f"kbound {escape_markup(sc.name)}") as update:
            res = k_bounds(model, region, epsilons=epsilons, k_grid=k_grid, samples=args.samples, seed=args.seed,
                           n_starts=args.starts, bisection_steps=args.bisection, progress=update,
                           certify_time=args.certify_time)
        data = res.to_dict()
        data["aggregate_certificate"] = _aggregate_certificate(sc, region, staged)
        if staged is not None:
            (staged.path / "kbound.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
            from ..report import kbound_figures

            kbound_figures(model, res, staged.path)
    out_dir = None if staged is None else staged.final
    if args.json:
        _common.print_json(data)
    else:
        print_kbound(res, sc)
        agg = data["aggregate_certificate"]
        if agg.get("certificate"):
            _common.console().print(f"aggregate bound k = {agg['k']:.6g}: certificate {agg['certificate']} "
                                    f"(re-check: navsym certify --recheck {agg['certificate']})", markup=False)
        if out_dir is not None:
            _common.console().print(f"wrote {', '.join(str(out_dir / f) for f in KBOUND_FILES)}", markup=False)
    return 0 if res.empirical_k is not None else EXIT_UNDECIDED


EXIT_UNDECIDED = 3


def _aggregate_certificate(sc, region, staged) -> dict:
    """Write the certificate of the aggregate bound (navsym.certify.aggcert): into the output
    directory, else certificates/SCENARIO/; returns {"k", "certificate" (final path or None), ...}."""
    from pathlib import Path

    from ..certify.aggcert import write_aggregate_certificate

    name = "aggregate_certificate.npz"
    where = staged.path if staged is not None else Path("certificates") / sc.name
    info = write_aggregate_certificate(sc, region, where / name)
    if info.get("certificate") and staged is not None:
        info["certificate"] = str(staged.final / name)
    return info


def fmt_k(v) -> str:
    return fmt(v, 4)


def _degrees(sc) -> str:
    deg = [int(v) for v in sc.degrees]
    if len(deg) <= 64:
        return str(deg)
    from collections import Counter

    return ", ".join(f"{c} agents of degree {d}" for d, c in sorted(Counter(deg).items()))


def _config(sc, q) -> str:
    from .check import _config as short

    return short(sc, q)


def print_kbound(res, sc) -> None:
    """The human summary: every k with its kind, then the search's trail."""
    out = _common.console()
    emp = res.empirical
    out.print(f"[bold]{escape_markup(sc.name)}[/bold]: N = {sc.n_agents}, R = {sc.R:g}, s = {sc.n_obstacles}, "
              f"d = {sc.d:g}, degrees n_i = {_degrees(sc)}")
    out.print(f"region: {res.region.describe(sc)}", markup=False)
    t = Table(title="how large must k be?")
    for col in ("k", "value", "kind", "note"):
        t.add_column(col)
    for v in res.values():
        t.add_row(v.name, fmt_k(v.value), v.kind, escape(v.note))
    out.print(t)
    r = res.ratios
    out.print(f"ratios: paper / empirical {fmt_k(r['paper_over_empirical'])}, aggregate / empirical "
              f"{fmt_k(r['aggregate_over_empirical'])}, aggregate / certified {fmt_k(r['aggregate_over_certified'])}, "
              f"per-agent corrected / empirical {fmt_k(r['corrected_over_empirical'])}", markup=False)
    if res.certified is not None:
        out.print(res.certified["summary"], markup=False)
    if res.certify_skipped:
        out.print(res.certify_skipped, markup=False)
    for note in res.notes:
        out.print(note, markup=False)
    for w in res.warnings:
        out.print(f"[red]warning:[/red] {escape(w)}")
    out.print(str(emp), markup=False)
    if emp.defeating is not None:
        d = emp.defeating
        out.print(f"largest failing k = {fmt(d['k'])}: S = {fmt(d['S'])} ({d['kind']}) at clearance "
                  f"{fmt(d['clearance'])} ({d['clearance_between']}), configuration {_config(sc, d['configuration'])}",
                  markup=False)
    for w in emp.warnings:
        out.print(f"[yellow]warning:[/yellow] {escape(w)}")
    g = Table(title="k searched (grid, bisection, recheck, confirmation)")
    for col in ("k", "how", "verdict", "worst S", "kind", "from", "clearance of worst", "between",
                "violating samples"):
        g.add_column(col, justify="right")
    for row in emp.rows:
        g.add_row(fmt(row["k"]), row["how"], "no violation found" if row["holds"] else "[red]violated[/red]",
                  fmt(row["worst_S"]), row["worst_kind"], row["worst_source"], fmt(row["clearance"]),
                  literal(row["clearance_between"]), str(row["n_violating"]))
    out.print(g)
    if res.epsilon_table:
        e = Table(title="dependence on the clearance epsilon (empirical k: evidence)")
        for col in ("epsilon", "empirical k", "largest failing k", "aggregate bound", "per-agent bound", "monotone"):
            e.add_column(col, justify="right")
        for row in res.epsilon_table:
            e.add_row(f"{row['epsilon']:g}", fmt_k(row["empirical_k"]), fmt_k(row["largest_failing_k"]),
                      fmt_k(row.get("aggregate_bound")), fmt_k(row["corrected_bound"]),
                      "yes" if row["monotone"] else "no")
        out.print(e)
    out.print(f"{res.seconds:.1f} s")
