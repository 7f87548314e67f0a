"""The README's first two commands are what CI runs and what a new user types."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)][:2]


def test_readme_starts_with_two_setup_commands():
    main_job, tests = _readme_commands()
    for cmd in (main_job, tests):
        assert cmd.startswith("python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]' && ")
    assert ".venv/bin/navsym " in main_job
    assert "pytest" in tests


def test_ci_runs_the_readme_test_command():
    _, tests = _readme_commands()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert tests in ci
