"""The ``navsym verify`` report: report.md plus a self-contained report.html (figures embedded).

:func:`run_verify` is the composition: build and compile, simulate, check the decrease
condition, compute the three k values, run the lemma checks of ``proofs_check``; then
:func:`write_report` writes the figures (PNG), ``report.md`` (linking them), ``report.html``
(the same content with the figures embedded as base64) and ``verify.json``.
"""

from __future__ import annotations

import base64
import html
import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .check import check_condition
from .evaluate import formation_tolerance
from .kbound import KBoundResult, default_delta, k_bounds
from .model import NavModel, build_model
from .plot import plot_configuration
from .region import Region, default_region, tightest_clearance
from .results import CheckResult, jsonable
from .scenario import Scenario
from .textsafe import mpl_text, one_line

__all__ = ["KBOUND_FIGURES", "REPORT_FILES", "VerifySettings", "run_verify", "write_report", "kbound_figures",
           "markdown_to_html"]

REPORT_FILES = ("report.md", "report.html", "verify.json", "fig_trajectory.png", "fig_simulation.png",
                "fig_worst_configuration.png", "fig_kbound_epsilon.png", "fig_kbound_trail.png",
                "fig_kbound_worst.png", "fig_equilibria.png", "fig_safe_set_phi.png")

#: The figures :func:`kbound_figures` writes, by key, after its prefix.
KBOUND_FIGURES = {"epsilon": "epsilon.png", "trail": "trail.png", "worst": "worst.png"}

Step = Callable[[str, float], None]


class VerifySettings(dict):
    """Settings of a verify run (a dict with defaults; every value lands in the report)."""

    # One budget for the condition search and the k search (as `navsym check` and `navsym kbound`):
    # the same region and budget give the same numbers in the report and on the command line.
    # The epsilon table (the empirical k at four more clearances) is `navsym kbound`'s; verify's
    # default run searches the region it reports on, so it stays a first command (see README).
    DEFAULTS = {"samples": 4096, "seed": 0, "n_starts": 8, "bisection_steps": 6, "epsilons": (),
                "lemma_samples": 2048, "t_final": 20.0, "certify_time": 20.0, "equilibria_starts": 50,
                "safe_set_time": 30.0}

    def __init__(self, **kw: Any):
        unknown = set(kw) - set(self.DEFAULTS)
        if unknown:
            raise TypeError(f"unknown verify settings: {sorted(unknown)}")
        super().__init__({**self.DEFAULTS, **kw})


def kbound_figures(model: NavModel, res: KBoundResult, out: Path, prefix: str = "kbound_") -> dict[str, Path]:
    """Figures of a k-bound result, named ``prefix`` + :data:`KBOUND_FIGURES`.

    ``epsilon``: empirical / corrected k against epsilon; ``trail``: the violations as k
    grows and the defeating configuration; ``worst``: the worst configurations found (agents,
    obstacles, -grad_i phi and -grad_i phi_i as arrows) at the largest failing k and at the
    empirical k.
    """
    import matplotlib.pyplot as plt

    files = {}
    sc = model.scenario
    fig, ax = plt.subplots(figsize=(6, 4))
    eps = [r["epsilon"] for r in res.epsilon_table]
    if not eps:
        ax.text(0.5, 0.5, "no epsilon table in this run\n(navsym kbound --epsilons E1 E2 ...)", ha="center",
                va="center", transform=ax.transAxes)
    for key, label, style in (("empirical_k", "empirical k (S > 0 not violated)", "o-"),
                              ("largest_failing_k", "largest failing k", "x--"),
                              ("aggregate_bound", "aggregate sound bound (proof)", "d-"),
                              ("corrected_bound", "per-agent corrected bound (proof)", "s-")):
        ys = [r.get(key) if r.get(key) is not None else np.nan for r in res.epsilon_table]
        if np.isfinite(ys).any():
            ax.plot(eps, ys, style, label=label)
    shown = [r[key] for r in res.epsilon_table for key in ("empirical_k", "largest_failing_k", "corrected_bound")
             if r[key] is not None]
    if shown and res.paper_bound > 100 * max(shown):
        # Far above the rest: a note, not a line ten empty decades up.
        ax.text(0.02, 0.97, f"paper (23): k > {res.paper_bound:.3g} (off this scale)", transform=ax.transAxes,
                va="top", fontsize=8, color="tab:red")
    else:
        ax.axhline(res.paper_bound, color="tab:red", lw=1, label=f"paper (23): {res.paper_bound:.3g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("clearance epsilon (length units of R)")
    ax.set_ylabel("k (dimensionless)")
    ax.set_title(f"{mpl_text(sc.name)}: k against the clearance (delta = {res.delta:g})", fontsize=10)
    ax.legend(fontsize=8)
    files["epsilon"] = out / f"{prefix}{KBOUND_FIGURES['epsilon']}"
    fig.savefig(files["epsilon"], dpi=120, bbox_inches="tight")
    plt.close(fig)

    trail = res.empirical.trail
    fig, ax = plt.subplots(figsize=(6, 4))
    if trail:
        ks = [t["k"] for t in trail]
        ax.semilogx(ks, [-t["worst_S"] for t in trail], "o-", label="-(worst S) at each failing k")
        ax.semilogx(ks, [t["clearance"] for t in trail], "s--", label="clearance of that configuration")
        ax.axhline(res.region.epsilon, color="0.5", lw=1, ls=":", label=f"epsilon = {res.region.epsilon:g}")
        ax.set_yscale("log")
        ax.set_xlabel("k")
        ax.set_ylabel("-S (1/time) and clearance (length)")
        ax.legend(fontsize=8)
        ax.set_title(f"{mpl_text(sc.name)}: violations as k grows", fontsize=10)
    else:
        ax.text(0.5, 0.5, "no violation found at any k", ha="center", transform=ax.transAxes)
        ax.axis("off")
    fig.tight_layout()
    files["trail"] = out / f"{prefix}{KBOUND_FIGURES['trail']}"
    fig.savefig(files["trail"], dpi=120, bbox_inches="tight")
    plt.close(fig)

    d = res.empirical.defeating
    panels = [(d, "defeating configuration at the largest failing k"),
              (res.empirical.at_k, "closest approach found at the empirical k (off the formation set)")]
    panels = [(p, what) for p, what in panels if p is not None]
    fig, axs = plt.subplots(1, max(len(panels), 1), figsize=(5.5 * max(len(panels), 1), 5), squeeze=False)
    for ax, (p, what) in zip(axs[0], panels):
        plot_configuration(model.with_k(p["k"]), np.array(p["configuration"]), ax=ax,
                           title=f"{what}\nk = {p['k']:.4g}: S = {p['S']:.3g} ({p['kind']}); clearance "
                                 f"{p['clearance']:.3g} ({p['clearance_between']})")
    if not panels:
        axs[0, 0].text(0.5, 0.5, "no configuration to show", ha="center", transform=axs[0, 0].transAxes)
        axs[0, 0].axis("off")
    fig.tight_layout()
    files["worst"] = out / f"{prefix}{KBOUND_FIGURES['worst']}"
    fig.savefig(files["worst"], dpi=120, bbox_inches="tight")
    plt.close(fig)
    return files


def run_verify(scenario: Scenario, out: Path, settings: VerifySettings | None = None,
               step: Step | None = None, cache: str | None = None,
               lemma_checks: Callable[..., list[dict]] | None = None, region: Region | None = None) -> dict[str, Any]:
    """Build, simulate, search S > 0, compute k, run the lemma checks and write the report into ``out``.

    ``region`` is the region of the condition and k searches (default
    :func:`~navsym.region.default_region`, as ``navsym check`` and ``navsym kbound``).
    ``lemma_checks`` is ``proofs_check.run_all`` (passed in by the CLI, the composition root:
    navsym's core never imports proofs_check); None skips that section.
    Returns the verify data (also written as ``verify.json``) with the report's file names.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plot
    from .simulate import simulate

    s = VerifySettings() if settings is None else settings
    step = step or (lambda msg, f: None)
    times: dict[str, float] = {}
    region = default_region(scenario) if region is None else region
    data: dict[str, Any] = {"scenario": scenario.name, "settings": dict(s), "region": region.to_dict(),
                            "region_description": region.describe(scenario)}

    t = time.perf_counter()
    step("building and compiling the model", 0.0)
    model = build_model(scenario, cache=cache)
    times["build"] = time.perf_counter() - t
    data["build"] = "compiled C (content-hash cache)" if model.build_info else "interpreted (CasADi SX VM)"

    t = time.perf_counter()
    step("simulating the closed loop", 0.05)
    traj = simulate(model, t_final=s["t_final"])
    times["simulate"] = time.perf_counter() - t
    data["simulation"] = traj.summary()
    data["simulation_text"] = traj.summary_text()
    figs: dict[str, Path] = {}
    # 3-D runs as their three coordinate-plane projections; the time series without the paths
    # (no panel twice).
    tfig = plot.plot_trajectories(traj).figure if scenario.dim == 2 else plot.plot_projections(traj)
    figs["trajectory"] = out / "fig_trajectory.png"
    tfig.savefig(figs["trajectory"], dpi=120, bbox_inches="tight")
    fig = plot.plot_summary(traj, trajectories=False)
    figs["simulation"] = out / "fig_simulation.png"
    fig.savefig(figs["simulation"], dpi=110, bbox_inches="tight")
    plt.close("all")

    t = time.perf_counter()
    delta = region.delta if region.delta is not None else default_delta(scenario)
    # The corrected bound needs a floor on ||grad_i gamma_di||, which an edge-label floor gives only
    # for degree-1 agents.  A second comparison imposes Lemma IV.1's conclusion as an explicit
    # assumption, g = min_i n_i delta^2 / R, on top of the region, so all three k exist on one region.
    # It runs first: its region is a subset of the main one, so its violators are candidates there too.
    degrees = [int(n) for n in scenario.degrees if n > 0]
    g_floor = min(degrees) * delta**2 / scenario.R if degrees else None
    kb_g = None
    known: list[np.ndarray] = []
    budget = dict(samples=s["samples"], seed=s["seed"], n_starts=s["n_starts"], bisection_steps=s["bisection_steps"])
    if g_floor is not None and region.grad_floor is None:
        kb_g = k_bounds(model, region.replace(grad_floor=g_floor), delta=delta, epsilons=(), **budget,
                        progress=lambda msg, f: step(f"k with a gradient floor: {msg}", 0.1 + 0.2 * f))
        data["kbound_gradient_floor"] = kb_g.to_dict()
        known = [np.array(r["configuration"]) for r in kb_g.empirical.trail]
    kb = k_bounds(model, region, delta=delta, epsilons=s["epsilons"], **budget,
                  progress=lambda msg, f: step(f"k for the scenario: {msg}", 0.3 + 0.5 * f), extra_starts=known,
                  certify_time=s["certify_time"])
    times["kbound"] = time.perf_counter() - t
    data["kbound"] = kb.to_dict()
    kf = kbound_figures(model, kb, out, prefix="fig_kbound_")
    figs.update({f"kbound_{key}": path for key, path in kf.items()})

    t = time.perf_counter()
    step("searching S > 0 at the scenario's k (sampling + IPOPT)", 0.8)
    # Candidates from elsewhere count too: the simulated states where S < 0 and the violating
    # configurations the k search found on the same region.
    extra = [traj.positions[j] for j in np.flatnonzero(traj.S < 0)[:8]]
    extra += [np.array(r["configuration"]) for r in kb.empirical.trail][-8:]
    chk = check_condition(model, region, samples=s["samples"], seed=s["seed"], n_starts=s["n_starts"],
                          extra_starts=extra)
    times["check"] = time.perf_counter() - t
    data["check"] = chk.to_dict()
    ax = chk.plot(model)
    figs["worst_configuration"] = out / "fig_worst_configuration.png"
    ax.figure.savefig(figs["worst_configuration"], dpi=120, bbox_inches="tight")
    plt.close("all")

    t = time.perf_counter()
    step("lemma checks (proofs_check)", 0.9)
    data["lemmas"] = [] if lemma_checks is None else lemma_checks(
        scenario, epsilon=region.epsilon, delta=delta, samples=s["lemma_samples"], seed=s["seed"], model=model)
    _decide_lemmas(data["lemmas"], scenario)
    times["lemmas"] = time.perf_counter() - t
    t = time.perf_counter()
    step("equilibria (navsym.find_equilibria)", 0.95)
    from .report_equilibria import equilibria_data

    data["equilibria"], figs["equilibria"] = equilibria_data(model, out, s["equilibria_starts"], s["seed"])
    times["equilibria"] = time.perf_counter() - t
    if s["safe_set_time"] >= 0:  # the certified safe set at the scenario's k (navsym.safeset_report)
        from .safeset_report import verify_section

        t = time.perf_counter()
        step("safe set (navsym certify --safe-set)", 0.95)
        data["safe_set"], fig_ss = verify_section(scenario, traj, out, s["safe_set_time"])
        if fig_ss is not None:
            figs["safe_set_phi"] = fig_ss
        times["safe_set"] = time.perf_counter() - t
    data["seconds"] = {key: round(v, 2) for key, v in times.items()}  # no 17-digit floats in the report
    step("writing the report", 0.98)
    paths = write_report(out, data, figs, scenario, chk, kb, kb_g)
    data["report"] = {k: str(v) for k, v in paths.items()}
    return data


def _decide_lemmas(rows: list[dict], scenario: Scenario) -> None:
    """Each row's decision at a stated tolerance and the audit's verdict on its general statement
    (navsym.decisions); ``holds`` becomes "not a failure" (rounding and the formation set included)."""
    from .decisions import FAILING, REL_TOL, audit_statuses, decide_row

    audit = audit_statuses(r.get("equation") for r in rows)
    for r in rows:
        r["decision"] = decide_row(r, scenario.d)
        r["tolerance"] = f"relative {REL_TOL:g} of max(|value|, |bound|)"
        r["holds"] = r["decision"] not in FAILING and r["decision"] != "undecided"
        st = audit.get(r.get("equation"))
        if st is not None:
            r["audit"] = {"status": st[0], "claim": st[1]}


def _audit_cell(r: dict) -> str:
    a = r.get("audit")
    if not a:
        return ""
    words = {"false": "refuted by the audit", "holds_with_correction": "holds only with a correction (audit)",
             "holds": "holds (audit)", "unclear": "undecided (audit)"}[a["status"]]
    if a["status"] != "holds" and r.get("holds"):
        words += ": this row checks the printed statement at this scenario only"
    return f"{words} ({a['claim']})"


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.{digits}g}"
    return str(v)


def _cell(v: Any) -> str:
    # A bare "|" would end a Markdown table cell: norms are written with look-alike bars.
    return _fmt(v).replace("||", "\u2016").replace("|", "\u2223")


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return lines


def _clear(sc: Scenario, q) -> str:
    gap, between = tightest_clearance(sc, q)
    return f"{gap:.4g}, {between}"


def _config(q) -> str:
    return " ".join("(" + ", ".join(f"{x:.4f}" for x in row) + ")" for row in q)


def _markdown(data: dict[str, Any], figs: dict[str, Path], sc: Scenario, chk: CheckResult,
              kb: KBoundResult, kb_g: KBoundResult | None = None) -> str:
    sim = data["simulation"]
    L = [f"# navsym verify: `{one_line(sc.name)}`", ""]
    L += [f"N = {sc.n_agents} agents in R^{sc.dim}, s = {sc.n_obstacles} obstacles, R = {sc.R:g}, d = {sc.d:g}, "
          f"k = {sc.k:g}, K = {sc.K:g}, lambda = {sc.lam:.8g}; degrees n_i = {list(map(int, sc.degrees))}.",
          f"Model: {data['build']}.", ""]
    L += ["## Summary", ""]
    L += [f"Region searched (every check and k below): {chk.region.describe(sc)}. Points with gamma_d below "
          f"{formation_tolerance(sc):.1g} count as the formation set, where S = 0 trivially; margins are "
          "S / ||grad gamma_d||^2 off that set.",
          "Kinds: **proof** = a proven sufficient k (a derivation whose every step is proved, or a certificate of "
          "the branch and bound); **refutation** = a configuration where S < 0 (the certifier's: sign proved "
          "with outward rounding; the search's: recomputed by the compiled model); **evidence** = no violation "
          "found by sampling and local optimisation (not a proof); **formula** = the paper's printed expression.",
          ""]
    for w in kb.warnings:
        L += [f"**Warning:** {w}.", ""]
    if chk.violated:
        verdict = f"violated: S = {_fmt(chk.worst_value)} at a configuration of the region (refutation)"
    else:
        t = chk.tightest
        verdict = (f"no violation found ({chk.searched()}; evidence)"
                   + ("" if t is None else f"; smallest margin {_fmt(t.margin, 3)}"))
    rows = [["simulation stop reason", sim["stop_reason"], ""],
            ["phi monotone along the run", sim["phi_monotone"], "simulation"],
            [f"S > 0 at the scenario's k = {_fmt(chk.k)}", verdict, "refutation" if chk.violated else "evidence"]]
    for v in kb.values():
        rows.append([f"k: {v.name}", v.value if v.value is not None else f"none ({v.note})", v.kind])
    if kb_g is not None and kb.corrected_bound is None:
        rows.append([f"k: corrected bound with ||grad_i gamma_di|| >= {_fmt(kb_g.region.grad_floor, 3)} imposed",
                     kb_g.corrected_bound, "proof" if kb_g.corrected_bound is not None else "undecided"])
    rows.append(["lemma checks that hold (optimised values against the printed bounds)",
                 f"{sum(r['holds'] for r in data['lemmas'])} of {len(data['lemmas'])}", "evidence"])
    L += _table(["question", "answer", "kind"], rows)
    L += ["", "## 1. Simulation", "", "```", data["simulation_text"], "```", "",
          f"![trajectories]({figs['trajectory'].name})", "", f"![simulation]({figs['simulation'].name})", ""]
    L += ["## 2. The decrease condition S(q) = sum_i <grad_i phi, grad_i phi_i> > 0", "",
          f"Region: {chk.region.describe(sc)}.", "",
          (f"Verdict at k = {_fmt(chk.k)}: **violated** (refutation). S = {_fmt(chk.worst_value)} < 0 "
           f"(found by {chk.worst.source}{' from the ' + chk.worst.family + ' family' if chk.worst.family else ''}; "
           f"||grad phi|| = {_fmt(chk.worst.grad_norm, 3)}, so phi increases there; "
           f"S / sum_i ||grad_i phi|| ||grad_i phi_i|| = {_fmt(chk.worst.normalised, 3)}) at "
           f"{_config(chk.worst_configuration)} (clearance {_clear(sc, chk.worst_configuration)})."
           if chk.violated else
           f"Verdict at k = {_fmt(chk.k)}: **no violation found** ({chk.evidence} evidence, not proof). "
           + ("" if chk.tightest is None else
              f"Closest approach off the formation set: margin S / ||grad gamma_d||^2 = "
              f"{_fmt(chk.tightest.margin, 3)} (S = {_fmt(chk.tightest.S, 3)}, gamma_d = "
              f"{_fmt(chk.tightest.gamma_d, 3)}) at {_config(chk.tightest.configuration)}.")
           + (" The smallest S found lies on the formation set (S = 0 there trivially) and is not a margin."
              if chk.worst.on_formation else "")),
          f"{chk.n_samples} samples ({chk.settings['method']}, seed {chk.settings['seed']}): {chk.n_violating} violate "
          f"({100 * chk.violating_fraction:.3g} %); sampled minimum {_fmt(chk.sampled_min)}; {chk.n_probes} start-"
          "family probes (clusters near the boundary band and the obstacles, shrunken rotated, reflected and "
          f"swapped formations), {chk.n_probe_violating} violating; {chk.n_local_searches} IPOPT runs from "
          f"{chk.settings['n_starts']} starts for S and from the worst samples of each P_i, after a continuation "
          f"in k through {', '.join(f'{x:.3g}' for x in chk.settings.get('continuation', []))}; "
          f"{chk.settings['extra_starts']} further candidates came from the simulated states with S < 0 "
          "and from the k search. Every evaluated configuration is a candidate; "
          f"{chk.n_climbed} IPOPT runs ended no better than their start, which was kept.", ""]
    L += _table(["#", "S", "kind", "margin", "||grad phi||", "S/scale", "start S", "start family", "IPOPT status"],
                [[n + 1, c.S, c.kind, "on formation set" if c.on_formation else c.margin, c.grad_norm,
                  c.normalised, c.start_value, c.family or "samples", c.status]
                 for n, c in enumerate(chk.worst_cases[:6])])
    L += ["", "Per agent, the smallest P_i found (the proof argues every P_i > 0):", ""]
    L += _table(["agent", "min P_i", "P_i < 0", "S there", "from"],
                [[a["agent"], a["min_P"], a["P_negative"], a["S_there"], a["source"]] for a in chk.agents])
    L += ["", f"![worst configuration]({figs['worst_configuration'].name})", ""]
    emp = kb.empirical
    L += ["## 3. How large must k be?", "",
          f"Region: {kb.region.describe(sc)}; (23) is evaluated at delta = {kb.delta:g}.", ""]
    rows = [["the region above", kb]]
    if kb_g is not None:
        rows.append([f"and ||grad_i gamma_di|| >= {kb_g.region.grad_floor:.3g} (Lemma IV.1's conclusion, "
                     "imposed)", kb_g])
    L += _table(["region", "paper (23) as printed", "aggregate sound bound", "per-agent corrected", "empirical",
                 "paper / empirical", "aggregate / empirical", "aggregate / certified"],
                [[label, r.paper_bound, r.aggregate_bound, r.corrected_bound, r.empirical_k,
                  r.ratios["paper_over_empirical"], r.ratios["aggregate_over_empirical"],
                  r.ratios["aggregate_over_certified"]] for label, r in rows])
    if kb.certified is not None:
        c = kb.certified
        L += ["", f"Certifier (`navsym certify --find-k`, {c['seconds']:g} s budget used on "
                  f"{Region.from_dict(c['region']).describe(sc)}): {c['summary']}. The certifier's region keeps only "
                  "the clearances of the region above. Its refuted end is a configuration whose S has an "
                  "outward-rounded upper bound < 0; its certified end carries a certificate that "
                  "`navsym certify --recheck` re-verifies with arb."]
    L += ["", "The empirical k is the smallest k at which this search (samples, start families, IPOPT "
          "multi-start, rechecks of every violating configuration found at any k, and a final search with "
          f"{emp.settings.get('confirm_factor', 1)}x the budget at that k: "
          f"{'no violation' if emp.confirmed else 'not confirmed'}) found no violation of S > 0: evidence, not "
          "proof, and a lower estimate of the k the region needs (a larger search tends to raise it). The paper's "
          "(23) is a formula whose derivation the audit refutes; the aggregate bound (docs/maths.md) is proven "
          "sufficient on the clearance region alone (graph Laplacian, every number in arb); the per-agent "
          "corrected bound is proven sufficient under the floors it states."]
    if kb.corrected_bound is None and kb.corrected_details.get("reason"):
        L += ["", f"Corrected bound: {kb.corrected_details['reason']}."]
    if emp.defeating:
        d = emp.defeating
        L += ["", f"Largest failing k = {d['k']:.5g}: S = {d['S']:.4g} ({d['kind']}) at clearance "
                  f"{d['clearance']:.4g} ({d['clearance_between']}), configuration {_config(d['configuration'])}."]
    for w in emp.warnings:
        L += ["", f"**Warning:** {w}."]
    L += ["", "k searched (grid, bisection, rechecks with every violating configuration found, confirmation):", ""]
    L += _table(["k", "how", "verdict", "worst S", "kind", "from", "clearance of worst", "between",
                 "violating samples"],
                [[r["k"], r["how"], "no violation found" if r["holds"] else "violated", r["worst_S"],
                  r["worst_kind"], r["worst_source"], r["clearance"], r["clearance_between"], r["n_violating"]]
                 for r in emp.rows])
    if kb.epsilon_table:
        L += ["", "Dependence on the clearance epsilon:", ""]
        L += _table(["epsilon", "empirical k", "largest failing k", "corrected bound", "monotone"],
                    [[r["epsilon"], r["empirical_k"], r["largest_failing_k"], r["corrected_bound"], r["monotone"]]
                     for r in kb.epsilon_table])
    if kb.epsilon_table:
        L += ["", f"![k against epsilon]({figs['kbound_epsilon'].name})"]
    else:
        L += ["", "The dependence on the clearance epsilon is `navsym kbound SCENARIO --epsilons E1 E2 ...`'s "
              "(not part of verify's default run)."]
    L += ["", f"![violations as k grows]({figs['kbound_trail'].name})", "",
          f"![worst configurations of the k search]({figs['kbound_worst'].name})", ""]
    if data.get("safe_set"):
        from .safeset_report import verify_markdown

        L += verify_markdown(data["safe_set"], figs.get("safe_set_phi"))
    L += ["## 4. Lemma checks (optimised values against the printed bounds)", ""]
    L += _table(["equation", "claim", "optimised value", "bound", "decision", "the general statement",
                 "attained at"],
                [[r["equation"], r["claim"], r["value"], r["bound"], r.get("decision", r["holds"]), _audit_cell(r),
                  _config(np.atleast_2d(r["configuration"]))] for r in data["lemmas"]])
    L += ["", "Decisions: 'holds (rounding)' is a shortfall within a relative 1e-12 of the quantity's scale "
              "(round-off, not a violation); 'zero at the formation set' is a strict positivity claim met with 0 "
              "where the quantity vanishes identically (outside the claim); 'fails' is a genuine violation.", ""]
    from .report_equilibria import equilibria_markdown

    L += equilibria_markdown(data.get("equilibria"), figs.get("equilibria"))
    L += ["", "## Settings and timings", "", "```", json.dumps(jsonable({"settings": data["settings"],
                                                                         "seconds": data["seconds"]}), indent=1),
          "```", ""]
    return "\n".join(L)


_STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
          "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 8px;"
          "font-size:90%}th{background:#f3f3f3}img{max-width:100%}pre{background:#f7f7f7;padding:1em;"
          "overflow-x:auto}")


def markdown_to_html(md: str, title: str, images: dict[str, Path] | None = None) -> str:
    """One self-contained HTML page from Markdown (markdown-it-py, CommonMark with tables).

    The one Markdown-to-HTML path of navsym: the verify report and the audit both use it.
    Raw HTML in the Markdown is escaped (``html=False``), so names and notes stay text.  Images
    whose ``src`` is a key of ``images`` (a file name) are embedded as base64 PNG data.

    Parameters
    ----------
    md : str
    title : str
        The page title (escaped).
    images : dict of str -> Path, optional
        File name in the Markdown -> file to embed.

    Returns
    -------
    str

    Example
    -------
    >>> "<td>1</td>" in markdown_to_html("| a |\\n|---|\\n| 1 |", "t")
    True
    """
    from markdown_it import MarkdownIt

    parser = MarkdownIt("commonmark", {"html": False}).enable("table")
    embedded = {name: base64.b64encode(Path(p).read_bytes()).decode() for name, p in (images or {}).items()}

    def image(renderer, tokens, idx, options, env) -> str:
        tok = tokens[idx]
        src = str(tok.attrGet("src") or "")
        if src in embedded:
            src = f"data:image/png;base64,{embedded[src]}"
        alt = html.escape("".join(c.content for c in (tok.children or [])))
        return f'<img src="{html.escape(src)}" alt="{alt}">'

    parser.add_render_rule("image", image)
    body = parser.render(md)
    return (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_STYLE}</style></head><body>\n{body}</body></html>\n")


def write_report(out: Path, data: dict[str, Any], figs: dict[str, Path], sc: Scenario, chk: CheckResult,
                 kb: KBoundResult, kb_g: KBoundResult | None = None) -> dict[str, Path]:
    """Write report.md, report.html (figures embedded) and verify.json; return their paths."""
    md = _markdown(data, figs, sc, chk, kb, kb_g)
    paths = {"markdown": out / "report.md", "html": out / "report.html", "json": out / "verify.json"}
    paths["markdown"].write_text(md)
    paths["html"].write_text(markdown_to_html(md, f"navsym verify: {one_line(sc.name)}",
                                              {p.name: p for p in figs.values()}))
    paths["json"].write_text(json.dumps(jsonable(data), indent=1, allow_nan=False) + "\n")
    return paths

