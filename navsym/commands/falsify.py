"""``navsym falsify SCENARIO --property P``: search for a start whose closed-loop run violates P.

Exit status: 1 falsified (a counterexample; for collision / workspace a contact confirmed by a
tight re-integration), 3 not falsified within the budget (undecided: never "verified"; a near
miss is not falsified), 2 bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import safeset_report
from ..errors import ParameterError
from ..falsify import DEFAULT_BUDGET, GLOBAL_METHODS, SearchSpace, falsify
from ..model import build_model
from ..properties import PROPERTIES, make_property
from ..validate import LIMITS, MAX_T_FINAL, SECONDS_EACH, check_count, check_number
from . import _common

FIGURES = ("trajectories", "distances", "clearances", "phi", "S")
EXIT_FALSIFIED, EXIT_UNDECIDED = 1, 3


def positive_int(flag: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ParameterError(f"argument {flag}: a positive integer, got {value!r}")
    return value


def write_run(tr, out_dir: Path, stem: str, animate: bool, closest: dict | None = None) -> list[str]:
    """Figures (``{stem}_{name}.png/.svg``) and, for planar runs, ``{stem}_animation.gif`` of one run.

    ``closest``: the confirmed closest approach, marked on the clearances figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .. import plot

    notes = []
    for name in FIGURES:
        if name == "trajectories" and tr.scenario.dim != 2:
            notes.append(f"{stem}_trajectories not written: the path plot is planar (dim = {tr.scenario.dim})")
            continue
        ax = plot.plot_clearances(tr, closest=closest) if name == "clearances" else getattr(plot, f"plot_{name}")(tr)
        plot.save_figure(ax.figure, out_dir / f"{stem}_{name}")
        plt.close(ax.figure)  # type: ignore[arg-type]  # an Axes' figure is a Figure here
    if animate:
        if tr.scenario.dim == 2:
            plot.animate(tr, out_dir / f"{stem}_animation.gif")
        else:
            notes.append(f"no animation: it is planar (dim = {tr.scenario.dim})")
    return notes


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("falsify", help="search starts (and k) for a run violating a closed-loop property",
                       description="Search starts (and k) for a run violating a closed-loop property. Exit status: "
                                   "1 falsified (a confirmed counterexample), 3 not falsified within the budget "
                                   "(undecided), 2 bad input.")
    _common.add_scenario_argument(p)
    p.add_argument("--property", required=True, choices=tuple(PROPERTIES), help="the property to falsify")
    p.add_argument("--k-range", type=float, nargs=2, metavar=("A", "B"), default=None,
                   help="also search k in [A, B]")
    p.add_argument("--budget", type=_common.count, default=DEFAULT_BUDGET,
                   help=f"adaptive simulations of the search (default {DEFAULT_BUDGET}, chosen by "
                        f"benchmarks/bench_falsify.py; at most {LIMITS['budget'].maximum}, {LIMITS['budget'].why})")
    p.add_argument("--around", type=float, default=None, metavar="SCALE",
                   help="search the scenario's start +- SCALE per coordinate (default: the whole workspace)")
    p.add_argument("--clearance", type=float, default=None,
                   help="every start keeps this distance to agents, obstacles and the boundary (default d/4)")
    p.add_argument("--t-final", type=float, default=20.0,
                   help=f"horizon (deadline for convergence; default 20; at most {MAX_T_FINAL:g})")
    p.add_argument("--method", choices=GLOBAL_METHODS, default="de",
                   help="global stage: differential evolution (default) or dual annealing")
    p.add_argument("--no-local", action="store_true", help="skip the local stage (fixed-step AD sensitivities)")
    p.add_argument("--seed", type=_common.count, default=0,
                   help="seed (default 0): same seed, same result on every executor")
    _common.add_executor_options(p)
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write falsify.json, summary.txt, the start as a scenario TOML, figures and an animation "
                        "(default falsify_SCENARIO_PROPERTY)")
    p.add_argument("--no-animation", action="store_true", help="do not write the animation")
    p.add_argument("--force", action="store_true", help="replace files of an earlier run in --out")
    _common.add_json_option(p)
    p.add_argument("--interpreted", action="store_true", help="CasADi's SX VM instead of compiled C")
    safeset_report.add_certificate_option(p)
    p.set_defaults(func=run)


def _out_files(animate: bool) -> list[str]:
    files = ["falsify.json", "summary.txt", "falsifying_start.toml", "closest_start.toml"]
    files += [f"run_{n}.{e}" for n in FIGURES for e in ("png", "svg")]
    return files + ["run_animation.gif"]  # always named: --force never leaves an old animation beside a new run


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    positive_int("--budget", args.budget)
    check_count("--budget", args.budget, LIMITS["budget"], seconds_each=SECONDS_EACH["budget"])
    check_number("--t-final", args.t_final, minimum=0.0, strict=True, maximum=MAX_T_FINAL)
    if args.clearance is not None:
        check_number("--clearance", args.clearance, minimum=0.0, maximum=sc.R)
    if args.around is not None:
        check_number("--around", args.around, minimum=0.0, strict=True, maximum=1e6)
    if args.k_range is not None:
        for v in args.k_range:
            check_number("--k-range", v, minimum=0.0, strict=True, maximum=1e300)
    if args.seed < 0:
        raise ParameterError(f"argument --seed: a non-negative integer, got {args.seed}")
    if args.workers is not None and args.workers < 0:
        raise ParameterError(f"argument --workers: a non-negative integer, got {args.workers}")
    header = safeset_report.certificate_for(args.certificate, sc)
    prop = make_property(args.property, t_final=args.t_final)
    space = SearchSpace(sc, clearance=args.clearance, around=args.around,
                        k_range=None if args.k_range is None else tuple(args.k_range))
    animate = not args.no_animation
    out = Path(args.out if args.out is not None else f"falsify_{sc.name}_{args.property}")
    with _common.output_dir(out, _out_files(animate), force=args.force) as staged:
        out_dir, final = staged.path, staged.final
        with _common.status("building the model", enabled=not args.json):
            model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
        with _common.status(f"falsifying {args.property} (budget {args.budget})", enabled=not args.json):
            res = falsify(model, prop, space, args.budget, seed=args.seed, method=args.method, local=not args.no_local,
                          workers=args.workers if args.scheduler is None else None, scheduler=args.scheduler)
        name = "falsifying_start.toml" if res.falsified else "closest_start.toml"
        scenario_file = out_dir / name
        shown_file = final / name
        scenario_file.write_text(res.scenario.to_toml())
        text = res.summary_text() + f"start written to {shown_file} (reproduce: navsym simulate {shown_file})\n"
        notes = write_run(res.trajectory, out_dir, "run", animate, closest=res.contact)
        d = {**res.to_dict(), "scenario_file": str(shown_file), "out": str(final)}
        if header is not None:
            if res.scenario.k != sc.k:  # a k-range search: the certificate is for the scenario's k only
                d["safe_set"] = {"inside": False, "reason": f"the start was found at k = {res.scenario.k:g}; the "
                                 f"certificate is for k = {sc.k:g}", "level": header["level"], "kind": "not covered"}
            else:
                d["safe_set"] = safeset_report.start_report(header, res.start)
            text += safeset_report.report_line(d["safe_set"])
        if notes:
            d["notes"] = notes
        _common.write_results(out_dir, "falsify", d, text)
    _common.print_results(args, d, text, staged.final)
    return EXIT_FALSIFIED if res.falsified else EXIT_UNDECIDED
