"""proofs_check: the lemma checks find what the closed forms say they must."""

from __future__ import annotations

import json

import numpy as np
import pytest

import navsym
import proofs_check
from navsym import bounds
from proofs_check import lemma_iv1, lemma_iv2, obstacle_gradients


@pytest.fixture(scope="module")
def triangle_rows(cache_dir):
    sc = navsym.load_scenario("triangle")
    model = navsym.build_model(sc, cache=cache_dir)
    return sc, model, proofs_check.run_all(sc, samples=256, model=model)


def test_run_all_rows_have_the_audit_fields(triangle_rows):
    _, _, rows = triangle_rows
    json.dumps(rows, allow_nan=False)
    eqs = {r["equation"] for r in rows}
    assert {"(14)", "(18)", "(20)", "(21)", "(23)"} <= eqs
    for r in rows:
        for key in ("claim", "equation", "value", "bound", "holds", "configuration", "region"):
            assert key in r


def test_lemma_iv1_fails_for_degree_two_and_holds_for_degree_one(triangle_rows):
    sc, model, rows = triangle_rows
    lem = {r["agent"]: r for r in rows if r["equation"] == "(14)"}
    # Agent 1 has two neighbours: at the midpoint of its two targets its goal gradient is 0
    # while both labels exceed delta^2.  Recompute both facts at the configuration returned.
    q = np.array(lem["1"]["configuration"])
    assert not lem["1"]["holds"]
    h = 1e-6
    grad = [(model.gamma_di(q + e, 0) - model.gamma_di(q - e, 0)) / (2 * h)
            for e in (np.eye(6)[a].reshape(3, 2) * h for a in range(2))]
    assert np.linalg.norm(grad) == pytest.approx(lem["1"]["value"], abs=1e-6)
    assert np.linalg.norm(grad) < lem["1"]["bound"]
    delta = lem["1"]["delta"]
    for i, j, c in sc.edges:
        assert np.sum((q[i] - q[j] - c) ** 2) >= delta**2 * (1 - 1e-9)
    # Degree 1: ||grad|| = 2 sqrt(label) >= 2 delta, the minimum, attained on the floor.
    for name in ("2", "3"):
        assert lem[name]["holds"]
        assert lem[name]["value"] == pytest.approx(2 * delta, rel=1e-6)


def test_lemma_iv2_maximum_matches_the_closed_form(get_model):
    m = get_model("diamond")
    (row,) = lemma_iv2.check(m, samples=256)
    assert row["value"] == pytest.approx(bounds.grad_beta_max(m.scenario.d, m.scenario.lam), rel=1e-8)
    assert row["holds"] and row["bound"] / row["value"] > 1e3  # (18) is loose by orders of magnitude
    assert 0 < row["distance"] < m.scenario.d


def test_product_gradients_are_at_least_one_term(get_model):
    m = get_model("diamond")
    rows = obstacle_gradients.check(m, samples=256, n_starts=3)
    single = bounds.grad_beta_max(m.scenario.d, m.scenario.lam)
    for r in rows:
        assert r["value"] >= single * (1 - 1e-6)  # one active term alone reaches the single-term max
        q = np.array(r["configuration"])
        assert np.all(np.linalg.norm(q, axis=1) <= m.scenario.R + 1e-9)


def test_lemma_iv1_helper_on_a_random_scenario(make_random_scenario, rng, get_model):
    sc = make_random_scenario(rng, n_agents=3, dim=2, n_obstacles=1)
    rows = lemma_iv1.check(get_model(sc, "interpreted"), delta=0.05, samples=128, n_starts=2)
    assert len(rows) == int(np.sum(sc.degrees > 0))
    for r in rows:
        assert r["holds"] == (r["value"] >= r["bound"] * (1 - 1e-9))


def test_proposition_rows_state_their_clearance(triangle_rows):
    # (23) is false on the paper's premise (the audit's counterexample sits 4.5e-17 from an
    # obstacle); a row checked with a clearance must say so, or "holds" reads as a contradiction.
    sc, _, rows = triangle_rows
    prop = [r for r in rows if r["equation"] in ("(23)", "(22)-(23)")]
    assert len(prop) == 1 + sc.n_agents
    eps = prop[0]["region"]["epsilon"]
    assert eps > 0
    for r in prop:
        assert f"clearance eps = {eps:g}" in r["claim"] and "no clearance" in r["claim"]
        assert r["region"]["epsilon"] == eps



def test_extreme_ignores_undefined_samples():
    # A quantity undefined (NaN) on part of the samples: the extreme comes from the rest, refined by IPOPT.
    import casadi as ca

    from proofs_check._optimise import extreme

    x = ca.SX.sym("x", 1)
    expr = ca.if_else(x[0] < 0.05, np.nan, (x[0] - 0.5) ** 2)
    samples = np.linspace(0.0, 1.0, 41).reshape(-1, 1)
    value, arg, info = extreme(x, expr, samples, ca.SX.zeros(0, 1), [], [], [0.0], [1.0],
                               inside=lambda xo: 0.0 <= xo[0] <= 1.0, maximise=False)
    assert np.isfinite(value) and value < 1e-12 and abs(arg[0] - 0.5) < 1e-6
    assert info["undefined_samples"] == 2


def test_rows_carry_certified_bounds_on_the_right_side(triangle_rows):
    _, _, rows = triangle_rows
    lem = [r for r in rows if r["equation"] == "(14)"]
    assert lem and all(r["sdp"]["verified"] for r in lem)
    for r in lem:   # a proved lower bound of the minimum cannot exceed a value attained by IPOPT
        assert r["certified"] <= r["value"] * (1 + 1e-9) + 1e-12 and r["gap"] >= 0
    by = {r["agent"]: r for r in lem}
    assert by["1"]["certified_status"] == "refuted" and by["2"]["certified_status"] == "proved"
    (r18,) = [r for r in rows if r["equation"] == "(18)"]
    assert r18["certified"] >= r18["value"] and r18["certified_status"] == "proved"
    (agg,) = [r for r in rows if r["equation"] == "aggregate"]
    assert agg["certified"] == pytest.approx(4.0, rel=1e-9) and agg["holds"]   # 4 lambda_2(P3) = 4
