"""Rule 4 (interior, docs/certificate.md): boxes where every agent is >= d from the wall and from every
obstacle are closed by an embedded relative certificate of the obstacle-free problem.

Soundness: dense sampling and a bounded optimiser never find S < 0 (off the formation set) in a
rule-4 leaf; the arb re-check accepts every rule-4 leaf and the embedded certificate, and rejects a
certificate whose interior part is perturbed (k range, boundary clearance, missing arrays) or in
which a leaf near the wall is relabelled rule 4."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import minimize

import navsym
from navsym import Region
from navsym.certify import certify, recheck_certificate
from navsym.certify.arb import _replay
from navsym.model import symbolic_functions

# two agents, one edge, one obstacle: absolute coordinates (4-D), boundary term active
PAIR_OBS = {
    "name": "pair_obs", "dim": 2, "R": 1.0, "d": 0.2, "k": 600.0, "K": 1.0, "obstacles": [[0.5, 0.5]],
    "notes": "", "agents": [{"name": "1", "position": [0.0, 0.0]}, {"name": "2", "position": [0.5, 0.0]}],
    "edges": [{"from": "1", "to": "2", "offset": [0.3, 0.0]}],
}
REGION = Region(epsilon=0.02)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    sc = navsym.Scenario.from_dict(PAIR_OBS)
    out = tmp_path_factory.mktemp("interior")
    r = certify(sc, REGION, k=600, time_limit=300, out=out)
    assert r.verdict == "certified", r.summary()
    with np.load(r.certificate, allow_pickle=False) as z:
        arrays = {key: z[key] for key in z.files}
    return sc, r, arrays


def _leaves(arrays):
    h = json.loads(str(arrays["header"][()]))
    return _replay(arrays["split"], np.asarray(h["domain"]["lo"]), np.asarray(h["domain"]["hi"]))


def test_rule4_closes_interior_boxes_and_embeds_a_relative_certificate(run):
    sc, r, arrays = run
    assert r.coordinates == "absolute"
    assert r.rule_counts["interior"] > 0 and r.interior["verdict"] == "certified"
    sub = json.loads(str(arrays["interior_header"][()]))
    assert sub["coordinates"] == "relative" and sub["region"]["boundary_clearance"] == sc.d
    assert sub["scenario"]["obstacles"] == []


def _in_region(q, sc, eps):
    return (np.linalg.norm(q, axis=-1).max(-1) <= sc.R - eps) & \
        (np.linalg.norm(q[..., 0, :] - q[..., 1, :], axis=-1) >= eps) & \
        (np.linalg.norm(q - np.asarray(sc.obstacles[0]), axis=-1).min(-1) >= eps)


def test_rule4_leaves_sampled_and_optimised_never_negative(run):
    sc, r, arrays = run
    LO, HI = _leaves(arrays)
    idx = np.flatnonzero(arrays["rule"] == 4)
    f = symbolic_functions(sc)["S"]
    g = symbolic_functions(sc)["gamma_d"]
    rng = np.random.default_rng(1)
    worst = np.inf
    for b in idx:
        X = LO[b] + rng.random((400, 4)) * (HI[b] - LO[b])
        q = X.reshape(-1, 2, 2)
        X = X[_in_region(q, sc, REGION.epsilon)]
        if not len(X):
            continue
        kk = np.tile([[600.0], [sc.K]], (1, len(X)))
        S = np.asarray(f.map(len(X))(X.T, kk)).ravel()
        gam = np.asarray(g.map(len(X))(X.T, kk)).ravel()
        assert np.all((S > 0) | (gam < 1e-12)), (b, S.min())
        worst = min(worst, float(S[gam > 1e-6].min()) if (gam > 1e-6).any() else worst)
    assert np.isfinite(worst)
    # an optimiser pushing S down inside the largest rule-4 leaves (bounded to the box)
    vol = np.prod(HI[idx] - LO[idx], axis=1)
    for b in idx[np.argsort(-vol)[:6]]:
        def obj(x):
            return float(f(x, [600.0, sc.K]))
        for _ in range(3):
            x0 = LO[b] + rng.random(4) * (HI[b] - LO[b])
            res = minimize(obj, x0, bounds=list(zip(LO[b], HI[b])), method="L-BFGS-B")
            q = res.x.reshape(1, 2, 2)
            if _in_region(q, sc, REGION.epsilon)[0] and float(g(res.x, [600.0, sc.K])) > 1e-9:
                assert res.fun > 0, (b, res.fun, res.x)


@pytest.mark.slow
def test_recheck_accepts_rule4_leaves_and_rejects_perturbations(run, tmp_path):
    sc, r, arrays = run
    full = recheck_certificate(r.certificate)
    assert full.ok and full.rule_counts[4] == r.rule_counts["interior"], full.failures[:3]
    idx4 = np.flatnonzero(arrays["rule"] == 4)
    # perturbations of the whole file: each must be rejected for its own reason

    def rewrite(name, **changes):
        a = dict(arrays)
        a.update(changes)
        p = tmp_path / name
        np.savez_compressed(p, **a)
        return recheck_certificate(p)

    sub = json.loads(str(arrays["interior_header"][()]))
    # 1. the interior certificate's k range no longer contains k = 600
    bad = dict(sub, k={"lo": 700.0, "hi": 700.0})
    res = rewrite("k.npz", interior_header=np.array(json.dumps(bad)))
    assert not res.ok and "interior" in res.failures[0]
    # 2. its boundary clearance moved below d
    bad = dict(sub, region=dict(sub["region"], boundary_clearance=0.1))
    res = rewrite("b.npz", interior_header=np.array(json.dumps(bad)))
    assert not res.ok and "interior" in res.failures[0]
    # 3. no embedded certificate: every rule-4 leaf fails
    a = {k: v for k, v in arrays.items() if not k.startswith("interior_")}
    p = tmp_path / "none.npz"
    np.savez_compressed(p, **a)
    res = recheck_certificate(p)
    assert not res.ok and sum("(rule 4)" in m for m in res.failures) >= min(len(idx4), 5)
    # 4. a leaf where an agent may be near the wall relabelled rule 4
    LO, HI = _leaves(arrays)
    near = [i for i in np.flatnonzero(arrays["rule"] == 0)
            if np.abs(np.concatenate([LO[i], HI[i]])).max() > sc.R - sc.d]
    rule = arrays["rule"].copy()
    rule[near[0]] = 4
    res = rewrite("relabel.npz", rule=rule)
    assert not res.ok and any(f"leaf {near[0]} (rule 4)" in m for m in res.failures)
