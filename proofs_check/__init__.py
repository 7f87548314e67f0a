"""Numeric checks of the paper's lemma bounds on a scenario, built on navsym's checker.

Each check optimises (sampling, then IPOPT with exact derivatives) the quantity a lemma
bounds, on the lemma's premise region, and compares it with the printed bound:

* :mod:`proofs_check.lemma_iv1` -- min ||grad_i gamma_di|| against n_i delta^2 / R (14);
* :mod:`proofs_check.lemma_iv2` -- max ||grad_i beta_it|| against (18);
* :mod:`proofs_check.obstacle_gradients` -- max ||grad_i beta_i|| and ||grad_i beta|| against (20)-(21);
* :mod:`proofs_check.proposition` -- S and each P_i at k = (23) as printed.

:func:`run_all` returns one dict per check with ``claim``, ``equation``, ``value``,
``bound``, ``holds``, ``configuration`` (the one attaining the value), ``region`` and
``details``.  navsym's core never imports this package.
"""

from __future__ import annotations

from typing import Any

from . import lemma_iv1, lemma_iv2, obstacle_gradients, proposition

__all__ = ["run_all", "lemma_iv1", "lemma_iv2", "obstacle_gradients", "proposition"]


def run_all(
    scenario: Any,
    epsilon: float | None = None,
    delta: float | None = None,
    samples: int = 2048,
    seed: int = 0,
    model: Any = None,
    proposition_check: bool = True,
) -> list[dict]:
    """Run every lemma check on a scenario.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario or a built-in name / TOML path.
    epsilon : float, optional
        Clearance for the proposition check (default d / 10).
    delta : float, optional
        The label floor of Lemma IV.1 and (23) (default d / 4).
    samples, seed : int
        Samples per check and their seed.
    model : NavModel, optional
        A model of the scenario to reuse (default: build the compiled one).
    proposition_check : bool
        Include the check of S and P_i at k = (23).

    Returns
    -------
    list of dict
        claim, equation, value, bound, holds, configuration, region, details.
    """
    import navsym
    from navsym.kbound import default_delta
    from navsym.region import default_region

    sc = navsym.load_scenario(scenario) if isinstance(scenario, str) else scenario
    if model is None:
        model = navsym.build_model(sc)
    delta = default_delta(sc) if delta is None else float(delta)
    epsilon = default_region(sc).epsilon if epsilon is None else float(epsilon)
    rows = []
    rows += lemma_iv1.check(model, delta, samples=samples, seed=seed)
    rows += lemma_iv2.check(model, samples=samples, seed=seed)
    rows += obstacle_gradients.check(model, samples=samples, seed=seed)
    if proposition_check:
        rows += proposition.check(model, epsilon, delta, samples=samples, seed=seed)
    for r in rows:
        r.setdefault("scenario", sc.name)
        r["delta"] = delta
    return rows
