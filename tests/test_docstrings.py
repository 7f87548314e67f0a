"""The docstrings are checked: their examples run (doctest), and every public function of the API
documents each of its parameters in a numpydoc "Parameters" section."""

from __future__ import annotations

import doctest
import importlib
import inspect
import io
import pkgutil
import re

import pytest

import navsym

# navsym.__main__ runs the command when imported (python -m navsym): it has no examples to run
MODULES = sorted(m.name for m in pkgutil.walk_packages(navsym.__path__, "navsym.") if m.name != "navsym.__main__")
#: modules whose examples take more than a few seconds (a search, a k search, a falsification)
SLOW = {"navsym.check", "navsym.kbound", "navsym.falsify"}


@pytest.mark.parametrize("name", [pytest.param(m, marks=pytest.mark.slow) if m in SLOW else m for m in MODULES])
def test_docstring_examples_run(name, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report = io.StringIO()
    for test in finder.find(module, name, globs=vars(module).copy()):
        if test.examples and test.name.startswith(name):  # not the re-exported objects' tests twice
            runner.run(test, out=report.write)
    assert runner.failures == 0, report.getvalue()


def test_every_module_is_collected():
    assert {"navsym.scenario", "navsym.certify.engine", "navsym.commands.certify", "navsym.extras"} <= set(MODULES)


def parameters_section(doc: str | None) -> set[str] | None:
    """The names a numpydoc "Parameters" section documents ("a, b : float" documents a and b)."""
    if not doc:
        return None
    doc = inspect.cleandoc(doc)
    m = re.search(r"^Parameters\n-{3,}\n(.*?)(?=^\S[^\n]*\n-{3,}\n|\Z)", doc, re.S | re.M)
    if not m:
        return None
    names = set()
    for line in m.group(1).splitlines():
        if line and not line[0].isspace():
            for n in line.split(" : ")[0].split(","):
                names.add(n.strip().lstrip("*"))
    return names


def test_the_section_parser():
    doc = """One line.

    Parameters
    ----------
    a, b : float
        Two.
    *args
    c : int

    Returns
    -------
    d : int
    """
    assert parameters_section(doc) == {"a", "b", "args", "c"}
    assert parameters_section("No sections.") is None


#: public classes that navsym returns rather than the user constructing them (their fields are
#: results, documented as attributes): the parameter check covers what users call
RETURNED = {"CertifiedK", "CertifyResult", "CheckResult", "EquilibriaResult", "FalsificationResult",
            "GeneratedController", "KBoundResult", "MonteCarloResult", "Trajectory", "NavModel", "Property"}


def public_api() -> dict[str, object]:
    objs: dict[str, object] = {}
    for name in navsym.__all__:
        obj = getattr(navsym, name)
        if inspect.ismodule(obj):  # navsym.formations, navsym.plot: their public functions
            for k, v in vars(obj).items():
                if not k.startswith("_") and inspect.isfunction(v) and v.__module__ == obj.__name__:
                    objs[f"{obj.__name__}.{k}"] = v
        elif inspect.isfunction(obj) or (inspect.isclass(obj) and not issubclass(obj, Exception)
                                         and name not in RETURNED):
            objs[f"navsym.{name}"] = obj
    certify_pkg = importlib.import_module("navsym.certify.arb")
    for name in ("recheck_certificate", "verify_witness", "enclose"):
        objs[f"navsym.certify.{name}"] = getattr(certify_pkg, name)
    objs["navsym.extras.require"] = importlib.import_module("navsym.extras").require
    return objs


API = public_api()


def test_the_api_is_covered():
    assert {"navsym.certify", "navsym.simulate", "navsym.Region", "navsym.Scenario", "navsym.formations.ring",
            "navsym.plot.plot_trajectories", "navsym.certify.recheck_certificate"} <= set(API)


@pytest.mark.parametrize("name", sorted(API))
def test_public_function_documents_its_parameters(name):
    obj = API[name]
    params = [p.name for p in inspect.signature(obj).parameters.values()
              if p.name != "self" and not p.name.startswith("_")]
    if not params:
        return
    documented = parameters_section(obj.__doc__)
    assert documented is not None, f"{name}: no Parameters section"
    missing = [p for p in params if p not in documented]
    assert not missing, f"{name}: parameters not documented: {missing}"
