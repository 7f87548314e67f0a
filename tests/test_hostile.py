"""Issue 14: every reproducer of the hostile-input campaign, through the API and the CLI.

Each bad input must give the documented error (ScenarioError / NumericalRangeError /
OutputExistsError), one line on stderr and exit 2; a legitimate input (a formation at
scale 1e-20, a scenario scaled by 1e6) must give correct results, checked against an
independent mpmath evaluation of docs/maths.md (derivations._mpeval), not against navsym.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import mpmath as mp
import numpy as np
import pytest

import navsym
from derivations import _mpeval
from navsym import Scenario, ScenarioError, SingularityError
from navsym.cli import main
from navsym.commands._common import OutputExistsError, output_dir, output_file
from navsym.errors import NumericalRangeError
from navsym.textsafe import literal, one_line, slug

BASE = """
name = "base"
dim = 2
R = 1.0
d = 0.2
k = 2.0
K = 1.0
obstacles = [[0.5, 0.5]]
notes = "test base"

[[agents]]
name = "1"
position = [0.0, 0.0]

[[agents]]
name = "2"
position = [0.3, 0.0]

[[agents]]
name = "3"
position = [0.0, 0.3]

[[edges]]
from = "1"
to = "2"
offset = [0.25, 0.0]

[[edges]]
from = "2"
to = "3"
offset = [0.0, 0.25]
"""


def _sub(old: str, new: str, text: str = BASE) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _cli_one_line(capsys, args, code=2) -> str:
    got = main(args)
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert got == code, cap.err
    assert len(lines) == 1, cap.err
    assert "Traceback" not in cap.err
    return lines[0]


# --- scenario files: (description, bytes, field, text the message must contain) -----------------
BAD_FILES = [
    ("non-UTF-8 byte", BASE.encode().replace(b'"base"', b'"ba\xffse"'), "path", "not valid UTF-8: byte 0xff at offset"),
    ("d underflows d^4", _sub("d = 0.2", "d = 1e-82").encode(), "d", "outside the supported range"),
    ("d overflows d^4", _sub("d = 0.2", "d = 1e78").encode(), "d", "outside the supported range"),
    ("integer too big for a double", _sub("R = 1.0", "R = 1" + "0" * 400).encode(), "R", "too large for a double"),
    ("integer too big in a position", _sub("position = [0.3, 0.0]", "position = [1" + "0" * 400 + ", 0.0]").encode(),
     "agents[1].position", "too large for a double"),
    ("integer of 5000 digits", _sub("R = 1.0", "R = 1" + "0" * 5000).encode(), "toml", "not valid TOML"),
    ("arrays nested 1000 deep", _sub("obstacles = [[0.5, 0.5]]", "obstacles = " + "[" * 1000 + "]" * 1000).encode(),
     "toml", "nested too deeply"),
    ("edge from is a table", _sub('from = "1"', "from = {a = 1}").encode(), "edges[0].from", "a dict"),
    ("edge from is a list", _sub('from = "1"', 'from = ["1"]').encode(), "edges[0].from", "a list"),
    ("position with a boolean", _sub("position = [0.3, 0.0]", "position = [false, 0.3]").encode(),
     "agents[1].position", "bool"),
    ("number as a string", _sub("d = 0.2", 'd = "0.128"').encode(), "d", "'0.128' (str)"),
    ("offset with a boolean", _sub("offset = [0.25, 0.0]", "offset = [true, 0.0]").encode(), "edges[0].offset",
     "bool"),
    ("obstacles as an empty string", _sub("obstacles = [[0.5, 0.5]]", 'obstacles = ""').encode(), "obstacles",
     "expected a list of points"),
    ("K overflows K grad", _sub("K = 1.0", "K = 1e300").encode(), "K", "outside the supported range"),
    ("K = 1e147", _sub("K = 1.0", "K = 1e147").encode(), "K", "outside the supported range"),
    ("subnormal k", _sub("k = 2.0", "k = 5e-324").encode(), "k", "outside the supported range"),
    ("lengths times 1e50", _sub("R = 1.0", "R = 1e50").encode(), "R", "outside the supported range"),
    ("R = 1e300 (numpy warnings)", _sub("R = 1.0", "R = 1e300").encode(), "R", "outside the supported range"),
    ("dim as a float", _sub("dim = 2", "dim = 2.0").encode(), "dim", "2.0"),
    ("allow_inconsistent_offsets as a string", _sub("K = 1.0", 'K = 1.0\nallow_inconsistent_offsets = "yes"').encode(),
     "allow_inconsistent_offsets", "'yes'"),
    ("agents as a table", _sub("[[agents]]", "[agentz]").encode(), "agentz", "unknown key"),
]


@pytest.mark.parametrize("desc,data,field,needle", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_api(desc, data, field, needle, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(data)
    with pytest.raises(ScenarioError) as info:
        navsym.load_scenario(path)
    assert info.value.field == field, str(info.value)
    assert needle in str(info.value)
    assert "\n" not in str(info.value) and len(str(info.value)) < 2200


@pytest.mark.parametrize("desc,data,field,needle", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_cli(desc, data, field, needle, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_bytes(data)
    line = _cli_one_line(capsys, ["show", str(path), "--interpreted"])
    assert f"field '{field}'" in line and needle in line


def test_utf8_error_names_file_and_offset(tmp_path):
    data = BASE.encode()
    offset = data.index(b"base")
    path = tmp_path / "latin.toml"
    path.write_bytes(data[:offset] + b"\xe9" + data[offset + 1:])
    with pytest.raises(ScenarioError, match=f"latin.toml is not valid UTF-8: byte 0xe9 at offset {offset}"):
        navsym.load_scenario(path)


def test_toml_syntax_error_names_the_file(tmp_path):
    path = tmp_path / "syntax.toml"
    path.write_text(_sub("d = 0.2", "d = = 0.2"))
    with pytest.raises(ScenarioError, match="syntax.toml: not valid TOML"):
        navsym.load_scenario(path)


def test_integer_position_is_a_legitimate_number():
    sc = Scenario.from_toml(_sub("position = [0.3, 0.0]", "position = [0, 1]").replace("R = 1.0", "R = 2"))
    assert sc.positions[1].tolist() == [0.0, 1.0] and sc.R == 2.0


@pytest.mark.parametrize("kind", ["fifo", "dir", "devzero", "toobig"])
def test_non_regular_or_huge_files_are_refused_without_blocking(kind, tmp_path):
    if kind == "fifo":
        path = tmp_path / "pipe.toml"
        os.mkfifo(path)
        needle = "a FIFO"
    elif kind == "dir":
        path = tmp_path / "adir.toml"
        path.mkdir()
        needle = "a directory"
    elif kind == "devzero":
        path = Path("/dev/zero")
        needle = "a device"
    else:
        path = tmp_path / "big.toml"
        path.write_bytes(b"#" * (navsym.scenario.MAX_FILE_BYTES + 1))
        needle = "larger than the limit"
    # A subprocess with a timeout: a blocking open (FIFO) or an endless read (/dev/zero) fails the test.
    out = subprocess.run([sys.executable, "-m", "navsym.cli", "show", str(path)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out.stderr


def test_huge_values_are_not_echoed():
    text = _sub("k = 2.0", 'k = "' + "x" * 20000 + '"')
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(text)
    assert len(str(info.value)) < 300


@pytest.mark.parametrize("change", [
    {"agent_names": ["a\nb", "c", "d"]},  # fine: names may hold anything, they are escaped
])
def test_names_with_newlines_load_and_errors_stay_one_line(change, capsys, tmp_path):
    sc = navsym.load_scenario("triangle").replace(**change)
    assert sc.agent_names[0] == "a\nb"
    # A duplicate name with a newline: the error is one line.
    with pytest.raises(ScenarioError) as info:
        sc.replace(agent_names=["x\ny", "x\ny", "z"])
    assert "\n" not in str(info.value) and "'x\\ny'" in str(info.value)
    path = tmp_path / "nl.toml"
    path.write_text(sc.replace(name="evil\n#define X 1").to_toml())
    assert main(["show", str(path), "--interpreted"]) == 0
    out = capsys.readouterr()
    assert "evil\\n#define X 1" in out.out and "\n#define" not in out.out


# --- untrusted text stays text --------------------------------------------------------------------------
MARKUP_NAMES = ["[bold]x[/bold]", "[/]", "[red", "a:smile:b", "[link=file:///etc/passwd]y[/link]", "\x1b[31mred"]


@pytest.mark.parametrize("name", MARKUP_NAMES)
def test_show_prints_names_and_notes_literally(name, tmp_path, capsys):
    sc = navsym.load_scenario("triangle").replace(name="s" + name, notes="note " + name,
                                                  agent_names=[name, "2", "3"])
    path = tmp_path / "markup.toml"
    path.write_text(sc.to_toml())
    assert main(["show", str(path), "--interpreted"]) == 0
    out = capsys.readouterr().out
    shown = one_line(name)  # control characters are shown escaped, everything else verbatim
    assert "scenario s" + shown in out and "note " + shown in out
    assert "\x1b" not in out


def test_textsafe_forms():
    assert slug("/../../x") == "x" and slug("..") == "scenario" and slug("a b/c") == "a-b-c"
    assert "/" not in slug("../" * 50) and not slug(".hidden").startswith(".")
    assert one_line("a\nb\x7f\u202e") == "a\\nb\\x7f\\u202e"
    assert literal("[b]x[/b]").plain == "[b]x[/b]"


def test_verify_default_out_is_a_slug_inside_the_working_directory(tmp_path, monkeypatch, capsys):
    # run_verify is replaced by a stub that writes every report file: the test is about where.
    from navsym.commands import verify as verify_cmd
    from navsym.report import REPORT_FILES

    def fake_run_verify(sc, out, settings, step=None, lemma_checks=None, region=None):
        for f in REPORT_FILES:
            (out / f).write_text("x")
        return {"report": {"html": str(out / "report.html"), "markdown": str(out / "report.md"),
                           "json": str(out / "verify.json")}}

    monkeypatch.setattr(verify_cmd, "run_verify", fake_run_verify)
    monkeypatch.setattr(verify_cmd, "summary_line", lambda name, data: f"{name}: stub")
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    path = work / "evil.toml"
    path.write_text(navsym.load_scenario("triangle").replace(name="/../../x").to_toml())
    assert main(["verify", str(path), "--quick"]) == 0
    assert sorted(p.name for p in (work / "verify-x").iterdir()) == sorted(REPORT_FILES)
    assert not (tmp_path / "x").exists() and not (tmp_path / "a" / "x").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["a"]
    assert str((work / "verify-x" / "report.html").resolve()) in capsys.readouterr().out


@pytest.mark.parametrize("text", ["a\x7fb", "\x00", "tab\there", "q\x9bz", "x\u202ey", "'''", "e'", "\\\"",
                                  "line\nbreak'", "\U0001f600", "\r\n", "\u2028"])
def test_to_toml_round_trips_every_string(text):
    sc = navsym.load_scenario("triangle").replace(name="n" + text, notes=text + "\nnotes" + text,
                                                  agent_names=[text, text + "2", "3"])
    back = Scenario.from_toml(sc.to_toml())
    assert back == sc and back.name == "n" + text and back.agent_names[0] == text
    assert "\x7f" not in sc.to_toml() and "\x9b" not in sc.to_toml()


# --- tolerances relative to the length scale --------------------------------------------------------------
def _scaled(sc: Scenario, s: float) -> Scenario:
    return sc.replace(positions=sc.positions * s, R=sc.R * s, d=sc.d * s, obstacles=sc.obstacles * s,
                      edges=[(i, j, c * s) for i, j, c in sc.edges])


@pytest.mark.parametrize("scale", [1e-20, 1e-28, 1e6, 1e20])
def test_formation_at_any_scale_loads_and_bad_geometry_is_still_refused(scale):
    sc = _scaled(Scenario.from_toml(BASE), scale)
    assert sc.R == 1.0 * scale
    with pytest.raises(ScenarioError, match="at the same point in the formation"):
        sc.replace(edges=[(0, 1, (0.0, 0.0)), (1, 2, (0.0, 0.25 * scale))])
    with pytest.raises(ScenarioError, match="inconsistent"):
        sc.replace(edges=[*sc.edges, (2, 0, (0.5 * scale, 0.5 * scale))])


def _reference(sc: Scenario, q: np.ndarray) -> dict:
    return _mpeval.evaluate(q, [(i, j, c) for i, j, c in sc.edges], sc.obstacles, sc.R, sc.d, sc.k, dps=80)


@pytest.mark.parametrize("scale", [1e6, 1e-6])
def test_scaled_scenario_gives_the_correct_values(scale, backend, get_model):
    """All lengths times 1e6 (or 1e-6): gamma_d scales by scale^2 exactly; beta, S, P against mpmath."""
    base = navsym.load_scenario("diamond")
    sc = _scaled(base, scale)
    m, m0 = get_model(sc, backend), get_model(base, backend)
    rng = np.random.default_rng(3)
    for q0 in [base.positions, base.positions + rng.normal(scale=0.02, size=base.positions.shape)]:
        q = q0 * scale
        assert m.gamma_d(q) == pytest.approx(m0.gamma_d(q0) * scale**2, rel=1e-12)
        ref = _reference(sc, q)
        assert m.beta(q) == pytest.approx(float(ref["beta"]), rel=1e-9)
        np.testing.assert_allclose([m.beta_i(q, i) for i in range(sc.n_agents)],
                                   [float(b) for b in ref["beta_i"]], rtol=1e-9)
        np.testing.assert_allclose(m.P(q), [float(p) for p in ref["P"]], rtol=1e-7,
                                   atol=1e-12 * max(abs(float(p)) for p in ref["P"]))


def test_lengths_beyond_the_range_are_a_named_range_error():
    base = navsym.load_scenario("triangle")
    with pytest.raises(ScenarioError, match="field 'positions': 1.28e[+]49 at index .0, 0. exceeds the supported "
                                            "magnitude 1e[+]30"):
        _scaled(base, 1e50)
    with pytest.raises(ScenarioError, match="field 'R': 1e[+]50 is outside the supported range"):
        base.replace(R=1e50)


# --- numerical edge cases: boundary contact, under/overflow --------------------------------------------------
def _on_boundary(sc: Scenario, i: int = 0) -> np.ndarray:
    q = sc.positions.copy()
    for scale in (1.0, np.nextafter(1.0, 2.0), np.nextafter(1.0, 0.0)):
        q[i] = sc.positions[i] / np.linalg.norm(sc.positions[i]) * sc.R * scale
        if np.sqrt(np.sum(q[i] ** 2)) == sc.R:
            return q
    raise AssertionError("no point found with ||q|| == R in floating point")


@pytest.mark.parametrize("k", [2.0, 3.5, 1.5])
def test_boundary_contact_raises_like_agent_contact(k, backend, get_model):
    sc = navsym.load_scenario("triangle").replace(k=k)
    m = get_model(sc, backend)
    q = _on_boundary(sc)
    for f in ("grad_phi", "u", "S", "P"):
        with pytest.raises(SingularityError, match="agent 1 and the workspace boundary, distance 0"):
            getattr(m, f)(q)
    with pytest.raises(SingularityError, match="contact"):
        m.grad_phi_i(q, 0)
    assert m.phi(q) == pytest.approx(m.gamma_d(q))  # phi is defined at contact: beta = 0, exp(0) = 1
    # agent contact behaves the same way
    qa = sc.positions.copy()
    qa[1] = qa[0]
    with pytest.raises(SingularityError, match="agents 1 and 2"):
        m.u(qa)


def test_boundary_contact_is_finite_for_k_at_most_one_as_agent_contact(get_model):
    sc = navsym.load_scenario("triangle").replace(k=0.8)
    m = get_model(sc, "interpreted")
    q = _on_boundary(sc)
    u = m.u(q)
    assert np.isfinite(u).all()
    # beta_i0 = 0 at contact, so u_1 = -K exp(0) grad_1 gamma_d1 (the obstacle term vanishes like r^(2/k-1))
    x = np.zeros(2)
    for a, b, c in sc.edges:
        if a == 0:
            x += 2 * (q[a] - q[b] - c)
        elif b == 0:
            x -= 2 * (q[a] - q[b] - c)
    np.testing.assert_allclose(u[0], -sc.K * x, rtol=1e-12)
    qa = sc.positions.copy()
    qa[1] = qa[0]
    assert np.isfinite(m.u(qa)).all()


def test_underflow_of_beta_is_a_range_error_not_a_fake_contact(tmp_path, capsys):
    """d much larger than R: every proximity factor is ~1e-120; beta underflows to 0 with no contact."""
    base = navsym.load_scenario("triangle")
    sc = base.replace(d=1e20)
    ref = _reference(sc, sc.positions)
    assert 0 < ref["beta"] < mp.mpf("1e-320")  # the true beta is positive: no contact, an underflow
    m = navsym.build_model(sc, backend="interpreted")
    for f in ("u", "grad_phi", "S"):
        with pytest.raises(NumericalRangeError) as info:
            getattr(m, f)(sc.positions)
        assert info.value.quantity.startswith("beta") and "underflowed to 0" in str(info.value)
        assert "without contact" in str(info.value)
    path = tmp_path / "wide.toml"
    path.write_text(sc.to_toml())
    line = _cli_one_line(capsys, ["show", str(path), "--interpreted"])
    assert "underflowed" in line and "contact of" not in line


def test_overflow_of_k_times_gradient_is_named():
    """Inside the documented ranges K * grad cannot overflow (that is what GAIN_RANGE is for); a K
    forced past validation shows that the model still names the overflow instead of a contact."""
    sc = navsym.load_scenario("triangle").replace(K=1.0)
    object.__setattr__(sc, "K", 1.7e308)  # bypasses the frozen, validated scenario on purpose
    m = navsym.build_model(sc, backend="interpreted")
    q = -sc.positions  # far from the formation: |grad_i phi_i| > 1.06, so 1.7e308 * it overflows
    g = m.call("grad_phi_i", q)
    assert np.isfinite(g).all() and np.abs(g).max() > np.finfo(float).max / 1.7e308
    with pytest.raises(NumericalRangeError, match=r"K \* grad_i phi_i overflowed.*K = 1.7e\+308"):
        m.u(q)


def test_no_warnings_leak_around_a_range_error(tmp_path):
    sc = navsym.load_scenario("triangle").replace(d=1e20)
    path = tmp_path / "wide.toml"
    path.write_text(sc.to_toml())
    out = subprocess.run([sys.executable, "-W", "default", "-m", "navsym.cli", "check", str(path), "--interpreted",
                          "--samples", "64", "--no-optimise"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "Warning" not in out.stderr


# --- atomic outputs ----------------------------------------------------------------------------------------
def test_output_dir_two_writers_one_wins_deterministic(tmp_path):
    target = tmp_path / "out"
    a, b = output_dir(target, ["f.txt", "g.txt"]), output_dir(target, ["f.txt", "g.txt"])
    sa, sb = a.__enter__(), b.__enter__()
    (sa.path / "f.txt").write_text("A")
    (sa.path / "g.txt").write_text("A")
    (sb.path / "f.txt").write_text("B")
    assert not target.exists()  # nothing visible while writing
    a.__exit__(None, None, None)
    with pytest.raises(OutputExistsError, match="appeared while this run was writing"):
        b.__exit__(None, None, None)
    assert {p.name: p.read_text() for p in target.iterdir()} == {"f.txt": "A", "g.txt": "A"}
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging directory left
    # An existing directory is locked: a second writer fails at once, before any work.
    with output_dir(target, ["f.txt", "g.txt"], force=True) as s1:
        with pytest.raises(OutputExistsError, match="being written by another navsym run"):
            with output_dir(target, ["f.txt", "g.txt"], force=True):
                pass
        (s1.path / "f.txt").write_text("C")
    # --force replaced the directory as a whole: g.txt of the earlier run is gone.
    assert {p.name: p.read_text() for p in target.iterdir()} == {"f.txt": "C"}


def test_output_dir_refuses_a_directory_with_foreign_files_even_with_force(tmp_path):
    # issue 23: --force acts only on navsym's own output (the command's expected file set)
    target = tmp_path / "mine"
    target.mkdir()
    (target / "notes.txt").write_text("user")
    (target / "a.png").write_text("old")
    for force in (False, True):
        with pytest.raises(OutputExistsError, match="not this command's output.*notes.txt"):
            with output_dir(target, ["a.png", "b.png"], force=force):
                pass
    assert {p.name: p.read_text() for p in target.iterdir()} == {"notes.txt": "user", "a.png": "old"}
    (target / "notes.txt").unlink()
    (target / "b.png").write_text("old")
    with pytest.raises(OutputExistsError, match="already holds a.png, b.png"):
        with output_dir(target, ["a.png", "b.png"]):
            pass
    with output_dir(target, ["a.png", "b.png"], force=True) as s:
        (s.path / "a.png").write_text("new")
    assert {p.name: p.read_text() for p in target.iterdir()} == {"a.png": "new"}  # stale b.png dropped


def test_failed_run_leaves_the_old_directory_untouched(tmp_path):
    target = tmp_path / "out"
    with output_dir(target, ["a", "b"]) as s:
        (s.path / "a").write_text("1")
        (s.path / "b").write_text("1")
    with pytest.raises(RuntimeError):
        with output_dir(target, ["a", "b"], force=True) as s:
            (s.path / "a").write_text("2")
            raise RuntimeError("half-way")
    assert {p.name: p.read_text() for p in target.iterdir()} == {"a": "1", "b": "1"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_codegen_force_failing_half_way_leaves_no_mixed_files(tmp_path, monkeypatch, capsys):
    out = tmp_path / "c"
    assert main(["codegen", "triangle", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    from navsym import embedded

    real_write = embedded.GeneratedController.write

    def half_write(self, out_dir):
        name, text = next(iter(self.files.items()))
        (Path(out_dir) / name).write_text("/* partial */" + text)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(embedded.GeneratedController, "write", half_write)
    assert main(["codegen", "triangle", "--out", str(out), "--force", "--precision", "float"]) == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    monkeypatch.setattr(embedded.GeneratedController, "write", real_write)
    capsys.readouterr()


def test_output_file_refuses_unwritable_place_before_work(tmp_path):
    locked = tmp_path / "ro"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):
            pytest.skip("running as root: permissions do not stop writes")
        with pytest.raises(OutputExistsError, match="cannot write --out"):
            with output_file(locked / "r.md"):
                raise AssertionError("the body (the long computation) must not run")
    finally:
        locked.chmod(0o700)


def test_audit_out_into_unwritable_place_fails_before_deriving(tmp_path, monkeypatch, capsys):
    from navsym.commands import audit

    monkeypatch.setattr(audit, "_audit_text", lambda args: (_ for _ in ()).throw(AssertionError("ran")))
    line = _cli_one_line(capsys, ["audit", "--out", str(tmp_path / "missing" / "r.md")])
    assert "is not a directory" in line
    (tmp_path / "r.md").write_text("keep")
    line = _cli_one_line(capsys, ["audit", "--out", str(tmp_path / "r.md")])
    assert "exists" in line and (tmp_path / "r.md").read_text() == "keep"


def _run_simulate(out: Path, k: float, results: dict, key: str) -> None:
    cmd = [sys.executable, "-m", "navsym.cli", "simulate", "triangle", "--interpreted", "--t-final", "4",
           "--k", str(k), "--out", str(out)]
    results[key] = subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def _strip_svg_date(b: bytes) -> bytes:
    """An SVG without what matplotlib randomises per process: the date and the clip-path/marker ids."""
    b = b"\n".join(line for line in b.split(b"\n") if b"<dc:date>" not in line)
    return re.sub(rb"\b[pm][0-9a-f]{10}\b", b"ID", b)


@pytest.mark.slow
@pytest.mark.parametrize("ks", [(2.0, 2.0), (2.0, 3.0)], ids=["same-k", "different-k"])
def test_two_concurrent_simulate_runs_one_wins_and_owns_every_file(ks, tmp_path):
    out = tmp_path / "same_dir"
    results: dict = {}
    threads = [threading.Thread(target=_run_simulate, args=(out, k, results, f"run{n}")) for n, k in enumerate(ks)]
    for t in threads:
        t.start()
        time.sleep(0.05)
    for t in threads:
        t.join()
    codes = sorted(r.returncode for r in results.values())
    assert codes == [0, 2], {n: r.stderr for n, r in results.items()}
    winner = next(n for n, r in results.items() if r.returncode == 0)
    loser = results[next(n for n in results if n != winner)]
    lines = loser.stderr.strip().splitlines()
    assert len(lines) == 1 and ("appeared" in lines[0] or "being written" in lines[0] or "already holds" in lines[0])
    # Every file comes from the winner: a fresh run with the winner's k alone gives the same bytes.
    k_win = ks[int(winner[-1])]
    ref = tmp_path / "reference"
    solo: dict = {}
    _run_simulate(ref, k_win, solo, "ref")
    assert solo["ref"].returncode == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(p.name for p in ref.iterdir())
    for name in names:
        if name == "trajectory.npz":
            a, b = np.load(out / name), np.load(ref / name)
            assert set(a.files) == set(b.files)
            for f in a.files:
                x, y = a[f], b[f]
                if x.dtype.kind == "U":  # metadata: equal but for the wall-clock time
                    x, y = (re.sub(r'"wall_seconds": [0-9.e-]+', "", str(v)) for v in (x, y))
                    assert f'"k": {float(k_win)!r}' in x or f"k = {float(k_win)!r}" in x
                np.testing.assert_array_equal(x, y)
            continue
        if name == "summary.json":  # wall-clock time is the one field that differs between runs
            got, want = json.loads((out / name).read_text()), json.loads((ref / name).read_text())
            got.pop("wall_seconds"), want.pop("wall_seconds")
            assert got == want and got["k"] == k_win
            continue
        got, want = (out / name).read_bytes(), (ref / name).read_bytes()
        if name == "summary.txt":
            got, want = (re.sub(rb" in [0-9.]+ m?s\n", b"\n", x, count=1) for x in (got, want))
        if name.endswith(".svg"):
            got, want = _strip_svg_date(got), _strip_svg_date(want)
        assert got == want, name
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# --- compiled cache: interrupted builds --------------------------------------------------------------------
def test_stale_build_folders_are_cleaned_and_live_ones_kept(tmp_path):
    from navsym.build import _try_lock, clean_stale

    stale = tmp_path / ".build-dead"
    stale.mkdir()
    (stale / "functions.c").write_text("/* half */")
    live = tmp_path / ".build-live"
    live.mkdir()
    young = tmp_path / ".build-young"
    young.mkdir()
    old = time.time() - 3600
    for p in (stale, live):
        os.utime(p, (old, old))
    fd = _try_lock(live)
    try:
        removed = clean_stale(tmp_path)
    finally:
        os.close(fd)
    assert removed == [stale] and not stale.exists() and live.exists() and young.exists()


@pytest.mark.slow
def test_build_killed_mid_compile_leaves_nothing_a_later_run_trips_on(tmp_path):
    cache = tmp_path / "cache"
    slow_cc = tmp_path / "slowcc"
    slow_cc.write_text("#!/bin/sh\n[ \"$1\" = --version ] && exec cc --version\nsleep 30\nexec cc \"$@\"\n")
    slow_cc.chmod(0o755)
    code = ("import navsym, sys; sc = navsym.load_scenario('triangle'); "
            f"navsym.build_model(sc, cache={str(cache)!r})")
    env = {**os.environ, "NAVSYM_CC": str(slow_cc)}
    proc = subprocess.Popen([sys.executable, "-c", code], env=env)
    for _ in range(600):
        if cache.exists() and any(p.name.startswith(".build-") for p in cache.iterdir()):
            break
        time.sleep(0.1)
    else:
        proc.kill()
        raise AssertionError("the build never started")
    time.sleep(0.5)
    proc.kill()  # SIGKILL: no finally block runs
    proc.wait()
    leftovers = [p for p in cache.iterdir() if p.name.startswith(".build-")]
    assert leftovers  # the kill really left a temporary folder behind
    old = time.time() - 3600
    for p in leftovers:
        os.utime(p, (old, old))
    m = navsym.build_model(navsym.load_scenario("triangle"), cache=cache)
    assert not m.build_info.reused
    assert not [p for p in cache.iterdir() if p.name.startswith((".build-", ".trash-"))]
    sc = m.scenario
    assert m.phi(sc.positions) == pytest.approx(navsym.build_model(sc, backend="interpreted").phi(sc.positions))
