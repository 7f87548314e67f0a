"""Scenario generators: consistent offsets (gamma_d = 0 at the formation), validation, the CLI."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

import navsym
from navsym import formations as fm
from navsym.cli import main


@pytest.mark.parametrize("kind", fm.KINDS)
@pytest.mark.parametrize("dim", [2, 3])
def test_offsets_consistent_and_scenario_valid(kind, dim):
    sc = fm.generate(kind, 40, dim, seed=3)
    assert sc.n_agents == 40 and sc.dim == dim
    # gamma_d = 0 at the generated formation points, computed here from the edges alone
    F, E = fm.formation_points(kind, 40, dim, 1.5 * sc.d, seed=3)
    F = F - F.mean(axis=0)
    gam = sum(float(np.sum((F[i] - F[j] - c) ** 2)) for i, j, c in sc.edges)
    assert gam <= 1e-24
    # the scenario's own least-squares formation is a zero of gamma_d too (independent solver)
    assert fm.offsets_consistent(sc) <= 1e-20
    # the round trip through TOML gives back an equal, validated scenario
    again = navsym.Scenario.from_toml(sc.to_toml())
    assert again == sc
    # every edge joins formation points one spacing (ring, grid) or a bounded distance apart
    lengths = np.array([np.linalg.norm(c) for _, _, c in sc.edges])
    if kind in ("ring", "grid"):
        np.testing.assert_allclose(lengths, 1.5 * sc.d, rtol=1e-12)
    # connected graph: the formation graph's components are one
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    A = coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(40, 40))
    assert connected_components(A, directed=False)[0] == 1


def test_phi_zero_at_the_formation_and_start_is_collision_free(cache_dir):
    sc = fm.ring(50, seed=2)
    m = navsym.build_model(sc, cache=cache_dir)
    F = sc.formation()
    assert m.gamma_d(F) <= 1e-24 and m.phi(F) <= 1e-24
    Q = sc.positions
    D = np.linalg.norm(Q[:, None] - Q[None], axis=2) + np.eye(50) * 1e9
    assert D.min() > sc.d  # spacing 1.5 d, perturbation 0.1 spacing per coordinate


def test_vectorised_validation_equals_full_validation(monkeypatch):
    """The large-N path (vectorised checks) builds the same Scenario as the full constructor."""
    full = fm.grid(64, 3, seed=5)
    monkeypatch.setattr(fm, "FULL_VALIDATION_LIMIT", 10)
    fast = fm.grid(64, 3, seed=5)
    assert fast.to_dict() == full.to_dict()
    assert fast.content_hash() == full.content_hash()
    assert not fast.positions.flags.writeable
    with pytest.raises(AttributeError):
        fast.k = 3.0
    assert fast.replace(k=3.0).k == 3.0  # and the full validation accepts it


def test_generator_errors():
    with pytest.raises(navsym.ParameterError, match="perturbation"):
        fm.ring(10, perturbation=0.6)
    with pytest.raises(navsym.ParameterError, match="n must be"):
        fm.ring(1)
    with pytest.raises(navsym.ParameterError, match="dim"):
        fm.grid(10, dim=4)
    with pytest.raises(navsym.ParameterError, match="kind"):
        fm.generate("star", 10)
    with pytest.raises(navsym.ParameterError, match="d must be"):
        fm.ring(10, d=-1.0)


def test_cli_scenario_new(tmp_path, capsys):
    out = tmp_path / "ring.toml"
    assert main(["scenario", "new", "ring", "--n", "25", "--out", str(out)]) == 0
    assert "25 agents" in capsys.readouterr().out
    sc = navsym.load_scenario(out)
    assert sc.n_agents == 25 and len(sc.edges) == 25
    assert tomllib.loads(out.read_text())["name"] == "ring_25_2d"
    # refuses to overwrite without --force, one line, exit 2
    assert main(["scenario", "new", "grid", "--n", "9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    assert main(["scenario", "new", "grid", "--n", "9", "--dim", "3", "--out", str(out), "--force",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_agents"] == 9 and summary["dim"] == 3
    assert navsym.load_scenario(out).dim == 3


@pytest.mark.parametrize("argv, word", [
    (["--n", "0"], "--n"),
    (["--n", "10", "--perturbation", "0.7"], "perturbation"),
    (["--n", "10", "--d", "0"], "--d: must be"),
])
def test_cli_scenario_bad_input(argv, word, tmp_path, capsys):
    out = tmp_path / "x.toml"
    assert main(["scenario", "new", "random", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and word in err
    assert not out.exists()
