"""Fault suite (issue 23), the cheap part: what navsym writes, what it reads back, how it stops.

Each reproducer of the issue is a test here or in tests/test_faults_slow.py (signals at random
points, races of real processes, full disks for the long commands).  Nothing here touches a real
device: device nodes, FIFOs and sockets are made in tmp_path (mknod as root; skipped otherwise).
"""

from __future__ import annotations

import fcntl
import json
import os
import shlex
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import navsym
from navsym import interrupt
from navsym.certify import arb as arb_mod
from navsym.certify import statement as st_mod
from navsym.cli import main
from navsym.errors import ParameterError
from navsym.fsout import OutputExistsError, output_dir, output_file

ROOT = Path(__file__).resolve().parent.parent
PAIR_TOML = """name = "pair"
dim = 2
R = 1.0
d = 0.2
k = 600.0
K = 1.0
obstacles = []
notes = ""

[[agents]]
name = "1"
position = [0.0, 0.0]

[[agents]]
name = "2"
position = [0.5, 0.0]

[[edges]]
from = "1"
to = "2"
offset = [0.3, 0.0]
"""
PAIR_CERTIFY = ["--boundary-clearance", "0.2", "--workers", "1", "--quiet", "--time-limit", "60"]


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _run(argv, **kw):
    """The CLI in a fresh process (signals, races and mounts need one)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "navsym", *argv], capture_output=True, text=True,
                          env=env, **kw)


def _special_files(tmp_path: Path) -> dict[str, Path]:
    """A FIFO, a socket, a character device (mknod 1:3, the numbers of /dev/null, as root) and a
    symbolic link to a directory outside the tree, all inside tmp_path."""
    out = {}
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    out["FIFO"] = fifo
    sock_path = tmp_path / "sock"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(sock_path))
    s.close()
    out["socket"] = sock_path
    dev = tmp_path / "devnull"
    try:
        os.mknod(dev, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        out["character device"] = dev
    except (PermissionError, OSError):
        pass
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    link = tmp_path / "link"
    link.symlink_to(elsewhere)
    out["symbolic link"] = link
    return out


def _kind(p: Path) -> int:
    return stat.S_IFMT(os.lstat(p).st_mode)


# --- 1. never destroy what is not ours -----------------------------------------------------------------
@pytest.mark.parametrize("force", [False, True])
def test_scenario_new_and_audit_refuse_devices_fifos_sockets_and_links(tmp_path, capsys, force):
    specials = _special_files(tmp_path)
    if os.geteuid() == 0:
        assert "character device" in specials  # as root the device case is always exercised
    for what, p in specials.items():
        before = _kind(p)
        for argv in (["scenario", "new", "ring", "--n", "5", "--out", str(p)], ["audit", "--out", str(p)]):
            assert main([*argv] + (["--force"] if force else [])) == 2, (what, argv)
            line = _one_line(capsys.readouterr().err)
            assert "refused" in line or "exists" in line, line
            assert _kind(p) == before, f"{what} was replaced"
    assert sorted(os.listdir(tmp_path / "elsewhere")) == []


def test_scenario_new_force_replaces_only_a_scenario_it_wrote(tmp_path, capsys):
    mine = tmp_path / "r.toml"
    assert main(["scenario", "new", "ring", "--n", "5", "--out", str(mine)]) == 0
    assert main(["scenario", "new", "ring", "--n", "6", "--out", str(mine), "--force"]) == 0
    assert navsym.load_scenario(mine).n_agents == 6
    theirs = tmp_path / "notes.toml"
    theirs.write_text("# my notes\n")
    capsys.readouterr()
    assert main(["scenario", "new", "ring", "--n", "5", "--out", str(theirs), "--force"]) == 2
    assert "not a file this command wrote" in _one_line(capsys.readouterr().err)
    assert theirs.read_text() == "# my notes\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.toml", "r.toml"]  # no staging file left


@pytest.mark.parametrize("force", [False, True])
def test_output_dir_refuses_what_is_not_navsym_output(tmp_path, force):
    specials = _special_files(tmp_path)
    for what, p in specials.items():
        before = _kind(p)
        with pytest.raises(OutputExistsError, match="refused|symbolic link"):
            with output_dir(p, ["a.txt"], force=force):
                pass
        assert _kind(p) == before, what
    d = tmp_path / "d"
    d.mkdir()
    os.mkfifo(d / "a.txt")  # an expected name, but not a regular file
    with pytest.raises(OutputExistsError, match="FIFO"):
        with output_dir(d, ["a.txt"], force=force):
            pass
    assert stat.S_ISFIFO(os.lstat(d / "a.txt").st_mode)
    e = tmp_path / "e"
    e.mkdir()
    (e / "a.txt").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(OutputExistsError, match="symbolic link"):
        with output_dir(e, ["a.txt"], force=force):
            pass


def test_certify_out_refuses_a_directory_with_foreign_files(tmp_path, capsys):
    sc = tmp_path / "pair.toml"
    sc.write_text(PAIR_TOML)
    out = tmp_path / "c"
    out.mkdir()
    (out / "thesis.tex").write_text("mine")
    assert main(["certify", str(sc), "--out", str(out), "--force", *PAIR_CERTIFY]) == 2
    assert "not this command's output" in _one_line(capsys.readouterr().err)
    assert sorted(os.listdir(out)) == ["thesis.tex"]


# --- 4. one atomic writer: concurrent writers ------------------------------------------------------------
WRITERS = {
    # command: (argv without --out, a file of its expected set)
    "certify": (["certify", "PAIR", *PAIR_CERTIFY], "certify.json"),
    "codegen": (["codegen", "triangle"], "navctrl.h"),
    "simulate": (["simulate", "triangle"], "summary.txt"),
    "verify": (["verify", "--quick"], "verify.json"),
    "check": (["check", "triangle"], "check.json"),
    "kbound": (["kbound", "triangle"], "kbound.json"),
    "falsify": (["falsify", "triangle", "--property", "collision"], "falsify.json"),
    "montecarlo": (["montecarlo", "triangle", "--runs", "2"], "montecarlo.json"),
    "equilibria": (["equilibria", "triangle"], "equilibria.json"),
}


@pytest.mark.parametrize("command", sorted(WRITERS))
def test_a_second_writer_of_an_existing_output_exits_2_at_once(command, tmp_path, capsys):
    """The first writer holds the lock (as navsym does while writing); the second one, --force or
    not, exits 2 before any work and the first one's files are untouched."""
    sc = tmp_path / "pair.toml"
    sc.write_text(PAIR_TOML)
    argv, name = WRITERS[command]
    argv = [str(sc) if a == "PAIR" else a for a in argv]
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_text("first writer")
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main([*argv, "--out", str(out), "--force"]) == 2
        assert "being written by another navsym run" in _one_line(capsys.readouterr().err)
    finally:
        os.close(fd)
    assert {p.name: p.read_text() for p in out.iterdir()} == {name: "first writer"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "pair.toml"]


@pytest.mark.parametrize("argv, own", [
    (["scenario", "new", "ring", "--n", "5"], 'name = "x"\ndim = 2\n'),
    (["audit"], "# Audit of the paper's claims\n"),
])
def test_a_second_writer_of_a_file_exits_2_at_once(argv, own, tmp_path, capsys):
    target = tmp_path / "f"
    target.write_text(own)
    fd = os.open(target, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main([*argv, "--out", str(target), "--force"]) == 2
        assert "being written by another navsym run" in _one_line(capsys.readouterr().err)
    finally:
        os.close(fd)
    assert target.read_text() == own and sorted(os.listdir(tmp_path)) == ["f"]


def test_two_scenario_new_processes_exactly_one_wins(tmp_path):
    out = tmp_path / "r.toml"
    argv = ["scenario", "new", "ring", "--n", "2000", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-m", "navsym", *argv, "--seed", str(s)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for s in (1, 2)]
    res = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    codes = sorted(c for c, _ in res)
    assert codes == [0, 2], res
    _one_line(next(e for c, e in res if c == 2))
    assert navsym.load_scenario(out).n_agents == 2000
    assert sorted(os.listdir(tmp_path)) == ["r.toml"]


# --- 4. full and read-only disks (a small tmpfs in a private mount namespace) ---------------------------------
def _have_private_mounts() -> str:
    try:
        r = subprocess.run(["unshare", "-m", "sh", "-c", "d=$(mktemp -d) && mount -t tmpfs -o size=64k tmpfs $d"
                            " && umount $d && rmdir $d"], capture_output=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unshare not usable: {exc}"
    return "" if r.returncode == 0 else f"no private mount namespace here: {r.stderr.decode().strip()[:100]}"


def run_on_small_disk(tmp_path: Path, argv: list[str], mode: str) -> tuple[int, str, list[str]]:
    """Run the CLI with --out on a tmpfs that is full (``mode`` "full") or read-only ("ro");
    returns (exit code, stderr, the entries left on that file system)."""
    why = _have_private_mounts()
    if why:
        pytest.skip(why)
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    cmd = " ".join(shlex.quote(a) for a in [sys.executable, "-m", "navsym", *argv])
    fill = "dd if=/dev/zero of=$M/fill bs=4k 2>/dev/null; " if mode == "full" else ""
    ro = "mount -o remount,ro $M; " if mode == "ro" else ""
    script = (f"M={shlex.quote(str(mnt))}; mount -t tmpfs -o size=256k tmpfs $M && mkdir $M/keep && {fill}{ro}"
              f"{cmd}; echo \"rc=$?\" >&2; ls -A $M | tr '\\n' ' ' >&2; umount $M")
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    lines = r.stderr.strip().splitlines()
    rc = int(next(ln for ln in lines if ln.startswith("rc="))[3:])
    left = lines[-1].split() if not lines[-1].startswith("rc=") else []
    err = "\n".join(ln for ln in lines if not ln.startswith("rc=") and ln is not lines[-1])
    return rc, err, left


@pytest.mark.parametrize("mode", ["full", "ro"])
def test_scenario_new_on_a_full_or_read_only_disk_leaves_nothing(tmp_path, mode):
    rc, err, left = run_on_small_disk(tmp_path, ["scenario", "new", "ring", "--n", "3000", "--out",
                                                 str(tmp_path / "mnt" / "r.toml")], mode)
    assert rc in (1, 2) and err.count("\n") == 0 and "Traceback" not in err, err
    assert sorted(left) == (["fill", "keep"] if mode == "full" else ["keep"])


# --- 2./3. certificates read back: statement and untrusted files ------------------------------------------------
@pytest.fixture(scope="module")
def pair_certificate(tmp_path_factory):
    d = tmp_path_factory.mktemp("pair")
    sc = d / "pair.toml"
    sc.write_text(PAIR_TOML)
    assert main(["certify", str(sc), "--out", str(d / "c"), *PAIR_CERTIFY]) == 0
    return d / "c" / "certificate.npz", sc


def _members(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _write(path: Path, arrays: dict) -> Path:
    np.savez_compressed(path, **arrays)
    return path


def _with_header(cert: Path, tmp: Path, name: str, **changes) -> Path:
    a = _members(cert)
    h = json.loads(str(a["header"]))
    for key, v in changes.items():
        if "." in key:
            top, sub = key.split(".")
            h[top] = dict(h[top], **{sub: v})
        else:
            h[key] = v
    a["header"] = np.array(json.dumps(h))
    return _write(tmp / name, a)


def test_recheck_states_what_it_verified(pair_certificate, capsys):
    cert, sc = pair_certificate
    assert main(["certify", "--recheck", str(cert), "--workers", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    s = data["statement"]
    want = navsym.load_scenario(sc)
    assert data["ok"] is True
    assert s["scenario"] == {"name": "pair", "hash": want.content_hash(), "n_agents": 2, "dim": 2}
    assert s["kind"] == "S" and s["k"] == {"lo": 600.0, "hi": 600.0} and s["coordinates"] == "relative"
    assert s["region"]["epsilon"] == 0.02 and s["boundary_clearance"] == 0.2
    # the interior point is a configuration strictly inside the region (checked here in floats, with margin)
    q = np.array(s["interior_point"])
    assert np.all(np.linalg.norm(q, axis=1) < 0.8 - 1e-9) and np.linalg.norm(q[0] - q[1]) > 0.02 + 1e-9
    assert main(["certify", "--recheck", str(cert), "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "verified: S(q) > 0" in out and "k = 600.0" in out and want.content_hash() in out


def test_recheck_expectations(pair_certificate, capsys):
    cert, sc = pair_certificate
    base = ["certify", "--recheck", str(cert), "--workers", "1"]
    assert main([*base, "--expect-k", "600", "--expect-scenario", str(sc)]) == 0
    capsys.readouterr()
    assert main([*base, "--expect-k", "32"]) == 1
    assert "does not cover" in capsys.readouterr().out
    assert main([*base, "--expect-scenario", "triangle"]) == 1
    assert "not this one" in capsys.readouterr().out


@pytest.mark.parametrize("changes, words", [
    # the reproducer: k claimed at 1 (refuted there) on an empty region
    ({"k": {"lo": 1.0, "hi": 1.0}, "region.epsilon": 2.0}, "leaves no room"),
    ({"region.epsilon": 1e300}, "leaves no room"),
    # measure zero: two agents 0.8 apart in a disc of radius R - b = 0.4 only on antipodal boundary points
    ({"region.epsilon": 0.8, "region.boundary_clearance": 0.6}, "empty or of measure zero"),
    ({"region.boundary_clearance": 1.0}, "empty region"),
    ({"k": {"lo": 0.0, "hi": 1.0}}, "k.lo"),
    ({"region.delta": 0.1}, "not supported"),
])
def test_vacuous_or_refused_statements_are_rejected(pair_certificate, tmp_path, capsys, changes, words):
    cert, _ = pair_certificate
    bad = _with_header(cert, tmp_path, "bad.npz", **changes)
    assert main(["certify", "--recheck", str(bad), "--workers", "1", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["ok"] is False and any(words in f for f in data["failures"]), data["failures"]
    r = arb_mod.recheck_certificate(bad)
    assert not r.ok and r.statement is None


def test_a_header_of_200_agents_is_refused_before_any_work(pair_certificate, tmp_path):
    cert, _ = pair_certificate
    a = _members(cert)
    h = json.loads(str(a["header"]))
    h["scenario"]["agents"] = [{"name": str(i), "position": [0.0, 0.0]} for i in range(200)]
    with pytest.raises(st_mod.StatementError, match="200 agents; navsym certify accepts at most"):
        st_mod.validate_statement(h)


def _bitflip(cert: Path, tmp: Path, where: float) -> Path:
    b = bytearray(cert.read_bytes())
    i = int(where * (len(b) - 1))
    b[i] ^= 0x5A
    p = tmp / f"flip{where}.npz"
    p.write_bytes(bytes(b))
    return p


@pytest.mark.parametrize("damage", ["truncated", "flip0.1", "flip0.5", "flip0.9", "empty", "npy", "fifo"])
def test_damaged_certificate_files_are_one_line_exit_2(pair_certificate, tmp_path, capsys, damage):
    cert, _ = pair_certificate
    if damage == "truncated":
        p = tmp_path / "t.npz"
        p.write_bytes(cert.read_bytes()[: cert.stat().st_size // 2])
    elif damage.startswith("flip"):
        p = _bitflip(cert, tmp_path, float(damage[4:]))
    elif damage == "empty":
        p = tmp_path / "e.npz"
        p.write_bytes(b"")
    elif damage == "npy":
        p = tmp_path / "a.npy"
        np.save(p, np.arange(3))
    else:
        p = tmp_path / "f.npz"
        os.mkfifo(p)  # must not block
    code = main(["certify", "--recheck", str(p), "--workers", "1"])
    out, err = capsys.readouterr()
    # a bit flip inside a compressed member is a CRC/zlib error (exit 2); one in unused bytes of the
    # zip may leave a readable file, which the re-check then judges (exit 0 or 1, never a traceback)
    assert code in ((2,) if not damage.startswith("flip") else (0, 1, 2))
    if code == 2:
        assert "navsym: error: --recheck" in _one_line(err)
    assert "Traceback" not in err + out


@pytest.mark.parametrize("field", ["k.lo", "gamma_min", "region.epsilon", "laplacian_floor", "boxes"])
def test_huge_integers_and_nested_json_in_the_header_are_refused(pair_certificate, tmp_path, field):
    cert, _ = pair_certificate
    a = _members(cert)
    text = str(a["header"])
    h = json.loads(text)
    top, _, sub = field.partition(".")
    marker = "__HUGE__"
    if sub:
        h[top][sub] = marker
    else:
        h[top] = marker
    a["header"] = np.array(json.dumps(h).replace(f'"{marker}"', "9" * 400))
    p = _write(tmp_path / "huge.npz", a)
    r = arb_mod.recheck_certificate(p)
    assert not r.ok and any("integer of 400 digits" in f for f in r.failures), r.failures
    a["header"] = np.array('{"format": ' + "[" * 100000 + "]" * 100000 + "}")
    r = arb_mod.recheck_certificate(_write(tmp_path / "deep.npz", a))
    assert not r.ok and any("nested deeper" in f for f in r.failures)


def test_unused_members_are_not_decompressed_and_huge_trees_refused(pair_certificate, tmp_path, monkeypatch):
    cert, _ = pair_certificate
    a = _members(cert)
    a["junk"] = np.zeros(1 << 22)  # 32 MB of zeros, ~32 KB compressed
    p = _write(tmp_path / "junk.npz", a)
    opened = []
    real_open = zipfile.ZipFile.open

    def spy(self, name, *args, **kw):
        opened.append(getattr(name, "filename", name))
        return real_open(self, name, *args, **kw)

    monkeypatch.setattr(zipfile.ZipFile, "open", spy)
    r = arb_mod.recheck_certificate(p)
    assert r.ok and "junk.npy" not in opened
    monkeypatch.setattr(zipfile.ZipFile, "open", real_open)
    big = dict(_members(cert), split=np.full(st_mod.LIMITS["nodes"] + 1, -1, np.int16))
    with pytest.raises(ParameterError, match="tree nodes need .* GiB to re-check; at most"):
        arb_mod.recheck_certificate(_write(tmp_path / "big.npz", big))
    many = dict(_members(cert), **{f"m{i}": np.zeros(1) for i in range(20)})
    with pytest.raises(ParameterError, match="members, at most"):
        arb_mod.recheck_certificate(_write(tmp_path / "many.npz", many))


def test_object_arrays_are_refused_without_unpickling(pair_certificate, tmp_path):
    cert, _ = pair_certificate
    a = _members(cert)
    p = tmp_path / "obj.npz"
    a["rule"] = np.array([object()] * 3, dtype=object)
    with zipfile.ZipFile(p, "w") as zf:
        for k, v in a.items():
            with zf.open(f"{k}.npy", "w") as f:
                np.lib.format.write_array(f, v, allow_pickle=True)
    with pytest.raises(ParameterError, match="cannot read it as a navsym certificate"):
        st_mod.read_certificate(p)


# --- 3. model cache entries ------------------------------------------------------------------------------
def _toy_functions(tag: str):
    import casadi as ca

    x = ca.SX.sym("x")
    return [ca.Function(f"navsym_toy_{tag}", [x], [x * x + (1 if tag == "a" else 2)])]


def test_cache_entries_swapped_corrupted_or_special_are_rebuilt_with_one_warning(tmp_path, caplog):
    from navsym import build

    cache = tmp_path / "cache"
    fa, info_a = build.compile_functions(_toy_functions("a"), cache=cache)
    fb, info_b = build.compile_functions(_toy_functions("b"), cache=cache)
    ea, eb = info_a.path.parent, info_b.path.parent
    # the reproducer: two entries swapped (each is sound, but under the other's key)
    tmp = cache / "swap"
    os.rename(ea, tmp)
    os.rename(eb, ea)
    os.rename(tmp, eb)

    def value(tag):
        f, info = build.compile_functions(_toy_functions(tag), cache=cache)
        return float(f[f"navsym_toy_{tag}"](3.0)), info

    with caplog.at_level("WARNING", logger="navsym.build"):
        va, info = value("a")
    assert va == 10.0 and not info.reused  # 3^2 + 1, rebuilt
    assert sum("does not match its key or hash" in r.message for r in caplog.records) == 1
    # a library that is a link to /dev/zero, a FIFO, garbage with a forged hash: never used, no hang
    # (the forged one in a fresh process: this one has the sound library loaded under that path)
    for damage in ("devzero", "fifo", "forged"):
        lib = build.compile_functions(_toy_functions("b"), cache=cache)[1].path
        lib.unlink()
        if damage == "devzero":
            lib.symlink_to("/dev/zero")
        elif damage == "fifo":
            os.mkfifo(lib)
        else:
            lib.write_bytes(b"\x7fELF garbage")
            meta = json.loads((lib.parent / "meta.json").read_text())
            meta["lib_sha256"] = build._sha256_file(lib)
            (lib.parent / "meta.json").write_text(json.dumps(meta))
        if damage == "forged":
            script = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); from tests.test_faults import _toy_functions;"
                      f"from navsym import build; f, info = build.compile_functions(_toy_functions('b'), "
                      f"cache={str(cache)!r}); print(float(f['navsym_toy_b'](3.0)), info.reused)")
            r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                               env=dict(os.environ, PYTHONPATH=str(ROOT)))
            assert r.stdout.split() == ["11.0", "False"], r.stderr
            assert r.stderr.count("does not load; rebuilding") == 1, r.stderr
            continue
        caplog.clear()
        with caplog.at_level("WARNING", logger="navsym.build"):
            vb, info = value("b")
        assert vb == 11.0 and not info.reused, damage
        assert sum("rebuilding" in r.message for r in caplog.records) == 1, damage


def test_trajectory_files_are_read_as_untrusted(tmp_path):
    from navsym.errors import NavsymError
    from navsym.trajectory import Trajectory

    fifo = tmp_path / "t.npz"
    os.mkfifo(fifo)
    with pytest.raises(NavsymError, match="not a regular file"):
        Trajectory.load(fifo)
    bad = tmp_path / "b.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(NavsymError, match="not a navsym trajectory file"):
        Trajectory.load(bad)


# --- 5. interruption and process hygiene ---------------------------------------------------------------------
def test_an_interrupt_a_solver_swallowed_is_raised_again_and_no_result_is_written(tmp_path):
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupt.reset()
    interrupt.install()
    try:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.5)  # the handler runs here
        except KeyboardInterrupt:
            pass  # what CasADi does inside IPOPT: swallowed
        assert interrupt.pending() == signal.SIGTERM and interrupt.exit_code() == 143
        with pytest.raises(interrupt.Terminated):
            interrupt.check()
        with pytest.raises(KeyboardInterrupt):
            with output_dir(tmp_path / "o", ["a"]) as s:
                (s.path / "a").write_text("result")
        with pytest.raises(KeyboardInterrupt):
            with output_file(tmp_path / "f") as t:
                t.write_text("result")
        assert os.listdir(tmp_path) == []  # nothing written, no staging left
        # the first signal restored the default: a second one would end the process at once
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    finally:
        interrupt.reset()
        for s, h in old.items():
            signal.signal(s, h)


def test_simulate_stops_on_sigterm_with_exit_143_and_leaves_nothing(tmp_path):
    out = tmp_path / "sim"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "navsym", "simulate", "triangle", "--t-final", "1e5",
                          "--max-steps", "10000000", "--out", str(out)], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    deadline = time.time() + 120
    while time.time() < deadline and not any(n.startswith(".sim.navsym-") for n in os.listdir(tmp_path)):
        time.sleep(0.2)  # wait until it is writing (its staging folder exists)
    time.sleep(1.0)
    p.send_signal(signal.SIGTERM)
    t0 = time.time()
    code = p.wait(timeout=60)
    stopped_after = time.time() - t0
    err = p.stderr.read()
    assert code == 143, err
    assert "interrupted (SIGTERM)" in _one_line(err)
    assert os.listdir(tmp_path) == []  # no result, no staging folder
    assert stopped_after < 10  # "within about a second", generously on a loaded machine


def test_pool_workers_exit_when_the_parent_is_killed(tmp_path):
    script = (
        "import os, sys, time\n"
        "from navsym.executor import ProcessExecutor\n"
        "ex = ProcessExecutor(2)\n"
        "fs = [ex._pool.submit(time.sleep, 600) for _ in range(2)]\n"
        "time.sleep(2)\n"
        "print(' '.join(str(p) for p in ex._pool._processes), flush=True)\n"
        "time.sleep(600)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    pids = [int(x) for x in p.stdout.readline().split()]
    assert len(pids) == 2
    p.kill()
    p.wait(timeout=30)
    deadline = time.time() + 20
    alive = pids
    while alive and time.time() < deadline:
        time.sleep(0.2)
        alive = [q for q in pids if _alive(q)]
    assert not alive, f"workers {alive} outlived their parent"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_workers_are_capped_by_the_cores_with_a_note(capsys):
    from navsym.executor import default_workers, get_executor

    cores = default_workers()
    if cores >= 256:
        pytest.skip("256 cores or more: no count above the cores is accepted at all")
    ex = get_executor(workers=cores + 1)
    try:
        assert ex.workers == cores or (cores == 1 and ex.kind == "serial")
    finally:
        ex.close()
    assert "capped at" in capsys.readouterr().err


def _server(behaviour: str) -> tuple[socket.socket, str]:
    """A loopback server that accepts and then stays silent (tarpit) or sends garbage (HTTP)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    conns = []

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            conns.append(c)
            if behaviour == "garbage":
                c.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")

    threading.Thread(target=serve, daemon=True).start()
    return srv, f"tcp://127.0.0.1:{srv.getsockname()[1]}"


@pytest.mark.parametrize("case, words", [
    ("tarpit", "no answer"), ("garbage", "not a Dask scheduler"), ("refused", "refused"),
    ("port", "invalid address"), ("scheme", "invalid address"),
])
def test_dask_scheduler_faults_are_one_line_in_bounded_time(case, words, monkeypatch):
    from navsym import executor

    monkeypatch.setattr(executor, "CONNECT_SECONDS", 1.0)
    monkeypatch.setattr(executor, "ANSWER_SECONDS", 1.0)
    srv = None
    if case in ("tarpit", "garbage"):
        srv, addr = _server(case)
    elif case == "refused":
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        addr = f"tcp://127.0.0.1:{s.getsockname()[1]}"
        s.close()  # nothing listens there now
    elif case == "port":
        addr = "tcp://127.0.0.1:99999"
    else:
        addr = "http://127.0.0.1:8786"
    try:
        with pytest.raises(ParameterError, match=words):
            executor.get_executor(scheduler=addr)
    finally:
        if srv is not None:
            srv.close()


# --- 6. bounded cost -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, flag", [
    (["montecarlo", "triangle", "--runs", "1e9"], "--runs"),
    (["montecarlo", "triangle", "--runs", "1e24"], "--runs"),
    (["montecarlo", "triangle", "--runs", "10", "--keep-worst", "1e8"], "--keep-worst"),
    (["montecarlo", "triangle", "--runs", "10", "--t-final", "1e300"], "--t-final"),
    (["equilibria", "triangle", "--starts", "1e9"], "--starts"),
    (["falsify", "triangle", "--property", "collision", "--budget", "1e22"], "--budget"),
    (["scenario", "new", "random", "--n", "5", "--spacing", "1e300", "--out", "X"], "--spacing"),
    (["scenario", "new", "ring", "--n", "100001", "--out", "X"], "--n"),
    (["check", "triangle", "--delta", "1e300"], "--delta"),
    (["kbound", "triangle", "--certify-time", "1e300"], "--certify-time"),
    (["certify", "triangle", "--time-limit", "1e300"], "--time-limit"),
])
def test_counts_and_floats_are_bounded_before_any_work(argv, flag, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    line = _one_line(capsys.readouterr().err)
    assert flag in line
    assert os.listdir(tmp_path) == []


def test_every_count_flag_states_its_bound_in_help(capsys):
    for cmd, flag in (("montecarlo", "--runs"), ("montecarlo", "--keep-worst"), ("equilibria", "--starts"),
                      ("falsify", "--budget"), ("kbound", "--certify-time"), ("certify", "--time-limit")):
        assert main([cmd, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        i = text.index(flag, text.index("options:"))
        assert "at most" in text[i:i + 400], (cmd, flag)


# --- rich markup and terminal escapes in names ----------------------------------------------------------------
def test_markup_in_a_scenario_name_is_printed_literally(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FORCE_COLOR", "1")
    name = "[/x]evil [link=http://e.example]click[/link] \x1b]8;;http://e.example\x07"
    sc = tmp_path / "pair.toml"
    sc.write_text(PAIR_TOML.replace('name = "pair"', "name = " + json.dumps(name), 1))
    out = tmp_path / "[bold]out"
    assert main(["certify", str(sc), "--out", str(out), *PAIR_CERTIFY]) == 0
    text = capsys.readouterr().out
    assert "[/x]evil [link=http://e.example]click[/link]" in text and "[bold]out" in text
    assert "\x1b]8" not in text and "\x07" not in text  # no hyperlink, no raw escape from the name
    assert main(["certify", "--recheck", str(out / "certificate.npz"), "--workers", "1"]) == 0
    text = capsys.readouterr().out
    assert "[/x]evil" in text and "[bold]out" not in text.replace(str(out), "") and "\x1b]8" not in text


# --- 7. honest generated text ----------------------------------------------------------------------------------
def test_codegen_regenerate_command_reproduces_the_files(tmp_path, capsys, monkeypatch):
    sc = tmp_path / "my scenario.toml"
    sc.write_text(navsym.load_scenario("triangle").replace(name="renamed").to_toml())
    a = tmp_path / "a"
    assert main(["codegen", str(sc), "--k", "3.25", "--precision", "float", "--max-neighbours", "3",
                 "--out", str(a)]) == 0
    header = (a / "navctrl.h").read_text()
    line = next(ln for ln in header.splitlines() if ln.startswith(" *   navsym codegen "))
    assert line.endswith(" --out DIR")
    argv = shlex.split(line[len(" *   "):-len(" --out DIR")])
    assert argv[2] == str(sc) and "--k" in argv and argv[argv.index("--k") + 1] == "3.25"
    monkeypatch.chdir(tmp_path / "a")  # another directory: the path is absolute
    b = tmp_path / "b"
    assert main([*argv[1:], "--out", str(b)]) == 0
    capsys.readouterr()
    assert {p.name: p.read_bytes() for p in a.iterdir()} == {p.name: p.read_bytes() for p in b.iterdir()}


def test_staging_left_by_killed_runs_is_removed_by_the_next_run_but_not_a_live_one(tmp_path):
    old = time.time() - 3600
    stale_file = tmp_path / ".r.toml.navsym-dead"
    stale_file.write_text("partial")
    live_file = tmp_path / ".r.toml.navsym-live"
    live_file.write_text("being written")
    stale_dir = tmp_path / ".out.navsym-dead"
    stale_dir.mkdir()
    (stale_dir / "a.txt").write_text("partial")
    for p in (stale_file, live_file, stale_dir):
        os.utime(p, (old, old))
    fd = os.open(live_file, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # a run still writing it (as output_file holds it)
    try:
        with output_file(tmp_path / "r.toml") as t:
            t.write_text("new")
        with output_dir(tmp_path / "out", ["a.txt"]) as s:
            (s.path / "a.txt").write_text("new")
    finally:
        os.close(fd)
    assert sorted(os.listdir(tmp_path)) == [".r.toml.navsym-live", "out", "r.toml"]
