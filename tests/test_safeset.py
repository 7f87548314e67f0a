"""Certified safe sets (docs/maths.md section 10): exact constants against independent references,
the arb re-check against tampered certificates, start membership at the edge of the level, the
equilibria and closed-loop runs against the certified set."""

from __future__ import annotations

import json
import math
from fractions import Fraction

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

from navsym import load_scenario
from navsym.certify.arb_safeset import exact_constants, phi_inner_box, recheck_safe_set, start_in_safe_set
from navsym.certify.safeset import certify_safe_set, check_starts, graph_constants, load_safe_set_certificate
from navsym.errors import ParameterError
from navsym.scenario import Scenario


def _random_scenario(rng: np.random.Generator, N: int, extra: int) -> Scenario:
    """A connected graph (random tree plus extra edges) on a random shape, offsets p_i - p_j."""
    p = rng.integers(-25, 26, (N, 2)) / 64.0  # dyadic: the offsets are exact and consistent
    while len({tuple(r) for r in p}) < N:
        p = rng.integers(-25, 26, (N, 2)) / 64.0
    edges = []
    for j in range(1, N):
        i = int(rng.integers(0, j))
        edges.append((i, j))
    for _ in range(extra):
        i, j = rng.choice(N, 2, replace=False)
        if (int(i), int(j)) not in edges:  # the reverse of a stored edge is allowed: it counts twice
            edges.append((int(i), int(j)))
    return Scenario(positions=p + 0.01, edges=[(i, j, tuple(p[i] - p[j])) for i, j in edges], R=3.0, d=0.05, k=2.0)


def _gamma(sc: Scenario, q: np.ndarray) -> float:
    return sum(float(np.sum((q[i] - q[j] - np.asarray(c)) ** 2)) for i, j, c in sc.edges)


def test_contact_level_closed_form_matches_brute_force_minimisation():
    rng = np.random.default_rng(7)
    for trial in range(6):
        N = int(rng.integers(3, 6))
        sc = _random_scenario(rng, N, int(rng.integers(0, 3)))
        gc = graph_constants(sc)
        ex = exact_constants(sc)
        Lp = np.linalg.pinv(_laplacian(sc))
        for (i, j), g in gc.g.items():
            assert ex["g"][(i, j)] == g          # the two exact implementations agree
            a = np.zeros(N)
            a[i], a[j] = 1, -1
            assert float(gc.R[(i, j)]) == pytest.approx(a @ Lp @ a, rel=1e-9)   # numpy pseudo-inverse

            # brute force: minimise gamma_d (a sum of squared residuals) over q with q_j := q_i, from
            # random starts (trust-region least squares, no use of the closed form)
            def res(z, i=i, j=j):
                q = z.reshape(N, 2).copy()
                q[j] = q[i]
                return np.concatenate([q[a] - q[b] - np.asarray(c) for a, b, c in sc.edges])

            tol = dict(xtol=1e-15, ftol=1e-15, gtol=1e-15)
            best = min(2 * least_squares(res, rng.normal(size=2 * N), method="trf", **tol).cost for _ in range(2))
            assert best == pytest.approx(float(g), rel=1e-6, abs=1e-12), (trial, i, j)


def _laplacian(sc: Scenario) -> np.ndarray:
    L = np.zeros((sc.n_agents, sc.n_agents))
    for i, j, _ in sc.edges:
        L[i, i] += 1
        L[j, j] += 1
        L[i, j] -= 1
        L[j, i] -= 1
    return L


def test_tube_lemma_bounds_and_is_attained():
    """||y_i - y_j||^2 <= gamma_d R_ij and ||y_i - y_bar||^2 <= gamma_d rho_i on random configurations;
    the extremal configuration of Lemma A attains the first."""
    rng = np.random.default_rng(3)
    sc = _random_scenario(rng, 5, 2)
    gc = graph_constants(sc)
    p = np.array([[float(x) for x in pi] for pi in gc.p])
    for _ in range(200):
        q = p + rng.normal(scale=0.3, size=p.shape)
        G = _gamma(sc, q)
        y = q - p
        for (i, j), R in gc.R.items():
            assert np.sum((y[i] - y[j]) ** 2) <= G * float(R) * (1 + 1e-9)
        for i, rho in enumerate(gc.rho):
            assert np.sum((y[i] - y.mean(0)) ** 2) <= G * float(rho) * (1 + 1e-9)
    Lp = np.linalg.pinv(_laplacian(sc))
    a = np.zeros(5)
    a[0], a[3] = 1, -1
    w = np.array([0.3, -0.2])
    Y = np.outer(Lp @ a, w)
    q = p + Y
    assert np.sum((Y[0] - Y[3]) ** 2) == pytest.approx(_gamma(sc, q) * float(gc.R[(0, 3)]), rel=1e-9)


def test_triangle_constants_by_hand():
    gc = graph_constants(load_scenario("triangle"))
    # path 2 - 1 - 3: R_12 = R_13 = 1, R_23 = 2; |p_2 - p_3| = 0.4 (as the stored floats)
    assert gc.R == {(0, 1): 1, (0, 2): 1, (1, 2): 2}
    d23 = Fraction(0.2) * 2
    assert gc.g[(1, 2)] == d23 ** 2 / 2
    assert gc.rho == (Fraction(2, 9), Fraction(5, 9), Fraction(5, 9))


def test_inconsistent_or_disconnected_is_refused():
    sc = Scenario(positions=[[0, 0], [0.5, 0], [0, 0.5]], edges=[(0, 1, (0.3, 0.0))], R=2.0, d=0.1, k=2.0)
    with pytest.raises(ParameterError, match="not connected"):
        graph_constants(sc)


# ---------------------------------------------------------------------------------------------
# certificates and the re-check
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_cert(tmp_path_factory):
    out = tmp_path_factory.mktemp("ss")
    res = certify_safe_set(load_scenario("triangle"), level=0.009, time_limit=120, out=out)
    assert res.verdict == "certified"
    return res, out / "certificate.npz"


def _tamper(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    h = json.loads(str(arrays["header"][()]))
    for key, fn in changes.items():
        h[key] = fn(h[key])
    arrays["header"] = np.array(json.dumps(h))
    np.savez_compressed(dst, **arrays)
    return dst


def test_recheck_accepts_the_certificate(small_cert):
    res, path = small_cert
    r = recheck_safe_set(path)
    assert r.ok, r.failures
    assert r.leaves == res.leaves
    from navsym.certify.arb import recheck_certificate

    assert recheck_certificate(path).ok  # the generic entry point dispatches on the statement


def test_recheck_rejects_a_raised_level(small_cert, tmp_path):
    _, path = small_cert
    bad = _tamper(path, tmp_path / "a.npz", level=lambda c: c * 1.2)
    assert not recheck_safe_set(bad).ok


def test_recheck_rejects_a_dropped_drift_condition(small_cert, tmp_path):
    """M divided by 10 (and the drift recomputed to match): the header is consistent, the leaves fail."""
    _, path = small_cert
    bad = _tamper(path, tmp_path / "b.npz", M=lambda m: m / 10, drift=lambda d: d / 10)
    # no bisection keeps the failing leaves cheap; the genuine certificate passes without it too
    assert recheck_safe_set(path, max_subdivision=0).ok
    r = recheck_safe_set(bad, max_subdivision=0)
    assert not r.ok
    assert all(f.split(": ", 1)[0].endswith(("(rule 5)", "(rule 6)")) for f in r.failures)


def test_recheck_rejects_a_raised_rate(small_cert, tmp_path):
    _, path = small_cert
    lam = load_safe_set_certificate(path)["laplacian_floor"]
    bad = _tamper(path, tmp_path / "c.npz", alpha=lambda a: 3.9 * lam / math.e ** 2, drift=lambda d: d)
    assert recheck_safe_set(path, max_subdivision=0).ok
    r = recheck_safe_set(bad, max_subdivision=0)
    assert not r.ok


def test_recheck_rejects_a_lowered_contact_level(small_cert, tmp_path):
    _, path = small_cert
    bad = _tamper(path, tmp_path / "d.npz", contact_levels=lambda cl: {**cl, "2,3": cl["2,3"] * 0.9})
    r = recheck_safe_set(bad)
    assert not r.ok and "contact_levels" in r.failures[0]


def test_recheck_rejects_a_shrunk_drift(small_cert, tmp_path):
    _, path = small_cert
    bad = _tamper(path, tmp_path / "e.npz", drift=lambda d: d * 0.5)
    assert not recheck_safe_set(bad).ok


def _on_ray(sc: Scenario, k: float, target: float) -> np.ndarray:
    """The configuration formation + t v (centred at the origin) with phi~ = target, by bisection on t
    (float evaluation; membership is then decided by arb)."""
    gc = graph_constants(sc)
    p = np.array([[float(x) for x in pi] for pi in gc.p])
    p -= p.mean(0)
    v = np.array([[0.0, 0.0], [0.05, -0.03], [-0.04, -0.02]])
    lo, hi = 0.0, 5.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        q = p + mid * v
        if phi_inner_box(sc, q, q, k) < target:
            lo = mid
        else:
            hi = mid
    return p + lo * v, p + hi * v


def test_start_just_outside_the_level_is_not_covered(small_cert):
    res, path = small_cert
    sc = load_scenario("triangle")
    h = load_safe_set_certificate(path)
    inside, _ = _on_ray(sc, 2.0, h["level"] * (1 - 1e-6))
    _, outside = _on_ray(sc, 2.0, h["level"] * (1 + 1e-6))
    a = start_in_safe_set(h, inside)
    b = start_in_safe_set(h, outside)
    assert a["covered"], a
    assert not b["covered"] and "not proved <" in b["reason"], b
    # the scenario's own start: phi there is far above every certifiable level
    assert not check_starts(h, sc.positions)[0]["covered"]


def test_start_box_and_centroid_condition(small_cert):
    _, path = small_cert
    sc = load_scenario("triangle")
    h = load_safe_set_certificate(path)
    q, _ = _on_ray(sc, 2.0, h["level"] * 0.5)
    assert start_in_safe_set(h, q - 1e-4, q + 1e-4)["covered"]
    far = q + np.array([0.6, 0.0])  # the same shape, the centroid near the boundary
    r = start_in_safe_set(h, far)
    assert not r["covered"] and "centroid" in r["reason"]


# ---------------------------------------------------------------------------------------------
# consistency with the rest of navsym
# ---------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_equilibria_lie_above_the_certified_level():
    """Every non-formation equilibrium navsym finds for triangle_k1.2 (a saddle) has phi >= the level
    certified by bisection at k = 1.2 (and lies outside the safe set)."""
    from navsym import build_model
    from navsym.equilibria import find_equilibria

    sc = load_scenario("triangle_k1.2")
    res = certify_safe_set(sc, time_limit=200, steps=4)
    assert res.verdict == "certified" and res.level > 0
    eq = find_equilibria(build_model(sc), starts=30, seed=0, basin_radii=())
    assert eq.equilibria, "the saddle of triangle_k1.2 was expected"
    for e in eq.equilibria:
        assert e.phi >= res.level, (e.phi, res.level)
        assert not check_starts(res.header, e.configuration)[0]["covered"]


@pytest.mark.slow
def test_runs_from_the_safe_set_converge_without_contact(tmp_path):
    """Starts drawn in the certified set (rejection, membership proved in arb): every run of navsym's
    simulator and of an independent scipy integration (DOP853, rtol 1e-10) keeps every pair >= epsilon,
    every agent >= d from the boundary, the centroid within D of its start, phi decreasing, and
    converges."""
    from navsym import build_model
    from navsym.simulate import simulate

    sc = load_scenario("triangle")
    res = certify_safe_set(sc, level=0.0147, time_limit=200, out=tmp_path)
    assert res.verdict == "certified"
    h = res.header
    model = build_model(sc)
    gc = graph_constants(sc)
    p = np.array([[float(x) for x in pi] for pi in gc.p])
    p -= p.mean(0)
    rng = np.random.default_rng(11)
    starts = []
    while len(starts) < 12:
        q = p + rng.normal(scale=0.07, size=p.shape) + rng.uniform(-0.1, 0.1, 2)
        if check_starts(h, q)[0]["covered"]:
            starts.append(q)
    for q0 in starts:
        tr = simulate(model, q0, t_final=60.0, rtol=1e-8, atol=1e-11)
        assert tr.min_pair_distance()[0] >= h["epsilon"]
        assert tr.min_boundary_distance() >= sc.d - 1e-9
        assert tr.converged_time() is not None
        assert np.all(np.diff(tr.phi) <= 1e-12)
        m = tr.positions.mean(1)
        assert np.max(np.linalg.norm(m - m[0], axis=1)) <= h["drift"]
        sol = solve_ivp(lambda t, x: np.asarray(model.u(x.reshape(sc.n_agents, sc.dim))).reshape(-1), (0.0, 60.0),
                        q0.reshape(-1), method="DOP853", rtol=1e-10, atol=1e-12, dense_output=False)
        Q = sol.y.T.reshape(-1, sc.n_agents, sc.dim)
        for i in range(sc.n_agents):
            assert np.all(np.linalg.norm(Q[:, i], axis=1) <= sc.R - sc.d + 1e-9)
            for j in range(i + 1, sc.n_agents):
                assert np.min(np.linalg.norm(Q[:, i] - Q[:, j], axis=1)) >= h["epsilon"]
        assert _gamma(sc, Q[-1]) < 1e-8


# ---------------------------------------------------------------------------------------------
# the CLI
# ---------------------------------------------------------------------------------------------

def test_cli_safe_set_json_keys_and_recheck(tmp_path, capsys):
    from navsym.cli import main

    out = tmp_path / "o"
    code = main(["certify", "triangle", "--safe-set", "--level", "0.009", "--json", "--quiet", "--workers", "1",
                 "--out", str(out)])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("verdict", "statement", "level", "k", "excludes", "certificate"):
        assert key in data
    assert data["verdict"] == "certified" and data["statement"] == "safe_set" and data["level"] == 0.009
    assert set(data["excludes"]) == {"agent-agent", "agent-boundary"}
    assert main(["certify", "--recheck", data["certificate"], "--json", "--workers", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"]


def test_cli_builtin_start_is_not_covered(tmp_path, capsys):
    from navsym.cli import main

    code = main(["certify", "triangle", "--start", "--json", "--quiet", "--workers", "1", "--out", str(tmp_path)])
    assert code == 3
    data = json.loads(capsys.readouterr().out)
    assert data["statement"] == "safe_set" and not data["starts"][0]["covered"]


def test_cli_starts_file_point_and_box(tmp_path, capsys, small_cert):
    from navsym.cli import main

    sc = load_scenario("triangle")
    h = load_safe_set_certificate(small_cert[1])
    q, _ = _on_ray(sc, 2.0, h["level"] * 0.5)
    f = tmp_path / "s.toml"
    f.write_text(f"starts = [{q.tolist()}]\n[[box]]\nlo = {(q - 1e-4).tolist()}\nhi = {(q + 1e-4).tolist()}\n")
    code = main(["certify", "triangle", "--starts-file", str(f), "--level", str(h["level"]), "--json", "--quiet",
                 "--workers", "1", "--out", str(tmp_path / "o")])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and [s["covered"] for s in data["starts"]] == [True, True]
    c = tmp_path / "s.csv"
    c.write_text("x1,y1,x2,y2,x3,y3\n" + ",".join(map(str, q.reshape(-1))) + "\n")
    code = main(["certify", "triangle", "--starts-file", str(c), "--level", str(h["level"]), "--json", "--quiet",
                 "--workers", "1", "--out", str(tmp_path / "o2")])
    assert code == 0 and json.loads(capsys.readouterr().out)["starts"][0]["covered"]


@pytest.mark.parametrize("argv,needle", [
    (["--safe-set", "--level", "0.5"], "--level"),
    (["--starts-file", "nope.toml"], "--starts-file"),
    (["--safe-set", "--level", "0.009", "--alpha", "5"], "--alpha"),
])
def test_cli_bad_input_one_line_exit_two(tmp_path, capsys, argv, needle):
    from navsym.cli import main

    code = main(["certify", "triangle", *argv, "--quiet", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err


def test_cli_bad_starts_csv(tmp_path, capsys):
    from navsym.cli import main

    c = tmp_path / "s.csv"
    c.write_text("0.1,0.2,0.3\n")
    code = main(["certify", "triangle", "--starts-file", str(c), "--quiet", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "row 1" in err and "N*n = 6" in err


def test_montecarlo_inside_the_set_split(tmp_path, capsys, small_cert):
    from navsym.cli import main

    code = main(["montecarlo", "triangle", "--certificate", str(small_cert[1]), "--in-set", "--runs", "6",
                 "--workers", "1", "--json", "--out", str(tmp_path / "mc")])
    assert code == 0
    d = json.loads(capsys.readouterr().out)["safe_set"]
    assert d["inside"]["runs"] == 6 and d["inside"]["converged"] == 6
    assert d["inside"]["contact"] == 0 and d["inside"]["stalled"] == 0 and d["outside"]["runs"] == 0


def test_certificate_for_another_scenario_is_refused(small_cert):
    from navsym.safeset_report import certificate_for

    with pytest.raises(ParameterError, match="--certificate"):
        certificate_for(str(small_cert[1]), load_scenario("triangle_k1.2"))


def test_safe_set_summary_for_the_audit():
    from navsym.certify.safeset import safe_set_summary

    s = safe_set_summary(load_scenario("triangle"), level=0.009)
    assert s["statement"] == "safe_set" and s["verdict"] == "certified" and s["kind"] == "proof"
    assert s["level"] == 0.009 and s["level_max"] > s["level"] and s["start_covered"] is False
    assert s["start_phi"] > s["level_max"]  # the built-in start needs 2 and 3 to pass each other
    assert "agent-agent" in s["excludes"]


@pytest.mark.slow
def test_find_k_for_a_start(tmp_path, capsys):
    """--find-k --starts-file: the smallest k tried whose safe set covers the start; the start is proved
    covered at the reported k (and the certificate there re-checks)."""
    from navsym.cli import main

    sc = load_scenario("triangle")
    q, _ = _on_ray(sc, 2.0, 0.012)
    f = tmp_path / "s.toml"
    f.write_text(f"starts = [{q.tolist()}]\n")
    code = main(["certify", "triangle", "--find-k", "--starts-file", str(f), "--json", "--quiet", "--workers", "1",
                 "--time-limit", "240", "--out", str(tmp_path / "o")])
    data = json.loads(capsys.readouterr().out)
    assert code == 0, data
    b = data["k_bracket"]
    assert b["covered"] == data["k"] and data["starts"][0]["covered"]
    assert b["not_covered"] is None or b["not_covered"] < b["covered"]
    assert recheck_safe_set(data["certificate"]).ok


def test_simulate_and_equilibria_with_a_certificate(tmp_path, capsys, small_cert):
    from navsym.cli import main

    assert main(["simulate", "triangle", "--certificate", str(small_cert[1]), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["safe_set"]
    assert rep["inside"] is False and rep["phi_upper"] > rep["level"]
    sc = load_scenario("triangle")
    q, _ = _on_ray(sc, 2.0, 0.5 * small_cert[0].level)
    f = tmp_path / "inside.toml"
    f.write_text(sc.replace(positions=q).to_toml())
    # the same scenario with another start (a user's TOML): the certificate applies, the start is inside
    assert main(["simulate", str(f), "--certificate", str(small_cert[1]), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["safe_set"]
    assert rep["inside"] is True and rep["kind"] == "proof"
    code = main(["equilibria", "triangle", "--certificate", str(small_cert[1]), "--starts", "10", "--no-basin",
                 "--json", "--out", str(tmp_path / "eq")])
    d = json.loads(capsys.readouterr().out)
    assert code == (1 if d["equilibria"] else 0)  # docs/exit_codes.md: 1 when non-formation equilibria are found
    assert len(d["safe_set"]) == len(d["equilibria"])
    assert all(r["phi_above_level"] or not r["inside"] for r in d["safe_set"])
    assert not any(r["inside"] for r in d["safe_set"])


@pytest.mark.slow
def test_falsify_reports_the_start_against_the_certificate(tmp_path, capsys, small_cert):
    from navsym.cli import main

    main(["falsify", "triangle", "--property", "collision", "--budget", "2", "--no-local", "--no-animation",
          "--certificate", str(small_cert[1]), "--json", "--out", str(tmp_path / "f")])
    d = json.loads(capsys.readouterr().out)
    rep = d["safe_set"]
    assert rep["level"] == 0.009 and rep["inside"] is check_starts(
        load_safe_set_certificate(small_cert[1]), np.asarray(d["start"]))[0]["covered"]
