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
"""

from . import contact, formations, plot
from .bounds import corrected_k_bound, paper_k_bound
from .certify import CertifiedK, CertifyResult, certified_k, certify, find_k
from .check import CheckResult, check_condition
from .embedded import GeneratedController, generate_controller
from .equilibria import EquilibriaResult, find_equilibria
from .errors import BuildError, NavsymError, NumericalRangeError, ParameterError, ScenarioError, SingularityError
from .falsify import FalsificationResult, SearchSpace, falsify
from .kbound import KBoundResult, empirical_k, k_bounds
from .model import FUNCTION_NAMES, NavModel, build_model
from .montecarlo import MonteCarloResult, montecarlo
from .properties import Property, make_property
from .region import Region
from .scenario import Scenario, builtin_scenarios, default_lambda, load_scenario
from .simulate import Trajectory, simulate
from .sparse import SparseModel

__version__ = "0.1.0"

__all__ = [
    "BuildError", "NavsymError", "NumericalRangeError", "ParameterError", "ScenarioError", "SingularityError",
    "FUNCTION_NAMES", "NavModel", "build_model",
    "Scenario", "builtin_scenarios", "default_lambda", "load_scenario",
    "Trajectory", "simulate", "plot",
    "GeneratedController", "generate_controller",
    "Region", "CheckResult", "check_condition", "KBoundResult", "empirical_k", "k_bounds",
    "paper_k_bound", "corrected_k_bound",
    "Property", "make_property", "SearchSpace", "FalsificationResult", "falsify",
    "EquilibriaResult", "find_equilibria", "MonteCarloResult", "montecarlo",
    "certify", "CertifyResult", "find_k", "certified_k", "CertifiedK",
    "SparseModel", "formations", "contact",
]
