"""Scenarios: built-ins, round trips, and every bad-input case through the API and the CLI."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import numpy as np
import pytest

import navsym
from navsym import Scenario, ScenarioError
from navsym.cli import main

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


# (description, toml text, expected field, text the message must contain)
BAD = [
    ("missing d", _sub("d = 0.2\n", ""), "d", "missing"),
    ("unknown top key", _sub("k = 2.0", "k = 2.0\nlamda = 3.0"), "lamda", "did you mean 'lam'"),
    ("unknown agent key", _sub('position = [0.0, 0.0]', 'positon = [0.0, 0.0]'), "agents[0].positon",
     "did you mean 'position'"),
    ("unknown edge key", _sub('offset = [0.25, 0.0]', 'ofset = [0.25, 0.0]'), "edges[0].ofset",
     "did you mean 'offset'"),
    ("missing agents", "\n".join(line for line in BASE.split("[[agents]]")[0].splitlines()), "agents", "missing"),
    ("position wrong length", _sub("position = [0.3, 0.0]", "position = [0.3, 0.0, 0.1]"),
     "agents[1].position", "expected 2 coordinates"),
    ("dim 4", _sub("dim = 2", "dim = 4"), "dim", "4"),
    ("obstacle wrong length", _sub("obstacles = [[0.5, 0.5]]", "obstacles = [[0.5, 0.5, 0.0]]"),
     "obstacles", "2 coordinates"),
    ("offset wrong length", _sub("offset = [0.0, 0.25]", "offset = [0.25]"), "edges[1].offset",
     "expected 2 coordinates"),
    ("unknown agent in edge", _sub('to = "3"', 'to = "7"'), "edges[1].to", "'7'"),
    ("self loop", _sub('to = "3"', 'to = "2"'), "edges[1]", "self-loop"),
    ("duplicate edge", BASE + '\n[[edges]]\nfrom = "1"\nto = "2"\noffset = [0.25, 0.0]\n', "edges[2]",
     "duplicate edge 1 -> 2"),
    ("zero d", _sub("d = 0.2", "d = 0.0"), "d", "0.0"),
    ("negative k", _sub("k = 2.0", "k = -1.0"), "k", "-1.0"),
    ("zero K", _sub("K = 1.0", "K = 0"), "K", "0"),
    ("negative R", _sub("R = 1.0", "R = -2.0"), "R", "-2.0"),
    ("nan position", _sub("position = [0.3, 0.0]", "position = [nan, 0.0]"), "agents[1].position", "nan"),
    ("inf d", _sub("d = 0.2", "d = inf"), "d", "inf"),
    ("string k", _sub("k = 2.0", 'k = "two"'), "k", "'two'"),
    ("agent outside", _sub("position = [0.3, 0.0]", "position = [1.3, 0.0]"), "agents[1].position",
     "outside the workspace"),
    ("obstacle outside", _sub("obstacles = [[0.5, 0.5]]", "obstacles = [[0.9, 0.9]]"), "obstacles[0]",
     "outside the workspace"),
    ("same start", _sub("position = [0.3, 0.0]", "position = [0.0, 0.0]"), "agents[1].position",
     "same point"),
    ("agent on obstacle", _sub("obstacles = [[0.5, 0.5]]", "obstacles = [[0.0, 0.3]]"), "agents[2].position",
     "on obstacle 0"),
    ("inconsistent offsets", BASE + '\n[[edges]]\nfrom = "3"\nto = "1"\noffset = [0.5, 0.5]\n', "edges",
     "least-squares minimum of gamma_d is"),
    ("zero offset: the formation is a collision", _sub("offset = [0.25, 0.0]", "offset = [0.0, 0.0]"), "edges",
     "agents 1 and 2 at the same point in the formation"),
    ("formation does not fit", _sub("offset = [0.25, 0.0]", "offset = [2.5, 0.0]"), "edges",
     "does not fit in the workspace"),
    ("lambda too large", _sub("k = 2.0", "k = 2.0\nlam = 2000.0"), "lam", "2000.0"),
    ("bad toml", _sub("d = 0.2", "d = = 0.2"), "toml", "not valid TOML"),
    ("edge endpoint is a number", _sub('to = "3"', "to = 3"), "edges[1].to", "unknown agent 3"),
]


def test_base_is_valid():
    sc = Scenario.from_toml(BASE)
    assert (sc.n_agents, sc.dim, sc.n_obstacles, len(sc.edges)) == (3, 2, 1, 2)


@pytest.mark.parametrize("desc,text,field,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_input_api(desc, text, field, needle):
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(text)
    assert info.value.field == field
    assert needle in str(info.value)


@pytest.mark.parametrize("desc,text,field,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_input_cli(desc, text, field, needle, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code = main(["show", str(path), "--interpreted"])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("navsym: error: scenario field") and field in lines[0] and needle in lines[0]


def test_bad_input_cli_subprocess_has_no_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(_sub("d = 0.2", "d = -0.2"))
    out = subprocess.run([sys.executable, "-m", "navsym.cli", "show", str(path)], capture_output=True, text=True)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert "'d'" in out.stderr and "-0.2" in out.stderr


def test_inconsistent_offsets_message_gives_the_amount():
    text = BASE + '\n[[edges]]\nfrom = "3"\nto = "1"\noffset = [0.5, 0.5]\n'
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(text)
    # Independent: the cycle 1->2->3->1 sums its offsets to e = c12 + c23 + c31; for one cycle of three
    # equally weighted edges the least-squares minimum of gamma_d is |e|^2 / 3.
    e = np.array([0.25, 0.0]) + np.array([0.0, 0.25]) + np.array([0.5, 0.5])
    expected = float(e @ e) / 3
    assert f"{expected:.6g}" in str(info.value)
    intended = text.replace('notes = "test base"', 'notes = "test base"\nallow_inconsistent_offsets = true')
    sc = Scenario.from_toml(intended)
    assert sc.allow_inconsistent_offsets and Scenario.from_toml(sc.to_toml()) == sc


def test_unknown_builtin_suggests():
    with pytest.raises(ScenarioError, match="did you mean 'diamond'"):
        navsym.load_scenario("diamnod")
    with pytest.raises(ScenarioError, match="no scenario file"):
        navsym.load_scenario("missing.toml")


@pytest.mark.parametrize("name", ["triangle", "triangle_k1.2", "diamond"])
def test_builtins_load_and_round_trip(name):
    sc = navsym.load_scenario(name)
    assert sc.d == 0.2 and sc.notes.strip()
    back = Scenario.from_toml(sc.to_toml())
    assert back == sc and back.to_toml() == sc.to_toml()
    assert np.array_equal(back.positions, sc.positions)
    assert all(np.array_equal(a[2], b[2]) and a[:2] == b[:2] for a, b in zip(back.edges, sc.edges))
    assert back.lam == sc.lam == (1 + 0.2**4) / 0.2**4


def test_builtin_contents():
    tri, tri12, dia = (navsym.load_scenario(n) for n in ("triangle", "triangle_k1.2", "diamond"))
    assert (tri.n_agents, tri.k, tri12.k, dia.n_agents) == (3, 2.0, 1.2, 4)
    assert tri12.replace(k=2.0, name="triangle", notes=tri.notes) == tri
    # Equilateral triangle pointing north: at the formation agent 1 is above the other two,
    # all three sides equal.
    f = tri.formation()
    sides = [np.linalg.norm(f[a] - f[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
    assert np.allclose(sides, sides[0]) and f[0, 1] > f[1, 1] and np.isclose(f[1, 1], f[2, 1])
    # Diamond with agent 1 north: 1 above, 4 below, 2 and 3 level with the centre.
    g = dia.formation()
    c = g.mean(axis=0)
    assert g[0, 1] > c[1] > g[3, 1] and np.isclose(g[0, 0], g[3, 0]) and np.isclose(g[1, 1], g[2, 1])
    assert dia.n_obstacles >= 5


def test_round_trip_random(make_random_scenario, rng):
    for _ in range(20):
        sc = make_random_scenario(rng)
        sc = sc.replace(notes="multi\nline 'notes' with \"quotes\"\n", lam=sc.lam * 0.5)
        back = Scenario.from_toml(sc.to_toml())
        assert back == sc
        assert tomllib.loads(sc.to_toml())["lam"] == sc.lam


def test_data_model_and_replace():
    sc = Scenario.from_toml(BASE)
    assert sc.positions.shape == (3, 2) and sc.obstacles.shape == (1, 2)
    i, j, c = sc.edges[1]
    assert (i, j) == (1, 2) and c.shape == (2,)
    assert sc.neighbours(1) == (0, 2) and list(sc.degrees) == [1, 2, 1]
    with pytest.raises(AttributeError):
        sc.k = 3.0
    with pytest.raises(ValueError):
        sc.positions[0, 0] = 1.0
    s3 = sc.replace(k=3.0)
    assert s3.k == 3.0 and sc.k == 2.0 and s3 != sc
    with pytest.raises(ScenarioError, match="did you mean 'k'"):
        sc.replace(kk=3.0)
    with pytest.raises(ScenarioError) as info:
        sc.replace(d=-1.0)
    assert info.value.field == "d"
    # lambda follows d unless overridden
    assert sc.replace(d=0.5).lam == pytest.approx((1 + 0.5**4) / 0.5**4)
    assert navsym.default_lambda(0.2) == sc.lam


def test_three_dimensional():
    sc = Scenario(positions=[[0, 0, 0], [0.3, 0, 0.1]], edges=[(0, 1, (-0.2, 0.0, 0.0))],
                  obstacles=[[0.0, 0.4, 0.0]], R=1.0, d=0.2, k=2.0)
    assert sc.dim == 3 and Scenario.from_toml(sc.to_toml()) == sc
    with pytest.raises(ScenarioError) as info:
        Scenario(positions=[[0, 0, 0], [0.3, 0, 0.1]], edges=[(0, 1, (-0.2, 0.0))], R=1.0, d=0.2, k=2.0)
    assert info.value.field == "edges[0].offset"


def test_python_constructor_errors():
    ok = dict(positions=[[0, 0], [0.3, 0]], edges=[(0, 1, (0.1, 0))], R=1.0, d=0.2, k=2.0)
    cases = [
        (dict(positions=[0.0, 1.0]), "positions", "shape"),
        (dict(positions=[[0, 0, 0, 0], [1, 0, 0, 0]]), "dim", "4"),
        (dict(edges=[(0, 5, (0.1, 0))]), "edges[0].to", "unknown agent 5"),
        (dict(edges=[(0, 1)]), "edges[0]", "expected (i, j, offset)"),
        (dict(edges=[(0, 1.5, (0.1, 0))]), "edges[0].to", "1.5"),
        (dict(obstacles=[[0.0, 0.0]]), "agents[0].position", "on obstacle"),
        (dict(agent_names=["a", "a"]), "agents.name", "duplicate"),
    ]
    for change, field, needle in cases:
        with pytest.raises(ScenarioError) as info:
            Scenario(**{**ok, **change})
        assert info.value.field == field and needle in str(info.value), (change, str(info.value))
