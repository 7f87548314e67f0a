"""The fast re-check (navsym.certify.fastcheck, C on FLINT's arb) against the python-flint reference
(navsym.certify.arb): leaf by leaf on certificates of every rule, coordinates, statement and k form,
and on corrupted certificates, which both must reject."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from navsym import Region, Scenario, load_scenario
from navsym.certify import arb as A
from navsym.certify import certify
from navsym.certify import fastcheck as F
from navsym.cli import main

if F.available() is not None:  # pragma: no cover - the CI installs libflint-arb-dev (.ci/apt-packages)
    pytest.skip(f"fast re-check unavailable: {F.available()}", allow_module_level=True)

PAIR = Scenario(positions=[[0.3, 0.0], [-0.3, 0.0]], edges=[(0, 1, (0.3, 0.0))], R=1.0, d=0.2, k=2.0, name="pair")
PAIR3 = Scenario(positions=[[0.3, 0, 0], [-0.3, 0, 0]], edges=[(0, 1, (0.3, 0.0, 0.0))], R=1.0, d=0.2, k=2.0,
                 name="pair3")
PAIR_OBS = Scenario(positions=[[0.3, 0.0], [-0.3, 0.0]], edges=[(0, 1, (0.3, 0.0))], R=1.0, d=0.2, k=2.0,
                    obstacles=[[0.0, 0.5]], name="pairo")
CLEAR = Region(epsilon=0.02, boundary_clearance=0.2)     # relative coordinates allowed
ABS = Region(epsilon=0.02)                               # boundary term active: absolute coordinates


def _leaves(path, max_subdivision=A.DEFAULT_MAX_SUBDIVISION):
    loaded = F._load(Path(path), max_subdivision)
    assert not isinstance(loaded[0], str), loaded[0]
    return loaded


def _codes(path, idx=None):
    """(C codes, reference codes) per leaf (1 rejected, 0 verified), on the leaves ``idx`` (default all)."""
    cx, LO, HI, rule, bound, info = _leaves(path)
    idx = np.arange(len(LO)) if idx is None else np.asarray(idx)
    lib = F.library_for(Scenario.from_dict(cx["scenario"]))
    lib.setup(cx)
    fast = lib.check(LO[idx], HI[idx], rule[idx], bound[idx], info[idx])[0]
    ref = np.array([1 if A._check_batch((cx, int(r), LO[r:r + 1], HI[r:r + 1], rule[r:r + 1], bound[r:r + 1],
                                         info[r:r + 1]))["failures"] else 0 for r in idx])
    return fast, ref, rule[idx]


def _agree(path, idx=None, need_rules=()):
    fast, ref, rules = _codes(path, idx)
    assert set(need_rules) <= set(rules.tolist()), (need_rules, np.unique(rules))
    bad = np.flatnonzero(fast != ref)
    assert bad.size == 0, f"leaves {bad[:10]}: fast {fast[bad[:10]]}, reference {ref[bad[:10]]}"
    return fast, rules


def _copy(path, tmp_path, name, **changes):
    # the changed certificate re-sealed with its payload hash (a forger recomputes it): the leaf and header
    # checks must reject it on their own (tests/test_payload_hash.py tests the hash)
    from navsym.certify.statement import seal

    z = dict(np.load(path))
    z.update(changes)
    z["header"] = np.array(json.dumps(seal(json.loads(str(z["header"][()])),
                                           {k: v for k, v in z.items() if k != "header"})))
    out = tmp_path / name
    np.savez_compressed(out, **z)
    return out


def _header(path):
    return json.loads(str(np.load(path)["header"]))


def _both(path):
    r = A.recheck_certificate(path)
    f = F.recheck_certificate(path)
    assert f.engine == "fast"
    return r, f


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    out = {}

    def make(name, sc, region, **kw):
        d = tmp_path_factory.mktemp(name)
        r = certify(sc, region, out=d, time_limit=120, max_boxes=20000, **kw)
        assert r.verdict == "certified", (name, r.verdict)
        out[name] = r.certificate

    make("rel0", PAIR, CLEAR, k=600, formation_rule=False)          # rules 0, 2
    make("rel3", PAIR, CLEAR, k=600)                                # rules 2, 3
    make("obs", PAIR_OBS, ABS, k=600)                               # absolute, obstacle: rules 0, 1, 2, 3
    make("d3", PAIR3, CLEAR, k=600)                                 # 3-D
    make("tall", PAIR3, CLEAR, k_all_above=600)                     # every k >= 600: t = 1/k a coordinate
    return out


def test_relative_rules_0_and_2_agree(certs):
    _agree(certs["rel0"], need_rules=(0, 2))


def test_rule_3_agrees(certs):
    _agree(certs["rel3"], need_rules=(3,))


def test_3d_and_t_coordinate_agree(certs):
    _agree(certs["d3"], need_rules=(2, 3))
    assert _header(certs["tall"])["k_coordinate"] == "t"
    _agree(certs["tall"], need_rules=(2, 3))


def test_absolute_with_obstacle_agrees_on_every_rule(certs):
    """A sample of leaves of each rule (the reference is slow on leaves it cannot prove)."""
    cx, LO, HI, rule, bound, info = _leaves(certs["obs"])
    fast_all = F.leaf_verdicts(certs["obs"])
    rng = np.random.default_rng(0)
    idx = []
    for r in (0, 1, 2, 3):
        for code in (0, 1):
            cand = np.flatnonzero((rule == r) & (fast_all == code))
            idx += rng.choice(cand, min(len(cand), 12 if code == 0 else 2), replace=False).tolist()
    _agree(certs["obs"], sorted(idx), need_rules=(0, 1, 2, 3))
    # rule 1 of each type, true and false claims, on boxes made here: agents 0 and 1 about 0.005
    # apart (type 0), agent 0 about 0.005 from the obstacle (0, 0.5) (type 1), agent 1 at (0.99, 0),
    # beyond R - b = 0.98 (type 2); each also where the claim is false, and malformed infos
    w = 0.003
    boxes = {(0, 0, 1): [0.1, 0.1, 0.105, 0.1], (1, 0, 0): [0.0, 0.495, -0.5, 0.0], (2, 1, 0): [0.0, 0.0, 0.99, 0.0],
             (0, 0, 1, "false"): [0.1, 0.1, 0.2, 0.1], (1, 0, 0, "false"): [0.0, 0.4, -0.5, 0.0],
             (2, 1, 0, "false"): [0.0, 0.0, 0.9, 0.0], (3, 0, 0, "bad type"): [0.1, 0.1, 0.105, 0.1],
             (0, 0, 0, "same agent"): [0.1, 0.1, 0.105, 0.1], (1, 0, 1, "no such obstacle"): [0.0, 0.495, -0.5, 0.0]}
    lib = F.library_for(PAIR_OBS)
    lib.setup(cx)
    for key, c in boxes.items():
        lo, hi = np.array([c]) - w, np.array([c]) + w
        inf = np.array([key[:3]])
        fast = int(lib.check(lo, hi, np.array([1]), np.array([np.nan]), inf)[0][0])
        ref = int(bool(A._check_batch((cx, 0, lo, hi, np.array([1]), np.array([np.nan]), inf))["failures"]))
        assert fast == ref == (len(key) == 4), key


def test_statement_p_and_k_interval_agree(tmp_path):
    import sys
    sys.path.insert(0, str(Path(__file__).parent))
    from test_certify_arb import REGION, bisect_certificate, write_certificate

    h, a = bisect_certificate(PAIR, REGION, k=60.0, k_hi=80.0)
    assert h["k"] == {"lo": 60.0, "hi": 80.0}
    fast, _ = _agree(write_certificate(tmp_path / "s.npz", h, a), need_rules=(0, 1, 2))
    assert not fast.any()
    # the same leaves claimed for statement P: rule 2 is refused, rule 0 is decided on min_i P_i
    fast, rules = _agree(write_certificate(tmp_path / "p.npz", dict(h, statement="P"), a))
    assert fast[rules == 2].all() and not fast[rules == 1].any()


def test_good_certificates_accepted_by_both(certs):
    for name in ("rel0", "rel3", "d3", "tall"):
        r, f = _both(certs[name])
        assert r.ok and f.ok, (name, r.failures, f.failures)
        assert (f.leaves, f.rule_counts, f.subdivided, f.evaluations) == (r.leaves, r.rule_counts, r.subdivided,
                                                                          r.evaluations)


def test_corruptions_rejected_by_both(certs, tmp_path):
    path = certs["rel0"]
    z = np.load(path)
    h = _header(path)
    rule, bound, split = z["rule"], z["bound"].copy(), z["split"].copy()
    r0 = int(np.flatnonzero(rule == 0)[0])
    raised = bound.copy()
    raised[r0] = bound[r0] * 1e6
    cases = {
        "raised bound": _copy(path, tmp_path, "b.npz", bound=raised),
        "lowered k": _copy(path, tmp_path, "k.npz", header=np.array(json.dumps(dict(h, k={"lo": 2.0, "hi": 2.0})))),
        "wrong rule code": _copy(path, tmp_path, "r.npz", rule=np.where(np.arange(len(rule)) == r0, 1, rule).astype(
            np.int8)),
        "unknown rule code": _copy(path, tmp_path, "u.npz", rule=np.where(np.arange(len(rule)) == r0, 9, rule).astype(
            np.int8)),
    }
    node = int(np.flatnonzero(split >= 0)[0])
    moved = split.copy()
    moved[node] = (split[node] + 1) % len(h["domain"]["lo"])
    cases["moved split"] = _copy(path, tmp_path, "s.npz", split=moved)
    h3 = _header(certs["rel3"])
    cases["raised laplacian_floor"] = _copy(certs["rel3"], tmp_path, "l.npz", header=np.array(json.dumps(
        dict(h3, laplacian_floor=2.5))))
    cases["lowered k (rule 3)"] = _copy(certs["rel3"], tmp_path, "k3.npz", header=np.array(json.dumps(
        dict(h3, k={"lo": 2.0, "hi": 2.0}))))
    for what, p in cases.items():
        r, f = _both(p)
        assert not r.ok and not f.ok, what
        assert f.n_failures == r.n_failures, (what, f.failures, r.failures)
        if what == "unknown rule code":
            assert f.deferred == 1
        if r.leaves and what not in ("raised laplacian_floor", "unknown rule code"):
            _agree(p)


@pytest.mark.slow
def test_two_processes_agree_with_serial(certs):
    from navsym.executor import get_executor

    serial = F.recheck_certificate(certs["obs"])
    with get_executor(2) as ex:
        f = F.recheck_certificate(certs["obs"], executor=ex, chunk_size=64)
    assert f.workers == 2
    assert (f.ok, f.n_failures, f.subdivided, f.evaluations) == (serial.ok, serial.n_failures, serial.subdivided,
                                                                 serial.evaluations)


def test_cli_engines(certs, capsys):
    assert main(["certify", "--recheck", str(certs["rel3"]), "--json", "--workers", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["engine"] == "fast"
    assert main(["certify", "--recheck", str(certs["rel3"]), "--json", "--workers", "1",
                 "--recheck-engine", "arb"]) == 0
    assert json.loads(capsys.readouterr().out)["engine"] == "arb"
    bad = certs["rel3"].replace("certificate.npz", "nothing.npz")
    assert main(["certify", "--recheck", bad, "--workers", "1"]) == 2


def test_fallback_when_arb_missing(certs, monkeypatch, capsys):
    monkeypatch.setattr(F, "available", lambda: "FLINT's arb is not installed for C (test)")
    f = F.recheck_certificate(certs["rel3"])
    assert f.ok and f.engine == "arb"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "using the python-flint re-check" in err


def test_generated_source_is_the_template_with_the_scenario():
    src = F.generate_c(PAIR_OBS)
    assert "#define NA 2" in src and "#define NO 1" in src and 0.5.hex() in src


def test_prepass_changes_no_verdict(certs):
    """The double-interval pre-pass only accepts: on and off give the same leaf codes and counts."""
    for name in ("rel0", "rel3", "d3", "tall"):
        cx, LO, HI, rule, bound, info = _leaves(certs[name])
        lib = F.library_for(Scenario.from_dict(cx["scenario"]))
        lib.setup(cx)
        on, st_on = lib.check(LO, HI, rule, bound, info)
        lib.prepass(False)
        try:
            off, st_off = lib.check(LO, HI, rule, bound, info)
        finally:
            lib.prepass(True)
        assert (on == off).all() and st_on[:2].tolist() == st_off[:2].tolist(), name
        assert st_off[2] == 0 and (st_on[2] > 0 or name == "tall"), (name, st_on)


def _context(sc, coordinates, statement, k, b, t_coordinate=False):
    D = (sc.n_agents - (coordinates == "relative")) * sc.dim
    return {"hash": sc.content_hash(), "coordinates": coordinates, "statement": statement,
            "t_coordinate": t_coordinate, "epsilon": 0.02, "boundary_clearance": b, "k_lo": k,
            "k_hi": math.inf if t_coordinate else k, "max_subdivision": 10, "laplacian_floor": None,
            "offsets_consistent": True, "scale": [1.0] * (D + t_coordinate), "D": D}


@pytest.mark.parametrize("case", range(4))
def test_prepass_encloses_arb_point_values(case):
    """Soundness of the pre-pass: on random boxes (near contact, near the boundary, obstacles, 3-D,
    t = 1/k) its enclosure of S / min P_i over box ∩ region contains the arb value at sampled points
    of the box that are in the region."""
    rng = np.random.default_rng(100 + case)
    sc = [PAIR_OBS, PAIR3, load_scenario("triangle"), load_scenario("diamond")][case]
    coords = "relative" if case == 1 else "absolute"
    b = 0.2 if coords == "relative" else 0.02
    statement = "P" if case == 3 else "S"
    tcoord = case == 2
    cx = _context(sc, coords, statement, 30.0, b, tcoord)
    lib = F.library_for(sc)
    lib.setup(cx)
    N, n = sc.n_agents, sc.dim
    checked = 0
    for _ in range(40):
        q = sc.positions + rng.normal(0, 0.15, sc.positions.shape)
        if rng.random() < 0.5:   # two agents near each other (proximity terms active)
            a, c = rng.choice(N, 2, replace=False)
            q[c] = q[a] + rng.normal(0, 0.08, n)
        x = (q[1:] - q[0]).reshape(-1) if coords == "relative" else q.reshape(-1)
        w = rng.choice([1e-4, 1e-3, 1e-2])
        lo, hi = x - w, x + w
        if tcoord:
            lo, hi = np.append(lo, 1 / 40), np.append(hi, 1 / 30)
        code, elo, ehi = lib.enclose_double(lo, hi)
        if code in (2, 3):
            continue
        for _ in range(4):
            y = rng.uniform(lo, hi)
            Q = np.vstack([np.zeros(n), y[:(N - 1) * n].reshape(N - 1, n)]) if coords == "relative" else \
                y[:N * n].reshape(N, n)
            if A.verify_witness(sc, {"epsilon": 0.02, "boundary_clearance": b}, Q, 30.0).in_region is False:
                continue
            k = 1 / y[-1] if tcoord else 30.0
            v = A.enclose(sc, "absolute", Q.reshape(-1), Q.reshape(-1), k, k, statement=statement)
            vlo = v[0] if statement == "S" else v[:, 0].min()
            vhi = v[1] if statement == "S" else v[:, 1].min()
            assert elo <= vlo and vhi <= ehi, (case, lo, hi, (elo, ehi), (vlo, vhi))
            checked += 1
    assert checked >= 20


def test_subdivided_leaves_agree(tmp_path):
    """Leaves too wide for a direct enclosure make both engines bisect: the rule-0 leaves of a
    plain-bisection certificate, each enlarged 6 times about its centre (claimed bound 1e-9):
    the same verdicts, the same numbers of subdivided leaves and of evaluations."""
    import sys
    sys.path.insert(0, str(Path(__file__).parent))
    from test_certify_arb import REGION, bisect_certificate, write_certificate

    h, a = bisect_certificate(PAIR, REGION, k=60.0)
    cx, LO, HI, rule, bound, info = _leaves(write_certificate(tmp_path / "c.npz", h, a))
    sel = np.flatnonzero(rule == 0)[::2]
    mid, half = 0.5 * (LO[sel] + HI[sel]), 3.0 * (HI[sel] - LO[sel])
    lo, hi = mid - half, mid + half
    r0, b0, i0 = np.zeros(len(sel), dtype=np.int64), np.full(len(sel), 1e-9), np.zeros((len(sel), 3), dtype=np.int64)
    lib = F.library_for(PAIR)
    lib.setup(cx)
    fast, st = lib.check(lo, hi, r0, b0, i0)
    ref = A._check_batch((cx, 0, lo, hi, r0, b0, i0))
    assert ref["subdivided"] > 5
    assert (int(st[0]), int(st[1])) == (ref["subdivided"], ref["evaluations"])
    failed = {int(line.split()[1]) for line in ref["failures"]}
    assert {int(x) for x in np.flatnonzero(fast)} == failed


def test_prepass_exp_and_log_enclose_arb():
    """The pre-pass's own exp and log (basic operations only) contain arb's values, over the whole
    double range they accept, including subnormal and boundary arguments."""
    from flint import arb, ctx

    lib = F.library_for(PAIR)
    lib.setup(_context(PAIR, "relative", "S", 30.0, 0.2))
    rng = np.random.default_rng(7)
    xs = np.concatenate([rng.uniform(-745, 705, 1500), rng.uniform(-1, 1, 1500), rng.normal(0, 1e-8, 200),
                         [0.0, -700.0, 700.0, 1e-310, -1e-310, 5e-324, 0.6931471805599453]])
    ys = np.concatenate([10.0 ** rng.uniform(-300, 300, 1500), rng.uniform(0.5, 2, 1500),
                         [1.0, 1 + 2**-52, 1 - 2**-53, 5e-324, 2.2250738585072014e-308, 1.7e308]])
    with ctx.workprec(200):     # arb's own balls far narrower than the enclosures tested
        for x in xs:
            elo, ehi, _, _, failed = lib.explog(float(x))
            assert failed == (x > 700)
            if not failed:
                assert arb(elo) <= arb(float(x)).exp() <= arb(ehi), x
                assert ehi - elo <= 1e-11 * ehi + 1e-300, x
        for y in ys:
            _, _, llo, lhi, _ = lib.explog(float(y))
            assert arb(llo) <= arb(float(y)).log() <= arb(lhi), y
            assert lhi - llo <= 1e-11, y


def test_rejections_are_confirmed_by_the_reference(certs, tmp_path, monkeypatch):
    """A leaf the C rejects is re-decided by the reference (here a valid leaf flipped to 'rejected':
    accepted and counted as disputed); beyond MAX_CONFIRM rejections the C's verdict stands."""
    real = F._check_chunk

    def flip_first(task):
        out = real(task)
        if out["start"] == 0:
            out["result"] = out["result"].copy()
            out["result"][0] = 1
        return out

    monkeypatch.setattr(F, "_check_chunk", flip_first)
    f = F.recheck_certificate(certs["rel3"])
    assert f.ok and f.disputed == 1
    monkeypatch.setattr(F, "_check_chunk", real)
    z = np.load(certs["rel0"])
    raised = np.where(z["rule"] == 0, z["bound"] * 1e6, z["bound"])
    bad = _copy(certs["rel0"], tmp_path, "b.npz", bound=raised)
    n0 = int((z["rule"] == 0).sum())
    monkeypatch.setattr(F, "MAX_CONFIRM", 1)
    f = F.recheck_certificate(bad)
    assert not f.ok and f.n_failures == n0 and f.disputed == 0
    assert any("not re-worded by the reference" in line for line in f.failures)
