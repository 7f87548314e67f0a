"""docs/scenario.md is the scenario file reference: its example loads and means what the page says,
and its field table lists exactly the keys the loader accepts."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from navsym import scenario as scenario_mod
from navsym.errors import ScenarioError
from navsym.scenario import Scenario, load_scenario

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenario.md"


def _example() -> str:
    blocks = re.findall(r"```toml\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)
    assert len(blocks) == 1, "docs/scenario.md should hold exactly one annotated TOML example"
    return blocks[0]


def test_example_loads_and_equals_the_shared_square_obs():
    sc = Scenario.from_toml(_example())
    assert (sc.name, sc.dim, sc.R, sc.d, sc.k, sc.K) == ("square_obs", 2, 1.0, 0.2, 2.0, 1.0)
    assert sc.n_agents == 4 and len(sc.edges) == 4 and sc.obstacles.shape == (1, 2)
    shared = Path(__file__).resolve().parents[2] / "shared" / "scenarios" / "square_obs.toml"
    if shared.exists():  # the page says the example is that file; where shared/ is present, check it
        ref = load_scenario(str(shared))
        np.testing.assert_array_equal(ref.positions, sc.positions)
        np.testing.assert_array_equal(ref.obstacles, sc.obstacles)
        assert [(i, j, tuple(c)) for i, j, c in ref.edges] == [(i, j, tuple(c)) for i, j, c in sc.edges]


def test_offset_sign_convention_as_documented():
    # "the edge is satisfied when q_i - q_j = c_ij": at the formation every label is zero
    sc = Scenario.from_toml(_example())
    p = {0: np.zeros(2)}
    for i, j, c in sc.edges:  # the cycle 1->2->3->4->1, walked from agent 1
        if i in p and j not in p:
            p[j] = p[i] - c
    for i, j, c in sc.edges:
        assert np.allclose(p[i] - p[j], c)


def test_field_table_lists_exactly_the_accepted_keys():
    text = DOC.read_text(encoding="utf-8")
    table = re.findall(r"^\| `([A-Za-z_]+)`", text, flags=re.M)
    documented = set(table)
    accepted = set(scenario_mod._TOP_REQUIRED) | set(scenario_mod._TOP_OPTIONAL)
    assert documented == accepted
    required = set(re.findall(r"^\| `([A-Za-z_]+)` \| [^|]+ \| yes \|", text, flags=re.M))
    assert required == set(scenario_mod._TOP_REQUIRED)


@pytest.mark.parametrize(
    "edit, field",
    [
        (("dim = 2", "dim = 4"), "dim"),
        (("position = [-0.55, -0.35]", "positon = [-0.55, -0.35]"), "agents[0].positon"),
        (("offset = [-0.3, 0.0]", "offset = [-0.3, 0.0, 1.0]"), "edges[0].offset"),
        (("R = 1.0 ", "R = 0.5 "), "agents[0].position"),  # outside the workspace
        (("k = 2.0 ", "k = true "), "k"),
    ],
)
def test_documented_rules_are_enforced(edit, field):
    old, new = edit
    text = _example()
    assert old in text
    with pytest.raises(ScenarioError) as info:
        Scenario.from_toml(text.replace(old, new, 1))
    assert info.value.field == field


def test_example_is_valid_toml_with_comments():
    data = tomllib.loads(_example())
    assert "lam" not in data  # shown commented out: the default applies
    assert Scenario.from_toml(_example()).lam == pytest.approx((1 + 0.2**4) / 0.2**4)
