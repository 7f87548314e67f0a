"""The paper audit's packages: the repository's ``derivations/`` and ``proofs_check/`` folders.

They stay top-level folders of the repository (their tests import them as ``derivations`` and
``proofs_check`` from a source checkout) but install under navsym's namespace, as
``navsym.derivations`` and ``navsym.proofs_check`` (pyproject.toml maps the folders), so a wheel
puts no generic top-level name into site-packages.  :func:`install` makes the short names import
the namespaced packages, the same module objects, so that code written against the short names
(``from derivations.verdict import verdict``) works from a wheel, and a foreign package that
happens to be called ``derivations`` is never picked up.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from types import ModuleType

from .extras import require

#: short name -> installed name
PACKAGES = {"derivations": "navsym.derivations", "proofs_check": "navsym.proofs_check"}


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``derivations[.x]`` -> the module ``navsym.derivations[.x]`` itself (one copy, not two)."""

    def find_spec(self, fullname, path=None, target=None):
        head, _, tail = fullname.partition(".")
        if head not in PACKAGES:
            return None
        target_name = PACKAGES[head] + ("." + tail if tail else "")
        if importlib.util.find_spec(target_name) is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec):
        head, _, tail = spec.name.partition(".")
        return importlib.import_module(PACKAGES[head] + ("." + tail if tail else ""))

    def exec_module(self, module):  # already executed under its installed name
        pass


_FINDER = _AliasFinder()


def install() -> None:
    """Make ``import derivations`` / ``import proofs_check`` resolve to navsym's installed copies.

    Idempotent.  Modules already imported under the short names (a test that imported the
    repository's folder directly) are left as they are.
    """
    if _FINDER not in sys.meta_path:
        sys.meta_path.insert(0, _FINDER)


def load(name: str, purpose: str = "navsym audit") -> ModuleType:
    """Import one of the audit packages (``"derivations"``, ``"proofs_check"`` or a submodule).

    Parameters
    ----------
    name : str
        The short name, e.g. ``"proofs_check"`` or ``"derivations.verdict"``.
    purpose : str
        What needs it, for the message when the ``audit`` extra is missing.

    Returns
    -------
    module
        The module, the same object under its short and its installed name.

    Raises
    ------
    MissingExtraError
        When sympy or cvxpy (the ``audit`` extra) is not installed.
    ModuleNotFoundError
        When the package itself is not installed (navsym installed without it).
    """
    install()
    for dep in ("sympy", "cvxpy"):
        require(dep, "audit", purpose)
    return importlib.import_module(name)
