"""navsym: decentralized navigation functions for formation stabilization, built and checked.

Public API
----------
Scenario, load_scenario, builtin_scenarios  -- scenarios (TOML, validated, frozen)
NavModel, build_model                       -- CasADi model, interpreted or compiled C
NavsymError, ScenarioError, BuildError, SingularityError
GeneratedController, generate_controller    -- standalone per-agent controller C code
Region, check_condition, CheckResult        -- the decrease condition S > 0 on a region
k_bounds, empirical_k, KBoundResult         -- k for a scenario: (23), corrected, empirical
paper_k_bound, corrected_k_bound            -- (23) as printed; the corrected sufficient bound
make_property, falsify, SearchSpace         -- closed-loop properties with robustness; falsification
find_equilibria, montecarlo                 -- equilibria other than the formation; outcome shares
certify, find_k, certified_k                -- rigorous proof / refutation of S > 0 (navsym.certify)
SparseModel, formations                     -- large formations: per-agent kernel, generators

The names are imported lazily (PEP 562): ``import navsym`` loads none of CasADi, the certifier,
the embedded generator or matplotlib until a name that needs them is first used, so the command
line starts fast.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

#: public name -> the submodule that defines it (a submodule itself when the value is None)
_EXPORTS: dict[str, str | None] = {
    "contact": None, "formations": None, "plot": None,
    "corrected_k_bound": "bounds", "paper_k_bound": "bounds",
    "CertifiedK": "certify", "CertifyResult": "certify", "certified_k": "certify",
    "certify": "certify", "find_k": "certify",
    "CheckResult": "check", "check_condition": "check",
    "GeneratedController": "embedded", "generate_controller": "embedded",
    "EquilibriaResult": "equilibria", "find_equilibria": "equilibria",
    "BuildError": "errors", "NavsymError": "errors", "NumericalRangeError": "errors",
    "ParameterError": "errors", "ScenarioError": "errors", "SingularityError": "errors",
    "FalsificationResult": "falsify", "SearchSpace": "falsify", "falsify": "falsify",
    "KBoundResult": "kbound", "empirical_k": "kbound", "k_bounds": "kbound",
    "FUNCTION_NAMES": "model", "NavModel": "model", "build_model": "model",
    "MonteCarloResult": "montecarlo", "montecarlo": "montecarlo",
    "Property": "properties", "make_property": "properties",
    "Region": "region",
    "Scenario": "scenario", "builtin_scenarios": "scenario", "default_lambda": "scenario",
    "load_scenario": "scenario",
    "Trajectory": "simulate", "simulate": "simulate",
    "SparseModel": "sparse",
}

__all__ = list(_EXPORTS)


#: exported functions that share their name with the submodule defining them (``navsym.certify`` is
#: the function, as the eager imports bound it, even after ``import navsym.certify.engine``)
_SHADOWED = frozenset({"certify", "falsify", "montecarlo", "simulate"})


class _Package(types.ModuleType):
    def __setattr__(self, name: str, value: Any) -> None:
        # the import system binds a submodule to its parent's attribute after loading it
        if name in _SHADOWED and isinstance(value, types.ModuleType) and value.__name__ == f"{__name__}.{name}":
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def _version() -> str:
    from importlib import metadata  # the one version source: pyproject.toml, through the installed metadata

    try:
        return metadata.version("navsym")
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str) -> Any:
    value: Any
    if name == "__version__":
        value = globals()["__version__"] = _version()
        return value
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'navsym' has no attribute {name!r}") from None
    if module is None:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # static checkers and IDEs see the eager imports
    from . import contact, formations, plot  # noqa: F401
    from .bounds import corrected_k_bound, paper_k_bound  # noqa: F401
    from .certify import CertifiedK, CertifyResult, certified_k, certify, find_k  # noqa: F401
    from .check import CheckResult, check_condition  # noqa: F401
    from .embedded import GeneratedController, generate_controller  # noqa: F401
    from .equilibria import EquilibriaResult, find_equilibria  # noqa: F401
    from .errors import BuildError, NavsymError, NumericalRangeError, ParameterError, ScenarioError, SingularityError  # noqa: F401
    from .falsify import FalsificationResult, SearchSpace, falsify  # noqa: F401
    from .kbound import KBoundResult, empirical_k, k_bounds  # noqa: F401
    from .model import FUNCTION_NAMES, NavModel, build_model  # noqa: F401
    from .montecarlo import MonteCarloResult, montecarlo  # noqa: F401
    from .properties import Property, make_property  # noqa: F401
    from .region import Region  # noqa: F401
    from .scenario import Scenario, builtin_scenarios, default_lambda, load_scenario  # noqa: F401
    from .simulate import Trajectory, simulate  # noqa: F401
    from .sparse import SparseModel  # noqa: F401
