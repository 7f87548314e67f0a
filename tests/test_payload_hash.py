"""Files navsym reads back carry a payload hash (issue 23): a certificate or a resume checkpoint changed
after it was written is refused, even where every leaf of the change would still pass."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify import certify, fastcheck, recheck_certificate
from navsym.certify.resume import STATE_FILE, Checkpoint
from navsym.errors import ParameterError

PAIR = {
    "name": "pair", "dim": 2, "R": 1.0, "d": 0.2, "k": 600.0, "K": 1.0, "obstacles": [], "notes": "",
    "agents": [{"name": "1", "position": [0.0, 0.0]}, {"name": "2", "position": [0.5, 0.0]}],
    "edges": [{"from": "1", "to": "2", "offset": [0.3, 0.0]}],
}
REGION = Region(epsilon=0.02, boundary_clearance=0.2)


@pytest.fixture(scope="module")
def cert(tmp_path_factory):
    out = tmp_path_factory.mktemp("cert")
    r = certify(navsym.Scenario.from_dict(PAIR), REGION, k=600, time_limit=300, out=out)
    assert r.verdict == "certified"
    with np.load(r.certificate) as z:
        return r.certificate, {k: z[k] for k in z.files}


def _save(path, arrays):
    np.savez_compressed(path, **arrays)
    return path


@pytest.mark.parametrize("engine", ["arb", "fast"])
def test_a_sealed_certificate_rechecks(cert, engine):
    path, arrays = cert
    assert "payload_sha256" in json.loads(str(arrays["header"][()]))
    r = (recheck_certificate if engine == "arb" else fastcheck.recheck_certificate)(path)
    assert r.ok, r.failures


@pytest.mark.parametrize("engine", ["arb", "fast"])
def test_an_edit_that_every_leaf_survives_is_caught_by_the_payload(cert, engine, tmp_path):
    # an informational header field changed: every leaf still passes, only the hash sees the change
    path, arrays = cert
    h = json.loads(str(arrays["header"][()]))
    h["seconds"] = float(h["seconds"]) + 1.0
    a = dict(arrays, header=np.array(json.dumps(h)))
    r = (recheck_certificate if engine == "arb" else fastcheck.recheck_certificate)(_save(tmp_path / "c.npz", a))
    assert not r.ok
    assert any("payload" in f for f in r.failures) and r.failures[-1].startswith("payload")


def test_an_unsealed_certificate_is_not_accepted(cert, tmp_path):
    path, arrays = cert
    h = json.loads(str(arrays["header"][()]))
    del h["payload_sha256"]
    a = dict(arrays, header=np.array(json.dumps(h)))
    r = recheck_certificate(_save(tmp_path / "c.npz", a))
    assert not r.ok and any("unsealed" in f for f in r.failures)


def _checkpoint(tmp_path):
    # a real checkpoint: a run stopped by its box budget leaves its state
    state = tmp_path / "state"
    r = certify(navsym.Scenario.from_dict(PAIR), REGION, k=600, time_limit=300, max_boxes=10, resume=state)
    assert r.verdict == "undecided" and (state / STATE_FILE).exists()
    return state


def _problem_of(state):
    with np.load(state / STATE_FILE) as z:
        return json.loads(str(z["meta"][()]))["problem"]


def test_an_edited_checkpoint_is_refused(tmp_path):
    state = _checkpoint(tmp_path)
    f = state / STATE_FILE
    with np.load(f) as z:
        a = {k: z[k] for k in z.files}
    a["stack_lo"] = a["stack_lo"].copy()
    a["stack_lo"][0, 0] += 1e-6  # a box moved: the resumed tree would not cover the domain
    np.savez(f, **a)
    with pytest.raises(ParameterError, match="payload_sha256"):
        Checkpoint(state, _problem_of(state)).load()


def test_a_checkpoint_with_a_foreign_member_or_not_a_file_is_refused(tmp_path):
    state = _checkpoint(tmp_path)
    f = state / STATE_FILE
    with np.load(f) as z:
        a = {k: z[k] for k in z.files}
    a["extra"] = np.zeros(3)
    np.savez(f, **a)
    with pytest.raises(ParameterError, match="member"):  # one more member than the format has
        Checkpoint(state, _problem_of(state)).load()
    problem = _problem_of(state)
    f.unlink()
    os.mkfifo(f)  # a FIFO is refused without being opened (a blocking read would hang)
    with pytest.raises(ParameterError, match="not a regular file"):
        Checkpoint(state, problem).load()


def test_a_checkpoint_resumes_after_the_checks(tmp_path):
    state = _checkpoint(tmp_path)
    r = certify(navsym.Scenario.from_dict(PAIR), REGION, k=600, time_limit=300, resume=state)
    assert r.verdict == "certified"
