"""``navsym scenario new KIND --n N --out FILE``: write a generated formation scenario as TOML."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import formations
from ..errors import ParameterError
from ..scenario import GAIN_RANGE, K_RANGE
from ..scenario import MAX_AGENTS as _SCENARIO_MAX_AGENTS
from ..validate import check_int, check_number
from . import _common

MAX_AGENTS = _SCENARIO_MAX_AGENTS
"""Largest --n accepted: what :func:`navsym.load_scenario` reads back (about 17 MB of TOML)."""
#: Ranges of the float flags (checked before any arithmetic): lengths as a scenario file allows them,
#: with room for R ~ spacing sqrt(N); k and K as the scenario loader documents them.
SPACING_RANGE = (1e-6, 1e6)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help="generate scenarios (ring, grid, random geometric formation)")
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    new = actions.add_parser("new", help="write a generated formation scenario to a TOML file")
    new.add_argument("kind", choices=formations.KINDS, help="ring, grid (lattice) or random (geometric graph)")
    new.add_argument("--n", type=int, required=True, metavar="N",
                     help=f"number of agents, 2..{MAX_AGENTS} (what a scenario file may hold)")
    new.add_argument("--dim", type=int, choices=(2, 3), default=2, help="dimension (default 2)")
    new.add_argument("--spacing", type=float, default=None,
                     help=f"distance between neighbouring formation points (default 1.5 d; in [{SPACING_RANGE[0]:g}, "
                          f"{SPACING_RANGE[1]:g}])")
    new.add_argument("--d", type=float, default=0.2, help="sensing radius (default 0.2)")
    new.add_argument("--k", type=float, default=2.0, help="tuning parameter k (default 2)")
    new.add_argument("--K", type=float, default=1.0, help="gain K (default 1)")
    new.add_argument("--perturbation", type=float, default=0.1,
                     help="start = formation + uniform noise of this many spacings (default 0.1, < 0.5)")
    new.add_argument("--degree", type=float, default=4.0, help="random: mean formation degree aimed at")
    new.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    new.add_argument("--name", default=None, help="scenario name (default KIND_N_DIMd)")
    new.add_argument("--out", required=True, metavar="FILE", help="the TOML file to write")
    new.add_argument("--force", action="store_true", help="overwrite an existing FILE")
    new.add_argument("--json", action="store_true", help="print a JSON summary instead of text")
    new.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not 2 <= args.n <= MAX_AGENTS:
        raise ParameterError(f"argument --n: must be in 2..{MAX_AGENTS} (what a scenario file may hold), got {args.n}")
    if args.spacing is not None:
        check_number("--spacing", args.spacing, minimum=SPACING_RANGE[0], maximum=SPACING_RANGE[1])
    check_number("--d", args.d, minimum=SPACING_RANGE[0], maximum=SPACING_RANGE[1])
    check_number("--k", args.k, minimum=K_RANGE[0], maximum=K_RANGE[1])
    check_number("--K", args.K, minimum=GAIN_RANGE[0], maximum=GAIN_RANGE[1])
    check_number("--perturbation", args.perturbation, minimum=0.0, maximum=0.5)
    check_number("--degree", args.degree, minimum=0.0, strict=True, maximum=float(args.n - 1))
    check_int("--seed", args.seed, minimum=0, maximum=2**63 - 1)
    out = Path(args.out)
    # One atomic writer (navsym.fsout): refused before the generation (a file navsym did not write, a
    # device, a FIFO, a symbolic link, a directory), staged beside FILE and moved into place.
    with _common.output_file(out, args.force, own=is_scenario_toml) as tmp:
        kw = dict(spacing=args.spacing, d=args.d, k=args.k, K=args.K, perturbation=args.perturbation,
                  seed=args.seed, name=args.name)
        if args.kind == "random":
            kw["degree"] = args.degree
        with _common.status(f"generating a {args.kind} of {args.n} agents", enabled=not args.json):
            sc = formations.generate(args.kind, args.n, args.dim, **kw)
            text = sc.to_toml()
        tmp.write_text(text)
    summary = {"out": str(out), "name": sc.name, "kind": args.kind, "n_agents": sc.n_agents, "dim": sc.dim,
               "edges": len(sc.edges), "R": sc.R, "d": sc.d, "k": sc.k, "K": sc.K}
    if args.json:
        _common.print_json(summary)
    else:
        _common.console().print(f"wrote {out}: {sc.name}, {sc.n_agents} agents, {len(sc.edges)} edges, "
                                f"dim {sc.dim}, R = {sc.R:.6g}, d = {sc.d:g}, k = {sc.k:g}", markup=False)
    return 0


def is_scenario_toml(head: bytes) -> bool:
    """Whether the first bytes of a file are those of a scenario navsym wrote (``Scenario.to_toml``)."""
    return head.startswith(b"name = \"") and b"\ndim = " in head[:4096]
