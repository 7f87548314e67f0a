"""``navsym check SCENARIO``: search for violations of S(q) > 0 on a region (sampling + IPOPT).

Exit status like a linter: 0 when no violation was found (evidence, not proof), 1 when one was
found (the counterexample is printed), 2 for bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import json

from rich.table import Table

from ..check import check_condition
from ..model import build_model
from ..region import tightest_clearance as _dense_clearance
from ..results import fmt, fmt_config
from ..textsafe import escape_markup, literal
from . import _common

CHECK_FILES = ("check.json", "worst_configuration.png")
EXIT_VIOLATED = 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="search for violations of the decrease condition S(q) > 0 on a region "
                                     "(exit 0: none found, 1: violated)")
    _common.add_scenario_argument(p)
    _common.add_region_options(p)
    _common.add_search_options(p)
    p.add_argument("--method", choices=("sobol", "random"), default="sobol", help="sampling (default sobol)")
    p.add_argument("--no-optimise", action="store_true", help="sampling only, no IPOPT (same as --starts 0)")
    _common.add_output_options(p, "check.json and worst_configuration.png")
    _common.add_json_option(p)
    p.add_argument("--interpreted", action="store_true", help="CasADi's SX VM instead of compiled C")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    region = _common.region_from_args(args, sc)
    _common.check_search_budget(args, sc)  # bad arguments fail before anything is built or written
    out_ctx = _common.output_dir(args.out, CHECK_FILES, args.force) if args.out else contextlib.nullcontext()
    with out_ctx as staged:
        res, data, model = _run_and_write(args, sc, region, None if staged is None else staged.path)
    out_dir = None if staged is None else staged.final
    if args.json:
        _common.print_json(data)
    else:
        print_check(res, sc)
        if out_dir is not None:
            _common.console().print(f"wrote {out_dir / 'check.json'} and {out_dir / 'worst_configuration.png'}",
                                    markup=False)
    return EXIT_VIOLATED if res.violated else 0


def _run_and_write(args: argparse.Namespace, sc, region, out_dir):
    with _common.status("building the model", enabled=not args.json):
        model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
    with _common.progress(f"check {escape_markup(sc.name)}") as update:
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
    return res, data, model


def tightest_clearance(sc, q):
    """The tightest clearance; in O(N log N) for large N (the pairwise list is N^2)."""
    if sc.n_agents <= 64:
        return _dense_clearance(sc, q)
    from ..sparse_check import sparse_tightest_clearance

    return sparse_tightest_clearance(sc, q)


def _config(sc, q) -> str:
    """The configuration as printed: every agent up to 64, else the agents near the tightest spot."""
    if sc.n_agents <= 64:
        return fmt_config(q)
    import numpy as np
    from scipy.spatial import cKDTree

    Q = np.asarray(q, dtype=float)
    dd, jj = cKDTree(Q).query(Q, k=2)
    i = int(np.argmin(dd[:, 1]))
    rb = sc.R - np.linalg.norm(Q, axis=1)
    if rb.min() < dd[i, 1]:
        i = int(np.argmin(rb))
    near = sorted(cKDTree(Q).query_ball_point(Q[i], sc.d))[:12]
    names = sc.agent_names
    shown = " ".join(f"{literal(names[j], limit=12)}:({Q[j, 0]:.3f}, " + ", ".join(f"{x:.3f}" for x in Q[j, 1:]) + ")"
                     for j in near)
    return (f"[{sc.n_agents} agents; those within d of the tightest spot: {shown}; the full configuration: "
            "--json or --out]")


def print_check(res, sc) -> None:
    """The human summary: verdict and evidence first, then the tables."""
    out = _common.console()
    out.print(f"[bold]{escape_markup(sc.name)}[/bold], k = {fmt(res.k)}, K = {fmt(res.K)}")
    out.print(f"region: {res.region.describe(sc)}", markup=False)
    if res.violated:
        w = res.worst
        gap, between = tightest_clearance(sc, w.configuration)
        out.print(f"[red]S(q) > 0 VIOLATED[/red]: S = {fmt(w.S, 4)} < 0 at {_config(sc, w.configuration)} "
                  f"(||grad phi|| = {fmt(w.grad_norm, 3)}: phi increases there; S/sum||grad_i phi|| "
                  f"||grad_i phi_i|| = {fmt(w.normalised, 3)}; clearance {fmt(gap, 3)}, "
                  f"{escape_markup(between)}; found by "
                  f"{w.source}{' from the ' + w.family + ' family' if w.family else ''})")
    else:
        out.print(f"[green]no violation of S(q) > 0 found[/green] ({res.evidence} evidence, not proof)")
        t = res.tightest
        if t is not None:
            out.print(f"closest approach off the formation set: margin S/||grad gamma_d||^2 = {fmt(t.margin, 3)} "
                      f"(S = {fmt(t.S, 3)}, gamma_d = {fmt(t.gamma_d, 3)}) at {_config(sc, t.configuration)}",
                      markup=False)
        if res.worst.on_formation:
            out.print("the smallest S found lies on the formation set, where S = 0 trivially: not a margin",
                      markup=False)
    out.print(f"searched: {res.searched()}; {res.n_violating} of {res.n_samples} samples and "
              f"{res.n_probe_violating} probes violate; {res.seconds:.1f} s", markup=False)
    t = Table(title="worst configurations found by IPOPT (minimising S)")
    for col in ("#", "S", "kind", "margin", "||grad phi||", "S/scale", "start S", "from family", "configuration"):
        t.add_column(col)
    for n, c in enumerate(res.worst_cases[:6]):
        margin = "on formation set" if c.on_formation else fmt(c.margin, 3)
        t.add_row(str(n + 1), fmt(c.S, 4), c.kind, margin, fmt(c.grad_norm, 3), fmt(c.normalised, 3),
                  fmt(c.start_value, 3), c.family or "samples", _config(sc, c.configuration))
    out.print(t)
    if res.agents:
        a = Table(title="per agent: the smallest P_i = <grad_i phi, grad_i phi_i> found")
        for col in ("agent", "min P_i", "P_i < 0", "S there", "from", "configuration"):
            a.add_column(col)
        for row in res.agents:
            a.add_row(literal(row["agent"], limit=40), fmt(row["min_P"], 4), "yes" if row["P_negative"] else "no",
                      fmt(row["S_there"], 3), row["source"], _config(sc, row["configuration"]))
        out.print(a)
