"""``navsym scenario new KIND --n N --out FILE``: write a generated formation scenario as TOML."""

from __future__ import annotations

import argparse
from pathlib import Path

from .. import formations
from ..errors import ParameterError
from . import _common

MAX_AGENTS = 1_000_000
"""Largest --n accepted (about 0.3 GB of TOML and minutes of generation at the limit)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help="generate scenarios (ring, grid, random geometric formation)")
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    new = actions.add_parser("new", help="write a generated formation scenario to a TOML file")
    new.add_argument("kind", choices=formations.KINDS, help="ring, grid (lattice) or random (geometric graph)")
    new.add_argument("--n", type=int, required=True, metavar="N",
                     help=f"number of agents, 2..{MAX_AGENTS}")
    new.add_argument("--dim", type=int, choices=(2, 3), default=2, help="dimension (default 2)")
    new.add_argument("--spacing", type=float, default=None,
                     help="distance between neighbouring formation points (default 1.5 d)")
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
        raise ParameterError(f"--n must be in 2..{MAX_AGENTS}, got {args.n}")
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
