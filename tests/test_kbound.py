"""k for a scenario: (23) by hand, the empirical k and its evidence, the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import navsym
from navsym import bounds
from navsym.check import check_condition
from navsym.cli import main
from navsym.kbound import corrected_bound_for, empirical_k, k_bounds
from navsym.region import Region


def small_scenario():
    """N = 2, R = 1.5, one obstacle, d = 0.3, one edge (n_i = 1 for both agents)."""
    return navsym.Scenario(positions=[[0.5, 0.0], [-0.5, 0.2]], edges=[(0, 1, (0.4, 0.0))],
                           obstacles=[[0.0, 0.6]], R=1.5, d=0.3, k=2.0, name="small")


def test_paper_bound_matches_a_hand_computation():
    # (23): k > 1/2 + 2 N^2 R^4 (s+1)^2 {8 (1 + d^4) / (3 sqrt(3) d^7)} / (n_i^2 delta^4)
    # N^2 = 4, R^4 = 5.0625, (s+1)^2 = 4, n_i^2 = 1, delta^4 = 1e-4 (delta = 0.1), so the
    # prefactor is 2 * 4 * 5.0625 * 4 / 1e-4 = 1.62e6, and with d = 0.3:
    # 8 (1 + 0.0081) / (3 sqrt(3) 0.0002187) = 8.0648 / 0.001136398... = 7096.806...
    sc = small_scenario()
    by_hand = 0.5 + 1.62e6 * 7096.80605
    assert bounds.paper_k_bound(sc, 0.1) == pytest.approx(by_hand, rel=1e-9)
    m = navsym.build_model(sc, backend="interpreted")
    res = k_bounds(m, delta=0.1, epsilons=(), k_grid=(2.0, 8.0), samples=64, n_starts=1, bisection_steps=1)
    assert res.paper_bound == pytest.approx(by_hand, rel=1e-9)
    # The k values carry their kinds: (23) is a printed formula, the empirical k evidence.
    kinds = {v.name: v.kind for v in res.values()}
    assert kinds["paper (23) as printed"] == "formula" and kinds["empirical"] == "evidence"


def test_no_violation_gives_the_smallest_grid_k(get_model):
    # Clearance >= d: no proximity term is active, S is a sum of squares at every k.
    sc = navsym.Scenario(positions=[[0.3, 0.1], [-0.3, -0.2]], edges=[(0, 1, (0.3, 0.0))],
                         R=1.0, d=0.2, k=2.0, name="pair")
    emp = empirical_k(get_model(sc), Region(epsilon=0.2), k_grid=(0.5, 2.0, 8.0), samples=256, n_starts=2)
    assert emp.k == 0.5
    assert emp.defeating is None and emp.largest_failing_k is None
    assert emp.trail == []
    assert all(r["holds"] for r in emp.grid)


def test_empirical_k_and_its_defeating_configuration(get_model):
    sc = navsym.load_scenario("triangle")
    m = get_model(sc)
    region = Region(epsilon=0.05, delta=0.05)
    emp = empirical_k(m, region, k_grid=(0.5, 1.0, 4.0, 32.0, 256.0), samples=512, n_starts=3,
                      bisection_steps=3)
    assert emp.largest_failing_k is not None  # triangle has violations at small k (k = 0.5 at least)
    d = emp.defeating
    q = np.array(d["configuration"])
    assert region.contains(sc, q, tol=1e-9)
    assert m.with_k(d["k"]).S(q) == pytest.approx(d["S"], rel=1e-10) and d["S"] < 0
    assert emp.k is not None and emp.k > emp.largest_failing_k
    # The k reported holds on the same evidence: re-checking there finds nothing, and no configuration
    # of the trail (violators at smaller k) violates at it (S recomputed by the model).
    again = check_condition(m, region, k=emp.k, samples=512, n_starts=3, agents=False,
                            continuation=(), extra_starts=[np.array(t["configuration"]) for t in emp.trail])
    assert again.holds
    assert all(m.with_k(emp.k).S(np.array(t["configuration"])) >= -1e-9 * abs(t["worst_S"]) for t in emp.trail)
    # The confirmation ran at the answer with twice the budget.
    assert emp.settings["confirmation"]["k"] == emp.k and emp.settings["confirmation"]["samples"] == 1024
    # The trail lists the failing k in increasing order, each with a configuration in the region.
    ks = [t["k"] for t in emp.trail]
    assert ks == sorted(ks) and emp.largest_failing_k == max(ks)
    assert all(region.contains(sc, np.array(t["configuration"]), tol=1e-9) for t in emp.trail)


def test_persistent_violations_give_no_empirical_k(get_model):
    sc = navsym.load_scenario("diamond")
    emp = empirical_k(get_model(sc), Region(epsilon=0.02), k_grid=(0.5, 0.75), samples=1024, n_starts=2)
    assert emp.k is None
    assert emp.largest_failing_k == 0.75
    assert any("persist" in w for w in emp.warnings)
    assert [t["k"] for t in emp.trail] == [0.5, 0.75]


@pytest.mark.slow
def test_corrected_bound_is_respected_by_the_checker(get_model):
    # With a gradient floor the corrected bound is finite; the empirical k may not exceed it,
    # and at the corrected k the checker finds no violation (the bound is sufficient).
    sc = navsym.load_scenario("triangle")
    m = get_model(sc)
    region = Region(epsilon=0.05, grad_floor=0.2)
    corrected, info = corrected_bound_for(sc, region, delta=0.05)
    assert corrected is not None and math.isfinite(corrected) and info["floor"] == "gradient"
    res = check_condition(m, region, k=corrected, samples=512, n_starts=3)
    assert res.holds
    assert all(not a["P_negative"] for a in res.agents)  # the bound is for every P_i
    # With the corrected k itself (and 2x it) on the grid, the search must hold there: the
    # empirical k can then only come out <= corrected (a failure at k >= corrected would put it above).
    emp = empirical_k(m, region, k_grid=(1.0, 8.0, 64.0, corrected, 2 * corrected), samples=256, n_starts=2,
                      bisection_steps=2)
    rows = {r["k"]: r for r in emp.grid}
    assert rows[corrected]["holds"] and rows[2 * corrected]["holds"]
    assert emp.largest_failing_k is None or emp.largest_failing_k < corrected
    assert emp.k is not None and emp.k <= corrected
    # Without a gradient floor and with an agent of degree 2, nothing can be certified.
    none, why = corrected_bound_for(sc, Region(epsilon=0.05), delta=0.05)
    assert none is None and "agent 1 has degree >= 2" in why["reason"]


def test_kbound_cli_json(capsys, cache_dir, monkeypatch, tmp_path):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    monkeypatch.chdir(tmp_path)  # the aggregate certificate goes to certificates/triangle/ here
    rc = main(["kbound", "triangle", "--json", "--k-grid", "1", "64", "--samples", "128", "--starts", "1",
               "--bisection", "1", "--epsilons"])
    assert rc == 0
    out = capsys.readouterr().out
    data = json.loads(out)  # stdout is one JSON object and nothing else
    for key in ("paper_bound", "corrected_bound", "empirical_k", "region", "ratios", "epsilon_table"):
        assert key in data
    assert data["paper_bound"] == pytest.approx(bounds.paper_k_bound(navsym.load_scenario("triangle"), 0.05))
    assert data["corrected_bound"] is None  # no floor in the default region (and agent 1 has degree 2)
    # The default region is check's (no label floor); (23) is evaluated at delta = d / 4.
    assert data["region"]["delta"] is None and data["delta"] == 0.05
    # the proved aggregate k comes with a certificate file that the re-check accepts
    agg = data["aggregate_certificate"]
    assert agg["k"] == data["aggregate_bound"] and (tmp_path / agg["certificate"]).is_file()
    from navsym.certify import recheck_certificate

    assert recheck_certificate(tmp_path / agg["certificate"]).ok


@pytest.mark.slow
def test_kbound_cli_table(capsys, cache_dir, monkeypatch, tmp_path):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    rc = main(["kbound", "triangle", "--k-grid", "1", "64", "--samples", "128", "--starts", "1",
               "--bisection", "1", "--epsilons", "0.02", "0.05", "--grad-floor", "0.2",
               "--out", str(tmp_path / "kb")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "paper (23) as printed" in text and "corrected" in text and "empirical" in text
    assert "dependence on the clearance epsilon" in text
    for f in ("kbound.json", "kbound_epsilon.png", "kbound_trail.png", "kbound_worst.png"):
        assert (tmp_path / "kb" / f).exists()
    assert "kbound_worst.png" in text
    # The figure files are the clobber-protected ones: a second run refuses.
    assert main(["kbound", "triangle", "--k-grid", "1", "--samples", "64", "--starts", "0", "--bisection", "0",
                 "--epsilons", "none", "--out", str(tmp_path / "kb")]) == 2


@pytest.mark.slow
def test_kbound_worst_figure_draws_agents_obstacles_and_gradients(get_model, tmp_path):
    import matplotlib.image as mpimg

    from navsym.report import kbound_figures

    sc = navsym.load_scenario("diamond")
    m = get_model(sc)
    res = k_bounds(m, Region(epsilon=0.02, delta=0.05), epsilons=(), k_grid=(0.5, 4096.0), samples=128,
                   n_starts=1, bisection_steps=0)
    emp = res.empirical
    assert emp.defeating is not None and emp.at_k is not None and emp.at_k["k"] == emp.k == 4096.0
    assert emp.at_k["S"] == pytest.approx(m.with_k(emp.k).S(np.array(emp.at_k["configuration"])), rel=1e-10)
    files = kbound_figures(m, res, tmp_path)
    assert set(files) == {"epsilon", "trail", "worst"} and files["worst"].name == "kbound_worst.png"
    assert mpimg.imread(files["worst"]).shape[1] > mpimg.imread(files["epsilon"]).shape[1]  # two panels


@pytest.mark.parametrize("kwargs, word", [
    ({"k_grid": (-1.0, 2.0)}, "k_grid"), ({"k_grid": (0.0, 1.0)}, "k_grid"), ({"k_grid": ()}, "k_grid"),
    ({"bisection_steps": -3}, "bisection_steps"), ({"n_starts": -3}, "n_starts"), ({"samples": 0}, "samples"),
    ({"seed": -1}, "seed"), ({"delta": 0.0}, "delta"), ({"epsilons": (0.01, 5.0)}, "epsilon"),
])
def test_out_of_range_arguments_are_parameter_errors(get_model, kwargs, word):
    m = get_model("triangle")
    with pytest.raises(navsym.ParameterError, match=word):
        k_bounds(m, **{"k_grid": (1.0,), "samples": 64, "n_starts": 0, "bisection_steps": 0, "epsilons": (),
                       **kwargs})


@pytest.mark.parametrize("argv", [
    ["--k-grid", "-1", "2"], ["--k-grid", "0", "1"], ["--bisection", "-3"], ["--starts", "-3"],
    ["--samples", "0"], ["--seed", "-1"], ["--epsilons", "5"], ["--epsilons", "0.1", "x"],
])
def test_kbound_cli_bad_arguments_exit_2_with_one_line(argv, capsys, tmp_path):
    assert main(["kbound", "triangle", *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("navsym: error: ")
    assert not (tmp_path / "o").exists()  # nothing written before the arguments are checked


def test_kbound_cli_epsilons_none_skips_the_table(capsys, cache_dir, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", cache_dir)
    assert main(["kbound", "triangle", "--json", "--k-grid", "64", "--samples", "64", "--starts", "0",
                 "--bisection", "0", "--epsilons", "none"]) == 0
    assert json.loads(capsys.readouterr().out)["epsilon_table"] == []
