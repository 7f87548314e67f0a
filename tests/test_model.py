"""The CasADi model: AD gradients vs finite differences, compiled vs interpreted, invariants,
the singularity at contact, and the numpy interface."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_configuration

import navsym
from navsym import NavsymError, Scenario, SingularityError

BUILTINS = ["triangle", "triangle_k1.2", "diamond"]


def central_difference(f, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """d f / d q by central differences; f maps (N, n) to a flat array; result (len(f), N*n)."""
    x = q.reshape(-1)
    cols = []
    for a in range(x.size):
        e = np.zeros_like(x)
        e[a] = h
        cols.append((np.atleast_1d(f((x + e).reshape(q.shape))) - np.atleast_1d(f((x - e).reshape(q.shape))))
                    / (2 * h))
    return np.array(cols).T


def _scenarios(make_random_scenario, rng):
    out = [navsym.load_scenario(n) for n in BUILTINS]
    for N in (2, 3, 5, 8):
        for dim in (2, 3):
            out.append(make_random_scenario(rng, n_agents=N, dim=dim))
    return out


def _assert_close(ad, fd, what, rtol=2e-6):
    scale = max(1.0, float(np.max(np.abs(ad))))
    err = float(np.max(np.abs(ad - fd)))
    assert err <= rtol * scale, f"{what}: max |AD - FD| = {err:.3g} (scale {scale:.3g})"


def test_gradients_vs_finite_differences(make_random_scenario, rng):
    active = 0
    for sc in _scenarios(make_random_scenario, rng):
        m = navsym.build_model(sc, backend="interpreted")
        for _ in range(3):
            q = random_configuration(sc, rng)
            active += int(m.beta(q) < 1.0)
            _assert_close(m.grad_phi(q).reshape(1, -1), central_difference(m.phi, q), f"grad phi {sc.name}")
            J = central_difference(lambda x: m.call("phi_i", x), q)  # (N, N*n)
            G = m.grad_phi_i(q, 0)
            n = sc.dim
            for i in range(sc.n_agents):
                _assert_close(m.grad_phi_i(q, i), J[i, i * n:(i + 1) * n], f"grad_{i} phi_{i} {sc.name}")
            _assert_close(m.jac_u(q), central_difference(lambda x: m.u(x).reshape(-1), q), f"jac u {sc.name}",
                          rtol=1e-5)
            assert G.shape == (n,)
    assert active >= 10  # the proximity terms were really exercised


def test_compiled_matches_interpreted(get_model, make_random_scenario, rng):
    scs = [navsym.load_scenario(n) for n in BUILTINS] + [
        make_random_scenario(rng, n_agents=6, dim=3, n_obstacles=3),
        make_random_scenario(rng, n_agents=5, dim=2, n_obstacles=2),
    ]
    for sc in scs:
        mi, mc = get_model(sc, "interpreted"), get_model(sc, "compiled")
        assert mc.build_info is not None and mi.build_info is None
        assert set(mc.compiled_names) == set(navsym.FUNCTION_NAMES) - {"jac_u"} and not mi.compiled_names
        for _ in range(5):
            q = random_configuration(sc, rng)
            for name in navsym.FUNCTION_NAMES:
                a, b = mi.call(name, q), mc.call(name, q)
                scale = np.maximum(np.abs(a), 1e-300)
                assert np.all(np.abs(a - b) <= 1e-12 * np.maximum(scale, np.max(np.abs(a)) * 1e-3)), name


def test_invariants(make_random_scenario, rng):
    for sc in _scenarios(make_random_scenario, rng):
        m = navsym.build_model(sc, backend="interpreted")
        # phi, gamma_d, P and S never see the agents' order
        perm = rng.permutation(sc.n_agents)
        inv = np.argsort(perm)
        sp = sc.replace(positions=sc.positions[perm],
                        edges=[(int(inv[i]), int(inv[j]), c) for i, j, c in sc.edges],
                        agent_names=[sc.agent_names[p] for p in perm])
        mp = navsym.build_model(sp, backend="interpreted")
        for _ in range(5):
            q = random_configuration(sc, rng, near=False)
            assert m.phi(q) >= 0.0
            assert m.gamma_d(q) == pytest.approx(0.5 * m.call("gamma_di", q).sum(), rel=1e-13, abs=1e-15)
            t = rng.normal(size=sc.dim)
            assert m.gamma_d(q + t) == pytest.approx(m.gamma_d(q), rel=1e-10)
            assert mp.phi(q[perm]) == pytest.approx(m.phi(q), rel=1e-12)
            assert mp.S(q[perm]) == pytest.approx(m.S(q), rel=1e-9, abs=1e-12)
            assert np.allclose(mp.P(q[perm]), m.P(q)[perm], rtol=1e-9, atol=1e-12)


def test_translation_of_everything_leaves_phi_unchanged(rng):
    # Away from the boundary, moving agents and obstacles together changes nothing.
    sc = navsym.load_scenario("diamond")
    m = navsym.build_model(sc, backend="interpreted")
    t = np.array([0.05, -0.03])
    moved = navsym.build_model(sc.replace(obstacles=sc.obstacles + t, positions=sc.positions + t),
                               backend="interpreted")
    for _ in range(5):
        q = random_configuration(sc, rng)
        q = q * 0.5  # keep clear of the boundary
        if min(np.linalg.norm(q[i] - p) for i in range(4) for p in sc.obstacles) < 0.01:
            continue
        assert moved.phi(q + t) == pytest.approx(m.phi(q), rel=1e-10)


def test_phi_zero_exactly_at_formation():
    sc = navsym.load_scenario("diamond")
    m = navsym.build_model(sc, backend="interpreted")
    # Dyadic coordinates: q_i - q_j - c_ij is exactly zero in floating point.
    q = np.array([[0.0, 0.25], [-0.25, 0.0], [0.25, 0.0], [0.0, -0.25]]) + np.array([0.5, 0.125])
    assert m.gamma_d(q) == 0.0 and m.phi(q) == 0.0
    assert np.all(m.u(q) == 0.0) and m.S(q) == 0.0
    tri = navsym.load_scenario("triangle")
    mt = navsym.build_model(tri, backend="interpreted")
    assert mt.phi(tri.formation()) < 1e-28


def test_singularity_at_contact_is_an_error_not_nan():
    sc = Scenario(positions=[[0.0, 0.0], [0.1, 0.0]], edges=[(0, 1, (0.3, 0.0))], obstacles=[[0.0, 0.3]],
                  R=1.0, d=0.2, k=2.0)
    m = navsym.build_model(sc, backend="interpreted")
    contact = np.array([[0.0, 0.0], [0.0, 0.0]])
    assert m.beta(contact) == 0.0
    assert m.phi(contact) == pytest.approx(m.gamma_d(contact))  # phi = gamma_d exp(0) at contact
    raw = np.array(m.functions["u"](contact.reshape(-1), m.params)).ravel()
    assert np.isnan(raw).any()  # the raw casadi.Function returns NaN ...
    for f in (m.u, m.grad_phi, m.S, m.P):
        with pytest.raises(SingularityError, match="agents 1 and 2"):  # ... the numpy methods refuse it
            f(contact)
    with pytest.raises(SingularityError, match="obstacle p1"):
        m.u(np.array([[0.0, 0.3], [0.5, 0.0]]))
    # For k < 1, beta^(1/k - 1) -> 0 and the gradient is defined (and finite) at contact.
    m08 = navsym.build_model(sc.replace(k=0.8), backend="interpreted")
    assert np.isfinite(m08.u(contact)).all()
    # Near (not at) contact everything is finite: the proximity function has no cancellation.
    for r in (1e-6, 1e-9, 1e-12):
        q = np.array([[0.0, 0.0], [r, 0.0]])
        assert 0.0 < m.beta(q) and np.isfinite(m.u(q)).all() and np.isfinite(m.S(q))


def test_proximity_matches_paper_formula(rng):
    # Our cancellation-free form equals the paper's 1 - lam z^2/(z^2+1) (4) away from contact.
    sc = Scenario(positions=[[0.0, 0.0], [0.5, 0.0]], edges=[(0, 1, (0.3, 0.0))], R=1.0, d=0.2, k=2.0)
    for lam in (None, 300.0):
        s = sc.replace(lam=lam)
        m = navsym.build_model(s, backend="interpreted")
        for r in rng.uniform(0.001, 0.3, 50):
            q = np.array([[0.0, 0.0], [r, 0.0]])
            z = r * r - s.d ** 2
            expected = 1.0 - s.lam * z * z / (z * z + 1.0) if r < s.d else 1.0
            assert m.beta(q) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_numpy_interface_shapes_and_errors():
    sc = navsym.load_scenario("diamond")
    m = navsym.build_model(sc, backend="interpreted")
    q = sc.positions
    assert m.grad_phi(q).shape == (4, 2) and m.u(q).shape == (4, 2) and m.P(q).shape == (4,)
    assert isinstance(m.S(q), float) and m.S(q) == pytest.approx(m.P(q).sum())
    assert np.allclose(m.u(q), -sc.K * np.array([m.grad_phi_i(q, i) for i in range(4)]))
    assert np.array_equal(m.u(q.reshape(-1)), m.u(q))  # flat input accepted
    assert np.array_equal(m.u(q.tolist()), m.u(q))
    with pytest.raises(NavsymError, match=r"shape \(4, 2\)"):
        m.u(np.zeros((3, 2)))
    with pytest.raises(NavsymError, match="agent index"):
        m.phi_i(q, 4)
    with pytest.raises(NavsymError, match="backend"):
        navsym.build_model(sc, backend="jit")
    m3 = m.with_k(3.0)
    assert m3.scenario.k == 3.0 and m3.functions is m.functions
    assert m3.phi(q) != m.phi(q) or m.beta(q) in (0.0, 1.0)
    ref = navsym.build_model(sc.replace(k=3.0), backend="interpreted")
    assert m3.S(q) == pytest.approx(ref.S(q), rel=1e-14)


def test_S_is_the_derivative_of_phi_along_the_closed_loop():
    sc = navsym.load_scenario("triangle")
    m = navsym.build_model(sc, backend="interpreted")
    q = sc.positions
    h = 1e-6
    dphi = (m.phi(q + h * m.u(q)) - m.phi(q - h * m.u(q))) / (2 * h)
    assert dphi == pytest.approx(-sc.K * m.S(q), rel=1e-6)
    assert m.S(q) == pytest.approx(float(np.sum(m.grad_phi(q) * (-m.u(q) / sc.K))), rel=1e-12)


def test_outside_the_workspace_is_a_boundary_contact_and_nan_input_is_named():
    sc = navsym.load_scenario("diamond")
    m = navsym.build_model(sc, backend="interpreted")
    q = sc.positions.copy()
    for y in (-1.0, -1.05, -1.1, -1.5):  # on and beyond the boundary R = 1
        q[0] = [0.0, y]
        assert m.beta_i(q, 0) == 0.0 and m.beta(q) == 0.0
        assert m.phi_i(q, 0) == pytest.approx(m.gamma_di(q, 0))
    q[0] = [0.0, -0.95]  # inside, within d of the boundary: the proximity term is active
    assert 0.0 < m.beta_i(q, 0) < 1.0
    q = sc.positions.copy()
    q[2, 1] = np.nan
    with pytest.raises(SingularityError, match="agent\\(s\\) 3 are not finite"):
        m.u(q)


def _ad_inner_products(m, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """<grad_phi[i], grad_phi_i[i]> and |grad_phi[i]| |grad_phi_i[i]| in numpy from the AD outputs."""
    a = m.call("grad_phi", q).reshape(m.n_agents, m.dim)
    b = m.call("grad_phi_i", q).reshape(m.n_agents, m.dim)
    return np.einsum("ik,ik->i", a, b), np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)


def test_P_equals_the_inner_product_of_the_AD_gradients(get_model, make_random_scenario, rng, backend):
    # P and S are built from (12) and (10) with grad_i beta = bar_beta_i grad_i beta_i; grad_phi and
    # grad_phi_i are CasADi's AD of phi and phi_i. Relative to |grad_i phi| |grad_i phi_i|.
    scs = [navsym.load_scenario("diamond")] + [
        make_random_scenario(rng, n_agents=N, dim=dim, n_obstacles=2, d=0.4) for N, dim in
        ((2, 2), (5, 2), (3, 3), (6, 3))]
    worst, active = 0.0, 0
    for sc in scs:
        m0 = get_model(sc, backend)
        for k in (0.7, 1.0, sc.k, 5.0):
            m = m0.with_k(k)
            for _ in range(6):
                q = random_configuration(sc, rng)
                active += int(m.beta(q) < 1.0)
                ref, scale = _ad_inner_products(m, q)
                P = m.P(q)
                err = float(np.max(np.abs(P - ref) / np.maximum(scale, 1e-300)))
                worst = max(worst, err)
                assert err <= 1e-12, f"{sc.name} k={k}: max |P - <grad phi, grad phi_i>| / scale = {err:.3g}"
                assert m.S(q) == pytest.approx(ref.sum(), rel=1e-12, abs=1e-12 * scale.sum())
    assert active >= 50  # the proximity terms (and so bar_beta_i) were really exercised
    assert worst > 0.0  # two different formulations: exact agreement everywhere would be suspicious


def test_P_and_S_are_finite_at_contact_for_k_at_most_1(get_model, backend):
    # At contact beta = 0; for k <= 1 the gradients (so P and S) have a finite limit, for k > 1 not.
    sc = Scenario(positions=[[0.0, 0.0], [0.1, 0.0]], edges=[(0, 1, (0.3, 0.0))], obstacles=[[0.0, 0.3]],
                  R=1.0, d=0.2, k=2.0)
    m = get_model(sc, backend)
    for contact in (np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.3], [0.5, 0.0]])):
        assert m.beta(contact) == 0.0
        for k in (0.5, 0.8, 1.0):
            mk = m.with_k(k)
            ref, scale = _ad_inner_products(mk, contact)
            P = mk.P(contact)  # raises SingularityError if not finite
            np.testing.assert_allclose(P, ref, rtol=1e-12, atol=1e-12 * scale.max())
            assert mk.S(contact) == pytest.approx(ref.sum(), rel=1e-12, abs=1e-12 * scale.sum())
        for k in (1.5, 2.0):
            with pytest.raises(SingularityError):
                m.with_k(k).S(contact)
