"""``navsym kbound SCENARIO``: the paper's k-bound (23), the corrected bound and the empirical k."""

from __future__ import annotations

import argparse
import contextlib
import json

from rich.table import Table

from ..check import check_int, check_number
from ..errors import ParameterError
from ..kbound import DEFAULT_K_GRID, check_k_grid, default_delta, k_bounds
from ..model import build_model
from ..report import KBOUND_FIGURES
from ..textsafe import escape_markup, literal
from . import _common
from .check import add_region_arguments, progress_bar, region_from_args

KBOUND_FILES = ("kbound.json", *(f"kbound_{name}" for name in KBOUND_FIGURES.values()))


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("kbound", help="k for a scenario: (23) as printed, corrected, and empirical")
    _common.add_scenario_argument(p)
    add_region_arguments(p)
    p.add_argument("--samples", type=int, default=2048, help="configurations sampled (default 2048)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument("--starts", type=int, default=6, help="IPOPT starts for S at each k (default 6)")
    p.add_argument("--k-grid", type=float, nargs="+", default=list(DEFAULT_K_GRID), metavar="K",
                   help="k values tried before bisection")
    p.add_argument("--bisection", type=int, default=6, help="bisection steps (default 6)")
    p.add_argument("--epsilons", nargs="*", default=None, metavar="E",
                   help="clearances for the epsilon table (default d/20 d/10 d/4 d/2); "
                        "'--epsilons none' or '--epsilons' with no value skips the table")
    p.add_argument("--out", default=None,
                   help="write kbound.json and the figures (k against epsilon, the violating trail, the "
                        "worst configurations with their gradients) here")
    p.add_argument("--force", action="store_true", help="overwrite files in --out")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout and nothing else")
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
    except ValueError:
        raise ParameterError(f"--epsilons takes numbers >= 0 or 'none', got {' '.join(values)!r}") from None


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    delta = args.delta if args.delta is not None else default_delta(sc)
    region = region_from_args(args, sc, delta_default=delta)
    # Bad arguments fail before anything is built or written (k_bounds checks them too).
    epsilons = parse_epsilons(args.epsilons)
    if epsilons and max(epsilons) >= sc.R:
        raise ParameterError(f"--epsilons must be < R = {sc.R:g}, got {max(epsilons):g}")
    k_grid = check_k_grid(args.k_grid)
    check_int("--samples", args.samples, minimum=1)
    check_int("--seed", args.seed, minimum=0)
    check_int("--starts", args.starts, minimum=0)
    check_int("--bisection", args.bisection, minimum=0)
    out_ctx = _common.output_dir(args.out, KBOUND_FILES, args.force) if args.out else contextlib.nullcontext()
    with out_ctx as staged:
        with _common.status("building the model", enabled=not args.json):
            model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
        with progress_bar(f"kbound {escape_markup(sc.name)}") as update:
            res = k_bounds(model, region, delta=delta, epsilons=epsilons, k_grid=k_grid,
                           samples=args.samples, seed=args.seed, n_starts=args.starts,
                           bisection_steps=args.bisection, progress=update)
        data = res.to_dict()
        if staged is not None:
            (staged.path / "kbound.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
            from ..report import kbound_figures

            kbound_figures(model, res, staged.path)
    out_dir = None if staged is None else staged.final
    if args.json:
        _common.print_json(data)
        return 0
    print_kbound(res, sc)
    if out_dir is not None:
        _common.console().print(f"wrote {', '.join(str(out_dir / f) for f in KBOUND_FILES)}")
    return 0


def fmt_k(v) -> str:
    if v is None:
        return "none"
    return f"{v:.4g}"


def print_kbound(res, sc) -> None:
    out = _common.console()
    emp = res.empirical
    out.print(f"[bold]{escape_markup(sc.name)}[/bold]: N = {sc.n_agents}, R = {sc.R:g}, s = {sc.n_obstacles}, "
              f"d = {sc.d:g}, "
              f"degrees n_i = {list(map(int, sc.degrees))}, delta = {res.delta:g}")
    out.print(f"region: {res.region.describe(sc)}")
    t = Table(title="how large must k be?")
    for col in ("paper (23) as printed", "corrected (sufficient)", "empirical (S > 0 not violated)",
                "paper / empirical", "corrected / empirical", "paper / corrected"):
        t.add_column(col, justify="right")
    r = res.ratios
    t.add_row(fmt_k(res.paper_bound), fmt_k(res.corrected_bound), fmt_k(res.empirical_k),
              fmt_k(r["paper_over_empirical"]), fmt_k(r["corrected_over_empirical"]),
              fmt_k(r["paper_over_corrected"]))
    out.print(t)
    if res.corrected_bound is None and res.corrected_details.get("reason"):
        out.print(f"corrected bound: {res.corrected_details['reason']}")
    if emp.defeating is not None:
        d = emp.defeating
        out.print(f"largest failing k = {d['k']:.4g}: S = {d['S']:.4g} ({d['kind']}) at clearance "
                  f"{d['clearance']:.4g} ({escape_markup(d['clearance_between'])}), configuration "
                  + " ".join("(" + ", ".join(f"{x:.4f}" for x in row) + ")" for row in d["configuration"]))
    for w in emp.warnings:
        out.print(f"[yellow]warning:[/yellow] {w}")
    g = Table(title="k tried (grid, bisection, recheck)")
    for col in ("k", "S > 0", "worst S", "kind", "from", "clearance of worst", "between", "violating samples"):
        g.add_column(col, justify="right")
    for row in sorted(emp.grid + [b for b in emp.bisection if b not in emp.grid], key=lambda x: x["k"]):
        g.add_row(f"{row['k']:.4g}", "holds" if row["holds"] else "[red]violated[/red]", f"{row['worst_S']:.4g}",
                  row["worst_kind"], row["worst_source"], f"{row['clearance']:.4g}", literal(row["clearance_between"]),
                  str(row["n_violating"]))
    out.print(g)
    if res.epsilon_table:
        e = Table(title="dependence on the clearance epsilon")
        for col in ("epsilon", "empirical k", "largest failing k", "corrected bound", "monotone"):
            e.add_column(col, justify="right")
        for row in res.epsilon_table:
            e.add_row(f"{row['epsilon']:g}", fmt_k(row["empirical_k"]), fmt_k(row["largest_failing_k"]),
                      fmt_k(row["corrected_bound"]), "yes" if row["monotone"] else "no")
        out.print(e)
    out.print(f"{res.seconds:.1f} s")
