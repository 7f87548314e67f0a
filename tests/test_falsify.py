"""Falsification: a constructed computable contact is found and reproduced; a holding case is not falsified."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import navsym
from navsym.errors import ParameterError
from navsym.falsify import SearchSpace, falsify


def headon(k: float = 1.2, dy: float = 0.05) -> navsym.Scenario:
    """Two agents on a line that must swap sides (offset 0.1 < d).

    Exactly head-on (dy = 0) the mirror symmetry y -> -y keeps both on the x axis, so they must
    meet; near contact the repulsion ~ r^(2/k - 1) vanishes for k < 2 while the attraction stays
    ~ 2 ||e|| > 0, so they touch.  The start has a lateral offset dy and passes.
    """
    return navsym.Scenario(positions=[[-0.3, dy], [0.3, 0.0]], edges=[(0, 1, (0.1, 0.0))], R=1.0, d=0.2, k=k,
                           name="headon")


@pytest.mark.slow
def test_exact_headon_start_makes_contact(get_model):
    m = get_model(headon())
    tr = navsym.simulate(m, [[-0.3, 0.0], [0.3, 0.0]])
    assert tr.stop_reason == "contact"
    assert np.abs(tr.positions[:, :, 1]).max() == 0.0  # the symmetry keeps both on the line
    # ... while the scenario's own start passes without contact
    assert navsym.simulate(m).stop_reason == "converged"


def _independent_min_distance(sc, q0, t_final=20.0):
    """Smallest pair distance of an independent integration: scipy DOP853 (rtol 1e-12) on the
    interpreted model's u, stopped by a terminal event at distance 1e-7."""
    from scipy.integrate import solve_ivp

    m = navsym.build_model(sc, backend="interpreted")
    N, n = sc.n_agents, sc.dim
    iu, ju = np.triu_indices(N, 1)

    def dist(t, x):
        Q = x.reshape(N, n)
        return float(np.min(np.linalg.norm(Q[iu] - Q[ju], axis=1)))

    def ev(t, x):
        return dist(t, x) - 1e-7
    ev.terminal = True

    def rhs(t, x):
        try:
            return m.u(x.reshape(N, n)).ravel()
        except navsym.SingularityError:
            return np.zeros_like(x)
    sol = solve_ivp(rhs, (0.0, t_final), np.asarray(q0, float).ravel(), method="DOP853", rtol=1e-12, atol=1e-14,
                    events=ev, dense_output=True)
    if sol.status == 1:
        return dist(0.0, sol.y[:, -1]), True
    from scipy.optimize import minimize_scalar

    ts = np.linspace(0.0, sol.t[-1], 20001)
    vals = [dist(t, sol.sol(t)) for t in ts]
    i = int(np.argmin(vals))
    lo, hi = ts[max(0, i - 1)], ts[min(len(ts) - 1, i + 1)]
    r = minimize_scalar(lambda t: dist(t, sol.sol(t)), bounds=(lo, hi), method="bounded",
                        options={"xatol": 1e-15})
    return min(vals[i], float(r.fun)), False


def test_headon_swap_is_falsified_on_the_whole_workspace_with_defaults(get_model):
    sc = headon()                                          # its own start passes (a lateral offset)
    m = get_model(sc)
    own = navsym.contact.confirm(m, sc.positions)
    assert own.verdict == "clear" and own.distance > 0.02
    res = falsify(m, "collision", seed=0)                  # defaults: whole workspace, default budget
    assert res.falsified and res.robustness < 0
    assert res.stage != "scenario start" and res.start_robustness is not None and res.start_robustness > 0
    assert res.contact["verdict"] == "contact" and res.runs <= res.budget
    # The confirmed run makes contact under an independent tight integration (scipy DOP853).
    dmin, stopped = _independent_min_distance(sc, res.start)
    assert dmin < 1e-6
    # The written scenario reproduces it with a fresh simulation.
    again = navsym.Scenario.from_toml(res.scenario.to_toml())
    assert np.array_equal(again.positions, res.start)
    assert navsym.simulate(navsym.build_model(again, backend="interpreted")).stop_reason == "contact"
    assert res.neighbourhood and all(nb["samples"] > 0 for nb in res.neighbourhood)


def test_near_miss_is_reported_as_a_near_miss(get_model):
    # The 2-edge triangle at k = 1.2, 1e-7 off its invariant line: the nominal run (rtol 1e-6,
    # contact_tol 1e-3) stops with a "contact"; the true minimum distance is ~3.3e-5.
    from proofs_check.closed_loop import _invariant_line_start

    sc = navsym.load_scenario("triangle_k1.2")
    m = get_model(sc)
    q = _invariant_line_start(sc)
    q[1, 1] += 1e-7
    assert navsym.simulate(m, q).stop_reason == "contact"
    c = navsym.contact.confirm(m, q)
    assert c.verdict == "near miss" and not c.confirmed
    dmin, stopped = _independent_min_distance(sc, q, t_final=3.0)
    assert not stopped and 1e-5 < dmin < 1e-4
    assert abs(c.distance - dmin) < 1e-3 * dmin + c.error + 1e-9
    assert "near miss" in c.text() and f"{c.distance:.4g}" in c.text()
    # montecarlo applies the same rule: the run counts by the tight run's outcome, as a near miss
    from navsym.montecarlo import _run_task

    spec = {"scenario_toml": sc.to_toml(), "backend": m.backend, "cache": None, "t_final": 20.0,
            "contact_tol": 1e-3, "phi_rise": False, "simulate": {}}
    outcome, _, dist, _, near = _run_task((spec, [q.ravel().tolist()]))[0]
    assert near and outcome == "converged" and 1e-5 < dist < 1e-4


@pytest.mark.slow
def test_cli_simulate_reports_a_near_miss(tmp_path, cache_dir, monkeypatch):
    from proofs_check.closed_loop import _invariant_line_start

    sc = navsym.load_scenario("triangle_k1.2")
    q = _invariant_line_start(sc)
    q[1, 1] += 1e-7
    f = tmp_path / "near.toml"
    f.write_text(sc.replace(positions=q, name="near").to_toml())
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    r = _cli("simulate", str(f), "--json", cwd=tmp_path)
    d = json.loads(r.stdout)
    assert d["stop_reason"] == "contact" and d["contact_check"]["verdict"] == "near miss"
    assert 1e-5 < d["contact_check"]["distance"] < 1e-4


def test_holding_property_is_not_falsified(get_model):
    # Starts near the triangle's start, clearance 0.05: every run tried keeps far from the boundary.
    sc = navsym.load_scenario("triangle")
    m = get_model(sc)
    res = falsify(m, "workspace", SearchSpace(sc, around=0.02), budget=15, seed=0, local_starts=1)
    assert not res.falsified
    assert res.robustness > 0.3
    assert res.verdict == "not falsified within the budget"
    assert "verified" not in res.summary_text().lower()
    assert 1 <= res.runs <= 15


def test_k_range_is_searched(get_model):
    sc = headon(k=1.5)
    m = get_model(sc)
    res = falsify(m, "collision", SearchSpace(sc, k_range=(1.0, 1.5)), budget=200, seed=0, neighbourhood=())
    assert res.search_robustness < 0 and 1.0 <= res.k <= 1.5   # a nominal contact at a searched k
    assert res.falsified or (res.near_miss and res.contact["distance"] < 1e-6)
    assert res.scenario.k == res.k


def test_bad_arguments():
    sc = headon()
    m = navsym.build_model(sc, backend="interpreted")
    with pytest.raises(ParameterError, match="budget"):
        falsify(m, "collision", budget=0)
    with pytest.raises(ParameterError, match="unknown property"):
        falsify(m, "nothing")
    with pytest.raises(ParameterError, match="k-range"):
        SearchSpace(sc, k_range=(2.0, 1.0))
    with pytest.raises(ParameterError, match="around"):
        SearchSpace(sc, around=-1.0)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "navsym.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_cli_falsify_writes_a_reproducible_start(tmp_path, cache_dir, monkeypatch):
    f = tmp_path / "headon.toml"
    f.write_text(headon().to_toml())
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    r = _cli("falsify", str(f), "--property", "collision", "--seed", "0",
             "--workers", "1", "--out", str(tmp_path / "out"), "--no-animation", "--json", cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    d = json.loads(r.stdout)
    for key in ("falsified", "robustness", "start", "k", "runs", "seconds", "scenario_file"):
        assert key in d
    assert d["falsified"] is True
    r2 = _cli("simulate", d["scenario_file"], "--json", cwd=tmp_path)
    assert json.loads(r2.stdout)["stop_reason"] == "contact"
    assert (tmp_path / "out" / "run_trajectories.png").exists()


def test_cli_bad_budget_is_one_line(tmp_path):
    r = _cli("falsify", "triangle", "--property", "collision", "--budget", "0", "--out", str(tmp_path / "o"),
             cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--budget" in r.stderr
    assert not (tmp_path / "o").exists()


def test_shooting_sensitivity_matches_finite_differences(get_model):
    # Phi = dq(t)/dq0 from the variational equation along the run, against central differences of
    # independent tight re-integrations to the same time
    from navsym.contact import closest_approach
    from navsym.shooting import sensitivity

    sc = headon()
    m = get_model(sc)
    q0 = sc.positions.copy()
    tr = navsym.simulate(m, q0, rtol=1e-10, atol=1e-13, contact_tol=1e-9)
    ap = closest_approach(tr)
    Phi = sensitivity(m, tr, ap["step"], ap["theta"])

    def q_at(q):
        r = navsym.simulate(m, q, t_final=ap["time"], rtol=1e-12, atol=1e-14, contact_tol=1e-9,
                            stop_when_converged=False)
        return r.positions[-1].ravel()
    h = 1e-6
    FD = np.column_stack([(q_at(q0 + h * e.reshape(q0.shape)) - q_at(q0 - h * e.reshape(q0.shape))) / (2 * h)
                          for e in np.eye(q0.size)])
    assert np.max(np.abs(FD - Phi)) < 1e-4 * max(1.0, np.max(np.abs(FD)))
