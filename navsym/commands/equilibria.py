"""``navsym equilibria SCENARIO``: equilibria u(q) = 0 other than the formation, classified.

Exit status 0 no equilibrium other than the formation found, 1 non-formation equilibria found
(evidence), 2 bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import safeset_report
from ..equilibria import find_equilibria
from ..errors import ParameterError
from ..model import build_model
from ..validate import LIMITS, SECONDS_EACH, check_count, check_number
from . import _common
from .falsify import positive_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("equilibria", help="find equilibria u(q) = 0 other than the formation and classify them",
                       description="Find equilibria u(q) = 0 other than the formation and classify them. Exit "
                                   "status: 0 none found, 1 non-formation equilibria found, 2 bad input.")
    _common.add_scenario_argument(p)
    p.add_argument("--starts", default=50, type=_common.count,
                   help="random collision-free starts of the search for equilibria, u = 0 (default 50; at most "
                        f"{LIMITS['eq_starts'].maximum}, {LIMITS['eq_starts'].why})")
    p.add_argument("--seed", type=_common.count, default=0, help="seed of the starts (default 0)")
    p.add_argument("--residual", type=float, default=1e-10, help="report only points with ||u|| below this "
                   "(default 1e-10)")
    p.add_argument("--no-basin", action="store_true", help="skip the basin estimate of stable equilibria")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="write equilibria.json, summary.txt and one scenario TOML per equilibrium "
                        "(default equilibria_SCENARIO)")
    p.add_argument("--force", action="store_true", help="replace files of an earlier run in --out")
    _common.add_json_option(p)
    p.add_argument("--interpreted", action="store_true", help="CasADi's SX VM instead of compiled C")
    safeset_report.add_certificate_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    positive_int("--starts", args.starts)
    check_count("--starts", args.starts, LIMITS["eq_starts"], seconds_each=SECONDS_EACH["eq_starts"])
    check_number("--residual", args.residual, minimum=0.0, strict=True, maximum=1.0)
    if args.seed < 0:
        raise ParameterError(f"argument --seed: a non-negative integer, got {args.seed}")
    if not args.residual > 0:
        raise ParameterError(f"argument --residual: a positive number, got {args.residual}")
    header = safeset_report.certificate_for(args.certificate, sc)
    out = Path(args.out if args.out is not None else f"equilibria_{sc.name}")
    # Every file a run can write is named, so --force replaces the whole set (no stale equilibrium_N.toml).
    names = ["equilibria.json", "summary.txt", *(f"equilibrium_{i + 1}.toml" for i in range(args.starts))]
    with _common.output_dir(out, names, force=args.force) as staged:
        out_dir, final = staged.path, staged.final
        with _common.status("building the model", enabled=not args.json):
            model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
        with _common.status(f"searching equilibria from {args.starts} starts", enabled=not args.json):
            res = find_equilibria(model, args.starts, seed=args.seed, residual_tol=args.residual,
                                  basin_radii=() if args.no_basin else (0.01, 0.05))
        files = []
        for idx, e in enumerate(res.equilibria):
            f = out_dir / f"equilibrium_{idx + 1}.toml"
            f.write_text(sc.replace(positions=e.configuration, name=f"{sc.name}_equilibrium_{idx + 1}",
                                    notes=f"navsym equilibria: a {e.kind} equilibrium of {sc.name} (k = {sc.k:g}), "
                                          f"||u|| = {e.residual:.3g}, gamma_d = {e.gamma_d:.6g}.").to_toml())
            files.append(str(final / f.name))
        d = {**res.to_dict(), "scenario_files": files, "out": str(final)}
        text = res.summary_text()
        if header is not None:
            d["safe_set"], extra = safeset_report.equilibria_against_level(header, res.equilibria)
            text += extra
        _common.write_results(out_dir, "equilibria", d, text)
    _common.print_results(args, d, text, staged.final)
    return 1 if res.equilibria else 0
