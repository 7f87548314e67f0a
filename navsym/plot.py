"""Figures of a :class:`~navsym.simulate.Trajectory` (matplotlib; never calls ``plt.show()``).

The layout follows the paper's Figures 3-8: agent paths from primed start
points (1', 2', ...) to numbered final points, formation edges between the
final positions drawn solid (with arrow heads at both ends: information flows
both ways), the other final inter-agent distances dotted, point obstacles and
the sensing radius d; inter-agent distances over time with the line at d and
the contact tolerance.  Every ``plot_*`` function takes an optional ``ax`` and
returns the Axes it drew on.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import NavsymError
from .textsafe import mpl_text

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

    from .trajectory import Trajectory

__all__ = ["plot_trajectories", "plot_distances", "plot_phi", "plot_S", "plot_summary", "animate",
           "save_figure", "agent_colors"]


def _axes(ax: Axes | None, figsize=(5.5, 5.0)) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.figure(figsize=figsize).add_subplot()


def agent_colors(n: int) -> list:
    """One colour per agent (matplotlib's default cycle, repeated if needed)."""
    import matplotlib.pyplot as plt

    cycle = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    return [cycle[i % len(cycle)] for i in range(n)]


def plot_trajectories(tr: Trajectory, ax: Axes | None = None, *, sensing: str = "final",
                      show_boundary: bool | None = None, title: str | None = None) -> Axes:
    """Agent paths, primed start points, numbered final points, edges, obstacles, sensing discs.

    Parameters
    ----------
    tr : Trajectory
    ax : matplotlib Axes, optional
    sensing : {"final", "start", "none"}
        Where to draw each agent's sensing disc of radius d.
    show_boundary : bool, optional
        Draw the workspace circle ||q|| = R (default: when it is within 1.5x the data extent).
    title : str, optional

    Returns
    -------
    Axes
        Artists are labelled (``get_gid()``): "path-<agent>", "edge-<i>-<j>", "distance-<i>-<j>",
        "obstacles", "obstacle-<p1..ps>" (the obstacles' name labels), "sensing-<agent>", "boundary".

    Example
    -------
    >>> ax = plot_trajectories(tr)            # doctest: +SKIP
    """
    from matplotlib.patches import Circle, FancyArrowPatch

    ax = _axes(ax)
    sc = tr.scenario
    if sc.dim != 2:
        raise NavsymError(f"plot_trajectories draws planar scenarios; this one has dim = {sc.dim}")
    names = [mpl_text(nm) for nm in sc.agent_names]  # untrusted: no mathtext
    X = tr.positions
    colors = agent_colors(sc.n_agents)
    final = X[-1]
    edge_pairs = {frozenset((i, j)) for i, j, _ in sc.edges}
    for i in range(sc.n_agents):
        for j in range(i + 1, sc.n_agents):
            if frozenset((i, j)) in edge_pairs:
                continue
            (ln,) = ax.plot(final[[i, j], 0], final[[i, j], 1], ls=":", color="0.45", lw=1.0, zorder=1)
            ln.set_gid(f"distance-{names[i]}-{names[j]}")
    for i, j, _ in sc.edges:
        arrow = FancyArrowPatch(final[i], final[j], arrowstyle="<|-|>", mutation_scale=10, color="0.15",
                                lw=1.3, shrinkA=4, shrinkB=4, zorder=2)
        arrow.set_gid(f"edge-{names[i]}-{names[j]}")
        ax.add_patch(arrow)
    for i in range(sc.n_agents):
        (ln,) = ax.plot(X[:, i, 0], X[:, i, 1], color=colors[i], lw=1.6, label=f"agent {names[i]}", zorder=3)
        ln.set_gid(f"path-{names[i]}")
        ax.plot(*X[0, i], "o", mfc="white", mec=colors[i], ms=6, zorder=4)
        ax.plot(*final[i], "o", color=colors[i], ms=6, zorder=4)
        ax.annotate(f"{names[i]}'", X[0, i], xytext=(5, 5), textcoords="offset points", color=colors[i])
        ax.annotate(names[i], final[i], xytext=(5, -11), textcoords="offset points", color=colors[i],
                    fontweight="bold")
        centre = {"final": final[i], "start": X[0, i]}.get(sensing)
        if centre is not None:
            disc = Circle(centre, sc.d, fill=False, ls="--", lw=0.7, color=colors[i], alpha=0.6)
            disc.set_gid(f"sensing-{names[i]}")
            ax.add_patch(disc)
    if sc.n_obstacles:
        (obs,) = ax.plot(sc.obstacles[:, 0], sc.obstacles[:, 1], "ks", ms=5, label="obstacles", zorder=5)
        obs.set_gid("obstacles")
        for p, name in zip(sc.obstacles, sc.obstacle_names):
            ax.annotate(name, p, xytext=(4, -10), textcoords="offset points", fontsize=8,
                        color="0.2").set_gid(f"obstacle-{name}")
    pts = np.vstack([X.reshape(-1, 2), sc.obstacles]) if sc.n_obstacles else X.reshape(-1, 2)
    lo, hi = pts.min(axis=0) - sc.d, pts.max(axis=0) + sc.d
    extent = float(np.max(np.abs(np.vstack([lo, hi]))))
    if show_boundary is None:
        show_boundary = sc.R <= 1.5 * extent
    if show_boundary:
        b = Circle((0.0, 0.0), sc.R, fill=False, color="0.6", lw=1.0)
        b.set_gid("boundary")
        ax.add_patch(b)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: k = {sc.k:g}, d = {sc.d:g} ({tr.stop_reason} "
                 f"at t = {tr.t_end:.3g})")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_distances(tr: Trajectory, ax: Axes | None = None, *, obstacles: bool = False,
                   title: str | None = None) -> Axes:
    """Every inter-agent distance over time, with lines at d and at the contact tolerance.

    Parameters
    ----------
    obstacles : bool
        Also draw each agent's distance to its nearest obstacle (dashed).

    Returns
    -------
    Axes
        Distance lines have gid "d-<i>-<j>" (and "obs-<agent>"); the reference lines "d" and "contact_tol".
    """
    ax = _axes(ax, figsize=(6.0, 3.8))
    sc = tr.scenario
    names = [mpl_text(nm) for nm in sc.agent_names]  # untrusted: no mathtext
    edge_pairs = {frozenset((i, j)) for i, j, _ in sc.edges}
    for p, (i, j) in enumerate(tr.pairs):
        style = "-" if frozenset((i, j)) in edge_pairs else ":"
        (ln,) = ax.plot(tr.times, tr.pair_distances[:, p], ls=style, lw=1.5,
                        label=f"d{names[i]}{names[j]}" if max(len(names[i]), len(names[j])) == 1
                        else f"d({names[i]},{names[j]})")
        ln.set_gid(f"d-{names[i]}-{names[j]}")
    if obstacles and sc.n_obstacles:
        colors = agent_colors(sc.n_agents)
        for i in range(sc.n_agents):
            (ln,) = ax.plot(tr.times, tr.obstacle_distances[:, i, :].min(axis=1), ls="--", lw=1.0,
                            color=colors[i], label=f"agent {names[i]} - nearest obstacle")
            ln.set_gid(f"obs-{names[i]}")
    ref = ax.axhline(sc.d, color="k", lw=0.8, ls="--", label=f"d = {sc.d:g}")
    ref.set_gid("d")
    tol = ax.axhline(tr.contact_tol, color="r", lw=0.8, ls="-.", label=f"contact tol {tr.contact_tol:g}")
    tol.set_gid("contact_tol")
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("t")
    ax.set_ylabel("distance")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: inter-agent distances (k = {sc.k:g})")
    ax.legend(loc="best", fontsize="small", ncol=2)
    return ax


def plot_phi(tr: Trajectory, ax: Axes | None = None, *, log: bool = True, title: str | None = None) -> Axes:
    """phi(t) along the run (log scale by default), with its increases (if any) marked."""
    ax = _axes(ax, figsize=(6.0, 3.5))
    sc = tr.scenario
    (ln,) = ax.plot(tr.times, tr.phi, color="C0", lw=1.5, label="phi")
    ln.set_gid("phi")
    for e in tr.phi_increases():
        span = ax.axvspan(e["t_start"], e["t_end"], color="r", alpha=0.15, lw=0)
        span.set_gid("phi-increase")
    if log and np.all(tr.phi > 0):
        ax.set_yscale("log")
    ax.set_xlabel("t")
    ax.set_ylabel("phi")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: phi(t), monotone: "
                 f"{'yes' if tr.phi_monotone else 'no (increases shaded)'}")
    return ax


def plot_S(tr: Trajectory, ax: Axes | None = None, *, title: str | None = None) -> Axes:
    """S(t) = sum_i <grad_i phi, grad_i phi_i> (phi' = -K S) with the zero line (symlog scale)."""
    ax = _axes(ax, figsize=(6.0, 3.5))
    sc = tr.scenario
    (ln,) = ax.plot(tr.times, tr.S, color="C1", lw=1.5, label="S")
    ln.set_gid("S")
    ax.axhline(0.0, color="k", lw=0.8)
    scale = float(np.nanmax(np.abs(tr.S))) if tr.S.size else 1.0
    ax.set_yscale("symlog", linthresh=max(scale * 1e-6, 1e-300))
    ax.set_xlabel("t")
    ax.set_ylabel("S")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: S(t) = -phi'/K")
    return ax


def plot_summary(tr: Trajectory):
    """A 2x2 figure: trajectories, distances, phi, S.  Returns the Figure."""
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 2, figsize=(11, 8.5))
    plot_trajectories(tr, axs[0, 0])
    plot_distances(tr, axs[0, 1])
    plot_phi(tr, axs[1, 0])
    plot_S(tr, axs[1, 1])
    fig.tight_layout()
    return fig


def save_figure(fig_or_ax, path: str | Path, formats: tuple[str, ...] = ("png", "svg"), dpi: int = 150) -> list[Path]:
    """Save a figure (or an Axes' figure) as ``path.<fmt>`` for each format; returns the files."""
    fig = getattr(fig_or_ax, "figure", fig_or_ax)
    base = Path(path)
    out = []
    for fmt in formats:
        p = base.with_suffix("." + fmt)
        with warnings.catch_warnings():  # a name in a script the font lacks: a box, not a stderr line
            warnings.filterwarnings("ignore", message="Glyph .* missing from font", category=UserWarning)
            fig.savefig(p, dpi=dpi, bbox_inches="tight")
        out.append(p)
    return out


def animate(tr: Trajectory, path: str | Path, *, fps: int = 15, duration: float = 5.0, dpi: int = 72) -> Path:
    """Animate the agents along the run and save it as GIF (pillow) or MP4 (ffmpeg).

    The run is resampled to ``fps * duration`` evenly spaced times (linear interpolation of
    the recorded states).

    Raises
    ------
    NavsymError
        For an unknown suffix, or ``.mp4`` without ffmpeg on PATH.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    p = Path(path)
    if p.suffix == ".gif":
        writer = PillowWriter(fps=fps)
    elif p.suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise NavsymError("writing .mp4 needs ffmpeg on PATH; use a .gif path instead")
        writer = FFMpegWriter(fps=fps)
    else:
        raise NavsymError(f"animation path must end in .gif or .mp4, got {p.name!r}")
    sc = tr.scenario
    n_frames = max(2, int(fps * duration))
    ts = np.linspace(tr.times[0], tr.times[-1], n_frames)
    X = np.stack([np.stack([np.interp(ts, tr.times, tr.positions[:, i, a]) for a in range(sc.dim)], axis=1)
                  for i in range(sc.n_agents)], axis=1)
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot()
    plot_trajectories(tr, ax, sensing="none")
    for ln in ax.lines:
        if (ln.get_gid() or "").startswith("path-"):
            ln.set_alpha(0.25)
    colors = agent_colors(sc.n_agents)
    dots = [ax.plot([], [], "o", color=colors[i], ms=8)[0] for i in range(sc.n_agents)]
    from matplotlib.patches import Circle

    discs = [ax.add_patch(Circle(X[0, i], sc.d, fill=False, ls="--", color=colors[i])) for i in range(sc.n_agents)]
    label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top")

    def frame(k: int):
        for i in range(sc.n_agents):
            dots[i].set_data([X[k, i, 0]], [X[k, i, 1]])
            discs[i].center = X[k, i]
        label.set_text(f"t = {ts[k]:.2f}")
        return [*dots, *discs, label]

    anim = FuncAnimation(fig, frame, frames=n_frames, blit=False)
    anim.save(p, writer=writer, dpi=dpi)
    plt.close(fig)
    return p
