"""navsym.plot: figures render headless and contain the expected artists."""

from __future__ import annotations

import shutil

import matplotlib.pyplot as plt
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
