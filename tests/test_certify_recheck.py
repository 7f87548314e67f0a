"""End to end: certificates written by navsym.certify.certify are accepted by the independent arb
re-check (navsym.certify.arb), corrupted copies are rejected, the CLI exits accordingly, and a
refuted witness of certify is confirmed by arb.verify_witness."""

from __future__ import annotations

import json

import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify import certify
from navsym.cli import main

arb = pytest.importorskip("navsym.certify.arb")

PAIR = {
    "name": "pair", "dim": 2, "R": 1.0, "d": 0.2, "k": 600.0, "K": 1.0, "obstacles": [], "notes": "",
    "agents": [{"name": "1", "position": [0.0, 0.0]}, {"name": "2", "position": [0.5, 0.0]}],
    "edges": [{"from": "1", "to": "2", "offset": [0.3, 0.0]}],
}
REGION = Region(epsilon=0.02, boundary_clearance=0.2)


@pytest.fixture(scope="module")
def pair_cert(tmp_path_factory):
    out = tmp_path_factory.mktemp("pair")
    # rule 0 leaves only (rule 3 would close most of them): the tests below corrupt rule 0 bounds
    r = certify(navsym.Scenario.from_dict(PAIR), REGION, k=600, time_limit=120, out=out, formation_rule=False)
    assert r.verdict == "certified" and r.rule_counts["formation"] == 0
    return r.certificate


@pytest.fixture(scope="module")
def pair_cert_rule3(tmp_path_factory):
    out = tmp_path_factory.mktemp("pair3")
    r = certify(navsym.Scenario.from_dict(PAIR), REGION, k=600, time_limit=120, out=out)
    assert r.verdict == "certified" and r.rule_counts["formation"] > 0
    return r.certificate


def test_rule3_certificate_is_accepted_and_its_corruptions_rejected(pair_cert_rule3, tmp_path):
    good = arb.recheck_certificate(pair_cert_rule3)
    assert good.ok, good.failures
    assert good.rule_counts.get(3, 0) > 0
    z = np.load(pair_cert_rule3)
    h = json.loads(str(z["header"]))
    # one edge: L^2 = 2 L, so lambda = 2 is the largest floor; a larger one is refused
    for lam, what in ((2.5, "not positive semidefinite"), (None, "needs the header field 'laplacian_floor'")):
        bad_h = dict(h, laplacian_floor=lam)
        bad = arb.recheck_certificate(_copy(pair_cert_rule3, tmp_path, "lam.npz", header=np.array(json.dumps(bad_h))))
        assert not bad.ok and any(what in f for f in bad.failures), bad.failures
    # the same leaves claimed for a much smaller k (where S < 0 somewhere): rule 3 fails on some leaf
    low_k = dict(h, k={"lo": 2.0, "hi": 2.0})
    bad = arb.recheck_certificate(_copy(pair_cert_rule3, tmp_path, "lowk.npz", header=np.array(json.dumps(low_k))))
    assert not bad.ok and any("rule 3" in f for f in bad.failures), bad.failures


def _copy(path, tmp_path, name, **changes):
    # the changed certificate re-sealed with its payload hash (a forger recomputes it): the leaf and header
    # checks must reject it on their own (tests/test_payload_hash.py tests the hash)
    from navsym.certify.statement import seal

    z = dict(np.load(path))
    z.update(changes)
    z["header"] = np.array(json.dumps(seal(json.loads(str(z["header"][()])),
                                           {k: v for k, v in z.items() if k != "header"})))
    p = tmp_path / name
    np.savez_compressed(p, **z)
    return p


def _raised(path, tmp_path):
    z = np.load(path)
    rule, bound = z["rule"], z["bound"].copy()
    i = int(np.flatnonzero(rule == 0)[len(np.flatnonzero(rule == 0)) // 2])
    bound[i] = bound[i] * 1e6 + 1e6  # far above any value of S on the box
    return _copy(path, tmp_path, "raised.npz", bound=bound)


def _leaf_removed(path, tmp_path):
    z = np.load(path)
    split = z["split"]
    last = int(np.flatnonzero(split == -1)[-1])
    return _copy(path, tmp_path, "removed.npz", split=np.delete(split, last), rule=z["rule"][:-1],
                 bound=z["bound"][:-1], info=z["info"][:-1])


def test_certificate_of_certify_is_accepted_and_corruptions_rejected(pair_cert, tmp_path):
    good = arb.recheck_certificate(pair_cert)
    assert good.ok, good.failures
    h = json.loads(str(np.load(pair_cert)["header"]))
    assert good.leaves == int(np.count_nonzero(np.load(pair_cert)["split"] == -1)) and h["coordinates"] == "relative"
    bad = arb.recheck_certificate(_raised(pair_cert, tmp_path))
    assert not bad.ok and any("claimed bound" in f for f in bad.failures)
    cut = arb.recheck_certificate(_leaf_removed(pair_cert, tmp_path))
    assert not cut.ok


def test_cli_recheck_exit_codes(pair_cert, tmp_path, capsys):
    assert main(["certify", "--recheck", str(pair_cert), "--workers", "1"]) == 0
    capsys.readouterr()
    assert main(["certify", "--recheck", str(_raised(pair_cert, tmp_path)), "--workers", "1", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["ok"] is False and data["failures"]
    assert main(["certify", "--recheck", str(_leaf_removed(pair_cert, tmp_path)), "--workers", "1"]) == 1


@pytest.mark.slow
def test_triangle_complete_large_k_certificate_is_accepted(tmp_path):
    tc = navsym.load_scenario("triangle_complete")
    r = certify(tc, REGION, k=10000, time_limit=120, out=tmp_path / "o")
    assert r.verdict == "certified"
    # straddling leaves (closed on box ∩ region by the clamp) are present and accepted
    assert arb.recheck_certificate(r.certificate).ok
    assert not arb.recheck_certificate(_raised(r.certificate, tmp_path)).ok


def test_refuted_witness_is_confirmed_by_arb():
    sc = navsym.load_scenario("triangle")
    r = certify(sc, REGION, k=2, time_limit=60)
    assert r.verdict == "refuted"
    w = r.witness
    chk = arb.verify_witness(sc, REGION.to_dict(), np.asarray(w["configuration"]), w["k"])
    assert chk.ok and chk.in_region and chk.S_upper < 0
    # the engine records the same check: both evaluators agree
    assert w["arb"]["ok"] is True and w["arb"]["S_upper"] < 0


def test_straddling_leaf_bound_raised_is_rejected(pair_cert, tmp_path):
    """A rule-0 leaf cut by the clearance circle |x| = epsilon (closed on box ∩ region only):
    its true bound is accepted, a raised one is not."""
    z = np.load(pair_cert)
    h = json.loads(str(z["header"]))
    LO, HI = arb._replay(z["split"], np.asarray(h["domain"]["lo"]), np.asarray(h["domain"]["hi"]))
    near = np.maximum(np.maximum(LO, -HI), 0.0)  # the smallest |x_m| on each box
    far = np.maximum(np.abs(LO), np.abs(HI))
    straddle = (np.linalg.norm(near, axis=1) < 0.02) & (np.linalg.norm(far, axis=1) > 0.02) & (z["rule"] == 0)
    assert straddle.any()  # the clamp closes such leaves
    i = int(np.flatnonzero(straddle)[0])
    bound = z["bound"].copy()
    bound[i] = bound[i] * 1e6 + 1e6
    bad = arb.recheck_certificate(_copy(pair_cert, tmp_path, "straddle.npz", bound=bound))
    assert not bad.ok and bad.n_failures == 1 and f"leaf {i} " in bad.failures[0]
