"""Proposition IV.3 at the printed k: S > 0 and every P_i > 0 on the premise region at k = (23)."""

from __future__ import annotations

from navsym import bounds
from navsym.check import check_condition
from navsym.model import NavModel
from navsym.region import Region


def check(model: NavModel, epsilon: float, delta: float, samples: int = 2048, seed: int = 0,
          n_starts: int = 4) -> list[dict]:
    """Check S > 0 and min P_i at k = (23) as printed, with clearance epsilon and labels >= delta^2.

    The region is the premise (labels >= delta^2) *with a clearance* epsilon, which the
    paper's premise does not have: every claim says so, since a verdict "holds" here does
    not contradict a counterexample at a smaller clearance (the audit's needs 4.5e-17).
    """
    sc = model.scenario
    k = float(bounds.paper_k_bound(sc, delta))
    region = Region(epsilon=epsilon, delta=delta)
    res = check_condition(model, region, k=k, samples=samples, seed=seed, n_starts=n_starts)
    where = (f"on the premise region with clearance eps = {epsilon:g} (the paper's premise has no "
             "clearance; see the audit)")
    out = [{
        "claim": f"Proposition IV.3 with k = (23) as printed: S = sum_i P_i > 0 {where}",
        "equation": "(23)", "kind": "minimum", "agent": None, "value": res.worst_value, "bound": 0.0,
        "holds": res.holds, "configuration": res.worst_configuration.tolist(), "k": k,
        "region": {**region.to_dict(), "description": region.describe(sc)},
        "details": {"worst_kind": res.worst.kind, "n_violating": res.n_violating, "samples": res.n_samples,
                    "clearance": epsilon},
    }]
    for a in res.agents:
        out.append({
            "claim": f"Proof of Proposition IV.3 with k = (23): P_{a['agent']} > 0 {where}",
            "equation": "(22)-(23)", "kind": "minimum", "agent": a["agent"], "value": a["min_P"],
            "bound": 0.0, "holds": not a["P_negative"], "configuration": a["configuration"].tolist(), "k": k,
            "region": {**region.to_dict(), "description": region.describe(sc)}, "details": {"source": a["source"]},
            "gamma_d": float(model.gamma_d(a["configuration"])),
        })
    return out
