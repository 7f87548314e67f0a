"""SparseModel against an independent dense reference built here from navsym.potentials.

The reference is the centralized definition of docs/maths.md written out whole (every agent pair
in beta, every obstacle for every agent), differentiated by CasADi's AD: phi, grad phi (AD of
phi), u_i = -K grad_i phi_i (AD of each phi_i) and P_i as the inner product of those two AD
gradients.  The sparse model instead uses neighbour lists, the per-agent kernel and the
closed form (12) with beta^(1/k) / beta_i; both must agree to 1e-12.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import navsym
from navsym import potentials as pot
from navsym.sparse import SparseModel

RTOL = 1e-12


def dense_reference(sc):
    N, n = sc.n_agents, sc.dim
    q = ca.SX.sym("q", N * n)
    qs = pot.agent_columns(q, N, n)
    k = sc.k
    phi = pot.nav(pot.gamma_d(qs, sc), pot.beta(qs, sc), k)
    grad = ca.gradient(phi, q)
    gi = [ca.gradient(pot.nav(pot.gamma_di(qs, sc, i), pot.beta_i(qs, sc, i), k), qs[i]) for i in range(N)]
    u = -sc.K * ca.vertcat(*gi)
    P = ca.vertcat(*[ca.dot(grad[i * n:(i + 1) * n], gi[i]) for i in range(N)])
    f = ca.Function("ref", [q], [phi, grad, u, P, ca.sum1(P), pot.beta(qs, sc), pot.gamma_d(qs, sc)])

    def ev(Q):
        out = f(np.asarray(Q, dtype=float).reshape(-1))
        return {"phi": float(out[0]), "grad_phi": np.array(out[1]).reshape(N, n),
                "u": np.array(out[2]).reshape(N, n), "P": np.array(out[3]).ravel(), "S": float(out[4]),
                "beta": float(out[5]), "gamma_d": float(out[6])}
    return ev


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _compare(m, ref, Q):
    r = ref(Q)
    for name in ("phi", "grad_phi", "u", "P", "S", "beta", "gamma_d"):
        got = getattr(m, name)(Q)
        assert _rel(got, r[name]) <= RTOL, (name, _rel(got, r[name]))
    # per-agent accessors and call() agree with the stacked ones
    assert np.array_equal(m.call("u", Q), m.u(Q).ravel())
    np.testing.assert_allclose(m.call("grad_phi_i", Q), -m.u(Q).ravel() / m.scenario.K, rtol=1e-15)


def tricky_scenario(rng, dim: int, n_agents: int, k: float, n_obstacles: int = 3):
    """Random scenario with pairs at exactly d, just inside and just outside, and obstacles that
    several agents sense at once.

    d = 0.25 and dyadic coordinates make ||q_0 - q_1||^2 == d^2 exactly in floating point.
    """
    d = 0.25
    pts = [np.r_[0.125, 0.375, np.zeros(dim - 2)], np.r_[0.375, 0.375, np.zeros(dim - 2)]]
    base = np.r_[-0.5, 0.25, np.zeros(dim - 2)]
    pts += [base, base + np.r_[d * (1 - 1e-13), 0.0, np.zeros(dim - 2)]]       # just inside
    base = np.r_[-0.5, -0.25, np.zeros(dim - 2)]
    pts += [base, base + np.r_[0.0, d * (1 + 1e-13), np.zeros(dim - 2)]]       # just outside
    # a cluster around an obstacle at the origin-ish: several agents sense it
    obst = [np.r_[0.1, -0.4, np.zeros(dim - 2)]]
    for _ in range(3):
        obst_c = obst[0] + rng.uniform(-0.15, 0.15, dim)
        if np.linalg.norm(obst_c - obst[0]) > 0.05:
            pts.append(obst_c)
    while len(obst) < n_obstacles:
        p = rng.uniform(-0.8, 0.8, dim)
        if all(np.linalg.norm(p - x) > 0.05 for x in pts + obst) and np.linalg.norm(p) < 0.9:
            obst.append(p)
    while len(pts) < n_agents:
        p = rng.uniform(-0.85, 0.85, dim)
        if np.linalg.norm(p) < 0.9 and all(np.linalg.norm(p - x) > 0.04 for x in pts + obst):
            pts.append(p)
    Q = np.array(pts[:n_agents])
    F = rng.uniform(-0.3, 0.3, (n_agents, dim)) + np.arange(n_agents)[:, None] * 0.02
    edges = [(i, i + 1, F[i] - F[i + 1]) for i in range(n_agents - 1)]
    edges += [(int(a), int(b), F[a] - F[b]) for a, b in rng.choice(n_agents, (n_agents // 3, 2)) if a != b
              and not any((a, b) == e[:2] or (b, a) == e[:2] for e in edges)]
    return navsym.Scenario(positions=Q, edges=edges, R=1.0, d=d, k=k, K=1.3, obstacles=np.array(obst))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("k", [2.0, 0.7])
def test_sparse_equals_dense_tricky(rng, dim, k, cache_dir):
    sc = tricky_scenario(rng, dim, 14, k)
    Q = np.array(sc.positions)
    # the special pairs are what the test claims they are
    d2 = sc.d ** 2
    assert np.sum((Q[0] - Q[1]) ** 2) == d2
    assert np.sum((Q[2] - Q[3]) ** 2) < d2 and np.sum((Q[4] - Q[5]) ** 2) > d2
    near = np.linalg.norm(Q - sc.obstacles[0], axis=1) < sc.d
    assert near.sum() >= 2
    m = SparseModel(sc, cache=cache_dir)
    ref = dense_reference(sc)
    _compare(m, ref, Q)
    # and at random configurations near the start (pairs entering and leaving range)
    for _ in range(4):
        Qr = Q + rng.normal(0, 0.03, Q.shape)
        if np.all(np.linalg.norm(Qr, axis=1) < 0.95):
            _compare(m, ref, Qr)


@pytest.mark.parametrize("dim", [2, 3])
def test_sparse_equals_dense_n30(rng, dim, cache_dir):
    sc = tricky_scenario(rng, dim, 30, 2.0, n_obstacles=5)
    m = SparseModel(sc, cache=cache_dir)
    ref = dense_reference(sc)
    _compare(m, ref, sc.positions)


@pytest.mark.parametrize("name", ["triangle", "diamond", "triangle_complete"])
def test_builtins_against_navmodel(name, get_model, cache_dir):
    """Against the package's own NavModel too (its P uses local_gradients, a third form)."""
    dm = get_model(name)
    sc = dm.scenario
    m = SparseModel(sc, cache=cache_dir)
    q = sc.positions
    for f in ("phi", "grad_phi", "u", "P", "S", "gamma_d", "beta"):
        assert _rel(getattr(m, f)(q), getattr(dm, f)(q)) <= RTOL, f
    for i in range(sc.n_agents):
        assert abs(m.phi_i(q, i) - dm.phi_i(q, i)) <= RTOL * abs(dm.phi_i(q, i))
        assert abs(m.beta_i(q, i) - dm.beta_i(q, i)) <= RTOL * abs(dm.beta_i(q, i))
        assert abs(m.gamma_di(q, i) - dm.gamma_di(q, i)) <= RTOL * abs(dm.gamma_di(q, i))


def test_slot_growth(rng, cache_dir):
    """Start with one sensed-agent slot; a configuration with many agents within d widens the
    kernel (a rebuild) and the results still equal the dense reference."""
    sc = tricky_scenario(rng, 2, 12, 2.0)
    m = SparseModel(sc, cache=cache_dir, slots=(1, 1))
    assert m.capacities[1:] == (1, 1)
    ref = dense_reference(sc)
    # squeeze five agents into a disc of radius d/2: each senses the other four
    Q = np.array(sc.positions)
    centre = np.array([0.5, -0.3])
    for t, i in enumerate(range(6, 11)):
        Q[i] = centre + 0.1 * np.array([np.cos(t), np.sin(t)])
    _compare(m, ref, Q)
    assert m.rebuilds >= 1 and m.capacities[1] >= 4
    # a dense version of the same starting with wide slots gives bitwise-equal u
    wide = SparseModel(sc, cache=cache_dir, slots=m.capacities[1:])
    np.testing.assert_allclose(wide.u(Q), m.u(Q), rtol=1e-15, atol=0)


def test_unused_slots_contribute_nothing(cache_dir):
    """NaN in every unused slot changes nothing (the kernel selects them away)."""
    from navsym.kernel import agent_function
    f = agent_function(2, 3, 4, 2)
    q = np.array([0.1, 0.2])
    nb = np.array([0.3, 0.2, np.nan, np.nan, np.nan, np.nan])
    off = np.array([-0.2, 0.0, np.nan, np.nan, np.nan, np.nan])
    sa = np.array([0.15, 0.25] + [np.nan] * 6)
    so = np.array([0.0, 0.2, np.nan, np.nan])
    par = np.array([1.0, 0.2, 2.0, 1.0])
    out = f(q, nb, off, sa, so, [1, 1, 1, 1], par)
    clean = f(q, np.r_[nb[:2], 0, 0, 0, 0], np.r_[off[:2], 0, 0, 0, 0], np.r_[sa[:2], [0] * 6],
              np.r_[so[:2], 0, 0], [1, 1, 1, 1], par)
    for a, b in zip(out, clean):
        assert np.all(np.isfinite(np.array(a)))
        np.testing.assert_array_equal(np.array(a), np.array(b))


def test_singularity_and_shape_errors(cache_dir):
    sc = navsym.load_scenario("triangle")
    m = SparseModel(sc, cache=cache_dir)
    Q = np.array(sc.positions)
    Q[1] = Q[2]
    with pytest.raises(navsym.SingularityError, match="contact"):
        m.u(Q)
    with pytest.raises(navsym.NavsymError, match="shape"):
        m.u(np.zeros(5))
    with pytest.raises(navsym.NavsymError, match="unknown function"):
        m.call("jac_u", sc.positions)


def test_with_k_and_interpreted(cache_dir):
    sc = navsym.load_scenario("diamond")
    m = SparseModel(sc, cache=cache_dir)
    mi = SparseModel(sc, backend="interpreted")
    q = sc.positions
    assert _rel(mi.S(q), m.S(q)) <= RTOL
    m3 = m.with_k(3.0)
    ref = dense_reference(sc.replace(k=3.0))
    assert _rel(m3.S(q), ref(q)["S"]) <= RTOL


@pytest.mark.slow
def test_build_model_chooses_the_form(cache_dir):
    from navsym import formations
    from navsym.sparse import SPARSE_ABOVE
    small = formations.ring(SPARSE_ABOVE, seed=1)
    big = formations.ring(SPARSE_ABOVE + 1, seed=1)
    assert isinstance(navsym.build_model(small, backend="interpreted"), navsym.NavModel)
    assert isinstance(navsym.build_model(big, cache=cache_dir), SparseModel)
    assert isinstance(navsym.build_model(small, form="sparse", cache=cache_dir), SparseModel)
    with pytest.raises(navsym.NavsymError, match="form"):
        navsym.build_model(small, form="banded")


def test_simulate_rk4_sparse_equals_dense(get_model, cache_dir):
    """Same RK4 steps on both forms: the recorded states agree to round-off."""
    dm = get_model("diamond")
    sm = SparseModel(dm.scenario, cache=cache_dir)
    a = navsym.simulate(dm, t_final=3.0, method="rk4", dt=0.01)
    b = navsym.simulate(sm, t_final=3.0, method="rk4", dt=0.01)
    assert a.stop_reason == b.stop_reason == "time_limit" and len(a.times) == len(b.times) == 301
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-11)
    np.testing.assert_allclose(b.phi, a.phi, rtol=1e-9)
    np.testing.assert_allclose(b.S, a.S, rtol=1e-8, atol=1e-14)
    assert b.info["events"] == "chord"


def test_simulate_sparse_ring_converges(cache_dir):
    from navsym import formations
    sc = formations.ring(40, seed=4)
    m = navsym.build_model(sc, cache=cache_dir)
    assert isinstance(m, SparseModel)
    seen = []
    tr = navsym.simulate(m, t_final=2000.0, progress=lambda t, T: seen.append(t))
    assert tr.stop_reason == "converged"
    assert np.max(tr.edge_errors[-1]) < 1e-4 and np.max(tr.speeds[-1]) < 1e-4
    # phi decreased overall and the recorded gamma_d is the edge errors' sum of squares
    assert tr.phi[-1] < 1e-3 * tr.phi[0]
    np.testing.assert_allclose(tr.gamma_d, np.sum(tr.edge_errors ** 2, axis=1), rtol=1e-9, atol=1e-300)
    summary = tr.summary()
    assert summary["stop_reason"] == "converged"
    # large-N figures: no per-agent legend or labels
    import matplotlib.pyplot as plt

    from navsym import plot
    for fn in (plot.plot_trajectories, plot.plot_distances):
        ax = fn(tr)
        assert ax.get_legend() is None or len(ax.get_legend().get_texts()) <= 3
        assert len(ax.texts) == 0 and len(ax.lines) <= 4
        plt.close(ax.figure)


def test_chord_event_detects_a_crossing_between_recorded_states():
    """Two agents that swap places in one step are never close at the step's ends, yet the
    chord between the ends passes through contact."""
    from navsym.sparse_sim import _Events
    sc = navsym.load_scenario("triangle")
    ev = _Events(SparseModel(sc, backend="interpreted"), contact_tol=1e-3)
    Q0 = np.array(sc.positions)
    Q1 = Q0.copy()
    Q0[1], Q0[2] = [0.0, -0.3], [0.05, -0.3]
    Q1[1], Q1[2] = [0.05, -0.3], [0.0, -0.3]
    hit = ev.check(Q0, Q1, ev.near(Q0), ev.near(Q1))
    assert hit is not None and hit["kind"] == "agent-agent" and hit["agents"] == [1, 2]
    assert hit["distance"] < 1e-12
    assert ev.check(Q0, Q0, ev.near(Q0), ev.near(Q0)) is None


def test_dependencies_and_symbolic_fallback(cache_dir, get_model):
    dm = get_model("diamond")
    sc = dm.scenario
    m = SparseModel(sc, cache=cache_dir)
    q = np.array(sc.positions)
    q[3] = q[0] + [0.1, 0.05]  # agents 1 and 4 (not neighbours) within d of each other
    assert len(m.close_pairs(q)) >= 1 and 3 in m.dependencies(q)[0] and 3 not in sc.neighbours(0)
    assert m.dependencies(q) == dm.dependencies(q)
    assert m.allowed_dependencies(q) == dm.allowed_dependencies(q)
    # the lazily built dense SX functions evaluate to the sparse values
    S = float(m.symbolic["S"](np.asarray(q).ravel(), m.params))
    assert abs(S - m.S(q)) <= RTOL * abs(S)
