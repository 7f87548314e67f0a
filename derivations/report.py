"""Collect every verdict and render the audit report (JSON list, Markdown, HTML)."""

from __future__ import annotations

import html
import importlib
import json
from typing import Any

from .verdict import Verdict

MODULES = (
    "eq02_ranges", "eq05_lambda", "eq07_09_local", "eq10_grad_phi_i", "eq11_gamma", "eq12_grad_phi",
    "lemma_iv1", "lemma_iv2", "eq19_21_product", "prop_iv3", "safety", "corrected_bound",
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


def to_markdown(records: list[dict], bound_section: str = "", evidence: list[dict] | None = None) -> str:
    lines = ["# Audit of the paper's claims", "",
             "| # | equation | claim | verdict | paper | correct | counterexample |",
             "|---|---|---|---|---|---|---|"]
    cell = lambda s: str(s).replace("|", "\\|").replace("\n", " ")
    for n, r in enumerate(records, 1):
        lines.append(f"| {n} | {cell(r['equation'])} | {cell(r['claim'])} | **{r['verdict']}** | {cell(r['paper'])} | "
                     f"{cell(r['correct'])} | {cell(_short(r['counterexample']))} |")
    counts: dict[str, int] = {}
    for r in records:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    lines += ["", "Totals: " + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())), ""]
    if bound_section:
        lines += [bound_section, ""]
    if evidence is not None:
        lines += ["## Numeric evidence (proofs_check)", ""]
        if not evidence:
            lines.append("proofs_check is not installed: no numeric evidence joined.")
        for e in evidence:
            lines.append(f"- {e.get('claim')} {e.get('equation', '')}: value {e.get('value')} vs bound"
                         f" {e.get('bound')}")
        lines.append("")
    return "\n".join(lines)


def to_html(records: list[dict], bound_section: str = "", evidence: list[dict] | None = None) -> str:
    esc = lambda s: html.escape(str(s))
    rows = "\n".join(
        f"<tr class='{esc(r['verdict'])}'><td>{esc(r['equation'])}</td><td>{esc(r['claim'])}</td>"
        f"<td><b>{esc(r['verdict'])}</b></td><td>{esc(r['paper'])}</td><td>{esc(r['correct'])}</td>"
        f"<td>{esc(_short(r['counterexample']))}</td></tr>" for r in records)
    ev = ""
    if evidence is not None:
        items = "".join(f"<li>{esc(e.get('claim'))}: {esc(e.get('value'))} vs {esc(e.get('bound'))}</li>"
                        for e in evidence)
        ev = f"<h2>Numeric evidence (proofs_check)</h2><ul>{items or '<li>proofs_check not installed</li>'}</ul>"
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>navsym audit</title><style>"
            "td{vertical-align:top;border:1px solid #ccc;padding:4px} .false{background:#fdd} "
            ".holds_with_correction{background:#ffd} .holds{background:#dfd}</style></head><body>"
            "<h1>Audit of the paper's claims</h1><table><tr><th>equation</th><th>claim</th><th>verdict</th>"
            f"<th>paper</th><th>correct</th><th>counterexample</th></tr>{rows}</table>"
            f"<pre>{esc(bound_section)}</pre>{ev}</body></html>")
