"""The documentation site's configuration stays whole: every page of the nav exists, the API
reference names every public name, and the tutorial is the notebook the tests execute.

The build itself (``mkdocs build --strict``, which executes the tutorial) runs in CI (.ci/run)."""

from __future__ import annotations

import re
from pathlib import Path

import navsym

ROOT = Path(__file__).resolve().parent.parent
MKDOCS = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")


def nav_pages() -> list[str]:
    return re.findall(r"^\s*- (?:[^:\n]+: )?(\S+\.(?:md|ipynb))\s*$", MKDOCS, re.M)


def test_every_nav_page_exists():
    pages = nav_pages()
    assert {"index.md", "tutorial.ipynb", "scenario.md", "cli.md", "maths.md", "certificate.md", "findings.md",
            "benchmarks.md", "api/index.md"} <= set(pages)
    missing = [p for p in pages if not (ROOT / "docs" / p).exists()]
    assert not missing, missing


def test_the_tutorial_page_is_the_tested_notebook():
    page = ROOT / "docs" / "tutorial.ipynb"
    assert page.resolve() == (ROOT / "notebooks" / "tutorial.ipynb").resolve()


def test_the_build_is_strict_and_executes_the_notebooks():
    assert re.search(r"^strict: true$", MKDOCS, re.M)
    assert "docstring_style: numpy" in MKDOCS
    assert re.search(r"execute: !ENV \[NAVSYM_DOCS_EXECUTE, true\]", MKDOCS)


def test_the_api_reference_covers_every_public_name():
    text = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "docs" / "api").glob("*.md"))
    directives = re.findall(r"^::: (navsym[\w.]*)$", text, re.M)
    documented = {d.rsplit(".", 1)[-1] for d in directives} | {d for d in directives}
    missing = [n for n in navsym.__all__ if n not in documented and f"navsym.{n}" not in documented]
    assert not missing, missing
    # every directive names an object that exists
    import importlib

    for target in directives:
        parts = target.split(".")
        for cut in range(len(parts), 0, -1):
            try:
                obj = importlib.import_module(".".join(parts[:cut]))
            except ImportError:
                continue
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
            break
        else:
            raise AssertionError(f"{target} does not import")
