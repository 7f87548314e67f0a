"""Packaging: one version source, the package list, the audit packages under navsym's namespace,
the extras' one-line messages, and (slow) what a built wheel contains."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_every_package_folder_is_listed():
    st = PYPROJECT["tool"]["setuptools"]
    listed = set(st["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "navsym").rglob("__init__.py")}
    assert found <= listed, found - listed
    # the audit folders stay top-level in the repository and install under navsym's namespace
    assert st["package-dir"] == {"navsym.derivations": "derivations", "navsym.proofs_check": "proofs_check"}
    for pkg, folder in st["package-dir"].items():
        assert pkg in listed and (ROOT / folder / "__init__.py").exists()
    assert not any(p.split(".")[0] != "navsym" for p in listed)


def test_the_version_is_written_once():
    version = PYPROJECT["project"]["version"]
    hits = [str(p.relative_to(ROOT)) for p in [*ROOT.glob("navsym/**/*.py"), ROOT / "setup.py"]
            if re.search(r"__version__\s*=\s*['\"]|" + re.escape(f'"{version}"'), p.read_text(encoding="utf-8"))]
    assert not hits, hits
    from importlib import metadata

    import navsym

    assert navsym.__version__ == metadata.version("navsym") == version


def test_test_extra_pulls_the_others():
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert {"audit", "distributed", "embedded", "docs", "test"} <= set(extras)
    pulled = [d for d in extras["test"] if d.startswith("navsym[")]
    assert pulled and {"audit", "distributed", "embedded"} <= set(pulled[0][7:-1].split(","))
    required = " ".join(PYPROJECT["project"]["dependencies"])
    for optional in ("sympy", "cvxpy", "dask", "distributed", "jinja2"):
        assert optional not in required


def _run(code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=cwd)


def test_short_names_resolve_to_the_namespaced_packages(tmp_path):
    # outside the repository the folders are not on sys.path: only navsym.derivations exists
    code = (
        "import importlib.util as u\n"
        "assert u.find_spec('derivations') is None, 'a top-level derivations is importable'\n"
        "from navsym import paperchecks\n"
        "v = paperchecks.load('derivations.verdict')\n"
        "import derivations, navsym.derivations, navsym.derivations.verdict as nv\n"
        "assert v is nv and derivations is navsym.derivations, (v, nv)\n"
        "from derivations.verdict import verdict\n"
        "assert verdict is nv.verdict\n"
        "import proofs_check, navsym.proofs_check\n"
        "assert proofs_check is navsym.proofs_check\n"
        "print('ok')\n"
    )
    run = _run(code, tmp_path)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr


@pytest.mark.parametrize("blocked,extra,argv", [
    ("sympy", "audit", ["audit"]),
    ("cvxpy", "audit", ["verify", "triangle", "--quick"]),
])
def test_a_missing_extra_is_one_line_naming_it(tmp_path, blocked, extra, argv):
    code = (f"import sys; sys.modules[{blocked!r}] = None\n"
            f"from navsym.cli import main\nsys.exit(main({argv + ['--out', str(tmp_path / 'o')]!r}))\n")
    run = _run(code, tmp_path)
    lines = run.stderr.strip().splitlines()
    assert run.returncode != 0 and len(lines) == 1, run.stderr
    assert f"pip install 'navsym[{extra}]'" in lines[0] and blocked in lines[0]
    assert "Traceback" not in run.stderr


def test_codegen_without_jinja2_names_the_embedded_extra(tmp_path):
    code = ("import sys; sys.modules['jinja2'] = None\n"
            "import navsym\n"
            "try:\n    navsym.generate_controller(navsym.load_scenario('triangle'))\n"
            "except navsym.NavsymError as exc:\n    print(exc)\n")
    run = _run(code, tmp_path)
    assert "pip install 'navsym[embedded]'" in run.stdout, run.stdout + run.stderr


@pytest.mark.slow
def test_wheel_contents(tmp_path):
    run = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                          "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    (whl,) = tmp_path.glob("navsym-*.whl")
    names = zipfile.ZipFile(whl).namelist()
    tops = {n.split("/")[0] for n in names if not n.startswith("navsym-")}
    assert tops == {"navsym"}, tops
    assert "navsym/py.typed" in names
    assert "navsym/derivations/verdict.py" in names and "navsym/proofs_check/closed_loop.py" in names
    assert "navsym/templates/controller.c.j2" in names and "navsym/scenarios/triangle.toml" in names
    assert not [n for n in names if n.rsplit("/", 1)[-1].startswith("test_")]
