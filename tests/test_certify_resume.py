"""certify(resume=DIR) / navsym certify --resume DIR: an interrupted run, resumed, reaches the same
verdict and a certificate that the independent arb re-check accepts; after an interruption at a
round boundary (Ctrl-C) the certificate is the very same tree as the uninterrupted run's."""

from __future__ import annotations

import json

import numpy as np
import pytest

import navsym
from navsym import Region
from navsym.certify import certify, recheck_certificate
from navsym.certify.resume import STATE_FILE
from navsym.cli import main
from navsym.errors import ParameterError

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
def reference(pair, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    r = certify(pair, REGION, k=600, time_limit=300, out=out)
    assert r.verdict == "certified", r.summary()
    with np.load(r.certificate) as z:
        return r, {k: z[k] for k in ("split", "rule", "bound", "info")}


class _StopAfter:
    """A progress callback that raises KeyboardInterrupt (as Ctrl-C would) at its n-th call."""

    def __init__(self, n: int):
        self.n, self.calls = n, 0

    def __call__(self, *args, final=False):
        if final:
            return
        self.calls += 1
        if self.calls == self.n:
            raise KeyboardInterrupt


def test_interrupted_run_resumes_to_the_same_certificate(pair, reference, tmp_path):
    ref, arrays = reference
    state = tmp_path / "state"
    r1 = certify(pair, REGION, k=600, time_limit=300, resume=state, progress=_StopAfter(3),
                 checkpoint_every=1e9)
    assert r1.verdict == "undecided" and r1.interrupted
    assert 0 < r1.boxes < ref.boxes  # stopped in the middle of the search
    assert (state / STATE_FILE).is_file()
    r2 = certify(pair, REGION, k=600, time_limit=300, resume=state, out=tmp_path / "cert")
    assert r2.verdict == "certified", r2.summary()
    assert r2.boxes == ref.boxes and r2.leaves == ref.leaves
    with np.load(r2.certificate) as z:
        for key, want in arrays.items():
            np.testing.assert_array_equal(z[key], want, err_msg=key)
    assert not (state / STATE_FILE).exists() and json.loads((state / "finished.json").read_text())["verdict"] == \
        "certified"
    chk = recheck_certificate(r2.certificate)
    assert chk.ok, chk.failures[:3]


def test_budget_stop_resumes_to_the_same_verdict_and_a_valid_certificate(pair, reference, tmp_path):
    ref, _ = reference
    state = tmp_path / "state"
    r1 = certify(pair, REGION, k=600, max_boxes=ref.boxes // 3, resume=state)
    assert r1.verdict == "undecided" and 0 < r1.undecided_fraction < 1
    r2 = certify(pair, REGION, k=600, max_boxes=ref.boxes // 3, resume=state)
    assert r2.verdict == "undecided" and r2.undecided_fraction < r1.undecided_fraction
    r3 = certify(pair, REGION, k=600, time_limit=300, resume=state, out=tmp_path / "cert")
    assert r3.verdict == "certified", r3.summary()
    chk = recheck_certificate(r3.certificate)
    assert chk.ok and chk.leaves == r3.leaves


def test_checkpoint_of_another_problem_is_refused(pair, tmp_path):
    state = tmp_path / "state"
    certify(pair, REGION, k=600, max_boxes=10, resume=state)
    with pytest.raises(ParameterError, match="another problem"):
        certify(pair, REGION, k=700, max_boxes=50, resume=state)


def test_cli_resume_flag(tmp_path, capsys):
    sc = tmp_path / "pair.toml"
    sc.write_text(navsym.Scenario.from_dict(PAIR).to_toml())
    state = tmp_path / "state"
    code = main(["certify", str(sc), "--k", "600", "--epsilon", "0.02", "--boundary-clearance", "0.2",
                 "--max-boxes", "10", "--resume", str(state), "--out", str(tmp_path / "o1"), "--json", "--quiet",
                 "--workers", "1"])
    assert code == 3
    assert (state / STATE_FILE).is_file()
    capsys.readouterr()
    code = main(["certify", str(sc), "--k", "600", "--epsilon", "0.02", "--boundary-clearance", "0.2",
                 "--resume", str(state), "--out", str(tmp_path / "o2"), "--json", "--quiet", "--workers", "1"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["verdict"] == "certified"
