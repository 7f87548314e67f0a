"""``navsym codegen SCENARIO --out DIR``: the standalone per-agent controller in C."""

from __future__ import annotations

import argparse

from ..embedded import generate_controller, operation_counts
from ..errors import NavsymError
from ..validate import LIMITS, check_count
from . import _common


class CodegenOptionError(NavsymError, ValueError):
    """A codegen option is invalid for this scenario (exit 2)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "codegen",
        help="write dependency-free C99 for the per-agent controller u_i (one function for every agent)",
    )
    _common.add_scenario_argument(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--precision", choices=("double", "float"), default="double",
                   help="arithmetic of the generated code (default: double)")
    p.add_argument("--max-neighbours", type=_common.count, default=None, metavar="M",
                   help="neighbour-slot capacity (default: the most edges at one agent; at most 4096)")
    p.add_argument("--max-sensed-agents", type=_common.count, default=None, metavar="A",
                   help="sensed-agent capacity (default: N - 1; at most 4096)")
    p.add_argument("--max-sensed-obstacles", type=_common.count, default=None, metavar="B",
                   help="sensed-obstacle capacity (default: the number of obstacles; at most 4096)")
    p.add_argument("--prefix", default="navctrl", help="prefix of C identifiers and file names")
    p.add_argument("--constants", choices=("baked", "runtime"), default="baked",
                   help="compile R, d, k, K, lambda in, or pass them at run time (default: baked)")
    p.add_argument("--scratch", choices=("stack", "caller"), default="stack",
                   help="kernel temporaries as C locals, or in a caller-provided work array")
    p.add_argument("--force", action="store_true", help="replace files of an earlier run in --out")
    _common.add_json_option(p)
    p.set_defaults(func=run)


def _scenario_arg(given: str) -> str:
    """The scenario as the header's regenerate command names it: a built-in name, or the file's absolute path."""
    import os

    from ..scenario import builtin_scenarios

    return given if given in builtin_scenarios() and not os.path.exists(given) else os.path.abspath(given)


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    for flag in ("max_neighbours", "max_sensed_agents", "max_sensed_obstacles"):
        if getattr(args, flag) is not None:  # bounded: every slot is a fixed table row of the C code
            check_count("--" + flag.replace("_", "-"), getattr(args, flag), LIMITS["slots"])
    try:
        gc = generate_controller(
            sc, precision=args.precision, max_neighbours=args.max_neighbours,
            max_sensed_agents=args.max_sensed_agents, max_sensed_obstacles=args.max_sensed_obstacles,
            prefix=args.prefix, constants=args.constants, scratch=args.scratch,
            scenario_arg=_scenario_arg(args.scenario),
        )
    except NavsymError as exc:
        raise CodegenOptionError(str(exc)) from None
    with _common.output_dir(args.out, gc.files, force=args.force) as staged:
        gc.write(staged.path)
    out = staged.final
    paths = [out / name for name in gc.files]
    counts = operation_counts(gc.function)
    summary = {
        "scenario": sc.name, "files": [str(p) for p in paths], "precision": gc.precision,
        "constants": gc.constants, "scratch": gc.scratch, "dim": gc.dim,
        "max_neighbours": gc.max_neighbours, "max_sensed_agents": gc.max_sensed_agents,
        "max_sensed_obstacles": gc.max_sensed_obstacles, "work_size": gc.work_size,
        "operations": counts,
    }
    if args.json:
        _common.print_json(summary)
        return 0
    con = _common.console()
    # Names are untrusted text: printed literally (no rich markup).
    con.print(f"wrote {', '.join(p.name for p in paths)} to {out}", markup=False, highlight=False)
    con.print(f"controller {gc.prefix}_u for scenario {sc.name}: {gc.precision}, n = {gc.dim}, "
              f"slots: {gc.max_neighbours} neighbours, {gc.max_sensed_agents} agents, "
              f"{gc.max_sensed_obstacles} obstacles; {counts['total']} operations "
              f"({counts['div']} div, {counts['sqrt']} sqrt, {counts['exp']} exp, {counts['pow']} pow)",
              markup=False, highlight=False)
    return 0
