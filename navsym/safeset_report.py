"""Safe-set certificates where a start appears: ``--certificate FILE`` of simulate, montecarlo and
falsify, the inside / outside split of a Monte Carlo table, starts drawn inside a certified set.

Membership is always proved in arb (:func:`navsym.certify.arb_safeset.start_in_safe_set`):
"inside" is a proof that the run reaches the formation without contact (docs/maths.md section 10);
"outside" only means not covered (nothing is claimed about that run).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from .errors import ParameterError
from .scenario import Scenario

__all__ = ["add_certificate_option", "certificate_for", "start_report", "split_outcomes", "sample_in_set",
           "equilibria_against_level"]


def add_certificate_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--certificate", default=None, metavar="FILE",
                   help="a safe-set certificate (navsym certify --safe-set): say whether each start is inside "
                        "the certified set (proved in arb)")


def certificate_for(path: str | None, sc: Scenario) -> dict[str, Any] | None:
    """The header of the safe-set certificate ``path`` for scenario ``sc`` (None when no path);
    ParameterError naming --certificate if it is not one, or is for another scenario or k."""
    if path is None:
        return None
    from .certify.safeset import load_safe_set_certificate

    h = load_safe_set_certificate(path)
    # the statement does not depend on the start, the name or the notes: compare everything else
    try:
        other = Scenario.from_dict(h.get("scenario"))
        same = other.replace(positions=sc.positions, name=sc.name, notes=sc.notes).content_hash() == sc.content_hash()
    except (ValueError, TypeError):
        same = False
    if not same:
        other = (h.get("scenario") or {}).get("name", "?")
        ks = (h.get("k") or {}).get("lo")
        raise ParameterError(f"argument --certificate: {path!r} certifies scenario {other!r} at k = {ks}, not this "
                             f"scenario ({sc.name!r}, k = {sc.k:g}): the statement holds only for the scenario "
                             "it was made for")
    return h


def start_report(header: dict[str, Any], q: Any) -> dict[str, Any]:
    """``{"inside", "level", "phi_upper", "reason"}`` for one start (proved in arb)."""
    from .certify.arb_safeset import start_in_safe_set

    q = np.asarray(q, dtype=float)
    r = start_in_safe_set(header, q, q)
    return {"inside": bool(r["covered"]), "level": header["level"], "k": header["k"]["lo"],
            "phi_upper": r["phi_upper"], "margin": r["margin"], "reason": r["reason"],
            "kind": "proof" if r["covered"] else "not covered"}


def report_line(rep: dict[str, Any]) -> str:
    if rep["inside"]:
        return (f"safe set (certificate, level {rep['level']:.6g}): the start is INSIDE: certified: reaches the "
                "formation without contact (proof)\n")
    return f"safe set (certificate, level {rep['level']:.6g}): the start is {rep['reason']}\n"


def split_outcomes(header: dict[str, Any], starts: np.ndarray, outcomes: list[str],
                   names: tuple[str, ...]) -> tuple[dict[str, Any], str]:
    """The Monte Carlo outcome counts split by membership of the start in the certified set."""
    inside = np.array([start_report(header, q)["inside"] for q in starts], dtype=bool)
    table = {}
    for part, mask in (("inside", inside), ("outside", ~inside)):
        sub = [o for o, m in zip(outcomes, mask) if m]
        table[part] = {"runs": int(mask.sum()), **{o: sub.count(o) for o in names}}
    lines = [f"split by the safe-set certificate (level {header['level']:.6g}, k = {header['k']['lo']:g}; membership "
             "proved in arb):"]
    for part in ("inside", "outside"):
        row = table[part]
        lines.append(f"  {part:8s} {row['runs']:6d} runs: " + ", ".join(f"{o} {row[o]}" for o in names))
    lines.append("  inside: every run is proved to reach the formation without contact (docs/maths.md section 10); "
                 "a contact or a stall there would be a bug")
    return {"level": header["level"], "k": header["k"]["lo"], **table}, "\n".join(lines) + "\n"


def sample_in_set(header: dict[str, Any], runs: int, seed: int = 0, max_tries: int | None = None) -> np.ndarray:
    """``runs`` starts drawn inside the certified set by rejection (membership proved in arb).

    Proposal: the formation shape centred at the header's centroid plus a uniform offset in a disc
    of radius ``centroid_margin``, deformed by a random direction scaled so that gamma_d is
    uniform in [0, e c).  Raises ParameterError when too few proposals are accepted.
    """
    from .certify.safeset import graph_constants

    sc = Scenario.from_dict(header["scenario"])
    gc = graph_constants(sc)
    N, n = sc.n_agents, sc.dim
    p = np.array([[float(x) for x in pi] for pi in gc.p])
    p -= p.mean(0)
    centre = np.asarray(header.get("centroid") or np.zeros(n), dtype=float)
    rad = max(float(header.get("centroid_margin") or 0.0), 0.0)
    c = float(header["level"])
    L = np.zeros((N, N))
    for i, j, _ in sc.edges:
        L[i, i] += 1
        L[j, j] += 1
        L[i, j] -= 1
        L[j, i] -= 1
    rng = np.random.default_rng(seed)
    out = []
    tries = 0
    limit = max_tries if max_tries is not None else 200 * runs + 1000
    while len(out) < runs:
        tries += 1
        if tries > limit:
            raise ParameterError(f"argument --in-set: only {len(out)} of {runs} proposals accepted in {limit} tries "
                                 "(the certified set is too thin for rejection sampling)")
        Z = rng.normal(size=(N, n))
        Z -= Z.mean(0)
        g = float(np.trace(Z.T @ L @ Z))
        Z *= math.sqrt(rng.uniform(0, math.e * c) / g) if g > 0 else 0.0
        v = rng.normal(size=n)
        v *= rad * rng.uniform() ** (1 / n) / max(np.linalg.norm(v), 1e-300)
        q = p + Z + centre + v
        if start_report(header, q)["inside"]:
            out.append(q)
    return np.array(out)


def equilibria_against_level(header: dict[str, Any], equilibria: list) -> tuple[list[dict[str, Any]], str]:
    """Each non-formation equilibrium's phi against the certified level (both printed); an equilibrium
    proved inside the set would contradict the certificate."""
    rows, lines = [], [f"safe-set level {header['level']:.6g} (k = {header['k']['lo']:g}) against the equilibria:"]
    for idx, e in enumerate(equilibria):
        rep = start_report(header, e.configuration)
        rows.append({"equilibrium": idx + 1, "phi": float(e.phi), "level": header["level"],
                     "phi_above_level": bool(e.phi >= header["level"]), "inside": rep["inside"]})
        verdict = "CONTRADICTION: inside the certified set" if rep["inside"] else (
            "phi >= level" if e.phi >= header["level"] else "phi < level, but outside the set (centroid condition)")
        lines.append(f"  #{idx + 1} phi {e.phi:.6g} vs level {header['level']:.6g}: {verdict}")
    return rows, "\n".join(lines) + "\n"


def verify_section(scenario: Scenario, traj: Any, out: Any, time_limit: float) -> tuple[dict[str, Any], Any]:
    """For ``navsym verify``: the largest safe-set level certified at the scenario's k within
    ``time_limit`` s, whether the run's start is inside (arb), and a figure of phi along the run against
    the level (``out / fig_safe_set_phi.png``).  Returns (data, figure path or None)."""
    from pathlib import Path

    import matplotlib.pyplot as plt

    from .certify.safeset import SafeSetResult, certify_safe_set, graph_constants

    try:
        if time_limit > 0:
            res = certify_safe_set(scenario, time_limit=time_limit, steps=4)
        else:  # not attempted (verify --quick): the figure shows the bound min g_ij / e only
            res = SafeSetResult("undecided", scenario, scenario.k, None,
                                level_max=float(graph_constants(scenario).g_min) / math.e,
                                reason="not attempted (--quick)")
    except ParameterError as exc:  # e.g. inconsistent offsets, a disconnected graph
        return {"verdict": "not applicable", "reason": str(exc)}, None
    data = res.to_dict()
    data.pop("tried", None)
    data["start"] = start_report(res.header, traj.positions[0]) if res.verdict == "certified" else None
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.semilogy(traj.times, traj.phi, color="0.2", label="phi along the run")
    if res.level is not None:
        ax.axhline(res.level, color="tab:green", ls="--", label=f"certified level {res.level:.4g}")
    ax.axhline(res.level_max, color="tab:red", ls=":", label=f"min g_ij / e = {res.level_max:.4g}")
    ax.set_xlabel("t")
    ax.set_ylabel("phi")
    ax.legend(fontsize=8)
    ax.set_title(f"{scenario.name}: phi against the safe-set level (k = {scenario.k:g})")
    path = Path(out) / "fig_safe_set_phi.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    if res.level is not None:
        below = np.flatnonzero(np.asarray(traj.phi) < res.level)
        data["run_enters_level_at"] = float(traj.times[below[0]]) if below.size else None
        # the first recorded state proved inside the safe set: from there on the run is certified
        data["run_enters_set_at"] = None
        for j in below[:200]:
            if start_report(res.header, traj.positions[j])["inside"]:
                data["run_enters_set_at"] = float(traj.times[j])
                break
    return data, path


def verify_markdown(data: dict[str, Any], fig: Any) -> list[str]:
    """The report's section on the safe set (lines of markdown)."""
    L = ["## Safe set (`navsym certify --safe-set`, docs/maths.md section 10)", ""]
    if data.get("verdict") != "certified":
        L += [f"No safe-set level certified at k = {data.get('k', '?')} ({data.get('reason') or data.get('verdict')}); "
              "undecided, not a refutation.", ""]
    else:
        st = data.get("start") or {}
        L += [f"**Proof** at k = {data['k']:g}: every run starting with phi < {data['level']:.6g} (the largest level "
              f"the search certified in its budget; no level >= min g_ij / e = {data['level_max']:.6g} can be) "
              "and its centroid clear of the "
              f"obstacles and the boundary by d + tau_i + D (D = {data['drift']:.4g}) reaches the formation without "
              "contact. Excluded: " + "; ".join(f"{k_}: {v}" for k_, v in data["excludes"].items()) + ".",
              "", f"The scenario's start: {st.get('reason', '')}.",
              "" if data.get("run_enters_level_at") is None else
              f"The simulated run enters {{phi < level}} at t = {data['run_enters_level_at']:.3g} (simulation: "
              "evidence)" + ("." if data.get("run_enters_set_at") is None else
                             f"; its recorded state at t = {data['run_enters_set_at']:.3g} is proved inside the safe "
                             "set (arb), so from there on the run is certified contact-free and convergent (the "
                             "state itself comes from the simulation)."), ""]
    if fig is not None:
        L += [f"![phi along the run against the level]({fig.name})", ""]
    return L
