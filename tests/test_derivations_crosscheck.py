"""The derivations (sympy / mpmath) against the CasADi model, at counterexamples and random points."""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from derivations import _mpeval, eq19_21_product, lemma_iv1, prop_iv3, prop_iv3_family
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


# -- Issue 4: the sympy expressions themselves, lambdified, against the CasADi model -------------------------

def _sympy_functions(sc: navsym.Scenario):
    """The paper's functions as sympy expressions of the flat q, lambdified with numpy.

    beta_it in the printed form (4) (exponent (sign(d - r) + 1)/2), b_ij by (6), the boundary factor
    with r = R - |q_i|; gradients of the factors by (15) (whose norm is (16)), grad_i beta_i by (19),
    grad_i beta = bar_beta_i grad_i beta_i (21), grad_i phi_i by (10), grad_i phi by (12), P_i their
    inner product.  Nothing here comes from navsym.potentials.
    """
    import sympy as sp

    from derivations._sym import LAMBDA_PAPER, paper_form
    from derivations._sym import d as d_sym

    N, n = sc.n_agents, sc.dim
    qs = sp.symbols(f"q0:{N * n}", real=True)
    Q = [sp.Matrix(qs[i * n:(i + 1) * n]) for i in range(N)]
    d, R, k = sp.Float(sc.d, 30), sp.Float(sc.R, 30), sp.Float(sc.k, 30)
    lam = LAMBDA_PAPER.subs(d_sym, d)
    norm = lambda v: sp.sqrt((v.T * v)[0, 0])

    def factor(r, dr_dq):
        """(value, gradient) of one proximity factor at distance r with r's gradient dr_dq (15)."""
        z = r**2 - d**2
        val = paper_form(r, d, lam)
        grad = sp.Piecewise((1, r < d), (0, True)) * (-2 * lam * z / (1 + z**2) ** 2) * 2 * r * dr_dq
        return val, grad, sp.Piecewise((-4 * lam * z * sp.sqrt(z + d**2) / (1 + z**2) ** 2, r < d), (0, True))

    env = {i: [] for i in range(N)}       # factors of beta_i: (value, gradient w.r.t. q_i, (16) norm)
    for i in range(N):
        rb = R - norm(Q[i])
        env[i].append(factor(rb, -Q[i] / norm(Q[i])))
        for p in sc.obstacles:
            diff = Q[i] - sp.Matrix([sp.Float(float(v), 30) for v in p])
            env[i].append(factor(norm(diff), diff / norm(diff)))
        for j in range(N):
            if j != i:
                diff = Q[i] - Q[j]
                env[i].append(factor(norm(diff), diff / norm(diff)))
    beta_i = [sp.Mul(*(f[0] for f in env[i])) for i in range(N)]
    grad_beta_i = []
    for i in range(N):   # (19): sum_t bar_beta_it grad beta_it
        g = sp.zeros(n, 1)
        for t, (_, gt, _) in enumerate(env[i]):
            g += sp.Mul(*(f[0] for u, f in enumerate(env[i]) if u != t)) * gt
        grad_beta_i.append(g)
    beta = sp.Integer(1)
    for i in range(N):
        beta *= sp.Mul(*(f[0] for f in env[i][: 1 + sc.n_obstacles]))
        for j in range(i + 1, N):
            beta *= env[i][1 + sc.n_obstacles + (j - 1 if j > i else j)][0]
    labels = [((Q[i] - Q[j] - sp.Matrix(list(map(float, c)))).T * (Q[i] - Q[j] - sp.Matrix(list(map(float, c)))))[0, 0]
              for i, j, c in sc.edges]
    gamma_d = sum(labels)
    gamma_di = [sum(lab for lab, (a, b, _) in zip(labels, sc.edges) if i in (a, b)) for i in range(N)]
    x = [sp.Matrix([sp.diff(gamma_di[i], v) for v in Q[i]]) for i in range(N)]
    phi = gamma_d * sp.exp(-beta ** (1 / k))
    phi_i = [gamma_di[i] * sp.exp(-beta_i[i] ** (1 / k)) for i in range(N)]
    gphi_i = [sp.exp(-beta_i[i] ** (1 / k)) * (x[i] - gamma_di[i] / k * beta_i[i] ** (1 / k - 1) * grad_beta_i[i])
              for i in range(N)]                                                          # (10)
    gphi = [sp.exp(-beta ** (1 / k)) * (x[i] - gamma_d / k * beta ** (1 / k - 1) * (beta / beta_i[i])
                                        * grad_beta_i[i]) for i in range(N)]               # (12), (21)
    P = [(gphi[i].T * gphi_i[i])[0, 0] for i in range(N)]
    grad_norm_16 = [[f[2] for f in env[i]] for i in range(N)]
    grad_norm_15 = [[norm(f[1]) for f in env[i]] for i in range(N)]
    exprs = {"gamma_d": gamma_d, "beta": beta, "phi": phi, "gamma_di": gamma_di, "beta_i": beta_i, "phi_i": phi_i,
             "grad_phi_i": [c for g in gphi_i for c in g], "grad_phi": [c for g in gphi for c in g], "P": P,
             "(16)": [c for row in grad_norm_16 for c in row], "(15) norm": [c for row in grad_norm_15 for c in row]}
    return {key: sp.lambdify([qs], e, "numpy") for key, e in exprs.items()}


def test_sympy_expressions_agree_with_casadi_to_round_off(get_model, rng):
    sc = navsym.Scenario(positions=[[0.2, 0.1], [-0.1, 0.25], [0.05, -0.2]],
                         edges=[(0, 1, (0.3, -0.1)), (2, 0, (-0.1, -0.35)), (1, 2, (-0.15, 0.4))],
                         obstacles=[[0.3, 0.3], [-0.2, -0.1]], R=1.0, d=0.4, k=1.7, K=1.0,
                         allow_inconsistent_offsets=True)
    f = _sympy_functions(sc)
    m = get_model(sc, "interpreted")
    active = 0
    for _ in range(12):
        q = sc.positions + rng.normal(scale=0.12, size=sc.positions.shape)
        if np.any(np.linalg.norm(q, axis=1) >= sc.R - 1e-3):
            continue
        flat = q.ravel()
        beta_i = np.asarray(f["beta_i"](flat), dtype=float)
        active += int(np.sum(beta_i < 1))
        for key in ("gamma_d", "beta", "phi"):
            assert m.call(key, q)[0] == pytest.approx(float(f[key](flat)), rel=1e-12, abs=1e-300), key
        for key in ("gamma_di", "beta_i", "phi_i"):
            np.testing.assert_allclose(m.call(key, q), np.asarray(f[key](flat), dtype=float), rtol=1e-12, err_msg=key)
        for key in ("grad_phi_i", "grad_phi"):
            ref = np.asarray(f[key](flat), dtype=float)
            np.testing.assert_allclose(m.call(key, q), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max(), err_msg=key)
        ref_P = np.asarray(f["P"](flat), dtype=float)
        scale = np.linalg.norm(m.grad_phi(q), axis=1) * np.linalg.norm(m.call("grad_phi_i", q).reshape(3, 2), axis=1)
        np.testing.assert_allclose(m.P(q), ref_P, rtol=1e-12, atol=1e-13 * scale.max())
        # (16) is the norm of (15)'s gradient
        np.testing.assert_allclose(np.asarray(f["(16)"](flat), dtype=float),
                                   np.asarray(f["(15) norm"](flat), dtype=float), rtol=1e-12, atol=1e-300)
    assert active >= 10   # proximity factors were active: the comparison covers the repulsive terms


# -- Issue 10 item 4: the Prop. IV.3 family's scalar reduction against the CasADi model --------------------------

@pytest.mark.parametrize("k", [0.7, 1.2, 2.0, 3.0, 10.0, 1000.0])
def test_family_reduction_equals_model_S(get_model, k):
    import sympy as sp

    data = prop_iv3_family.scenario_data("triangle")
    S_red, ratio = prop_iv3_family.reduction_expr(data["d"])
    f = sp.lambdify([prop_iv3_family.r, prop_iv3_family.k],
                    S_red.subs({prop_iv3_family.cx: data["c_x"], prop_iv3_family.h: data["h"]}), "mpmath")
    m = get_model("triangle", "interpreted").with_k(k)
    negative = 0
    for rr in np.geomspace(1e-5, 0.199, 60):
        q = np.array([[float(v) for v in p] for p in prop_iv3_family.family_positions(rr, data)])
        ref = float(f(rr, k))
        got = m.S(q)
        assert got == pytest.approx(ref, rel=1e-12, abs=1e-12 * max(1.0, abs(ref)))
        negative += got < 0
    assert negative > 0        # the family does reach S < 0 at this k (the test is not vacuous)


def test_family_witness_is_negative_in_casadi(get_model):
    data = prop_iv3_family.scenario_data("triangle")
    for w in prop_iv3_family.witnesses(data)[:4]:
        m = get_model("triangle", "interpreted").with_k(float(w["k"]))
        q = np.array([[float(v) for v in p] for p in prop_iv3_family.family_positions(w["r"], data)])
        assert m.S(q) < 0, w
        labels = [float(np.sum((q[i] - q[j] - c) ** 2)) for i, j, c in m.scenario.edges]
        assert min(labels) > float(data["c_x"]) ** 2     # in the premise region for every delta < c_x
