"""Numeric checks of the paper's lemma bounds on a scenario, built on navsym's checker.

Each check optimises (sampling, then IPOPT with exact derivatives) the quantity a lemma
bounds, on the lemma's premise region, and compares it with the printed bound:

* :mod:`proofs_check.lemma_iv1` -- min ||grad_i gamma_di|| against n_i delta^2 / R (14);
* :mod:`proofs_check.lemma_iv2` -- max ||grad_i beta_it|| against (18);
* :mod:`proofs_check.obstacle_gradients` -- max ||grad_i beta_i|| and ||grad_i beta|| against (20)-(21);
* :mod:`proofs_check.proposition` -- S and each P_i at k = (23) as printed;
* :mod:`proofs_check.sdp` -- the polynomial statements (Lemma IV.1 per agent, Lemma IV.2, the
  aggregate inequality ||grad gamma_d||^2 >= c gamma_d) bounded by convex relaxations (cvxpy) and
  proved exactly from the SDP solution; with ``certify=True`` the (14) and (18) rows carry
  ``certified``, ``certified_status``, ``gap`` and ``sdp`` (the relaxation's details), and an
  "aggregate" row is added.

:func:`run_all` returns one dict per check with ``claim``, ``equation``, ``value``,
``bound``, ``holds``, ``configuration`` (the one attaining the value), ``region`` and
``details``.  navsym's core never imports this package.
"""

from __future__ import annotations

from typing import Any

from . import lemma_iv1, lemma_iv2, obstacle_gradients, proposition, sdp

__all__ = ["run_all", "lemma_iv1", "lemma_iv2", "obstacle_gradients", "proposition", "sdp"]


def run_all(
    scenario: Any,
    epsilon: float | None = None,
    delta: float | None = None,
    samples: int = 2048,
    seed: int = 0,
    model: Any = None,
    proposition_check: bool = True,
    certify: bool = True,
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
    certify : bool
        Attach the SDP-certified bounds (:mod:`proofs_check.sdp`) to the (14) and (18) rows and add
        the aggregate row.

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
    if certify:
        rows = _attach_certificates(sc, model, rows, delta, epsilon, samples, seed)
    for r in rows:
        r.setdefault("scenario", sc.name)
        r["delta"] = delta
    return rows


def _attach_certificates(sc, model, rows: list[dict], delta: float, epsilon: float, samples: int,
                         seed: int) -> list[dict]:
    """The SDP rows of :func:`proofs_check.sdp.rows`, merged into the optimisation rows they certify."""
    optimised = {("(14)", r["agent"]): r["value"] for r in rows if r["equation"] == "(14)"}
    optimised.update({("(14) configuration", r["agent"]): r["configuration"] for r in rows if r["equation"] == "(14)"})
    for r in rows:
        if r["equation"] == "(18)":
            optimised["(18)"], optimised["(18) distance"] = r["value"], r["distance"]
    cert = sdp.rows(sc, model=model, delta=delta, epsilon=epsilon, samples=samples, seed=seed, optimised=optimised)
    by_key = {(c["equation"], c["agent"]): c for c in cert}
    for r in rows:
        c = by_key.get((r["equation"], r["agent"]))
        if c is not None and r["equation"] in ("(14)", "(18)"):
            r.update({"certified": c["certified"], "certified_status": c["status"], "gap": c["gap"],
                      "sdp": {"verified": c["verified"], "method": c["method"], "sense": c["sense"], **c["details"]}})
    agg = by_key[("aggregate", None)]
    rows.append({
        "claim": agg["claim"], "equation": "aggregate", "kind": "minimum", "agent": None,
        "value": agg["optimised"], "bound": agg["certified"], "certified": agg["certified"],
        "holds": bool(agg["verified"] and agg["optimised"] >= agg["certified"]),
        "certified_status": agg["status"], "gap": agg["gap"],
        "configuration": agg["details"]["ipopt_configuration"],
        "region": {"epsilon": epsilon, "gamma_floor": 1e-4,
                   "description": f"clearance >= {epsilon:g}, gamma_d >= 1e-4 (the quotient is scale-free)"},
        "details": {"sdp": {"verified": agg["verified"], "method": agg["method"], **agg["details"]}},
    })
    return rows
