"""``navsym montecarlo SCENARIO --runs N``: outcome shares of random collision-free starts.

Exit status 0 every run converged, 1 contacts, stalls, departures or failed runs found
(sampling evidence), 2 bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import safeset_report
from ..errors import ParameterError
from ..model import build_model
from ..montecarlo import montecarlo
from ..validate import LIMITS, MAX_T_FINAL, SECONDS_EACH, check_count, check_number
from . import _common
from .falsify import positive_int

HISTOGRAMS = ("hist_t_converged", "hist_min_distance", "hist_phi_rise")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("montecarlo", help="simulate random collision-free starts; outcome shares with Wilson "
                       "intervals", description="Simulate random collision-free starts; outcome shares with Wilson "
                       "intervals. Exit status: 0 every run converged, 1 contacts, stalls, departures or failed runs "
                       "found, 2 bad input.")
    _common.add_scenario_argument(p)
    p.add_argument("--runs", type=_common.count, required=True,
                   help=f"number of random starts (at most {LIMITS['runs'].maximum}, {LIMITS['runs'].why})")
    p.add_argument("--seed", type=_common.count, default=0,
                   help="seed (default 0): same seed, same counts on every executor")
    p.add_argument("--t-final", type=float, default=20.0,
                   help=f"horizon of each run (default 20; at most {MAX_T_FINAL:g})")
    p.add_argument("--clearance", type=float, default=None,
                   help="starts keep this distance to agents, obstacles and the boundary (default d/4)")
    p.add_argument("--keep-worst", type=_common.count, default=5,
                   help="runs closest to contact kept as scenarios (default 5; at most "
                        f"{LIMITS['keep_worst'].maximum})")
    _common.add_executor_options(p)
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write montecarlo.json, summary.txt, histograms and the worst runs as scenario TOMLs "
                        "(default montecarlo_SCENARIO)")
    p.add_argument("--force", action="store_true", help="replace files of an earlier run in --out")
    _common.add_json_option(p)
    p.add_argument("--interpreted", action="store_true", help="CasADi's SX VM instead of compiled C")
    safeset_report.add_certificate_option(p)
    p.add_argument("--in-set", action="store_true",
                   help="with --certificate: draw the starts inside the certified set (rejection, proved in arb)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    positive_int("--runs", args.runs)
    positive_int("--keep-worst", args.keep_worst + 1)
    check_count("--runs", args.runs, LIMITS["runs"], minimum=1, seconds_each=SECONDS_EACH["runs"])
    check_count("--keep-worst", args.keep_worst, LIMITS["keep_worst"])
    check_number("--t-final", args.t_final, minimum=0.0, strict=True, maximum=MAX_T_FINAL)
    if args.clearance is not None:
        check_number("--clearance", args.clearance, minimum=0.0, maximum=sc.R)
    if args.seed < 0:
        raise ParameterError(f"argument --seed: a non-negative integer, got {args.seed}")
    if not (args.t_final > 0 and np.isfinite(args.t_final)):
        raise ParameterError(f"argument --t-final: a positive number, got {args.t_final}")
    if args.workers is not None and args.workers < 0:
        raise ParameterError(f"argument --workers: a non-negative integer, got {args.workers}")
    header = safeset_report.certificate_for(args.certificate, sc)
    if args.in_set and header is None:
        raise ParameterError("argument --in-set: needs --certificate FILE")
    given = safeset_report.sample_in_set(header, args.runs, seed=args.seed) if args.in_set else None
    out = Path(args.out if args.out is not None else f"montecarlo_{sc.name}")
    files = ["montecarlo.json", "summary.txt"] + [f"{h}.{e}" for h in HISTOGRAMS for e in ("png", "svg")]
    # Named generously, so --force replaces the whole set (no stale worst_N.toml of a larger earlier run).
    files += [f"worst_{i + 1}.toml" for i in range(max(args.keep_worst, 64))]
    with _common.output_dir(out, files, force=args.force) as staged:
        out_dir, final = staged.path, staged.final
        with _common.status("building the model", enabled=not args.json):
            model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
        with _common.status(f"simulating {args.runs} random starts", enabled=not args.json):
            res = montecarlo(model, args.runs, seed=args.seed, t_final=args.t_final, clearance=args.clearance,
                             keep_worst=args.keep_worst, workers=args.workers if args.scheduler is None else None,
                             scheduler=args.scheduler, starts=given)
        worst_files = []
        for rank in range(len(res.worst)):
            f = out_dir / f"worst_{rank + 1}.toml"
            f.write_text(res.worst_scenario(rank).to_toml())
            worst_files.append(str(final / f.name))
        _histograms(res, out_dir)
        d = res.to_dict()
        for w, f in zip(d["worst"], worst_files):
            w["scenario_file"] = f
        d["out"] = str(final)
        text = res.summary_text()
        if header is not None:
            from ..montecarlo import OUTCOMES

            d["safe_set"], extra = safeset_report.split_outcomes(header, res.starts, res.outcomes, OUTCOMES)
            d["safe_set"]["starts_drawn_in_set"] = bool(args.in_set)
            text += extra
        _common.write_results(out_dir, "montecarlo", d, text)
    _common.print_results(args, d, text, staged.final)
    return 0 if res.counts["converged"] == res.runs else 1


def _histograms(res, out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .. import plot

    data = (("hist_t_converged", res.t_converged[np.isfinite(res.t_converged)], "time to converge"),
            ("hist_min_distance", res.min_distance, "smallest agent-agent / agent-obstacle distance"),
            ("hist_phi_rise", res.phi_rise[np.isfinite(res.phi_rise)], "largest rise of phi along the run"))
    for name, x, label in data:
        fig, ax = plt.subplots(figsize=(5.5, 3.5))
        if x.size:
            ax.hist(x, bins=min(50, max(5, int(np.sqrt(x.size)))), color="0.35")
        else:
            ax.text(0.5, 0.5, "no runs", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.set_title(f"{res.scenario.name}: {x.size} of {res.runs} runs")
        fig.tight_layout()
        plot.save_figure(fig, out_dir / name)
        plt.close(fig)
