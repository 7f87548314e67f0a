"""The aggregate-bound certificate (navsym.certify.aggcert): written for the proved k of
bounds.aggregate_k_bound, accepted by recheck_certificate (navsym certify --recheck); a lowered k,
a raised lambda, a lowered gamma_max or a broken chain is rejected."""

from __future__ import annotations

import json

import numpy as np
import pytest

from navsym import Region, load_scenario
from navsym.bounds import aggregate_k_bound
from navsym.certify import recheck_certificate
from navsym.certify.aggcert import write_aggregate_certificate


@pytest.fixture(scope="module", params=["triangle", "diamond"])
def cert(request, tmp_path_factory):
    sc = load_scenario(request.param)
    region = Region(epsilon=0.02)
    p = tmp_path_factory.mktemp("agg") / "aggregate_certificate.npz"
    info = write_aggregate_certificate(sc, region, p)
    with np.load(p, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return sc, region, info, arrays, p


def test_the_aggregate_certificate_states_kbounds_k_and_rechecks(cert):
    sc, region, info, arrays, p = cert
    assert info["certificate"] == str(p)
    assert info["k"] == aggregate_k_bound(sc, region).k
    h = json.loads(str(arrays["header"][()]))
    assert h["k"] == {"lo": info["k"], "hi": None} and h["kind"] == "aggregate"
    res = recheck_certificate(p)
    assert res.ok, res.failures


def _rewrite(arrays, tmp_path, name, header=None, links=None):
    a = dict(arrays)
    if header is not None:
        a["header"] = np.array(json.dumps(header))
    if links is not None:
        a["links"] = links
    q = tmp_path / name
    np.savez_compressed(q, **a)
    return recheck_certificate(q)


def test_perturbed_aggregate_certificates_are_rejected(cert, tmp_path):
    sc, region, info, arrays, p = cert
    h = json.loads(str(arrays["header"][()]))
    links = arrays["links"].copy()
    # a lowered k (the chain lowered with it): the first link's inequality fails
    low = 0.9 * h["k"]["lo"]
    L = links.copy()
    L[0, 0] = low
    res = _rewrite(arrays, tmp_path, "k.npz", header=dict(h, k={"lo": low, "hi": None}), links=L)
    assert not res.ok and any("not below k_lo" in f for f in res.failures), res.failures
    # a lowered k alone: the chain no longer starts there
    res = _rewrite(arrays, tmp_path, "k2.npz", header=dict(h, k={"lo": low, "hi": None}))
    assert not res.ok and any("starts at" in f for f in res.failures)
    # a raised lambda: not a floor of the Laplacian's nonzero spectrum
    res = _rewrite(arrays, tmp_path, "lam.npz", header=dict(h, laplacian_floor=1.5 * h["laplacian_floor"]))
    assert not res.ok and any("laplacian_floor" in f for f in res.failures)
    # a lowered gamma_max
    res = _rewrite(arrays, tmp_path, "g.npz", header=dict(h, gamma_max=0.5 * h["gamma_max"]))
    assert not res.ok and any("gamma_max" in f for f in res.failures)
    # a lowered H on one link
    L = links.copy()
    L[-1, 2] *= 0.5
    res = _rewrite(arrays, tmp_path, "h.npz", links=L)
    assert not res.ok and any("H_k" in f for f in res.failures)
    # a gap in the chain
    assert len(links) > 2
    L = np.delete(links, 1, axis=0)
    res = _rewrite(arrays, tmp_path, "gap.npz", links=L)
    assert not res.ok and any("the next starts at" in f for f in res.failures)
