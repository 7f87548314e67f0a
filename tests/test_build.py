"""The compiled backend: content-hash cache, reuse, rebuild, corruption, failures, concurrency."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import navsym
from navsym import BuildError
from navsym.build import cache_dir, compile_functions


def _small():
    return navsym.Scenario(positions=[[0.0, 0.0], [0.15, 0.0]], edges=[(0, 1, (0.3, 0.0))],
                           obstacles=[[0.0, 0.15]], R=1.0, d=0.2, k=2.0, name="small")


def test_second_build_reused_changed_scenario_rebuilt(tmp_path):
    sc = _small()
    m1 = navsym.build_model(sc, cache=tmp_path)
    m2 = navsym.build_model(sc, cache=tmp_path)
    assert not m1.build_info.reused and m2.build_info.reused
    assert m1.build_info.path == m2.build_info.path
    assert "reused" in m2.build_info.describe()
    # k and K are runtime parameters: another k is the same code
    assert navsym.build_model(sc.replace(k=3.0), cache=tmp_path).build_info.reused
    m3 = navsym.build_model(sc.replace(d=0.25), cache=tmp_path)
    assert not m3.build_info.reused and m3.build_info.key != m1.build_info.key
    q = sc.positions
    assert m3.phi(q) != m1.phi(q)


def test_corrupted_cache_entry_is_detected_and_rebuilt(tmp_path):
    sc = _small()
    m1 = navsym.build_model(sc, cache=tmp_path)
    lib = m1.build_info.path
    good = lib.read_bytes()
    os.unlink(lib)  # a new inode: the library this process has mapped stays intact
    lib.write_bytes(good[: len(good) // 2])
    m2 = navsym.build_model(sc, cache=tmp_path)
    assert not m2.build_info.reused
    meta = json.loads((lib.parent / "meta.json").read_text())
    assert meta["lib_sha256"] == hashlib.sha256(lib.read_bytes()).hexdigest()
    assert len(lib.read_bytes()) > len(good) // 2
    assert navsym.build_model(sc, cache=tmp_path).build_info.reused
    # a missing metadata file also counts as corrupted
    (lib.parent / "meta.json").unlink()
    assert not navsym.build_model(sc, cache=tmp_path).build_info.reused


def test_failed_compile_raises_build_error_with_stderr(tmp_path, monkeypatch):
    monkeypatch.setenv("NAVSYM_CFLAGS", "-O1 -fno-such-flag-navsym")
    with pytest.raises(BuildError) as info:
        navsym.build_model(_small(), cache=tmp_path)
    err = info.value
    assert "no-such-flag-navsym" in err.stderr and "no-such-flag-navsym" in str(err)
    assert err.source and os.path.exists(err.source) and "casadi" in open(err.source).read()
    # nothing half-built is left in the cache
    assert not [p for p in tmp_path.iterdir() if not p.name.startswith(".")]


def test_missing_compiler_raises_build_error(tmp_path, monkeypatch):
    monkeypatch.setenv("NAVSYM_CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(BuildError, match="no-such-cc"):
        navsym.build_model(_small(), cache=tmp_path)


def test_cache_dir_resolution(tmp_path, monkeypatch):
    monkeypatch.setenv("NAVSYM_CACHE_DIR", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    assert cache_dir(tmp_path / "x") == tmp_path / "x"
    monkeypatch.delenv("NAVSYM_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "navsym"


def test_two_processes_building_at_once_both_succeed(tmp_path):
    script = textwrap.dedent(f"""
        import sys, navsym
        sc = navsym.load_scenario("triangle")
        m = navsym.build_model(sc, cache={str(tmp_path)!r})
        print(m.build_info.reused, m.phi(sc.positions))
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(3)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    values = {o[0].split()[1] for o in outs}
    assert len(values) == 1
    entries = [p for p in tmp_path.iterdir() if not p.name.startswith(".")]
    assert len(entries) == 1 and not [p for p in tmp_path.iterdir() if p.name.startswith(".build-")]


def test_compile_functions_generic_and_jac_u_on_request(tmp_path):
    sc = _small()
    m = navsym.build_model(sc, cache=tmp_path, names=navsym.FUNCTION_NAMES)
    assert "jac_u" in m.compiled_names
    mi = navsym.build_model(sc, backend="interpreted")
    q = np.array([[0.01, 0.02], [0.12, 0.03]])
    assert np.allclose(m.jac_u(q), mi.jac_u(q), rtol=1e-12, atol=1e-14)
    funcs, info = compile_functions([mi.symbolic["S"].map(8)], cache=tmp_path, name="batch")
    Q = np.tile(q.reshape(-1, 1), (1, 8))
    assert np.allclose(np.array(funcs[mi.symbolic["S"].map(8).name()](Q, mi.params)).ravel(), mi.S(q))
    assert not info.reused
