"""``navsym show SCENARIO``: the scenario, its graph, and the model at the start."""

from __future__ import annotations

import argparse

import numpy as np
from rich.table import Table
from rich.text import Text

from ..model import build_model
from ..textsafe import escape_markup, literal
from . import _common


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("show", help="print a scenario, its graph, phi at the start and the decentralization map")
    _common.add_scenario_argument(p)
    p.add_argument("--interpreted", action="store_true", help="use CasADi's SX VM instead of compiling C")
    p.add_argument("--toml", action="store_true", help="print the scenario as TOML and stop")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    out = _common.console()
    if args.toml:
        out.print(sc.to_toml(), end="", markup=False)
        return 0
    with _common.status("building the model"):
        model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
    names = [literal(nm, limit=40) for nm in sc.agent_names]  # untrusted: printed verbatim, never as markup
    out.print(f"[bold]scenario {escape_markup(sc.name)}[/bold]: N = {sc.n_agents} agents in R^{sc.dim}, "
              f"s = {sc.n_obstacles} obstacles, R = {sc.R:g}, d = {sc.d:g}, k = {sc.k:g}, "
              f"K = {sc.K:g}, lambda = {sc.lam:.10g}" + (" (default (1+d^4)/d^4)" if sc.lam_override is None else ""))
    if model.build_info is not None:
        out.print(f"model: compiled C, {model.build_info.describe()}")
    else:
        out.print("model: interpreted (CasADi SX virtual machine)")
    if sc.notes.strip():
        out.print(literal(sc.notes.strip(), style="dim"))

    q = sc.positions
    grad = model.grad_phi(q)
    u = model.u(q)
    deps = model.dependencies(q)
    allowed = model.allowed_dependencies(q)
    t = Table(title="agents at the initial configuration")
    for col in ("agent", "position", "n_i", "neighbours N_i", "phi_i", "|grad_i phi|", "|u_i|",
                "u_i depends on", "allowed"):
        t.add_column(col)
    for i in range(sc.n_agents):
        t.add_row(
            names[i], _vec(q[i]), str(sc.degrees[i]),
            Text(", ").join(names[j] for j in sc.neighbours(i)) or "-",
            f"{model.phi_i(q, i):.6g}", f"{np.linalg.norm(grad[i]):.6g}", f"{np.linalg.norm(u[i]):.6g}",
            Text(", ").join(names[j] for j in sorted(deps[i])),
            Text("ok " if deps[i] <= allowed[i] else "VIOLATION ")
            + Text(", ").join(names[j] for j in sorted(allowed[i])),
        )
    out.print(t)
    e = Table(title="formation graph (label ||q_i - q_j - c_ij||^2)")
    for col in ("edge", "offset c_ij", "label at start"):
        e.add_column(col)
    for i, j, c in sc.edges:
        e.add_row(Text.assemble(names[i], " -> ", names[j]), _vec(c), f"{float(np.sum((q[i] - q[j] - c) ** 2)):.6g}")
    out.print(e)
    if sc.n_obstacles:
        out.print("obstacles: " + ", ".join(_vec(p) for p in sc.obstacles))
    out.print(f"phi = {model.phi(q):.10g}   gamma_d = {model.gamma_d(q):.10g}   beta = {model.beta(q):.10g}   "
              f"|grad phi| = {np.linalg.norm(grad):.10g}   S = {model.S(q):.10g}")
    return 0


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"
