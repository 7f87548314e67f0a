"""navsym.simulate: the built-ins reproduce the paper's runs; integrators agree; events stop runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

import navsym
from navsym import NavsymError, Scenario, Trajectory, simulate
from navsym.errors import ParameterError
from navsym.simulate import DEFAULT_CONTACT_TOL, DEFAULT_FORMATION_TOL, check_arguments
from navsym.trajectory import geometry

BUILTINS = ("triangle", "triangle_k1.2", "diamond")


@pytest.fixture(scope="module")
def runs(get_model):
    return {name: simulate(get_model(name), t_final=40.0) for name in BUILTINS}


# -- the paper's figures ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", BUILTINS)
def test_builtins_converge_to_their_formation(runs, name):
    tr = runs[name]
    assert tr.stop_reason == "converged", tr.summary_text()
    X = tr.final_positions
    for i, j, c in tr.scenario.edges:
        # Stated tolerance: the convergence criterion's formation_tol (1e-4) on every edge.
        assert np.linalg.norm(X[i] - X[j] - c) < DEFAULT_FORMATION_TOL
    assert tr.pair_distances.min() > DEFAULT_CONTACT_TOL
    if tr.obstacle_distances.size:
        assert tr.obstacle_distances.min() > DEFAULT_CONTACT_TOL
    assert tr.boundary_distances.min() > DEFAULT_CONTACT_TOL


@pytest.mark.parametrize("name", BUILTINS)
def test_recorded_phi_matches_phi_at_recorded_positions(runs, get_model, name):
    tr = runs[name]
    ref = get_model(name, "interpreted")  # the other backend: an independent evaluation path
    idx = np.linspace(0, len(tr.times) - 1, 12).astype(int)
    for k in idx:
        q = tr.positions[k]
        assert tr.phi[k] == pytest.approx(ref.phi(q), rel=1e-11, abs=1e-15)
        assert tr.S[k] == pytest.approx(ref.S(q), rel=1e-9, abs=1e-14)
        np.testing.assert_allclose(tr.phi_i[k], ref.call("phi_i", q), rtol=1e-11, atol=1e-15)
        np.testing.assert_allclose(tr.speeds[k], np.linalg.norm(ref.u(q), axis=1), rtol=1e-10, atol=1e-15)


def test_recorded_distances_are_geometry(runs):
    tr = runs["diamond"]
    k = len(tr.times) // 2
    X = tr.positions[k]
    for p, (i, j) in enumerate(tr.pairs):
        assert tr.pair_distances[k, p] == pytest.approx(np.hypot(*(X[i] - X[j])), rel=1e-14)
    ob = tr.scenario.obstacles
    assert tr.obstacle_distances[k, 2, 4] == pytest.approx(np.hypot(*(X[2] - ob[4])), rel=1e-14)
    assert tr.boundary_distances[k, 1] == pytest.approx(tr.scenario.R - np.hypot(*X[1]), rel=1e-14)


def test_triangle_agent_2_comes_close_to_agent_3(runs):
    tr = runs["triangle"]
    dmin, pair, _ = tr.min_pair_distance()
    assert pair == (1, 2)  # agents "2" and "3"
    assert DEFAULT_CONTACT_TOL < dmin < 0.5 * tr.scenario.d


def _approach_rate(tr, model, i: int, j: int, level: float) -> float:
    """-d/dt |q_i - q_j| (exact, from u) at the first recorded state where |q_i - q_j| < level."""
    col = [tuple(p) for p in tr.pairs].index((i, j))
    k = int(np.flatnonzero(tr.pair_distances[:, col] < level)[0])
    q = tr.positions[k]
    u = model.u(q)
    e = q[i] - q[j]
    return float(-e @ (u[i] - u[j]) / np.linalg.norm(e))


def test_triangle_k12_avoids_earlier(runs, get_model):
    a, b = runs["triangle"], runs["triangle_k1.2"]
    np.testing.assert_array_equal(a.positions[0], b.positions[0])
    col = [tuple(p) for p in a.pairs].index((1, 2))
    assert b.pair_distances[:, col].min() > 1.5 * a.pair_distances[:, col].min()
    # "as soon as it starts coming close": at the same separation 0.15 (< d) agents 2 and 3
    # already approach each other much more slowly with k = 1.2 (measured 0.086 vs 0.19).
    ra = _approach_rate(a, get_model("triangle"), 1, 2, 0.15)
    rb = _approach_rate(b, get_model("triangle_k1.2"), 1, 2, 0.15)
    assert 0 < rb < 0.6 * ra, (ra, rb)


def _paths_cross(P: np.ndarray, Q: np.ndarray) -> bool:
    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    a0, a1 = P[:-1, None], P[1:, None]
    b0, b1 = Q[None, :-1], Q[None, 1:]
    d1, d2 = cross(a1 - a0, b0 - a0), cross(a1 - a0, b1 - a0)
    d3, d4 = cross(b1 - b0, a0 - b0), cross(b1 - b0, a1 - b0)
    return bool(np.any((d1 * d2 < 0) & (d3 * d4 < 0)))


def test_diamond_paths_cross_and_distances_stay_bounded(runs):
    tr = runs["diamond"]
    X = tr.positions
    crossing = [(i, j) for i in range(4) for j in range(i + 1, 4) if _paths_cross(X[:, i], X[:, j])]
    assert len(crossing) >= 2, crossing
    assert tr.pair_distances.min() > 0.5 * tr.scenario.d
    # Agents do engage the obstacles (within sensing range of one at some time).
    assert tr.obstacle_distances.min() < tr.scenario.d
    # The diamond: 1 north, 4 south, 2 west, 3 east.
    F = tr.final_positions
    assert F[0, 1] > F[1, 1] > F[3, 1] and F[2, 0] > F[0, 0] > F[1, 0]


def test_phi_monotonicity_is_reported_with_evidence(runs):
    for name, tr in runs.items():
        incs = tr.phi_increases()
        # Independent reference: the recorded phi itself (a rise larger than round-off anywhere).
        rises = np.diff(tr.phi) > 1e-12 * np.abs(tr.phi[:-1]).max()
        assert tr.phi_monotone == (not rises.any()), name
        # Every built-in run is known not to be monotone (README, the paper's runs): the detector
        # must report a rise with its evidence, never silently pass.
        assert incs, f"{name}: phi rises in the recorded run but no increase was reported"
        for e in incs:
            assert e["increase"] > 0 and e["t_end"] > e["t_start"]
            mask = (tr.times >= e["t_start"]) & (tr.times <= e["t_end"])
            assert tr.phi[mask].max() - tr.phi[mask][0] >= e["increase"] * (1 - 1e-12)
        # Where phi rose, S = -phi'/K went negative at some recorded state (consistency).
        assert tr.S_negative()["count"] > 0


def test_phi_increase_detector_on_known_series(runs):
    tr = runs["triangle"]
    arrays = {name: getattr(tr, name)[:5].copy() for name in
              ("times", "positions", "phi", "phi_i", "S", "gamma_d", "beta", "speeds", "edge_errors",
               "pair_distances", "obstacle_distances", "boundary_distances")}
    arrays["pairs"] = tr.pairs
    arrays["times"] = np.arange(5.0)
    arrays["phi"] = np.array([3.0, 2.0, 2.5, 2.75, 1.0])
    fake = Trajectory(tr.scenario, arrays, "time_limit", None, tr.info)
    assert fake.phi_increases() == [{"t_start": 1.0, "t_end": 3.0, "increase": 0.75}]
    assert not fake.phi_monotone
    arrays["phi"] = np.array([3.0, 2.0, 2.0, 1.0, 0.5])
    assert Trajectory(tr.scenario, arrays, "time_limit", None, tr.info).phi_monotone


# -- integrators -------------------------------------------------------------------------------------

def test_rk4_takes_exactly_round_tf_over_dt_classic_steps(get_model):
    m = get_model("triangle")
    tr = simulate(m, t_final=0.5, method="rk4", dt=0.01, stop_when_converged=False)
    assert len(tr.times) == 51 and tr.stop_reason == "time_limit"
    np.testing.assert_allclose(tr.times, 0.01 * np.arange(51), rtol=0, atol=1e-15)
    # Independent classic RK4 on the numpy API.
    q = m.scenario.positions.copy()
    h = 0.01
    for s in range(50):
        k1 = m.u(q)
        k2 = m.u(q + h / 2 * k1)
        k3 = m.u(q + h / 2 * k2)
        k4 = m.u(q + h * k3)
        q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(tr.positions[s + 1], q, rtol=0, atol=1e-14)


def test_rk4_dt_not_dividing_t_final_rounds(get_model):
    tr = simulate(get_model("triangle"), t_final=0.1, method="rk4", dt=0.03, stop_when_converged=False)
    assert len(tr.times) == 4  # round(0.1 / 0.03) = 3 steps
    assert tr.times[-1] == pytest.approx(0.09)


def test_adaptive_and_rk4_agree_at_small_dt(get_model):
    # Smooth stretch (every distance > d: no sensing boundary crossed): RK4's h^4 accuracy.
    m = get_model("triangle")
    a = simulate(m, t_final=0.5, rtol=1e-12, atol=1e-14, stop_when_converged=False)
    b = simulate(m, t_final=0.5, method="rk4", dt=5e-3, stop_when_converged=False)
    assert a.pair_distances.min() > m.scenario.d
    err = np.abs(a.final_positions - b.final_positions).max()
    assert err < 1e-9, err


def test_rk4_converges_to_adaptive_across_sensing_boundaries(get_model):
    # Diamond, t in [0, 3]: agents cross r = d, where u is continuous but not C^1, so RK4's
    # global error falls more slowly than h^4 there (measured: 1.5e-6 at h = 2e-3).
    m = get_model("diamond")
    a = simulate(m, t_final=3.0, rtol=1e-11, atol=1e-13, stop_when_converged=False)
    errs = []
    for dt in (4e-3, 1e-3):
        b = simulate(m, t_final=3.0, method="rk4", dt=dt, stop_when_converged=False)
        errs.append(np.abs(a.final_positions - b.final_positions).max())
    assert errs[1] < errs[0] / 3 and errs[1] < 1e-6, errs
    # and the adaptive error really follows rtol: a loose run is farther from the tight one
    c = simulate(m, t_final=3.0, rtol=1e-4, atol=1e-7, stop_when_converged=False)
    assert np.abs(c.final_positions - a.final_positions).max() > errs[1]


def test_adaptive_matches_scipy_reference(get_model):
    from scipy.integrate import solve_ivp

    m = get_model("triangle")
    tr = simulate(m, t_final=5.0, rtol=1e-10, atol=1e-12, stop_when_converged=False)
    ref = solve_ivp(lambda t, y: m.call("u", y), (0.0, 5.0), m.scenario.positions.ravel(), method="DOP853",
                    rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(tr.final_positions.ravel(), ref.y[:, -1], atol=1e-8)


def test_compiled_and_interpreted_backends_agree(get_model):
    a = simulate(get_model("triangle", "compiled"), t_final=20.0)
    b = simulate(get_model("triangle", "interpreted"), t_final=20.0)
    assert a.stop_reason == b.stop_reason == "converged"
    assert len(a.times) == len(b.times)
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-11)
    np.testing.assert_allclose(a.phi, b.phi, rtol=1e-9, atol=1e-15)
    r1 = simulate(get_model("diamond", "compiled"), t_final=1.0, method="rk4", dt=0.01)
    r2 = simulate(get_model("diamond", "interpreted"), t_final=1.0, method="rk4", dt=0.01)
    np.testing.assert_allclose(r1.positions, r2.positions, atol=1e-12)


def test_with_k_changes_dynamics_without_rebuild(get_model):
    m = get_model("triangle")
    a = simulate(m, t_final=3.0, stop_when_converged=False)
    b = simulate(m.with_k(1.2), t_final=3.0, stop_when_converged=False)
    assert b.scenario.k == 1.2
    assert np.abs(a.final_positions - b.final_positions).max() > 1e-3


# -- events ------------------------------------------------------------------------------------------

def _swap_pair(k: float, lam: float | None = 1.0) -> Scenario:
    """Agent 1 must end 0.3 to the right of agent 2: they start the other way round, head-on.

    lam = 1 (instead of (1 + d^4)/d^4 = 1250) makes the proximity functions almost flat
    (beta >= 0.998), so the avoidance is too weak to prevent the collision.
    """
    return Scenario(positions=[[-0.3, 0.0], [0.3, 0.0]], edges=[(0, 1, (0.3, 0.0))], R=1.0, d=0.2, k=k,
                    K=1.0, lam=lam, name="swap")


@pytest.mark.parametrize("method", ["adaptive", "rk4"])
def test_collision_is_stopped_and_named(get_model, method):
    m = get_model(_swap_pair(2.0), "interpreted")
    tr = simulate(m, t_final=10.0, method=method, dt=0.01 if method == "rk4" else None)
    assert tr.stop_reason == "contact"
    assert tr.contact["kind"] == "agent-agent" and tr.contact["agents"] == [0, 1]
    assert tr.contact["distance"] < DEFAULT_CONTACT_TOL
    last = tr.pair_distances[-1, 0]
    assert DEFAULT_CONTACT_TOL <= last < DEFAULT_CONTACT_TOL * 1.01  # stopped just outside
    assert tr.positions[-1, 0, 0] < tr.positions[-1, 1, 0]  # not integrated through
    assert tr.t_end < 10.0


def test_obstacle_contact_names_agent_and_obstacle(get_model):
    # The pair must meet 5e-4 apart around their centroid (0, 0), where obstacle 1 sits.
    sc = Scenario(positions=[[-0.3, 0.0], [0.3, 0.0]], edges=[(0, 1, (5e-4, 0.0))], R=1.0, d=0.2, k=2.0,
                  K=1.0, obstacles=[[-0.1, 0.4], [0.0, 0.0]], lam=1.0, name="obstacle")
    tr = simulate(get_model(sc, "interpreted"), t_final=10.0)
    assert tr.stop_reason == "contact"
    assert tr.contact["kind"] == "agent-obstacle" and tr.contact["obstacle"] == 1
    # Displayed with the paper's p_t (1-based): the second obstacle is p2, not "obstacle 1".
    assert tr.contact["obstacle_name"] == "p2" and tr.contact["label"].endswith("and obstacle p2")
    assert "and obstacle p2, distance" in tr.summary_text()
    m = tr.summary()["min_obstacle_distance"]
    assert (m["obstacle"], m["obstacle_name"]) == (1, "p2")
    assert f"and obstacle {m['obstacle_name']} at t" in tr.summary_text()


def test_contact_tol_is_a_parameter(get_model):
    m = get_model(_swap_pair(2.0), "interpreted")
    a = simulate(m, t_final=10.0, contact_tol=0.05)
    assert a.stop_reason == "contact" and 0.05 <= a.pair_distances[-1, 0] < 0.0505
    assert a.info["contact_tol"] == 0.05


def test_agent_driven_out_of_workspace(get_model):
    # The formation (length 1.9 < 2R) fits, but the gradient flow keeps the centroid at x = 0.45,
    # so it puts agent 2 at x = 1.4 > R; lam = 1 leaves beta_i0 > 0 at the boundary (no barrier).
    sc = Scenario(positions=[[0.2, 0.0], [0.7, 0.0]], edges=[(0, 1, (-1.9, 0.0))], R=1.0, d=0.2, k=2.0,
                  K=1.0, lam=1.0, name="escape")
    tr = simulate(get_model(sc, "interpreted"), t_final=20.0)
    assert tr.stop_reason == "left_workspace"
    assert tr.contact["kind"] == "agent-boundary"
    assert tr.boundary_distances[-1].min() >= DEFAULT_CONTACT_TOL
    assert tr.boundary_distances[-1].min() < 1.01 * DEFAULT_CONTACT_TOL


def test_head_on_with_barrier_does_not_collide(get_model):
    # The same swap with the default lambda and k = 3 (> 2: the repulsion grows without bound
    # near contact): the agents stop short of each other (a symmetric saddle on the line).
    tr = simulate(get_model(_swap_pair(3.0, lam=None), "interpreted"), t_final=10.0,
                  stop_when_converged=False)
    assert tr.stop_reason == "time_limit"
    assert tr.pair_distances.min() > DEFAULT_CONTACT_TOL


def test_time_limit_and_no_convergence_stop(get_model):
    tr = simulate(get_model("triangle"), t_final=2.0)
    assert tr.stop_reason == "time_limit" and tr.t_end == pytest.approx(2.0, abs=1e-12)
    tr = simulate(get_model("triangle"), t_final=30.0, stop_when_converged=False)
    assert tr.stop_reason == "time_limit" and tr.t_end == pytest.approx(30.0, abs=1e-12)
    assert tr.converged_time() is not None and tr.converged_time() < 30.0


# -- bad input -----------------------------------------------------------------------------------------

def test_bad_arguments(get_model):
    m = get_model("triangle")
    with pytest.raises(ParameterError, match="shape"):
        simulate(m, np.zeros((2, 2)))
    with pytest.raises(ParameterError, match="needs dt"):
        simulate(m, method="rk4")
    with pytest.raises(ParameterError, match="method"):
        simulate(m, method="euler")
    with pytest.raises(ParameterError, match="t_final"):
        simulate(m, t_final=-1.0)
    with pytest.raises(ParameterError, match="contact tolerance"):
        simulate(m, np.array([[0.0, 0.0], [0.0005, 0.0], [0.3, 0.3]]))
    with pytest.raises(ParameterError, match="NavModel"):
        simulate(m.scenario)


@pytest.mark.parametrize("kwargs, match", [
    (dict(method="rk4", dt=0.0), "dt must be a positive"),
    (dict(method="rk4", dt=-0.01), "dt must be a positive"),
    (dict(method="rk4", dt=math.nan), "dt must be a positive"),
    (dict(method="rk4", dt=100.0), "zero RK4 steps"),
    (dict(method="rk4", dt=1e-9, t_final=1e3), "more than max_steps"),
    (dict(method="rk4", dt=1e-300, t_final=1e300), "more than max_steps"),
    (dict(method="rk4", dt=0.01, t_final=10.0, max_steps=999), "more than max_steps"),
    (dict(method="adaptive", dt=0.01), "dt is for method='rk4'"),
    (dict(rtol=0.0), "rtol"), (dict(rtol=-1.0), "rtol"), (dict(atol=0.0), "atol"),
    (dict(contact_tol=-1.0), "contact_tol"), (dict(t_final=math.inf), "t_final"),
    (dict(formation_tol=0.0), "formation_tol"), (dict(speed_tol=math.inf), "speed_tol"),
    (dict(max_step=0.0), "max_step"), (dict(max_displacement=-1.0), "max_displacement"),
    (dict(max_steps=0), "max_steps"), (dict(max_steps=2.5), "max_steps"),
])
def test_out_of_range_arguments_raise_parameter_error(get_model, kwargs, match):
    # ParameterError is a ValueError (the CLI exits 2), raised by simulate() itself before any work.
    kwargs = {"t_final": 20.0, **kwargs}
    with pytest.raises(ParameterError, match=match) as err:
        simulate(get_model("triangle"), **kwargs)
    assert isinstance(err.value, ValueError) and isinstance(err.value, NavsymError)
    t_final = kwargs.pop("t_final")
    with pytest.raises(ParameterError, match=match):
        check_arguments(t_final, **kwargs)


def test_rk4_step_count_guard_admits_the_boundary(get_model):
    # round(t_final / dt) == max_steps is allowed; one more step is not.
    assert check_arguments(1.0, method="rk4", dt=0.1, max_steps=10) == 10
    with pytest.raises(ParameterError):
        check_arguments(1.0, method="rk4", dt=0.1, max_steps=9)
    tr = simulate(get_model("triangle"), t_final=1.0, method="rk4", dt=0.1, max_steps=10,
                  stop_when_converged=False)
    assert tr.info["n_steps"] == 10


# -- persistence ------------------------------------------------------------------------------------

def test_save_load_round_trip(runs, tmp_path):
    tr = runs["diamond"]
    path = tr.save(tmp_path / "run")
    assert path.name == "run.npz"
    back = Trajectory.load(path)
    for name in ("times", "positions", "phi", "phi_i", "S", "gamma_d", "beta", "speeds", "edge_errors",
                 "pairs", "pair_distances", "obstacle_distances", "boundary_distances"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))
    assert back.scenario == tr.scenario
    assert back.stop_reason == tr.stop_reason and back.contact == tr.contact and back.info == tr.info
    assert back.summary() == tr.summary()


def test_save_load_keeps_contact(get_model, tmp_path):
    tr = simulate(get_model(_swap_pair(2.0), "interpreted"), t_final=10.0)
    back = Trajectory.load(tr.save(tmp_path / "c.npz"))
    assert back.contact == tr.contact and back.stop_reason == "contact"


def test_load_rejects_other_files(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(NavsymError, match="not a navsym trajectory"):
        Trajectory.load(tmp_path / "x.npz")


def test_csv_export(runs, tmp_path):
    tr = runs["triangle"]
    path = tr.to_csv(tmp_path / "t.csv")
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (len(tr.times), len(header))
    col = {name: k for k, name in enumerate(header)}
    np.testing.assert_array_equal(data[:, col["t"]], tr.times)
    np.testing.assert_array_equal(data[:, col["y_2"]], tr.positions[:, 1, 1])
    np.testing.assert_array_equal(data[:, col["phi"]], tr.phi)
    np.testing.assert_array_equal(data[:, col["d_2_3"]], tr.pair_distances[:, 2])


def test_csv_names_obstacles_p1_to_ps(runs, tmp_path):
    tr = runs["diamond"]
    header = tr.to_csv(tmp_path / "d.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(tmp_path / "d.csv", delimiter=",", skiprows=1)
    s = tr.scenario.n_obstacles
    assert [h for h in header if h.startswith("d_4_p")] == [f"d_4_p{t}" for t in range(1, s + 1)]
    assert not any("obs" in h for h in header)
    np.testing.assert_array_equal(data[:, header.index(f"d_4_p{s}")], tr.obstacle_distances[:, 3, s - 1])


def test_geometry_shapes():
    sc = navsym.load_scenario("diamond")
    X = np.stack([sc.positions, sc.formation()])
    g = geometry(sc, X)
    assert g["edge_errors"].shape == (2, 4) and g["pair_distances"].shape == (2, 6)
    assert g["obstacle_distances"].shape == (2, 4, 7) and g["boundary_distances"].shape == (2, 4)
    np.testing.assert_allclose(g["edge_errors"][1], 0.0, atol=1e-12)


def test_contact_label_when_u_is_undefined_inside_a_step():
    from navsym.simulate import _contact_info

    sc = navsym.load_scenario("diamond")
    n_pair = sc.n_agents * (sc.n_agents - 1) // 2
    g = np.full(n_pair + sc.n_agents * sc.n_obstacles + sc.n_agents, 0.5)
    g[0] = 0.01  # agents 1 and 2 closest, but outside the tolerance
    info = _contact_info(sc, g, 1e-3)
    assert info["u_undefined"] and "u undefined" in info["label"] and info["agents"] == [0, 1]
    g[0] = -1e-4  # a genuine contact
    info = _contact_info(sc, g, 1e-3)
    assert not info["u_undefined"] and info["label"] == "agents 1 and 2"
