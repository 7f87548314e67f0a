"""The audit's convergence entry is computed from the equilibrium search, not written."""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from navsym.commands import audit
from navsym.equilibria import EquilibriaResult, Equilibrium


def _result(kinds: list[str]) -> EquilibriaResult:
    sc = navsym.load_scenario("diamond")
    eqs = []
    for j, kind in enumerate(kinds):
        re = [-1.0, -0.5] if kind == "stable" else [-1.0, 0.3]
        eqs.append(Equilibrium(configuration=sc.positions + 0.01 * j, phi=0.1 + j, gamma_d=0.2, residual=1e-12,
                               eigenvalues=np.array(re, dtype=complex), kind=kind, translation_removed=False))
    return EquilibriaResult(scenario=sc, equilibria=eqs, starts=13, tried=13, converged_to_formation=11,
                            failed=0, residual_tol=1e-10, seconds=0.0, seed=0)


def test_convergence_entry_follows_the_equilibria(monkeypatch):
    saddles = audit.convergence_verdict([_result(["saddle", "saddle"])]).to_dict()
    stable = audit.convergence_verdict([_result(["saddle", "stable"])]).to_dict()
    assert "consistent with almost global convergence" in saddles["correct"]
    assert "consistent with almost global" not in stable["correct"]
    assert "refuted for diamond" in stable["correct"] and "max Re(eig) -0.5" in stable["correct"]
    assert stable["counterexample"]["phi"] == 1.1
    # closed_loop_records uses the search's results (monkeypatched here), not a template
    monkeypatch.setattr(audit, "equilibria_results", lambda names: [_result(["stable"])])
    cl = {"findings": [{"scenario": "diamond", "k": 2.0, "falsified": False, "runs": 10, "start": [],
                        "contact": {"verdict": "clear", "distance": 0.1, "label": "agents 1 and 2", "time": 1.0},
                        "montecarlo": {"runs": 10, "converged": 9, "contact": 0, "stalled": 1, "left_workspace": 0,
                                       "failed": 0, "near_misses": 0, "smallest distance": 0.1},
                        "certified": None}]}
    col, conv = audit.closed_loop_records(cl)
    assert "refuted for diamond" in conv["correct"] and "diamond: 1 of 10 random starts stalled" in conv["correct"]
    assert col["verdict"] == "holds" and "clear (closest 0.1)" in col["correct"]
    monkeypatch.setattr(audit, "equilibria_results", lambda names: [_result(["saddle"])])
    assert "consistent with almost global" in audit.closed_loop_records(cl)[1]["correct"]


@pytest.mark.slow
def test_stable_equilibrium_is_proved_in_arb_and_a_saddle_is_not(get_model):
    from navsym.equilibrium_proof import prove_stable_equilibrium

    m = get_model("diamond")
    res = navsym.find_equilibria(m, 50, seed=0, basin_radii=())
    stable = [e for e in res.equilibria if e.kind == "stable"]
    others = [e for e in res.equilibria if e.kind != "stable"]
    assert stable and others
    # independent check of the floating-point classification: numpy eigenvalues of a central
    # finite-difference Jacobian of u
    for e in stable:
        q = e.configuration
        h = 1e-6
        J = np.column_stack([(m.u(q + h * v.reshape(q.shape)) - m.u(q - h * v.reshape(q.shape))).ravel() / (2 * h)
                             for v in np.eye(q.size)])
        assert np.max(np.linalg.eigvals(J).real) < 0
        assert prove_stable_equilibrium(m, q).status == "proved"
    for e in others:
        assert prove_stable_equilibrium(m, e.configuration).status == "undecided"
    # a box that holds no equilibrium is not "proved"
    moved = stable[0].configuration + 1e-4
    assert prove_stable_equilibrium(m, moved).status == "undecided"
    v = audit.convergence_verdict([res]).to_dict()
    assert v["strength"].startswith("refutation") and "proved in arb" in v["correct"]


def test_audit_rows_cite_the_certified_safe_set():
    # the rows cite what the safe-set certifier proved (navsym.certify.safeset), computed, not written
    from navsym.certify.safeset import safe_set_summary

    sc = navsym.load_scenario("diamond")
    ss = safe_set_summary(sc, level=0.004, time_limit=60)  # a level the certifier proves in a second
    assert ss["verdict"] == "certified" and ss["level"] == pytest.approx(0.004)
    # and at the proved aggregate k of the scenario (certified there too, the same level)
    from navsym.bounds import aggregate_k_bound
    from navsym.region import default_region

    k_proved = float(aggregate_k_bound(sc, default_region(sc)).k)
    ss["at_proved_k"] = safe_set_summary(sc, k=k_proved, level=0.004, time_limit=60)
    assert ss["at_proved_k"]["verdict"] == "certified"
    cl = {"findings": [{"scenario": "diamond", "k": 2.0, "falsified": False, "runs": 10, "start": [],
                        "contact": {"verdict": "clear", "distance": 0.1, "label": "agents 1 and 2", "time": 1.0},
                        "montecarlo": {"runs": 10, "converged": 9, "contact": 0, "stalled": 1, "left_workspace": 0,
                                       "failed": 0, "near_misses": 0, "smallest distance": 0.1},
                        "certified": ss}]}
    import navsym.commands.audit as A

    orig = A.equilibria_results
    try:
        A.equilibria_results = lambda names: [_result(["saddle", "stable"])]  # phi 0.1 and 1.1: above 0.004
        col, conv = A.closed_loop_records(cl)
        assert "phi < 0.004" in col["correct"] and "proof, navsym certify --safe-set" in col["correct"]
        assert f"at the proved k = {k_proved:.6g} (aggregate bound)" in col["correct"]
        assert "Proved convergence: diamond k = 2" in conv["correct"]
        assert "above its scenario's certified level" in conv["correct"]
        # an equilibrium below the level is reported as such, never hidden
        A.equilibria_results = lambda names: [_result(["saddle"])]
        low = dict(ss, level=0.5)
        cl["findings"][0]["certified"] = low
        _, conv2 = A.closed_loop_records(cl)
        assert "below a certified level" in conv2["correct"] and "0.1" in conv2["correct"]
    finally:
        A.equilibria_results = orig
