"""Contact along a step's path (review F8): the dense output, its certificate, the end-to-end catch."""

from __future__ import annotations

import numpy as np
import pytest

from navsym import simulate
from navsym.simulate import _A, _DEG, _P, _functions, _hermite, _Indicators, _reparametrize, _Stepper


def _segment_min(e0: np.ndarray, e1: np.ndarray) -> np.ndarray:
    de = e1 - e0
    s = np.clip(-np.sum(e0 * de, -1) / np.maximum(np.sum(de * de, -1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(e0 + s[..., None] * de, axis=-1)


def _evaluate(C: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """q(theta) for coefficients C (deg + 1, nx): shape (len(theta), nx)."""
    return np.stack([theta ** k for k in range(C.shape[0])], axis=1) @ C


def _brute_min_distance(sc, C: np.ndarray, samples: int = 20001) -> float:
    """Smallest pair / obstacle / boundary distance along the path, by dense sampling (numpy only)."""
    X = _evaluate(C, np.linspace(0.0, 1.0, samples)).reshape(samples, sc.n_agents, sc.dim)
    d = [np.linalg.norm(X[:, i] - X[:, j], axis=1).min() for i in range(sc.n_agents)
         for j in range(i + 1, sc.n_agents)]
    d += [np.linalg.norm(X[:, i] - p, axis=1).min() for i in range(sc.n_agents) for p in sc.obstacles]
    d += [(sc.R - np.linalg.norm(X[:, i], axis=1)).min() for i in range(sc.n_agents)]
    return float(min(d))


def test_dense_output_coefficients_reproduce_the_fifth_order_weights():
    # At theta = 1 the quartic must land on the 5th-order solution (the last row of _A, FSAL).
    b = np.array(_A[-1] + (0.0,))
    np.testing.assert_allclose(np.sum(_P, axis=1), b, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", ["triangle", "diamond"])
def test_dense_output_is_accurate_inside_a_step(get_model, name):
    # The first step the integrator accepts from the start (h halved from 0.5 until err <= 1); its
    # dense output at theta = 1/3, 1/2, 0.9 against an independent fine RK4 run (400 steps).
    m = get_model(name)
    nx = m.scenario.n_agents * m.scenario.dim
    f = _functions(m)
    ind = _Indicators(f["curve"], nx, 1e-3)
    st = _Stepper(f["step"], nx, ind.sample.size, m.params, [1e-6, 1e-9, 1e-3, 1e-4, 1e-4, 1.0])
    q0 = m.scenario.positions.ravel()
    h = 0.5
    while True:
        st.q[:] = q0
        st.k1[:] = m.call("u", q0)
        st.h[0] = h
        st.trigger()
        if st.err[0] <= 1.0:
            break
        h /= 2
    C = st.C.reshape(_DEG + 1, nx)
    np.testing.assert_allclose(_evaluate(C, np.array([1.0]))[0], st.q_new, rtol=0, atol=1e-14)
    for theta in (1 / 3, 0.5, 0.9):
        ref = simulate(m, t_final=theta * h, method="rk4", dt=theta * h / 400, stop_when_converged=False)
        q_ref = ref.final_positions.ravel()
        err = np.abs(_evaluate(C, np.array([theta]))[0] - q_ref).max()
        chord = np.abs(q0 + theta * (st.q_new - q0) - q_ref).max()
        # Measured: err ~1e-7 while the chord is off by ~5e-4 (diamond h = 2^-8, triangle h = 1/8).
        assert err < 1e-6 and err < chord / 100, (theta, err, chord)


def test_reparametrize_matches_composition(rng):
    C = rng.normal(size=(_DEG + 1, 6))
    s = np.linspace(0.0, 1.0, 7)
    for a, b in ((0.0, 0.5), (0.5, 1.0), (0.25, 0.3)):
        np.testing.assert_allclose(_evaluate(_reparametrize(C, a, b), s), _evaluate(C, a + (b - a) * s),
                                   rtol=0, atol=1e-12)


def test_hermite_interpolates_values_and_slopes(rng):
    q0, v0, q1, v1 = rng.normal(size=(4, 6))
    h = 0.3
    C = _hermite(q0, v0, q1, v1, h)
    np.testing.assert_allclose(_evaluate(C, np.array([0.0, 1.0])), np.stack([q0, q1]), atol=1e-14)
    dC = np.arange(1, _DEG + 1)[:, None] * C[1:]  # derivative coefficients, d/dtheta
    np.testing.assert_allclose(_evaluate(dC, np.array([0.0, 1.0])) / h, np.stack([v0, v1]), atol=1e-13)


@pytest.mark.parametrize("name", ["triangle", "diamond"])
def test_path_verdict_agrees_with_brute_force_sampling(get_model, rng, name):
    # Random curved paths (quartics) around the scenario's start: the verdict must never say "outside"
    # when dense sampling finds a distance below the tolerance, and must say "outside" when every
    # sampled distance is clearly above it (the subdivision settles undecided certificates).
    m = get_model(name)
    sc = m.scenario
    nx = sc.n_agents * sc.dim
    tol = 0.02
    ind = _Indicators(_functions(m)["curve"], nx, tol)
    verdicts = {"event": 0, "outside": 0}
    for _ in range(300):
        C = np.zeros((_DEG + 1, nx))
        C[0] = sc.positions.ravel() + rng.normal(0, 0.05, nx)
        C[1:] = rng.normal(0, 0.15, (_DEG, nx))
        true_min = _brute_min_distance(sc, C)
        if _brute_min_distance(sc, C[:1]) < tol:
            continue  # starts inside the tolerance: not a step the simulator would take
        g = ind.path(C)
        if true_min < tol - 1e-6:
            assert g is not None, true_min
            assert g.min() < 0 and g.min() + tol >= true_min - 1e-9  # a distance the path attains
            verdicts["event"] += 1
        elif true_min > tol + 1e-6:
            assert g is None, true_min
            verdicts["outside"] += 1
    assert verdicts["event"] > 20 and verdicts["outside"] > 20, verdicts


def test_dip_between_sample_points_is_found(get_model):
    # Agent 1 of the triangle passes agent 2 on a parabola, the others still: relative to agent 2,
    # x(theta) = 0.4 (theta - 3/8), y(theta) = 0.05 + 2 (theta - 3/8)^2, closest (0.05) at theta = 3/8,
    # between the samples theta = 1/4, 1/2 (distance 0.095 there); the chord between the end points
    # (the straight-segment test used before F8) stays >= 0.1 away.
    m = get_model("triangle")
    sc = m.scenario
    nx = sc.n_agents * sc.dim
    a = 0.375
    C = np.zeros((_DEG + 1, nx))
    C[0] = sc.positions.ravel()
    C[0, 0:2] = sc.positions[1] + [-0.4 * a, 0.05 + 2 * a * a]
    C[1, 0:2] = [0.4, -4 * a]
    C[2, 0:2] = [0.0, 2.0]
    theta = np.linspace(0, 1, 20001)
    rel = _evaluate(C, theta).reshape(-1, sc.n_agents, sc.dim)
    rel = rel[:, 0] - rel[:, 1]
    assert abs(np.linalg.norm(rel, axis=1).min() - 0.05) < 1e-9
    X = _evaluate(C, np.linspace(0, 1, 5)).reshape(5, sc.n_agents, sc.dim)
    assert np.linalg.norm(X[:, 0] - X[:, 1], axis=1).min() > 0.09
    assert _segment_min(X[0, 0] - X[0, 1], X[-1, 0] - X[-1, 1]) > 0.1
    for tol, expect_event in ((0.06, True), (0.045, False)):
        g = _Indicators(_functions(m)["curve"], nx, tol).path(C)
        if expect_event:
            assert g is not None and np.argmin(g) == 0 and g[0] < 0  # pair (1, 2) is indicator 0
            assert g[0] + tol >= 0.05 - 1e-12  # a distance the path attains
        else:
            assert _brute_min_distance(sc, C) > tol and g is None


def test_adaptive_run_stops_at_a_dip_inside_a_step(get_model):
    # Coarse steps (rtol 1e-3, no displacement cap): the triangle run's agents 2, 3 pass within
    # 0.05649 of each other inside a step, while the straight segments between the recorded states
    # never come closer than 0.05656 (a linear check along the step, as before F8, passes them).
    m = get_model("triangle")
    opts = dict(t_final=40.0, rtol=1e-3, atol=1e-6, max_displacement=10.0)
    free = simulate(m, contact_tol=1e-9, **opts)
    assert free.stop_reason == "converged"
    X = free.positions
    chords = min(_segment_min(X[:-1, i] - X[:-1, j], X[1:, i] - X[1:, j]).min()
                 for i in range(3) for j in range(i + 1, 3))
    tol = 0.0565
    assert chords > tol, chords
    tr = simulate(m, contact_tol=tol, **opts)
    assert tr.stop_reason == "contact" and tr.contact["kind"] == "agent-agent", tr.summary_text()
    assert tr.contact["distance"] < tol
    # The dip is real: an accurate run of the same flow goes below the tolerance too.
    fine = simulate(m, contact_tol=1e-9, t_final=40.0, rtol=1e-10, atol=1e-12, max_displacement=0.01)
    assert fine.pair_distances.min() < tol
    # The recorded run ends before the dip: every recorded state stays outside (the stop itself was
    # decided on the dense output of the step into the dip, asserted above by stop_reason == 'contact').
    assert tr.pair_distances.min() >= tol
