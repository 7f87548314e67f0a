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
    from ..decisions import FAILING, decide_row

    out = []
    for name in scenario_names:
        sc = load_scenario(name)
        for rec in run_all(sc):
            rec["decision"] = decide_row(rec, sc.d)   # at a stated tolerance (navsym.decisions)
            rec["holds"] = rec["decision"] not in FAILING and rec["decision"] != "undecided"
            out.append({"scenario": name, **rec})
    return out


def load_closed_loop() -> dict | None:
    """The closed-loop findings of every built-in (falsify, montecarlo), or None without proofs_check
    (the audit's closed-loop rows need the derivations' Check/verdict types and proofs_check)."""
    try:
        importlib.import_module("proofs_check.closed_loop")
    except ImportError:
        return None
    return {"findings": collision_findings(builtin_scenarios())}


AUDIT_FALSIFY_BUDGET = 150
"""Simulations of the audit's falsify search per built-in (navsym falsify's default is 400)."""
AUDIT_MONTECARLO_RUNS = 100
"""Random starts of the audit's Monte Carlo per built-in."""
AUDIT_SAFE_SET_TIME = 10.0
"""Seconds of the audit's safe-set level search per built-in (`navsym certify --safe-set` searches
until its own time limit; a shorter search certifies a smaller level, never a wrong one)."""


def safe_set_finding(scenario) -> dict | None:
    """What navsym certify --safe-set proves at the scenario's own k (navsym.certify.safeset), or None
    when nothing is certified within :data:`AUDIT_SAFE_SET_TIME`."""
    from ..certify.safeset import safe_set_summary
    from ..errors import NavsymError

    try:
        s = safe_set_summary(scenario, time_limit=AUDIT_SAFE_SET_TIME)
    except NavsymError:
        return None
    if s.get("verdict") != "certified":
        return None
    # and at the proved k: the aggregate bound on the scenario's default region (a certificate, kbound)
    from ..bounds import aggregate_k_bound
    from ..region import default_region

    try:
        k_proved = float(aggregate_k_bound(scenario, default_region(scenario)).k)
        at = safe_set_summary(scenario, k=k_proved, time_limit=AUDIT_SAFE_SET_TIME)
        s["at_proved_k"] = at if at.get("verdict") == "certified" else {"k": k_proved, "verdict": at.get("verdict")}
    except (NavsymError, ValueError, OverflowError):
        s["at_proved_k"] = None
    return s


def safe_set_text(name: str, s: dict) -> str:
    """One sentence of what a certified safe set proves (docs/maths.md section 10)."""
    return (f"{name} k = {s['k']:g}: every run starting with phi < {s['level']:.4g} and its centroid within the "
            f"certified disc reaches the formation with no agent-agent, agent-obstacle or agent-boundary contact "
            f"(proof, navsym certify --safe-set; contact ceiling min g_ij / e = {s['level_max']:.4g}); the "
            f"scenario's own start is {'inside' if s['start_covered'] else 'not inside'} it"
            + (f"; at the proved k = {s['at_proved_k']['k']:.6g} (aggregate bound) the certified level is "
               f"{s['at_proved_k']['level']:.4g}" if (s.get("at_proved_k") or {}).get("level") is not None else ""))


def collision_findings(names: list[str]) -> list[dict]:
    """navsym.falsify (collision, whole workspace) and navsym.montecarlo on each built-in at its own k.

    Each row's ``certified`` is what ``navsym certify --safe-set`` proves at that k
    (:func:`safe_set_finding`), or None.
    """
    from ..falsify import falsify
    from ..model import build_model
    from ..montecarlo import montecarlo

    out = []
    for name in names:
        m = build_model(load_scenario(name))
        f = falsify(m, "collision", budget=AUDIT_FALSIFY_BUDGET, seed=0, neighbourhood=())
        mc = montecarlo(m, AUDIT_MONTECARLO_RUNS, seed=0, phi_rise=False)
        out.append({"scenario": name, "k": float(m.scenario.k), "falsified": bool(f.falsified),
                    "runs": int(f.runs), "contact": f.contact, "start": f.start.tolist(),
                    "montecarlo": {"runs": mc.runs, **mc.counts, "near_misses": mc.near_misses,
                                   "smallest distance": float(mc.min_distance.min())},
                    "certified": safe_set_finding(m.scenario)})
    return out


def collision_verdict(findings: list[dict]):
    """Collision avoidance judged from falsify and montecarlo (see :func:`collision_findings`)."""
    from derivations.verdict import Check, verdict

    hit = [r for r in findings if r["falsified"] or r["montecarlo"]["contact"]]

    def one(r: dict) -> str:
        c = r["contact"] or {}
        mc = r["montecarlo"]
        found = (f"falsify ({r['runs']} runs): contact confirmed ({c.get('label')} at t = {c.get('time', 0):.4g})"
                 if r["falsified"] else
                 f"falsify ({r['runs']} runs): {c.get('verdict', 'no contact')} (closest {c.get('distance', 0):.3g})")
        return (f"{r['scenario']} k = {r['k']:g}: {found}; montecarlo: {mc['contact']} contacts, {mc['near_misses']} "
                f"near misses, {mc['stalled']} stalled, {mc['converged']} converged of {mc['runs']} random starts")
    text = "; ".join(one(r) for r in findings)
    cert = [r for r in findings if r.get("certified")]
    return verdict(
        "collision avoidance in closed-loop runs at the scenario's k", "abstract, Sec. V",
        paper="collision avoidance is guaranteed (runs at k = 2 and k = 1.2)",
        correct=(f"{text}. " + (f"A confirmed contact refutes avoidance for {', '.join(r['scenario'] for r in hit)} "
                                "(a tight re-integration reaches the contact; evidence). " if hit else
                                "No confirmed contact (not a proof of avoidance). ")
                 + ("What is proved instead, on certified safe sets: "
                    + "; ".join(safe_set_text(r["scenario"], r["certified"]) for r in cert) + ". " if cert else "")
                 + "The guarantee is refuted analytically (row 'collision avoidance is guaranteed')"),
        refutes=[Check("a confirmed contact (navsym falsify / montecarlo)", True, "evidence")] if hit else None,
        holds=None if hit else [Check("no confirmed contact found (not a proof of avoidance)", True, "evidence")],
        counterexample=({"scenario": hit[0]["scenario"], "start": hit[0]["start"], "contact": hit[0]["contact"]}
                        if hit else None),
        explanation=(f"navsym.falsify (collision, whole workspace, budget {AUDIT_FALSIFY_BUDGET}, seed 0; contacts "
                     f"confirmed by a tight re-integration) and navsym.montecarlo ({AUDIT_MONTECARLO_RUNS} random "
                     "starts, seed 0) on every built-in at its own k: the same searches as the commands."),
        module="navsym.falsify", evidence={"findings": findings})


def closed_loop_records(cl: dict | None) -> list[dict]:
    """The closed-loop claims (collision avoidance, LaSalle's set) as audit records, computed from
    navsym's falsify, montecarlo and equilibria on every built-in."""
    if not cl:
        return []
    findings = cl.get("findings")
    if findings is None:
        findings = collision_findings(builtin_scenarios())
    ca = collision_verdict(findings)
    mc = {r["scenario"]: r["montecarlo"] for r in findings}
    safe = {r["scenario"]: r["certified"] for r in findings if r.get("certified")}
    conv = convergence_verdict(equilibria_results(builtin_scenarios()), montecarlo=mc, safe_sets=safe)
    return [ca.to_dict(), conv.to_dict()]


EQUILIBRIA_STARTS = 50
"""Random starts per built-in of the audit's equilibrium search: the default of `navsym equilibria`."""


def equilibria_results(names: list[str]) -> list:
    """navsym.find_equilibria on each built-in at its own k (the same search as ``navsym equilibria``)."""
    from ..equilibria import find_equilibria
    from ..model import build_model

    return [find_equilibria(build_model(load_scenario(n)), EQUILIBRIA_STARTS, seed=0, basin_radii=())
            for n in names]


def convergence_verdict(results: list, prove: bool = True, montecarlo: dict | None = None,
                        safe_sets: dict | None = None):
    """The convergence claim judged from equilibrium searches (navsym.equilibria.EquilibriaResult list).

    A stable equilibrium other than the formation has an open basin that never reaches the
    formation: it refutes almost global convergence for that scenario (evidence: the equilibrium
    and its eigenvalues are computed in floating point; ``certified`` is the hook for a rigorous
    existence-and-stability proof, None until one is attached).  With ``prove`` each stable one is
    put to :func:`navsym.equilibrium_proof.prove_stable_equilibrium` (Krawczyk and Lyapunov in
    arb); a proved one makes the refutation a proof.  ``safe_sets`` (scenario name -> the
    :func:`safe_set_finding` dict) adds what is proved: convergence from every start of a certified
    safe set, and the certified level against the equilibria's phi.
    """
    from derivations.verdict import Check, verdict

    rows, stable_rows = [], []
    for res in results:
        sc = res.scenario
        kinds: dict[str, int] = {}
        for e in res.equilibria:
            kinds[e.kind] = kinds.get(e.kind, 0) + 1
        stable = [e for e in res.equilibria if e.kind == "stable"]
        proofs = {}
        if stable and prove:
            from ..equilibrium_proof import prove_stable_equilibrium
            from ..model import build_model

            m = build_model(sc)
            proofs = {id(e): prove_stable_equilibrium(m, e.configuration).to_dict() for e in stable}
        row = {"scenario": sc.name, "k": float(sc.k), "starts": res.starts, "found": len(res.equilibria),
               "kinds": kinds, "certified": None,
               "equilibria": [{"kind": e.kind, "phi": float(e.phi), "gamma_d": float(e.gamma_d),
                               "max real part": float(np.max(e.eigenvalues.real)),
                               "eigenvalues": [[float(z.real), float(z.imag)] for z in e.eigenvalues],
                               "q": e.configuration.tolist(), "proof": proofs.get(id(e))} for e in res.equilibria]}
        row["proved stable"] = sum(1 for p in proofs.values() if p["status"] == "proved")
        rows.append(row)
        if stable:
            stable_rows.append((row, stable))
    desc = "; ".join(
        f"{r['scenario']} k = {r['k']:g}: {r['found']} from {r['starts']} starts ("
        + (", ".join(f"{v} {kd}" for kd, v in sorted(r["kinds"].items())) or "none") + ")"
        for r in rows)
    if montecarlo:
        desc += ". Monte Carlo: " + "; ".join(
            f"{name}: {c['stalled']} of {c['runs']} random starts stalled, {c['converged']} converged"
            for name, c in montecarlo.items())
    if stable_rows:
        names = ", ".join(r["scenario"] for r, _ in stable_rows)
        detail = "; ".join(
            f"{r['scenario']}: " + ", ".join(f"phi {e.phi:.4g}, max Re(eig) {float(np.max(e.eigenvalues.real)):.3g}"
                                              for e in st) for r, st in stable_rows)
        n_proved = sum(r["proved stable"] for r, _ in stable_rows)
        strength = (f"proof: {n_proved} of them proved in arb (Krawczyk existence in a box of radius 1e-8, "
                    "gamma_d > 0, Lyapunov stability by interval Cholesky)" if n_proved else
                    "evidence: floating-point equilibria and eigenvalues; no arb proof succeeded")
        correct = (f"phi non-increasing gives convergence to the largest invariant set in {{S = 0}}; navsym equilibria "
                   f"finds stable equilibria other than the formation ({detail}), each with an open basin that never "
                   f"reaches the formation: almost global convergence is refuted for {names} ({strength}). "
                   f"All found: {desc}")
        refutes = [Check(f"stable non-formation equilibrium proved in arb ({names})", True, "proof")] if n_proved \
            else [Check(f"stable non-formation equilibria found ({names})", True, "evidence")]
        cex = {"scenario": stable_rows[0][0]["scenario"], "q": stable_rows[0][1][0].configuration.tolist(),
               "phi": float(stable_rows[0][1][0].phi),
               "eigenvalues": [[float(z.real), float(z.imag)] for z in stable_rows[0][1][0].eigenvalues]}
    else:
        n = sum(r["found"] for r in rows)
        correct = ("phi non-increasing gives convergence to the largest invariant set in {S = 0}, which contains "
                   f"equilibria other than the formation: {desc}. "
                   + ("None found is stable (each has an eigenvalue with positive real part), so the evidence refutes "
                      "convergence from every start but is consistent with almost global convergence (not a proof)"
                      if n else "none was found (evidence, not a proof that there are none)"))
        refutes = [Check("non-formation equilibria found (navsym equilibria)", True, "evidence")] if n else []
        cex = None
    if safe_sets:
        below = [(r["scenario"], e["phi"]) for r in rows for e in r["equilibria"]
                 if r["scenario"] in safe_sets and e["phi"] < safe_sets[r["scenario"]]["level"]]
        correct += (". Proved convergence: " + "; ".join(safe_set_text(n, s_) for n, s_ in safe_sets.items())
                    + (". Every non-formation equilibrium found has phi above its scenario's certified level"
                       if not below else ". Equilibria with phi below a certified level, so outside the set's centroid "
                       f"condition (some agent within d of an obstacle or the wall, where the proof does not reach): "
                       f"{below}"))
    return verdict(
        "convergence: what S = 0 contains (LaSalle)", "Prop. IV.3, Sec. VI",
        paper=("if the inner products are positive, phi decreases monotonically, 'implying that the system will "
               "eventually reach its desired configuration' (proof of Prop. IV.3); the abstract claims almost global "
               "convergence"),
        correct=correct, refutes=refutes or None, counterexample=cex,
        holds=None if refutes else [Check("no non-formation equilibrium found (not a proof)", True, "evidence")],
        explanation=(f"navsym.find_equilibria (Levenberg-Marquardt with the AD Jacobian from {EQUILIBRIA_STARTS} "
                     "random starts and the ends of stalled runs, Newton refinement, eigenvalues of du/dq) on every "
                     "built-in at its own k; the same search as `navsym equilibria`. Not exhaustive (evidence)."),
        module="navsym.equilibria", evidence={"equilibria": rows, "montecarlo": montecarlo, "safe_sets": safe_sets})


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
    from ..paperchecks import load

    report = load("derivations.report")  # installed as navsym.derivations; the short names resolve to it

    rows = bound_rows(args.epsilon, args.floor)  # first: bad --epsilon/--floor fail before the long part
    with _common.status("deriving every claim with sympy", enabled=args.out is not None):
        records = report.to_records()
    with _common.status("closed-loop findings: falsify, montecarlo, equilibria", enabled=args.out is not None):
        records += closed_loop_records(load_closed_loop())
    evidence = load_evidence(builtin_scenarios())
    if args.format == "json":
        text = json.dumps(records, indent=1, default=str, allow_nan=False)
    else:
        section = bound_text(rows, args.epsilon, args.floor)
        notes = scenario_notes(builtin_scenarios())
        text = (report.to_markdown if args.format == "md" else report.to_html)(records, section, evidence, notes)
    return text, len(records)
