"""check_condition: batches against the model, verdicts against independent recomputation."""

from __future__ import annotations

import json

import numpy as np
import pytest

import navsym
from navsym.check import (
    DEFAULT_CHUNK,
    BatchEvaluator,
    CheckResult,
    ConditionChecker,
    check_condition,
    classify,
    distinct_indices,
)
from navsym.region import Region


# --- an independent reference: numpy phi and phi_i, gradients by central differences ----------
def _prox(r, d, lam):
    z = r * r - d * d
    return np.where(r < d, 1.0 - lam * z * z / (z * z + 1.0), 1.0)


def _ref_phi(sc, q, k, agent=None):
    """phi (agent None) or phi_i, straight from the paper's (2)-(9) with docs/maths.md's decisions."""
    N = sc.n_agents
    labels = [(i, j, float(np.sum((q[i] - q[j] - c) ** 2))) for i, j, c in sc.edges]

    def env(i):
        b = float(_prox(sc.R - np.linalg.norm(q[i]), sc.d, sc.lam))
        for p in sc.obstacles:
            b *= float(_prox(np.linalg.norm(q[i] - p), sc.d, sc.lam))
        return b

    if agent is None:
        gamma = sum(v for _, _, v in labels)
        beta = np.prod([env(i) for i in range(N)])
        for i in range(N):
            for j in range(i + 1, N):
                beta *= float(_prox(np.linalg.norm(q[i] - q[j]), sc.d, sc.lam))
    else:
        gamma = sum(v for i, j, v in labels if agent in (i, j))
        beta = env(agent)
        for j in range(N):
            if j != agent:
                beta *= float(_prox(np.linalg.norm(q[agent] - q[j]), sc.d, sc.lam))
    return gamma * np.exp(-beta ** (1.0 / k))


def reference_S(sc, q, k, h=1e-7):
    """S = sum_i <grad_i phi, grad_i phi_i> with central differences of the numpy reference."""
    q = np.array(q, dtype=float)
    total = 0.0
    for i in range(sc.n_agents):
        g, gi = np.zeros(sc.dim), np.zeros(sc.dim)
        for a in range(sc.dim):
            e = np.zeros_like(q)
            e[i, a] = h
            g[a] = (_ref_phi(sc, q + e, k) - _ref_phi(sc, q - e, k)) / (2 * h)
            gi[a] = (_ref_phi(sc, q + e, k, i) - _ref_phi(sc, q - e, k, i)) / (2 * h)
        total += g @ gi
    return total


def pair_scenario(**kw):
    """One agent and one neighbour, no obstacles."""
    return navsym.Scenario(positions=[[0.3, 0.1], [-0.3, -0.2]], edges=[(0, 1, (0.3, 0.0))],
                           R=1.0, d=0.2, k=kw.pop("k", 2.0), K=1.0, name="pair", **kw)


# --- batches ----------------------------------------------------------------------------------
def test_batches_match_the_model_on_both_backends(get_model, backend):
    sc = navsym.load_scenario("diamond")
    m = get_model(sc, backend)
    Q = Region(epsilon=0.01).sample(sc, 70, seed=4)
    ev = BatchEvaluator(m, chunk=32 if backend == "interpreted" else BatchEvaluator(m).chunk)
    f = ev.fields(ev(Q, k=3.0))  # 70 = 2 full chunks + a partial one when chunk = 32
    mk = m.with_k(3.0)
    for j in (0, 31, 32, 69):
        assert f["S"][j] == pytest.approx(mk.S(Q[j]), rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(f["P"][j], mk.P(Q[j]), rtol=1e-12, atol=1e-14)
        assert f["grad_norm"][j] == pytest.approx(np.linalg.norm(mk.grad_phi(Q[j])), rel=1e-12)
        assert f["gamma_d"][j] == pytest.approx(mk.gamma_d(Q[j]), rel=1e-12)
        gi = np.array([mk.grad_phi_i(Q[j], i) for i in range(4)])
        scale = np.linalg.norm(mk.grad_phi(Q[j]), axis=1) * np.linalg.norm(gi, axis=1)
        np.testing.assert_allclose(f["P_scale"][j], scale, rtol=1e-12)
    S_only = BatchEvaluator(m, chunk=ev.chunk, outputs="S")(Q, k=3.0)[:, 0]
    np.testing.assert_allclose(S_only, f["S"], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("dim", [2, 3])
def test_batches_equal_the_AD_gradients_of_random_scenarios(make_random_scenario, rng, get_model, backend, dim):
    # The batch's P, S, scales and |grad phi| against numpy from the model's AD grad_phi, grad_phi_i.
    sc = make_random_scenario(rng, n_agents=int(rng.integers(1, 6)), dim=dim, n_obstacles=2, d=0.4)
    m = get_model(sc, backend)
    N, n = sc.n_agents, sc.dim
    Q = Region(epsilon=0.01).sample(sc, 40, seed=1)
    chunk = 16 if backend == "interpreted" else DEFAULT_CHUNK  # 40 = 2 chunks + a partial one
    for k in (0.7, 2.0, 5.0):
        ev = BatchEvaluator(m, chunk=chunk)
        f = ev.fields(ev(Q, k=k))
        mk = m.with_k(k)
        a = np.array([mk.call("grad_phi", q) for q in Q]).reshape(-1, N, n)
        b = np.array([mk.call("grad_phi_i", q) for q in Q]).reshape(-1, N, n)
        scale = np.linalg.norm(a, axis=2) * np.linalg.norm(b, axis=2)
        tol = 1e-12 * scale.sum(axis=1, keepdims=True)
        assert np.all(np.abs(f["P"] - np.einsum("mik,mik->mi", a, b)) <= tol)
        assert np.all(np.abs(f["S"] - np.einsum("mik,mik->m", a, b)) <= tol[:, 0])
        np.testing.assert_allclose(f["P_scale"], scale, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(f["grad_norm"], np.linalg.norm(a.reshape(len(Q), -1), axis=1), rtol=1e-12)


def test_model_S_agrees_with_the_independent_reference(get_model):
    sc = navsym.load_scenario("diamond")
    m = get_model(sc, "compiled").with_k(2.5)
    for q in Region(epsilon=0.02).sample(sc, 5, seed=9):
        assert m.S(q) == pytest.approx(reference_S(sc, q, 2.5), rel=1e-5, abs=1e-6)


# --- verdicts ---------------------------------------------------------------------------------
def test_condition_holds_where_S_is_a_sum_of_squares(get_model):
    # With clearance >= d no proximity term is active: beta = beta_i = 1, phi = gamma_d / e and
    # phi_i = gamma_di / e with gamma_d = gamma_d1 = gamma_d2, so P_i = |grad_i phi|^2 >= 0.
    sc = pair_scenario()
    m = get_model(sc, "compiled")
    res = check_condition(m, Region(epsilon=sc.d), samples=512, n_starts=3, seed=1)
    assert res.holds
    assert res.n_violating == 0 and res.violating_fraction == 0.0
    assert res.worst_value >= 0.0
    assert all(a["min_P"] >= -1e-12 for a in res.agents)


def test_a_known_violation_is_reported_with_a_genuine_counterexample(get_model):
    # Diamond at k = 1 with clearance 0.02: agents between obstacles see repulsions of very
    # different strength in phi (gamma_d) and phi_i (gamma_di), and S < 0 there.
    sc = navsym.load_scenario("diamond")
    m = get_model(sc, "compiled")
    region = Region(epsilon=0.02)
    res = check_condition(m, region, k=1.0, samples=1024, n_starts=4, seed=0)
    assert not res.holds
    assert res.worst.kind == "violation"
    q = res.worst_configuration
    assert region.contains(sc, q, tol=1e-9)
    s_ref = reference_S(sc, q, 1.0)
    assert s_ref < 0
    assert s_ref == pytest.approx(res.worst_value, rel=1e-4)
    assert res.worst.grad_norm > 1e-3  # not a critical point: phi really increases


def test_optimised_cases_stay_in_the_region_and_match_the_model(get_model):
    sc = navsym.load_scenario("triangle")
    m = get_model(sc, "compiled")
    region = Region(epsilon=0.02, delta=0.05)
    res = check_condition(m, region, k=1.0, samples=512, n_starts=4, seed=2)
    for case in res.worst_cases:
        # the reported value is the model's S at the reported configuration (not a stale IPOPT value)
        assert case.value == pytest.approx(m.with_k(1.0).S(case.configuration), rel=1e-10, abs=1e-14)
        assert region.contains(sc, case.configuration, tol=1e-9)
    for a in res.agents:
        assert region.contains(sc, a["configuration"], tol=1e-9)
        # P_i at its reported configuration, recomputed by the model.
        assert m.with_k(1.0).P(a["configuration"])[sc.agent_names.index(a["agent"])] == pytest.approx(
            a["min_P"], rel=1e-10, abs=1e-14)
    assert res.worst_value == pytest.approx(m.with_k(1.0).S(res.worst_configuration), rel=1e-10)


def test_same_seed_same_result(get_model):
    m = get_model("triangle", "compiled")
    kw = dict(region=Region(epsilon=0.02, delta=0.05), k=3.0, samples=256, n_starts=2, agents=False)
    a, b = check_condition(m, seed=5, **kw), check_condition(m, seed=5, **kw)
    assert a.worst_value == b.worst_value
    assert np.array_equal(a.worst_configuration, b.worst_configuration)
    assert a.n_violating == b.n_violating
    c = check_condition(m, seed=6, optimise=False, **kw)
    assert c.sampled_min != a.sampled_min


def test_sampling_only_counts_violating_samples(get_model):
    sc = navsym.load_scenario("diamond")
    m = get_model(sc, "compiled")
    res = check_condition(m, Region(epsilon=0.02), k=0.75, samples=2048, optimise=False, seed=0,
                          keep_samples=True)
    S = res.samples["S"]
    expected = classify(S, res.samples["grad_norm"], res.samples["scale"], 1e-9, 1e-7)
    assert res.n_violating == int(np.sum(expected == "violation")) > 0
    assert res.violating_fraction == pytest.approx(res.n_violating / 2048)
    assert res.sampled_min == pytest.approx(S.min())
    j = int(np.argmin(S))
    assert reference_S(sc, res.samples["q"][j], 0.75) == pytest.approx(S[j], rel=1e-4)


def test_classify():
    kinds = classify(np.array([1.0, -1.0, -1e-20, -1.0, np.nan]), np.array([1.0, 1.0, 1.0, 1e-9, 1.0]),
                     np.array([2.0, 2.0, 1.0, 2.0, 1.0]), rtol=1e-9, grad_tol=1e-7)
    assert list(kinds) == ["positive", "violation", "positive", "critical", "undefined"]


def test_result_is_json_ready(get_model):
    m = get_model("triangle", "compiled")
    res = check_condition(m, Region(epsilon=0.02), samples=128, n_starts=1, agents=False)
    assert isinstance(res, CheckResult)
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    for key in ("holds", "worst_value", "worst_configuration", "k", "region", "n_violating",
                "violating_fraction", "settings"):
        assert key in d
    assert len(d["worst_configuration"]) == 3 and all(len(r) == 2 for r in d["worst_configuration"])
    assert d["region"]["epsilon"] == 0.02
    assert "2" in res.summary()


@pytest.mark.slow
def test_plot_worst_configuration(get_model):
    m = get_model("diamond", "compiled")
    res = check_condition(m, Region(epsilon=0.02), samples=128, n_starts=1, agents=False)
    ax = res.plot(m)
    assert len(ax.collections) >= 2  # the two quiver fields
    assert len(ax.patches) >= 1 + m.scenario.n_obstacles


# --- every evaluated configuration is a candidate (review F1) --------------------------------
def _all_evaluated_S(m, sc, res, region, samples, seed, k):
    """S at every configuration the check evaluated, recomputed by the model (not the checker)."""
    mk = m.with_k(k)
    probes = ConditionChecker(m, region, samples=samples, seed=seed).probes  # the checker's probes
    values = [mk.S(q) for q in probes] + list(res.samples["S"])
    values += [c.S for c in res.worst_cases] + [a["S_there"] for a in res.agents]
    return np.array(values), np.array([mk.S(q) for q in probes])


@pytest.mark.parametrize("continuation", [(0.25, 0.5), ()])
def test_worst_value_is_the_minimum_over_every_evaluated_configuration(get_model, continuation):
    # Triangle at its own k = 2 with clearance 0.02: a clustered probe has S < 0 (-0.0129) and
    # IPOPT started there goes on to S ~ -0.47 at a pair clearance of exactly epsilon.  The old
    # checker kept only IPOPT end points as candidates and dropped IPOPT's end point (2.5e-9
    # outside the region within IPOPT's tolerance), then reported "holds" with worst S = 2.06e-19.
    sc = navsym.load_scenario("triangle")
    m = get_model(sc, "compiled")
    region = Region(epsilon=0.02)
    res = check_condition(m, region, k=2.0, samples=1024, seed=0, continuation=continuation,
                          keep_samples=True)
    every, probe_S = _all_evaluated_S(m, sc, res, region, 1024, 0, 2.0)
    assert probe_S.min() < 0  # the evidence the old code threw away
    assert res.worst_value <= probe_S.min() and res.worst_value <= res.sampled_min
    assert res.worst_value == pytest.approx(every.min(), rel=1e-12)
    assert not res.holds and res.worst.kind == "violation"
    q = res.worst_configuration
    assert region.contains(sc, q, tol=0.0)  # in the region itself, not within IPOPT's tolerance
    s_ref = reference_S(sc, q, 2.0)  # independent numpy + finite differences
    assert s_ref < 0 and s_ref == pytest.approx(res.worst_value, rel=1e-4)
    assert res.worst.grad_norm > 1e-3
    for case in res.worst_cases:
        assert case.source == "ipopt" and case.value <= case.start_value


def test_checker_with_no_optimisation_still_counts_the_probes(get_model):
    sc = navsym.load_scenario("triangle")
    m = get_model(sc, "compiled")
    region = Region(epsilon=0.02)
    checker = ConditionChecker(m, region, samples=1024, seed=0)
    res = checker.run(2.0, optimise=False)
    # The probes are the start families; their S recomputed one by one by the model.
    probe_S = np.array([m.S(q) for q in checker.probes])
    assert all(region.contains(sc, q) for q in checker.probes)
    assert res.sampled_min > 0 > probe_S.min()
    assert res.worst_value == pytest.approx(probe_S.min(), rel=1e-12) and res.worst.source == "probe"
    assert not res.holds and 1 <= res.n_probe_violating <= int(np.sum(probe_S < 0))
    assert res.evidence == "sampling" and res.n_local_searches == 0


class _ClimbingSolver:
    """Stands in for IPOPT: returns a fixed end point whatever the start (an uphill 'solution')."""

    def __init__(self, end):
        self.end = np.asarray(end, dtype=float).ravel()

    def __call__(self, **kw):
        return {"x": self.end.copy()}

    def stats(self):
        return {"return_status": "Solve_Succeeded", "iter_count": 7}


def test_minimise_never_returns_a_point_above_its_start(get_model):
    sc = navsym.load_scenario("triangle")
    m = get_model(sc, "compiled")
    region = Region(epsilon=0.02)
    checker = ConditionChecker(m, region, samples=256, seed=1)
    search = checker.search("S")
    S = checker.evaluate(checker.q, 2.0)["S"]
    low, high = checker.q[int(np.argmin(S))], checker.q[int(np.argmax(S))]
    search.solver = _ClimbingSolver(high)
    sol = search.minimise(low, 2.0)
    assert sol.kept_start and "above its start" in sol.note
    assert np.array_equal(sol.configuration, low)
    assert sol.start_value == pytest.approx(m.with_k(2.0).S(low), rel=1e-12)
    assert sol.end_value == pytest.approx(m.with_k(2.0).S(high), rel=1e-12) and sol.end_value > sol.start_value
    # An end point outside the region is no improvement either, whatever its value.
    outside = high.copy()
    outside[1] = outside[0] + 1e-3  # agents 1 and 2 closer than epsilon
    search.solver = _ClimbingSolver(outside)
    sol = search.minimise(low, 2.0)
    assert sol.kept_start and "outside the region" in sol.note and np.array_equal(sol.configuration, low)
    # Through the checker: every IPOPT case is flagged, none is above its start, the verdict's
    # worst S is the lowest sample.
    search.solver = _ClimbingSolver(high)
    res = checker.run(2.0, n_starts=3, agents=False)
    ipopt = [c for c in res.worst_cases if c.source == "ipopt"]
    assert ipopt and all(c.climbed and c.value <= c.start_value for c in ipopt)
    assert res.n_climbed >= len(ipopt)
    assert res.worst_value <= S.min()


def test_distinct_indices():
    pts = np.array([[0.0], [1e-4], [1.0], [2.0], [1.0 + 1e-5]])
    assert distinct_indices([0, 1, 2, 4, 3], pts, 3) == [0, 2, 3]
    assert distinct_indices([0, 1, 2], pts, 0) == []
    assert distinct_indices([4, 2, 0], pts, 5, min_dist=1e-6) == [4, 2, 0]
