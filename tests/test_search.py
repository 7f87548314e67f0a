"""The worst-case search finds what is there: the violations of issue 13, start families, one search.

Every violation below is confirmed by the independent numpy + finite-difference reference of
tests/test_check.py (not by the checker's own evaluation).
"""

from __future__ import annotations

import numpy as np
import pytest

import navsym
from navsym.check import check_condition
from navsym.cli import main
from navsym.region import Region
from navsym.search import FAMILIES, ConditionChecker, start_families
from tests.test_check import reference_S


def _pair_distances(q):
    return sorted(float(np.linalg.norm(q[i] - q[j])) for i in range(len(q)) for j in range(i + 1, len(q)))


def test_check_finds_the_boundary_band_violation_of_triangle_at_k_25(get_model):
    # Issue 13: kbound printed 24.99 and check said "holds" at k = 25, yet a cluster ~0.16 from the
    # boundary, inside its sensing band, with agents 1 and 2 at the clearance has S = -1.7e-3.
    sc = navsym.load_scenario("triangle")
    m = get_model(sc)
    region = Region(epsilon=0.02)
    res = check_condition(m, region, k=25.0)
    assert res.violated and res.verdict == "violated" and res.worst.kind == "violation"
    q = res.worst_configuration
    assert region.contains(sc, q, tol=0.0)
    s_ref = reference_S(sc, q, 25.0)
    assert s_ref < -1e-3 and s_ref == pytest.approx(res.worst_value, rel=1e-4)
    depth = sc.R - np.linalg.norm(q, axis=1)
    assert depth.min() < sc.d  # inside the boundary's sensing band
    assert _pair_distances(q)[0] == pytest.approx(0.02, abs=1e-6)  # a pair at the clearance


def test_check_cli_reports_the_triangle_violation_and_exits_1(capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    assert main(["check", "triangle", "--k", "25", "--epsilon", "0.02"]) == 1
    out = capsys.readouterr().out
    assert "S(q) > 0 VIOLATED" in out


def test_check_finds_a_formation_cluster_at_an_obstacle(get_model):
    # The triangle with one obstacle at the origin: at k = 25 the search finds S < 0 with an agent
    # next to the obstacle (the obstacle family's start), confirmed independently.
    sc = navsym.load_scenario("triangle").replace(obstacles=[[0.0, 0.0]], name="triangle_obstacle")
    m = get_model(sc)
    region = Region(epsilon=0.02)
    res = check_condition(m, region, k=25.0, agents=False)
    assert res.violated
    q = res.worst_configuration
    assert region.contains(sc, q, tol=0.0)
    assert reference_S(sc, q, 25.0) < 0
    assert np.linalg.norm(q - sc.obstacles[0], axis=1).min() < sc.d


def test_start_families_lie_where_they_say(get_model):
    sc = navsym.load_scenario("diamond")
    region = Region(epsilon=0.02)
    fam = start_families(sc, region, 128, seed=3)
    assert set(fam) == set(FAMILIES)
    for f, Q in fam.items():
        assert len(Q) == 128 and region.contains(sc, Q).all(), f
    # boundary: some agent within d of the boundary, and some pair within 1.5 epsilon
    for q in fam["boundary"]:
        assert (sc.R - np.linalg.norm(q, axis=1)).min() < sc.d + 2 * sc.d
        assert _pair_distances(q)[0] <= 0.02 * 1.5 + 1e-12
    for q in fam["obstacle"]:
        assert np.linalg.norm(q[:, None] - sc.obstacles[None], axis=2).min() < 3 * sc.d
    # formation: the formation's shape up to rotation, reflection and scale (distance ratios);
    # swapped: the same multiset of distances (a relabelling of the shape).
    F = sc.formation()
    ref = np.array(_pair_distances(F))
    rotated = 0
    for f in ("formation", "swapped"):
        for q in fam[f]:
            dist = np.array(_pair_distances(q))
            assert dist / dist[-1] == pytest.approx(ref / ref[-1], rel=1e-9)
    for q in fam["formation"]:
        c = q - q.mean(axis=0)
        f0 = F - F.mean(axis=0)
        scale = np.linalg.norm(c) / np.linalg.norm(f0)
        rotated += not np.allclose(c, scale * f0, atol=1e-9)
    assert rotated > 100  # not the formation's own orientation


def test_one_search_serves_check_and_kbound(get_model):
    # check_condition and the k search's checker on the same region and budget search the same
    # samples and families: the same verdict and worst S at the same k.
    from navsym.kbound import EmpiricalKSearch

    m = get_model("triangle")
    region = Region(epsilon=0.02)
    res = check_condition(m, region, k=25.0, continuation=(), agents=False)
    search = EmpiricalKSearch(m, region, k_grid=(25.0,), bisection_steps=0, confirm_factor=1)
    row = search._run(25.0, "grid")
    assert row["holds"] == res.holds and row["worst_S"] == pytest.approx(res.worst_value, rel=1e-9)
    assert np.array_equal(search.checker.probes, ConditionChecker(m, region).probes)
