"""navsym certify: a must-certify case (hand calculation), a must-refute case, certificates that
parse and whose leaves hold on samples, dense sampling never contradicts a proof, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify import certify, find_k
from navsym.certify import findk as findk_mod
from navsym.certify.engine import CertifyResult
from navsym.cli import main
from navsym.model import build_model

PAIR = {
    "name": "pair", "dim": 2, "R": 1.0, "d": 0.2, "k": 600.0, "K": 1.0, "obstacles": [], "notes": "",
    "agents": [{"name": "1", "position": [0.0, 0.0]}, {"name": "2", "position": [0.5, 0.0]}],
    "edges": [{"from": "1", "to": "2", "offset": [0.3, 0.0]}],
}
REGION = Region(epsilon=0.02, boundary_clearance=0.2)


@pytest.fixture(scope="module")
def pair():
    return navsym.Scenario.from_dict(PAIR)


@pytest.fixture(scope="module")
def pair_certified(pair, tmp_path_factory):
    out = tmp_path_factory.mktemp("cert")
    return certify(pair, REGION, k=600, time_limit=120, out=out)


def test_two_agents_one_edge_must_be_certified(pair_certified):
    """Hand calculation (why k = 600 must be certified).

    Two agents, one edge with offset c, |c| = 0.3 > d = 0.2, no obstacles, boundary clearance
    0.2 >= d (so beta_i0 = 1).  Then gamma_d1 = gamma_d2 = gamma_d = gamma = |y - c|^2 with
    y = q_1 - q_2, and beta_1 = beta_2 = beta = b_12(|y|^2), so phi_1 = phi_2 = phi and
    S = |grad_1 phi|^2 + |grad_2 phi|^2 >= 0, zero only where grad_1 phi = 0:
        2 (y - c) = (gamma / k) beta^(1/k - 1) beta'(s) 2 y,     s = |y|^2.
    For |y| >= d: beta' = 0, so y = c (the formation, gamma = 0: excluded).  For eps <= |y| < d
    taking norms: 1 = (|y - c| / k) beta^(1/k) (beta'/beta) |y|.  With |y - c| <= d + 0.3 = 0.5,
    |y| <= d = 0.2, beta^(1/k) <= 1 and, with w = s/d^2 >= eps^2/d^2, z = s - d^2,
        beta'/beta = (2 - 2w) / (d^2 w (2 - w)) - 2z/(1 + z^2) <= 2/(d^2 w) + 1 <= 2/eps^2 + 1 = 5001,
    the right side is <= 0.5 * 0.2 * 5001 / k = 500.1 / k < 1 for k = 600: no zero of S on the
    region away from the formation, so the statement is true and the certifier must prove it.
    """
    r = pair_certified
    assert r.verdict == "certified", r.summary()
    assert r.coordinates == "relative"
    assert r.certificate is not None and r.witness is None
    assert r.rule_counts["enclosure"] + r.rule_counts["formation"] > 0 and r.rule_counts["far"] > 0


def test_certified_region_is_not_contradicted_by_dense_sampling(pair):
    m = build_model(pair.replace(k=600.0), backend="interpreted")
    rng = np.random.default_rng(0)
    Q = np.concatenate([REGION.sample(pair, 20000, method="random", seed=1),
                        REGION.sample_clustered(pair, 20000, seed=2)])
    f = m.symbolic["S"].map(len(Q))
    g = m.symbolic["gamma_d"].map(len(Q))
    X = Q.reshape(len(Q), -1).T
    p = np.tile([[600.0], [1.0]], (1, len(Q)))
    S = np.asarray(f(X, p)).ravel()
    G = np.asarray(g(X, p)).ravel()
    assert np.all(S[G > 1e-12] > 0)
    del rng


def _parse_leaves(split, lo, hi):
    """Replay the preorder split tree (independent of the engine): leaf boxes in preorder."""
    out, pos = [], 0

    def rec(lo, hi):
        nonlocal pos
        c = int(split[pos])
        pos += 1
        if c == -1:
            out.append((lo, hi))
            return
        m = 0.5 * (lo[c] + hi[c])
        h1, l2 = hi.copy(), lo.copy()
        h1[c], l2[c] = m, m
        rec(lo, h1)
        rec(l2, hi)

    import sys

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10000))
    try:
        rec(np.array(lo, float), np.array(hi, float))
    finally:  # never leak a raised limit into other tests of this worker (scenario parsing depends on it)
        sys.setrecursionlimit(limit)
    assert pos == len(split)
    return out


def test_certificate_file_follows_the_format(pair, pair_certified):
    z = np.load(pair_certified.certificate)
    h = json.loads(str(z["header"]))
    assert h["format"] == "navsym.certificate/1" and h["statement"] == "S"
    assert h["scenario_hash"] == pair.content_hash()
    assert h["coordinates"] == "relative" and h["k"] == {"lo": 600.0, "hi": 600.0}
    assert h["region"]["boundary_clearance"] == 0.2 and h["gamma_min"] == 0.0
    leaves = _parse_leaves(z["split"], h["domain"]["lo"], h["domain"]["hi"])
    L = len(leaves)
    assert z["rule"].shape == (L,) and z["bound"].shape == (L,) and z["info"].shape == (L, 3)
    m = build_model(pair.replace(k=600.0), backend="interpreted")
    rng = np.random.default_rng(3)
    for (lo, hi), rule, bound, info in zip(leaves, z["rule"], z["bound"], z["info"]):
        pts = lo + (hi - lo) * rng.random((64, len(lo)))
        if rule == 0:  # S >= bound > 0 on box ∩ region: check at samples (relative: q_1 = 0)
            assert bound > 0
            for x in pts[:16]:
                if np.linalg.norm(x) < 0.02:
                    continue  # outside the region: rule 0 claims nothing there
                q = np.vstack([[0.0, 0.0], x.reshape(1, 2)])
                q -= q.mean(0)
                assert m.S(q) >= bound * (1 - 1e-9)
        elif rule == 2:
            assert np.isnan(bound)
            assert np.all(np.linalg.norm(pts, axis=1) >= 0.2)
        elif rule == 3:  # formation: S > 0 wherever gamma_d > 0, checked at samples of box ∩ region
            assert h["laplacian_floor"] is not None and 1.99 < h["laplacian_floor"] <= 2.0  # one edge: L^2 = 2 L
            for x in pts[:16]:
                q = np.vstack([[0.0, 0.0], x.reshape(1, 2)])
                if np.linalg.norm(x) < 0.02 or m.gamma_d(q) < 1e-12:
                    continue
                assert m.S(q - q.mean(0)) > 0
        else:
            assert rule == 1 and info[0] == 0
            assert np.all(np.linalg.norm(pts, axis=1) < 0.02)


def test_triangle_at_k2_must_be_refuted_with_a_proved_witness():
    sc = navsym.load_scenario("triangle")
    for region, samples in ((REGION, 4096), (Region(epsilon=0.02), 4096)):
        r = certify(sc, region, k=2, witness_samples=samples, time_limit=120)
        assert r.verdict == "refuted", r.summary()
        q = np.asarray(r.witness["configuration"])
        assert region.contains(sc, q)
        S = build_model(sc.replace(k=2.0), backend="interpreted").S(q)
        assert S < 0
        assert r.witness["S_upper"] < 0 and S <= r.witness["S_upper"]


@pytest.mark.slow
def test_refutation_by_the_box_search_alone():
    sc = navsym.load_scenario("triangle")
    r = certify(sc, REGION, k=2, witness_samples=0, time_limit=200)
    assert r.verdict == "refuted" and r.boxes > 0
    q = np.asarray(r.witness["configuration"])
    assert REGION.contains(sc, q)
    assert build_model(sc.replace(k=2.0), backend="interpreted").S(q) < 0


def test_budget_gives_an_honest_undecided(pair):
    r = certify(pair, REGION, k=600, max_boxes=20)
    assert r.verdict == "undecided"
    assert 0 < r.undecided_fraction <= 1 and r.undecided_boxes > 0 and r.certificate is None
    assert "undecided" in r.summary()


def test_all_k_above_certifies_an_interval_of_k(pair, tmp_path):
    r = certify(pair, REGION, k_all_above=600, time_limit=200, out=tmp_path)
    assert r.verdict == "certified", r.summary()
    h = json.loads(str(np.load(r.certificate)["header"]))
    assert h["k_coordinate"] == "t" and h["k"] == {"lo": 600.0, "hi": None}
    assert h["domain"]["lo"][-1] == 0.0 and h["domain"]["hi"][-1] >= 1 / 600


def test_find_k_bracket_logic(monkeypatch, pair):
    threshold = 37.0
    calls = []

    def fake(scenario, region, k, **kw):
        calls.append(k)
        v = "certified" if k >= threshold else "refuted"
        w = None if v == "certified" else {"configuration": np.zeros((2, 2)), "S_upper": -1.0, "k": k}
        return CertifyResult(v, "S", k, k, region, scenario, "relative", 1, 0.0, witness=w)

    monkeypatch.setattr(findk_mod, "certify", fake)
    res = find_k(pair, REGION, rel_width=0.15)
    assert res.status == "bracket"
    assert res.k_refuted < threshold <= res.k_certified
    assert res.k_certified / res.k_refuted - 1 <= 0.15
    assert res.witness is not None and "certified k in" in res.summary()
    assert calls[:6] == [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]


def test_cli_refuted_json_and_exit_code(tmp_path, capsys):
    code = main(["certify", "triangle", "--k", "2", "--boundary-clearance", "0.2", "--json",
                 "--out", str(tmp_path / "o"), "--quiet", "--workers", "1"])
    assert code == 1
    data = json.loads(capsys.readouterr().out)
    for key in ("verdict", "k", "region", "boxes", "seconds", "witness", "certificate", "undecided_fraction"):
        assert key in data
    assert data["verdict"] == "refuted" and data["witness"]["S_upper"] < 0
    assert np.asarray(data["witness"]["configuration"]).shape == (3, 2)


def test_cli_certified_exit_zero(tmp_path, capsys):
    p = tmp_path / "pair.toml"
    p.write_text(navsym.Scenario.from_dict(PAIR).to_toml())
    code = main(["certify", str(p), "--k", "600", "--boundary-clearance", "0.2", "--json", "--quiet",
                 "--workers", "1", "--out", str(tmp_path / "o")])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["verdict"] == "certified" and data["witness"] is None
    assert (tmp_path / "o" / "certificate.npz").is_file()


def test_cli_undecided_exit_three(tmp_path, capsys):
    p = tmp_path / "pair.toml"
    p.write_text(navsym.Scenario.from_dict(PAIR).to_toml())
    code = main(["certify", str(p), "--k", "600", "--boundary-clearance", "0.2", "--json", "--quiet",
                 "--workers", "1", "--max-boxes", "10", "--out", str(tmp_path / "o")])
    assert code == 3
    assert json.loads(capsys.readouterr().out)["undecided_fraction"] > 0


@pytest.mark.parametrize("argv,flag", [
    (["--k", "-1"], "--k"),
    (["--epsilon", "0"], "--epsilon"),
    (["--boundary-clearance", "2"], "--boundary-clearance"),
    (["--time-limit", "0"], "--time-limit"),
    (["--max-boxes", "0"], "--max-boxes"),
    (["--delta", "0.1"], "--delta"),
    (["--workers", "-3"], "--workers"),
    (["--all-k-above", "nan"], "--all-k-above"),
])
def test_cli_bad_flags_one_line_exit_2(argv, flag, tmp_path, capsys):
    code = main(["certify", "triangle", *argv, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and flag in err[0]
    assert not (tmp_path / "o").exists()


def test_cli_recheck_missing_file(tmp_path, capsys):
    assert main(["certify", "--recheck", str(tmp_path / "nope.npz")]) == 2
    assert "--recheck" in capsys.readouterr().err


def test_certified_k_api_for_kbound_and_verify(monkeypatch, pair):
    from navsym.certify import certified_k

    def fake(scenario, region, k, **kw):
        if k < 10:
            return CertifyResult("refuted", "S", k, k, region, scenario, "relative", 3, 0.1,
                                 witness={"configuration": np.zeros((2, 2)), "S_upper": -0.5, "k": k})
        return CertifyResult("undecided", "S", k, k, region, scenario, "relative", 9, 0.1,
                             undecided_fraction=0.25, reason="time limit")

    monkeypatch.setattr(findk_mod, "certify", fake)
    # a region with a delta: certified_k keeps only the clearances
    ck = certified_k(build_model(pair, backend="interpreted"), Region(epsilon=0.02, delta=0.05,
                                                                          boundary_clearance=0.2), time_limit=5)
    # witness searches climb the refuted end below the fake threshold 10; the certification above
    # it is undecided (and so are the doubled k after it)
    assert ck.status == "refuted" and 8.0 <= ck.k_refuted < 10.0 and ck.k_certified is None
    assert ck.undecided["k"] >= 10.0 and ck.undecided["fraction"] == 0.25 and ck.undecided["reason"] == "time limit"
    line = ck.summary()
    assert "\n" not in line and f"refuted at k = {ck.k_refuted:.4g}" in line and "undecided at k = " in line
    assert "0.25 of the" in line
    d = ck.to_dict()
    assert d["k_refuted"] == ck.k_refuted and d["k_certified"] is None and d["kind"] == "refutation"
    assert d["region"]["delta"] is None and d["region"]["boundary_clearance"] == 0.2
    json.dumps(d, allow_nan=False)


def test_certified_k_real_run_small_budget():
    from navsym.certify import certified_k

    sc = navsym.load_scenario("triangle")
    ck = certified_k(sc, REGION, time_limit=8)
    # k = 1 and k = 2 are refuted by proved witnesses; larger k need more than the budget
    assert ck.k_refuted is not None and ck.k_refuted >= 2
    assert ck.witness["S_upper"] < 0
    q = np.asarray(ck.witness["configuration"])
    assert REGION.contains(sc, q)
    assert build_model(sc.replace(k=ck.k_refuted), backend="interpreted").S(q) < 0


def test_per_agent_statement_refuted_and_undecided_near_the_formation(pair):
    sc = navsym.load_scenario("triangle")
    r = certify(sc, REGION, k=2, statement="P", time_limit=60)
    assert r.verdict == "refuted" and r.statement == "P"
    q = np.asarray(r.witness["configuration"])
    P = build_model(sc.replace(k=2.0), backend="interpreted").P(q)
    assert P.min() < 0 and r.witness["S_upper"] < 0 and P.min() <= r.witness["S_upper"]
    # P_i -> 0 at the formation and rule 2 is for S only: the per-agent statement cannot close
    # the boxes around the formation, so a small budget ends undecided, never certified
    r = certify(pair, REGION, k=600, statement="P", max_boxes=3000)
    assert r.verdict == "undecided"


def test_find_k_with_refutations_only_and_a_budget_that_ran_out_is_undecided(tmp_path, capsys):
    """Refuted low k and an undecided next k leave the threshold undecided: exit 3, not 1."""
    import json as _json

    from navsym.cli import main

    rc = main(["certify", "triangle", "--find-k", "--time-limit", "3", "--workers", "1", "--json",
               "--out", str(tmp_path / "c")])
    data = _json.loads(capsys.readouterr().out)
    assert data["k_refuted"] is not None and data["k_certified"] is None
    assert data["undecided"] is not None
    assert data["verdict"] == "undecided" and rc == 3
