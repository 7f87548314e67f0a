"""navsym.plot: figures render headless and contain the expected artists."""

from __future__ import annotations

import shutil

import matplotlib.pyplot as plt
import numpy as np
import pytest

from navsym import NavsymError, plot, simulate


@pytest.fixture(scope="module")
def diamond(get_model):
    return simulate(get_model("diamond"), t_final=20.0)


def _gids(ax, prefix):
    artists = [*ax.lines, *ax.patches]
    return sorted(a.get_gid() for a in artists if (a.get_gid() or "").startswith(prefix))


def test_trajectories_artists(diamond):
    ax = plot.plot_trajectories(diamond)
    sc = diamond.scenario
    assert _gids(ax, "path-") == [f"path-{n}" for n in sc.agent_names]
    assert len(_gids(ax, "edge-")) == len(sc.edges) == 4
    assert _gids(ax, "distance-") == ["distance-1-4", "distance-2-3"]  # the non-edges, dotted
    assert all(ln.get_linestyle() == ":" for ln in ax.lines if (ln.get_gid() or "").startswith("distance-"))
    assert _gids(ax, "obstacles") == ["obstacles"]
    obs = next(ln for ln in ax.lines if ln.get_gid() == "obstacles")
    assert len(obs.get_xdata()) == sc.n_obstacles
    assert len(_gids(ax, "sensing-")) == sc.n_agents
    labels = sorted(t.get_text() for t in ax.texts)
    assert labels == sorted([*sc.agent_names, *(n + "'" for n in sc.agent_names), *sc.obstacle_names])
    named = {t.get_gid(): tuple(t.xy) for t in ax.texts if (t.get_gid() or "").startswith("obstacle-")}
    assert named == {f"obstacle-p{t + 1}": tuple(p) for t, p in enumerate(sc.obstacles)}
    ax.figure.canvas.draw()


def test_trajectories_uses_given_axes(diamond):
    fig, axs = plt.subplots(1, 2)
    assert plot.plot_trajectories(diamond, axs[1]) is axs[1]
    assert not axs[0].lines


def test_distance_plot(diamond):
    ax = plot.plot_distances(diamond, obstacles=True)
    assert len(_gids(ax, "d-")) == 6
    ref = {ln.get_gid(): ln for ln in ax.lines if ln.get_gid() in ("d", "contact_tol")}
    assert ref["d"].get_ydata()[0] == pytest.approx(0.2)
    assert ref["contact_tol"].get_ydata()[0] == pytest.approx(diamond.contact_tol)
    assert len(_gids(ax, "obs-")) == 4
    ax.figure.canvas.draw()


def test_phi_and_S_plots(diamond):
    ax = plot.plot_phi(diamond)
    (phi,) = [ln for ln in ax.lines if ln.get_gid() == "phi"]
    assert len(phi.get_xdata()) == len(diamond.times)
    shaded = [p for p in ax.patches if p.get_gid() == "phi-increase"]
    assert len(shaded) == len(diamond.phi_increases())
    ax2 = plot.plot_S(diamond)
    assert [ln.get_gid() for ln in ax2.lines].count("S") == 1
    fig = plot.plot_summary(diamond)
    assert len(fig.axes) == 4
    fig.canvas.draw()


def test_save_figure(diamond, tmp_path):
    files = plot.save_figure(plot.plot_phi(diamond), tmp_path / "phi")
    assert [f.name for f in files] == ["phi.png", "phi.svg"]
    assert files[0].read_bytes()[:4] == b"\x89PNG" and b"<svg" in files[1].read_bytes()[:400]


def test_animation_gif(diamond, tmp_path):
    out = plot.animate(diamond, tmp_path / "a.gif", fps=4, duration=1.0, dpi=40)
    assert out.read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_animation_rejects_unknown_format(diamond, tmp_path):
    with pytest.raises(NavsymError, match="gif or .mp4"):
        plot.animate(diamond, tmp_path / "a.avi")
    if shutil.which("ffmpeg") is None:
        with pytest.raises(NavsymError, match="ffmpeg"):
            plot.animate(diamond, tmp_path / "a.mp4")


# --- labels, legends, units, projections (issue 13 item 5) ----------------------------------------
def _legend_texts(ax):
    leg = ax.get_legend()
    assert leg is not None
    return [t.get_text() for t in leg.get_texts()]


def test_trajectory_figure_has_units_and_a_legend_for_every_kind_of_mark(diamond):
    ax = plot.plot_trajectories(diamond)
    assert "length units" in ax.get_xlabel() and "length units" in ax.get_ylabel()
    texts = _legend_texts(ax)
    for needle in ("start", "end", "sensing radius d = 0.2", "formation edge", "final distance", "obstacles",
                   *(f"agent {n}" for n in diamond.scenario.agent_names)):
        assert any(needle in t for t in texts), (needle, texts)


def test_time_series_have_units_and_unclipped_curves(diamond):
    ax = plot.plot_distances(diamond)
    assert "time" in ax.get_xlabel() and "length" in ax.get_ylabel()
    assert ax.get_ylim()[1] >= diamond.pair_distances.max()  # no curve cut off at the top
    ax = plot.plot_S(diamond)
    assert ax.get_yscale() == "symlog"
    # linear within 1e-3 of the largest |S|: a handful of decades, none empty around 0
    assert ax.yaxis.get_transform().linthresh == pytest.approx(1e-3 * np.nanmax(np.abs(diamond.S)))
    assert "S = 0" in _legend_texts(ax)
    assert "phi" in plot.plot_phi(diamond).get_ylabel()


def test_summary_without_paths_has_no_duplicate_panel(diamond):
    fig = plot.plot_summary(diamond, trajectories=False)
    assert len(fig.axes) == 3
    assert not any((ln.get_gid() or "").startswith("path-") for ax in fig.axes for ln in ax.lines)


def test_3d_runs_are_drawn_as_three_projections(get_model, make_random_scenario, rng):
    sc = make_random_scenario(rng, n_agents=3, dim=3, n_obstacles=1)
    tr = simulate(get_model(sc), t_final=2.0)
    fig = plot.plot_projections(tr)
    assert len(fig.axes) == 3
    pairs = [(ax.get_xlabel()[0], ax.get_ylabel()[0]) for ax in fig.axes]
    assert pairs == [("x", "y"), ("x", "z"), ("y", "z")]
    for ax, (a, b) in zip(fig.axes, ((0, 1), (0, 2), (1, 2))):
        path = next(ln for ln in ax.lines if ln.get_gid() == f"path-{sc.agent_names[0]}")
        np.testing.assert_allclose(path.get_xdata(), tr.positions[:, 0, a])
        np.testing.assert_allclose(path.get_ydata(), tr.positions[:, 0, b])
    with pytest.raises(NavsymError, match="plane"):
        plot.plot_trajectories(tr, plane=(0, 0))


def test_configuration_figure_states_the_arrow_scale(get_model):
    m = get_model("diamond")
    q = m.scenario.positions
    ax = plot.plot_configuration(m, q)
    gids = {c.get_gid() for c in ax.collections}
    assert {"grad_phi", "grad_phi_i"} <= gids
    leg = ax.get_legend()
    texts = [t.get_text() for t in leg.get_texts()]
    assert r"$-\nabla_i\varphi$" in texts and r"$-\nabla_i\varphi_i$" in texts and "agent" in texts
    assert any("obstacle sensing disc" in t for t in texts)
    # the legend's title gives the scale: the longest arrow (either field) is 0.25 span long
    g = m.grad_phi(q)
    gi = np.array([m.grad_phi_i(q, i) for i in range(m.scenario.n_agents)])
    biggest = max(np.linalg.norm(g, axis=1).max(), np.linalg.norm(gi, axis=1).max())
    assert f"gradient norm {biggest:.2g}" in leg.get_title().get_text()
    assert "length units" in ax.get_xlabel()


def test_labels_of_nearly_coinciding_agents_do_not_collide(get_model):
    m = get_model("triangle")
    q = np.array([[0.3, 0.3], [0.3005, 0.3], [-0.4, -0.2]])
    ax = plot.plot_configuration(m, q)
    offsets = {t.get_text(): tuple(np.round(t.xyann, 6)) for t in ax.texts if t.get_text() in ("1", "2", "3")}
    assert offsets["1"] != offsets["2"]


def test_clearances_mark_the_closest_approach(get_model):
    import navsym
    from navsym.contact import closest_approach
    from navsym.plot import plot_clearances

    m = get_model("diamond")
    tr = navsym.simulate(m)
    ax = plot_clearances(tr)
    gids = {ln.get_gid() for ln in ax.lines}
    assert {"agent-agent", "agent-obstacle", "agent-boundary", "closest", "contact_tol"} <= gids
    mk = next(ln for ln in ax.lines if ln.get_gid() == "closest")
    ca = closest_approach(tr, ("agent-agent", "agent-obstacle", "agent-boundary"))
    # the marker sits at the localised minimum, at or below every recorded distance
    assert mk.get_ydata()[0] == ca["distance"] <= min(tr.pair_distances.min(), tr.obstacle_distances.min())
