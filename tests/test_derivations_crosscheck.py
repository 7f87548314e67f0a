"""The derivations (sympy / mpmath) against the CasADi model, at counterexamples and random points."""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from derivations import _mpeval, eq19_21_product, lemma_iv1, prop_iv3
from navsym import bounds


def _scenario(ce: dict) -> navsym.Scenario:
    return navsym.Scenario(positions=ce["positions"], edges=ce["edges"], obstacles=ce["obstacles"], R=ce["R"],
                           d=ce["d"], k=ce["k"], K=1.0, name="chain")


@pytest.mark.parametrize("k", [None, 3.0])
def test_chain_counterexample_S_negative_in_casadi(get_model, k):
    ce = prop_iv3.chain_counterexample(k)
    m = get_model(_scenario(ce), "interpreted")
    q = np.array(ce["positions"])
    P = m.P(q)
    np.testing.assert_allclose(P, ce["P"], rtol=1e-6, atol=1e-12)
    assert m.S(q) < 0 and m.S(q) == pytest.approx(ce["S"], rel=1e-6)
    # the premise of (23): every label above delta^2
    labels = [float(np.sum((q[i] - q[j] - np.asarray(c)) ** 2)) for i, j, c in ce["edges"]]
    assert min(labels) > ce["delta"] ** 2
    if k is None:
        assert ce["k"] >= bounds.paper_k_bound(m.scenario, ce["delta"])


def test_lemma_iv1_counterexample_in_casadi(get_model):
    ce = lemma_iv1.triangle_counterexample()
    m = get_model("triangle", "interpreted")
    q = np.array(ce["q"])
    assert m.beta_i(q, 0) == 1.0
    assert np.linalg.norm(m.grad_phi_i(q, 0)) < 1e-14
    assert m.gamma_di(q, 0) == pytest.approx(float(sum(ce["labels"])), rel=1e-12)


def test_product_counterexample_in_casadi(get_model):
    import casadi as ca

    ce = eq19_21_product.triangle_counterexample()
    m = get_model("triangle", "interpreted")
    qs = ca.SX.sym("q", 6)
    bi = m.symbolic["beta_i"](qs, ca.DM(m.params))[1]
    g = ca.Function("g", [qs], [ca.gradient(bi, qs)[2:4]])
    val = np.linalg.norm(np.array(g(np.ravel(ce["q"]))).ravel())
    assert val == pytest.approx(float(ce["|grad_i beta_i|"]), rel=1e-10)


def test_mpmath_formulas_match_casadi_at_random_points(get_model, make_random_scenario, rng):
    for _ in range(3):
        sc = make_random_scenario(rng, n_obstacles=3, d=0.4)
        m = get_model(sc, "interpreted")
        for _ in range(4):
            q = sc.positions + rng.normal(scale=0.05, size=sc.positions.shape)
            if np.any(np.linalg.norm(q, axis=1) >= sc.R):
                continue
            ev = _mpeval.evaluate(q.tolist(), [(i, j, c.tolist()) for i, j, c in sc.edges], sc.obstacles.tolist(),
                                  sc.R, sc.d, sc.k, dps=30)
            np.testing.assert_allclose(m.P(q), [float(v) for v in ev["P"]], rtol=1e-8, atol=1e-12)
            assert m.beta(q) == pytest.approx(float(ev["beta"]), rel=1e-10, abs=1e-300)
            assert m.gamma_d(q) == pytest.approx(float(ev["gamma_d"]), rel=1e-12)


def _pointwise(sc, q, k):
    """k |x_i| > gamma_d sum_tau h_k(r_tau) for each agent (the corrected condition at q)."""
    out = []
    gd = sum(float(np.sum((q[i] - q[j] - c) ** 2)) for i, j, c in sc.edges)
    for i in range(sc.n_agents):
        x = np.zeros(sc.dim)
        for a, b, c in sc.edges:
            if a == i:
                x += 2 * (q[a] - q[b] - c)
            elif b == i:
                x -= 2 * (q[a] - q[b] - c)
        rs = [sc.R - np.linalg.norm(q[i])] + [np.linalg.norm(q[i] - p) for p in sc.obstacles]
        rs += [np.linalg.norm(q[i] - q[j]) for j in range(sc.n_agents) if j != i]
        rep = gd * float(np.sum(bounds.repulsion(np.array(rs), k, sc.d, sc.lam)))
        out.append(k * np.linalg.norm(x) > rep)
    return np.array(out)


def test_pointwise_corrected_condition_implies_positive_P(get_model, make_random_scenario, rng):
    certified = negative = 0
    for _ in range(3):
        sc = make_random_scenario(rng, n_agents=3, dim=2, n_obstacles=3, d=0.3)
        m = get_model(sc, "interpreted")
        for _ in range(150):
            i = int(rng.integers(sc.n_agents))
            q = sc.positions.copy()
            t = int(rng.integers(sc.n_obstacles))
            u = rng.normal(size=2)
            q[i] = sc.obstacles[t] + u / np.linalg.norm(u) * rng.uniform(0.002, 0.3)
            if np.linalg.norm(q[i]) >= sc.R:
                continue
            k = float(rng.choice([0.8, 2.0, 3.0, 10.0, 50.0]))
            mk = m.with_k(k)
            P = mk.P(q)
            ok = _pointwise(sc, q, k)
            assert np.all(P[ok] > 0), (q, k, P, ok)
            certified += int(ok.sum())
            negative += int((P < 0).sum())
    assert certified > 50 and negative > 0  # the test is neither vacuous nor blind


def test_ab_bound_counterexample_in_casadi(get_model):
    import casadi as ca

    ab = prop_iv3.ab_bound_counterexample()
    m = get_model("triangle", "interpreted")
    assert m.scenario.k == ab["k"]
    qs = ca.SX.sym("q", 6)
    p = ca.DM(m.params)
    beta = m.symbolic["beta"](qs, p)
    beta_1 = m.symbolic["beta_i"](qs, p)[0]
    grads = ca.Function("g", [qs], [ca.gradient(beta, qs)[0:2], ca.gradient(beta_1, qs)[0:2]])
    q = np.ravel(ab["q"])
    gb, gbi = (np.linalg.norm(np.array(v).ravel()) for v in grads(q))
    qa = np.array(ab["q"])
    k = m.scenario.k
    a1 = m.gamma_d(qa) * m.beta(qa) ** (1 / k - 1) * gb
    b1 = m.gamma_di(qa, 0) * m.beta_i(qa, 0) ** (1 / k - 1) * gbi
    assert gb == pytest.approx(ab["|grad_1 beta|"], rel=1e-12)
    assert gbi == pytest.approx(ab["|grad_1 beta_1|"], rel=1e-12)
    assert a1 == pytest.approx(ab["|a_1|"], rel=1e-12) and b1 == pytest.approx(ab["|b_1|"], rel=1e-12)
    assert a1 > m.gamma_d(qa) * gb and b1 > m.gamma_di(qa, 0) * gbi and gb < gbi
