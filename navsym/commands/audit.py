"""``navsym audit``: every claim of the paper with its verdict, then the corrected k-bound.

The CLI is the composition root: it imports :mod:`derivations` (sympy verdicts) and, when it
exists, :mod:`proofs_check` (numeric evidence, ``run_all(scenario) -> list[dict]`` with keys
claim, equation, value, bound, configuration), both lazily.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json

import numpy as np

from ..bounds import corrected_k_details, paper_k_bound
from ..errors import NavsymError, ParameterError
from ..scenario import builtin_scenarios, load_scenario
from . import _common


class AuditOutputError(NavsymError, ValueError):
    """--out exists and --force was not given."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("audit", help="audit every claim of the paper: verdicts, corrections, counterexamples")
    p.add_argument("--format", choices=("md", "json", "html"), default="md", help="output format (default md)")
    p.add_argument("--out", default=None, help="write the report to this file instead of stdout")
    p.add_argument("--force", action="store_true", help="replace --out")
    _common.add_region_options(p, scenario_free=True)  # --epsilon: the same default as check (d/10)
    p.add_argument("--grad-floor", "--floor", dest="floor", type=_common.positive, default=0.1,
                   help="floor g on ||grad_i gamma_di|| assumed by the corrected bound (default 0.1; the bound "
                        "needs one, so unlike check there is no 'no floor' default)")
    p.set_defaults(func=run)


def load_evidence(scenario_names: list[str]) -> list[dict] | None:
    """Numeric evidence from proofs_check.run_all, or None when proofs_check is not installed."""
    try:
        mod = importlib.import_module("proofs_check")
    except ImportError:
        return None
    run_all = getattr(mod, "run_all", None)
    if run_all is None:
        return None
    out = []
    for name in scenario_names:
        for rec in run_all(load_scenario(name)):
            out.append({"scenario": name, **rec})
    return out


def load_closed_loop() -> dict | None:
    """Closed-loop evidence from proofs_check.closed_loop.run_all (runs, equilibria), or None if absent."""
    try:
        mod = importlib.import_module("proofs_check.closed_loop")
    except ImportError:
        return None
    return mod.run_all()


def closed_loop_records(cl: dict | None) -> list[dict]:
    """The closed-loop claims (collision avoidance at the paper's k, LaSalle's set) as audit records."""
    if not cl:
        return []
    from derivations.verdict import Check, verdict

    contacts = [r for r in cl["runs"] if r["contact_run"]]
    n_runs = sum(r["n_runs"] for r in cl["runs"])
    closest = min(cl["runs"], key=lambda r: r["stored start run"]["min inter-agent distance"])
    run_txt = "; ".join(f"{r['scenario']} k = {r['k']:g}: stored start {r['stored start run']['stop_reason']}, "
                        f"min inter-agent distance {r['stored start run']['min inter-agent distance']:.3g}, "
                        f"{r['n_converged']}/{r['n_runs']} converged, {r['n_phi_not_monotone']} with phi not monotone"
                        for r in cl["runs"])
    ca = verdict(
        "collision avoidance in closed-loop runs at the paper's k", "abstract, Sec. V",
        paper="collision avoidance is guaranteed (runs at k = 2 and k = 1.2)",
        correct=(f"{n_runs} runs (stored, perturbed and invariant-line starts): {len(contacts)} (scenario, k) pairs "
                 f"have a run that makes contact: "
                 + (", ".join(f"{r['scenario']} k = {r['k']:g} from the {r['contact_run']['start kind']} start "
                              f"(agents {'-'.join(r['contact_run']['pair'] or [])}, distance "
                              f"{r['contact_run']['min inter-agent distance']:.3g})" for r in contacts) or "none")
                 + ". " + run_txt
                 + ". Runs sample starts; the guarantee is refuted analytically (row 'collision avoidance is "
                   "guaranteed')"),
        refutes=[Check("a run stopped with a contact", bool(contacts), "evidence")] if contacts else None,
        holds=None if contacts else [Check(f"no contact in {n_runs} runs (not a proof of avoidance)", True,
                                           "evidence")],
        counterexample=contacts[0]["contact_run"] if contacts else None,
        explanation=f"navsym.simulate (adaptive Dormand-Prince, contact decided on each step's path); the closest "
                    f"encounter from a stored start is {closest['scenario']} at k = {closest['k']:g}.",
        module="proofs_check.closed_loop", evidence={"runs": cl["runs"]})
    eqs = [e for row in cl["equilibria"] for e in row["equilibria"]]
    stable = [e for e in eqs if e["n_unstable"] == 0]
    eq_txt = "; ".join(f"{row['scenario']} k = {row['k']:g}: {len(row['equilibria'])} (max real parts "
                       + ", ".join(f"{e['max real part']:.3g}" for e in row["equilibria"]) + ")"
                       for row in cl["equilibria"])
    conv = verdict(
        "convergence: what S = 0 contains (LaSalle)", "Prop. IV.3, Sec. VI",
        paper=("if the inner products are positive, phi decreases monotonically, 'implying that the system will "
               "eventually reach its desired configuration' (proof of Prop. IV.3)"),
        correct=("phi non-increasing gives convergence to the largest invariant set in {S = 0}, which contains "
                 f"equilibria of the decentralized flow other than the formation: {eq_txt}. "
                 + (f"{len(stable)} of them have no unstable eigenvalue" if stable else
                    "every one found has an eigenvalue with positive real part (a saddle), so the evidence refutes "
                    "convergence from every start but is consistent with the abstract's 'almost global' (not a "
                    "proof of it)")),
        refutes=[Check("equilibria with gamma_d > 0 and |u| < 1e-9 found (IPOPT + Newton)", bool(eqs), "evidence")],
        counterexample=({"scenario": cl["equilibria"][0]["scenario"], **{k: eqs[0][k] for k in
                         ("q", "gamma_d", "|u|", "max real part", "n_unstable")}} if eqs else None),
        explanation="IPOPT on ||u||^2 / (gamma_d + 1e-3) from seeded starts, Newton refinement on u = 0, "
                    "eigenvalues of du/dq; not exhaustive (evidence). For k > 2 the Prop. IV.3 family "
                    "(derivations.prop_iv3_family) has an equilibrium at V/X = 1.",
        module="proofs_check.closed_loop", evidence={"equilibria": cl["equilibria"]})
    return [ca.to_dict(), conv.to_dict()]


_FIELDS = ("positions", "edges", "obstacles", "R", "d", "k", "K", "lam")


def _differences(a, b) -> list[str]:
    out = []
    for f in _FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if f == "edges":
            same = len(x) == len(y) and all(i == k and j == l and np.array_equal(c, e)
                                            for (i, j, c), (k, l, e) in zip(x, y))
        else:
            same = np.shape(x) == np.shape(y) and np.array_equal(x, y)
        if not same:
            out.append(f)
    return out


def scenario_notes(scenario_names: list[str]) -> dict[str, dict[str, str]]:
    """notes[name][other]: how scenario ``name`` differs from an earlier ``other`` (labels duplicate evidence)."""
    scs = {name: load_scenario(name) for name in scenario_names}
    notes: dict[str, dict[str, str]] = {}
    for n, name in enumerate(scenario_names):
        notes[name] = {}
        for other in scenario_names[:n]:
            diff = _differences(scs[name], scs[other])
            if diff == ["k"]:
                text = (f"it differs from {other} only in k ({scs[name].k:g} vs {scs[other].k:g}); the lemma checks "
                        "do not involve k and the proposition check uses k = (23)")
            else:
                text = f"it differs from {other} in {', '.join(diff) or 'nothing'}"
            notes[name][other] = text
    return notes


def bound_rows(epsilon: float, floor: float) -> list[dict]:
    rows = []
    for name in builtin_scenarios():
        sc = load_scenario(name)
        det = corrected_k_details(sc, epsilon, floor, floor="gradient")
        rows.append({"scenario": name, "paper (23), delta = 0.1": paper_k_bound(sc, 0.1),
                     f"corrected k*, epsilon = {epsilon:g}, g = {floor:g}": det.k,
                     "gamma_max": det.gamma_max, "terms": det.terms})
    return rows


def bound_text(rows: list[dict], epsilon: float, floor: float) -> str:
    from derivations.corrected_bound import verdicts

    v = verdicts()[0]
    lines = ["## Corrected sufficient condition on k", "", v.correct, "",
             f"| scenario | paper (23), delta = 0.1 | corrected k*, epsilon = {epsilon:g}, g = {floor:g} |",
             "|---|---|---|"]
    for r in rows:
        vals = list(r.values())
        lines.append(f"| {vals[0]} | {vals[1]:.4g} | {vals[2]:.6g} |")
    return "\n".join(lines)


def is_audit_output(head: bytes) -> bool:
    """Whether the first bytes of a file are those of an audit navsym wrote (md, html or json)."""
    return (head.startswith(b"# Audit of the paper's claims") or b"<title>navsym audit</title>" in head
            or head.lstrip().startswith(b"[\n {"))


def run(args: argparse.Namespace) -> int:
    if not args.epsilon > 0 or not args.floor > 0:
        raise ParameterError(f"--epsilon and --floor must be > 0, got {args.epsilon!r} and {args.floor!r}")
    # Refused before the long part (an existing, unwritable or misplaced --out); written atomically.
    out_ctx = _common.output_file(args.out, args.force, own=is_audit_output) if args.out else contextlib.nullcontext()
    with out_ctx as tmp:
        text, n_claims = _audit_text(args)
        if tmp is not None:
            tmp.write_text(text + "\n", encoding="utf-8")
    if args.out:
        _common.console(stderr=True).print(f"wrote {args.out} ({n_claims} claims)", markup=False)
    else:
        print(text)
    return 0


def _audit_text(args: argparse.Namespace) -> tuple[str, int]:
    from derivations import report

    rows = bound_rows(args.epsilon, args.floor)  # first: bad --epsilon/--floor fail before the long part
    with _common.status("deriving every claim with sympy", enabled=args.out is not None):
        records = report.to_records()
    with _common.status("closed-loop runs and equilibria (proofs_check.closed_loop)", enabled=args.out is not None):
        records += closed_loop_records(load_closed_loop())
    evidence = load_evidence(builtin_scenarios())
    if args.format == "json":
        text = json.dumps(records, indent=1, default=str, allow_nan=False)
    else:
        section = bound_text(rows, args.epsilon, args.floor)
        notes = scenario_notes(builtin_scenarios())
        text = (report.to_markdown if args.format == "md" else report.to_html)(records, section, evidence, notes)
    return text, len(records)
