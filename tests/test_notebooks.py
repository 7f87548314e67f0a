"""Every notebook in notebooks/ executes headless, top to bottom, shows its figures, and is stored
without outputs."""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))

#: figures each notebook must show inline (PNG outputs), at least: one per figure its cells draw
MIN_IMAGES = {"paper_audit.ipynb": 2, "paper_figures.ipynb": 7, "tutorial.ipynb": 5}


def test_every_notebook_has_an_image_count():
    assert {p.name for p in NOTEBOOKS} == set(MIN_IMAGES)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    stored = [c for c in nb.cells if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count"))]
    assert not stored, f"{path.name} is stored with outputs"
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert "matplotlib.use(" not in code  # a non-interactive backend would hide every figure


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes_and_shows_its_figures(path, tmp_path, cache_dir, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's own inline backend, as for a user
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.get("output_type") == "error"]
    assert not errors
    images = [o for o in outputs if o.get("output_type") in ("display_data", "execute_result")
              and o.get("data", {}).get("image/png")]
    assert len(images) >= MIN_IMAGES[path.name], f"{path.name}: {len(images)} inline figures"
    # a real PNG, not an empty placeholder
    import base64

    assert all(base64.b64decode(o["data"]["image/png"])[:8] == b"\x89PNG\r\n\x1a\n" for o in images)
