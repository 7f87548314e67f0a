"""``navsym check SCENARIO``: S(q) > 0 against sampled and IPOPT worst cases on a region."""

from __future__ import annotations

import argparse
import contextlib
import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from ..check import check_condition, check_int
from ..model import build_model
from ..region import Region, RegionError, default_region, tightest_clearance
from ..textsafe import escape_markup, literal
from . import _common

CHECK_FILES = ("check.json", "worst_configuration.png")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="check the decrease condition S(q) > 0 on a region (sampling + IPOPT)")
    _common.add_scenario_argument(p)
    add_region_arguments(p)
    p.add_argument("--samples", type=int, default=4096, help="configurations sampled (default 4096)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    p.add_argument("--method", choices=("sobol", "random"), default="sobol", help="sampling (default sobol)")
    p.add_argument("--starts", type=int, default=8, help="IPOPT starts for S (default 8)")
    p.add_argument("--no-optimise", action="store_true", help="sampling only, no IPOPT")
    p.add_argument("--out", default=None, help="write check.json and worst_configuration.png here")
    p.add_argument("--force", action="store_true", help="overwrite files in --out")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout and nothing else")
    p.add_argument("--interpreted", action="store_true", help="CasADi's SX VM instead of compiled C")
    p.set_defaults(func=run)


def add_region_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--epsilon", type=float, default=None,
                   help="clearance between agents, to obstacles and to the boundary (default d/10)")
    p.add_argument("--delta", type=float, default=None, help="floor delta^2 on every edge label")
    p.add_argument("--gamma-floor", type=float, default=None, help="floor on gamma_d")
    p.add_argument("--grad-floor", type=float, default=None,
                   help="floor on ||grad_i gamma_di|| for every agent with edges")
    p.add_argument("--box", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                   help="every coordinate in [LO, HI]")


def region_from_args(args: argparse.Namespace, scenario, delta_default: float | None = None) -> Region:
    delta = args.delta if args.delta is not None else delta_default
    return default_region(scenario, epsilon=args.epsilon, delta=delta, gamma_floor=args.gamma_floor,
                          grad_floor=args.grad_floor, box=None if args.box is None else tuple(args.box))


@contextmanager
def progress_bar(description: str, enabled: bool = True) -> Iterator[Callable[[str, float], None]]:
    """A rich progress bar on stderr; yields ``update(message, fraction)``.

    Only on a terminal: piped or captured, rich would still print an empty line when the
    bar stops, and an error message must stay the one line on stderr.
    """
    err = _common.console(stderr=True)
    if not enabled or not err.is_terminal:
        yield lambda msg, f: None
        return
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                   TimeElapsedColumn(), console=err, transient=True)
    with bar:
        task = bar.add_task(description, total=1.0)

        def update(msg: str, fraction: float) -> None:
            bar.update(task, completed=max(0.0, min(1.0, fraction)), description=f"{description}: {msg}")

        yield update


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    region = region_from_args(args, sc)
    # Bad arguments fail before anything is built or written (check_condition checks them too).
    check_int("--samples", args.samples, minimum=1)
    check_int("--seed", args.seed, minimum=0)
    check_int("--starts", args.starts, minimum=0)
    if region.epsilon >= sc.R:
        raise RegionError(f"--epsilon {region.epsilon:g} leaves no room in a workspace of R = {sc.R:g}")
    out_ctx = _common.output_dir(args.out, CHECK_FILES, args.force) if args.out else contextlib.nullcontext()
    with out_ctx as staged:
        out_dir = None if staged is None else staged.path
        res, data = _run_and_write(args, sc, region, out_dir)
    out_dir = None if staged is None else staged.final
    if args.json:
        _common.print_json(data)
        return 0
    print_check(res, sc)
    if out_dir is not None:
        _common.console().print(f"wrote {out_dir / 'check.json'} and {out_dir / 'worst_configuration.png'}",
                                markup=False)
    return 0


def _run_and_write(args: argparse.Namespace, sc, region: Region, out_dir):
    with _common.status("building the model", enabled=not args.json):
        model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
    with progress_bar(f"check {escape_markup(sc.name)}") as update:
        res = check_condition(model, region, samples=args.samples, seed=args.seed, method=args.method,
                              optimise=not args.no_optimise, n_starts=args.starts, progress=update)
    data = res.to_dict()
    if out_dir is not None:
        (out_dir / "check.json").write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        ax = res.plot(model)
        ax.figure.savefig(out_dir / "worst_configuration.png", dpi=130, bbox_inches="tight")
        plt.close(ax.figure)
    return res, data


def print_check(res, sc) -> None:
    out = _common.console()
    colour = "green" if res.holds else "red"
    out.print(f"[bold]{escape_markup(sc.name)}[/bold], k = {res.k:g}, K = {res.K:g}")
    out.print(f"region: {res.region.describe(sc)}")
    out.print(f"[{colour}]S(q) > 0 {res.verdict.upper()}[/{colour}]: worst S = {res.worst_value:.6g} "
              f"({res.worst.kind}, from {res.worst.source}; |grad phi| = {res.worst.grad_norm:.3g}, "
              f"S / sum|grad_i phi||grad_i phi_i| = {res.worst.normalised:.3g})")
    gap, between = tightest_clearance(sc, res.worst_configuration)
    out.print(f"worst configuration {_config(res.worst_configuration)}: clearance {gap:.4g} ({escape_markup(between)})")
    out.print(f"samples: {res.n_samples} ({res.settings['method']}, seed {res.settings['seed']}); violating "
              f"{res.n_violating} ({100 * res.violating_fraction:.3g} %); near-critical negatives "
              f"{res.n_critical}; sampled minimum {res.sampled_min:.6g}; clustered probes {res.n_probes}, "
              f"violating {res.n_probe_violating}; IPOPT runs ending no better than their start (start kept) "
              f"{res.n_climbed}; {res.seconds:.2f} s")
    t = Table(title="worst configurations found by IPOPT (minimising S)")
    for col in ("#", "S", "kind", "|grad phi|", "S/scale", "from start S", "status", "configuration"):
        t.add_column(col)
    for n, c in enumerate(res.worst_cases[:6]):
        t.add_row(str(n + 1), f"{c.S:.6g}", c.kind, f"{c.grad_norm:.3g}", f"{c.normalised:.3g}",
                  f"{c.start_value:.4g}", c.status + (" (start kept)" if c.climbed else ""),
                  _config(c.configuration))
    out.print(t)
    a = Table(title="per agent: the smallest P_i = <grad_i phi, grad_i phi_i> found")
    for col in ("agent", "min P_i", "P_i < 0", "S there", "from", "configuration"):
        a.add_column(col)
    for row in res.agents:
        a.add_row(literal(row["agent"], limit=40), f"{row['min_P']:.6g}", "yes" if row["P_negative"] else "no",
                  f"{row['S_there']:.4g}", row["source"], _config(row["configuration"]))
    out.print(a)


def _config(q) -> str:
    return " ".join("(" + ", ".join(f"{x:.3f}" for x in row) + ")" for row in q)
