"""The documentation pages that are generated or referenced stay true."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_cli_reference_is_generated_from_the_parser():
    # docs/cli.md must be exactly what the parser prints today (regenerate: python docs/gen_cli.py)
    run = subprocess.run([sys.executable, str(ROOT / "docs" / "gen_cli.py"), "--check"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr


def test_every_documentation_link_of_the_readme_exists():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    links = set(re.findall(r"\]\(((?:docs|examples)/[^)#]+)\)", text))
    assert {"docs/maths.md", "docs/certificate.md", "docs/scenario.md", "docs/cli.md"} <= links
    missing = [p for p in links if not (ROOT / p).exists()]
    assert not missing, missing


def test_readme_is_an_entry_point_not_a_lab_notebook():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text) < 12_000
    assert "## Benchmarks" not in text  # dated measurements live in docs/benchmarks.md
