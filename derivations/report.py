"""Collect every verdict and render the audit report (JSON list, Markdown, HTML)."""

from __future__ import annotations

import importlib
import json
from typing import Any

from .verdict import Verdict

MODULES = (
    "eq02_ranges", "eq05_lambda", "eq07_09_local", "eq10_grad_phi_i", "eq11_gamma", "eq12_grad_phi",
    "lemma_iv1", "lemma_iv2", "eq19_21_product", "prop_iv3", "prop_iv3_family", "safety", "notation",
    "corrected_bound", "aggregate_bound",
)


def all_verdicts() -> list[Verdict]:
    """Every verdict of every claim module, in the paper's order."""
    out: list[Verdict] = []
    for name in MODULES:
        out.extend(importlib.import_module(f"{__package__}.{name}").verdicts())
    return out


def to_records(verdicts: list[Verdict] | None = None) -> list[dict[str, Any]]:
    return [v.to_dict() for v in (all_verdicts() if verdicts is None else verdicts)]


def _short(obj: Any, limit: int = 400) -> str:
    if obj is None:
        return ""
    s = obj if isinstance(obj, str) else json.dumps(obj, default=str)
    return s if len(s) <= limit else s[: limit - 3] + "..."


_PREMISE_ROW = "the bound (23) and Proposition IV.3"


def evidence_groups(evidence: list[dict]) -> list[tuple[str, list[dict], str | None]]:
    """Group proofs_check rows by scenario: (name, rows, name of an earlier scenario with identical rows)."""
    order: list[str] = []
    rows: dict[str, list[dict]] = {}
    for e in evidence:
        name = str(e.get("scenario", "?"))
        if name not in rows:
            order.append(name)
            rows[name] = []
        rows[name].append(e)
    key = lambda rs: [(r.get("claim"), r.get("equation"), repr(r.get("value")), repr(r.get("bound")), r.get("holds"))
                      for r in rs]
    out = []
    for n, name in enumerate(order):
        same = next((o for o in order[:n] if key(rows[o]) == key(rows[name])), None)
        out.append((name, rows[name], same))
    return out


def premise_distance(records: list[dict]) -> float | None:
    """The agent-obstacle distance of the (23) counterexample, from the audit records."""
    for r in records:
        if r["claim"] == _PREMISE_ROW and r.get("counterexample"):
            return r["counterexample"].get("distance to obstacle")
    return None


def evidence_line(e: dict, distance: float | None = None) -> str:
    """One proofs_check row: holds flag, claim, value vs bound, and the region's clearance where it matters."""
    holds = e.get("holds")
    flag = "holds" if holds is True else ("FAILS" if holds is False else "no verdict")
    text = f"[{flag}] {e.get('claim')} {e.get('equation', '')}: value {e.get('value')} vs bound {e.get('bound')}"
    if "(23)" in str(e.get("equation", "")):
        eps = (e.get("region") or {}).get("epsilon")
        where = ("" if distance is None
                 else f": its counterexample at (23)'s k has an agent {distance:.2g} from an obstacle")
        if "clearance" not in str(e.get("claim", "")):
            text += f" -- on the region with clearance epsilon = {eps}; the paper's premise has no clearance"
        text += f" (audit row '{_PREMISE_ROW}'{where})"
    return text


def _note(notes: dict[str, dict[str, str]] | None, name: str, same: str) -> str:
    return (notes or {}).get(name, {}).get(same, "the same numbers")


def _evidence_markdown(evidence: list[dict], notes: dict[str, dict[str, str]] | None,
                       distance: float | None) -> list[str]:
    lines = ["## Numeric evidence (proofs_check)", ""]
    if not evidence:
        return lines + ["proofs_check is not installed: no numeric evidence joined.", ""]
    for name, rows, same in evidence_groups(evidence):
        n_ok = sum(1 for r in rows if r.get("holds") is True)
        lines += [f"### scenario {name}: {n_ok}/{len(rows)} checks hold", ""]
        if same is not None:
            lines += [f"Identical to scenario {same} ({_note(notes, name, same)}): not repeated.", ""]
            continue
        lines += [f"- {evidence_line(e, distance)}" for e in rows] + [""]
    return lines


def to_markdown(records: list[dict], bound_section: str = "", evidence: list[dict] | None = None,
                notes: dict[str, dict[str, str]] | None = None) -> str:
    """The audit as Markdown: the verdict table, the corrected bound, the proofs_check evidence by scenario."""
    lines = ["# Audit of the paper's claims", "",
             "| # | equation | claim | verdict | strength | paper | strongest earned form | counterexample |",
             "|---|---|---|---|---|---|---|---|"]
    cell = lambda s: str(s).replace("|", "\\|").replace("\n", " ")
    for n, r in enumerate(records, 1):
        lines.append(f"| {n} | {cell(r['equation'])} | {cell(r['claim'])} | **{r['verdict']}** | "
                     f"{cell(r.get('strength', ''))} | {cell(r['paper'])} | "
                     f"{cell(r['correct'])} | {cell(_short(r['counterexample']))} |")
    counts: dict[str, int] = {}
    for r in records:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    lines += ["", "Totals: " + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())), ""]
    if bound_section:
        lines += [bound_section, ""]
    if evidence is not None:
        lines += _evidence_markdown(evidence, notes, premise_distance(records))
    return "\n".join(lines)


def to_html(records: list[dict], bound_section: str = "", evidence: list[dict] | None = None,
            notes: dict[str, dict[str, str]] | None = None) -> str:
    """The audit as one HTML page: :func:`to_markdown` rendered by navsym's one Markdown-to-HTML path."""
    from navsym.report import markdown_to_html

    return markdown_to_html(to_markdown(records, bound_section, evidence, notes), "navsym audit")
