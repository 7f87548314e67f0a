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

__all__ = ["plot_trajectories", "plot_projections", "plot_configuration", "plot_distances", "plot_clearances",
           "plot_phi", "plot_S", "plot_summary", "animate",
           "save_figure", "agent_colors"]


def _axes(ax: Axes | None, figsize=(5.5, 5.0)) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.figure(figsize=figsize).add_subplot()


def agent_colors(n: int) -> list:
    """One colour per agent (matplotlib's default cycle, repeated if needed).

    Parameters
    ----------
    n : int
        The number of agents.
    """
    import matplotlib.pyplot as plt

    cycle = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    return [cycle[i % len(cycle)] for i in range(n)]


def plot_trajectories(tr: Trajectory, ax: Axes | None = None, *, sensing: str = "final",
                      show_boundary: bool | None = None, title: str | None = None,
                      plane: tuple[int, int] = (0, 1)) -> Axes:
    """Agent paths, primed start points, numbered final points, edges, obstacles, sensing discs.

    3-D runs are drawn as their projection onto the coordinate plane ``plane`` (the sensing
    spheres and the workspace ball project to the circles drawn); :func:`plot_projections`
    draws all three.

    Parameters
    ----------
    tr : Trajectory
    ax : matplotlib Axes, optional
    sensing : {"final", "start", "none"}
        Where to draw each agent's sensing disc of radius d.
    show_boundary : bool, optional
        Draw the workspace circle ||q|| = R (default: when it is within 1.5x the data extent).
    title : str, optional
    plane : (int, int)
        The coordinates drawn (default (0, 1): x and y).

    Returns
    -------
    Axes
        Artists are labelled (``get_gid()``): "path-<agent>", "edge-<i>-<j>", "distance-<i>-<j>",
        "obstacles", "obstacle-<p1..ps>" (the obstacles' name labels), "sensing-<agent>", "boundary".

    Example
    -------
    >>> import navsym
    >>> tr = navsym.simulate(navsym.build_model(navsym.load_scenario("triangle")), t_final=5.0)
    >>> ax = plot_trajectories(tr)
    >>> len([a for a in ax.get_children() if (a.get_gid() or '').startswith('path-')])
    3
    """
    from matplotlib.patches import Circle, FancyArrowPatch

    ax = _axes(ax)
    sc = tr.scenario
    a0, a1 = plane
    if not (0 <= a0 < sc.dim and 0 <= a1 < sc.dim and a0 != a1):
        raise NavsymError(f"plane must name two different coordinates of a {sc.dim}-D scenario, got {plane}")
    if sc.n_agents > LARGE_N and sc.dim == 2:
        return _trajectories_large(tr, ax, title)
    names = [mpl_text(nm) for nm in sc.agent_names]  # untrusted: no mathtext
    X = tr.positions[..., [a0, a1]]
    obstacles = sc.obstacles[:, [a0, a1]] if sc.n_obstacles else np.zeros((0, 2))
    colors = agent_colors(sc.n_agents)
    final = X[-1]
    edge_pairs = {frozenset((i, j)) for i, j, _ in sc.edges}
    handles = []
    from matplotlib.lines import Line2D

    for i in range(sc.n_agents):
        for j in range(i + 1, sc.n_agents):
            if frozenset((i, j)) in edge_pairs:
                continue
            (ln,) = ax.plot(final[[i, j], 0], final[[i, j], 1], ls=":", color="0.45", lw=1.0, zorder=1)
            ln.set_gid(f"distance-{names[i]}-{names[j]}")
            if len(handles) == 0:
                handles.append(Line2D([], [], ls=":", color="0.45", label="final distance (not an edge)"))
    for i, j, _ in sc.edges:
        arrow = FancyArrowPatch(final[i], final[j], arrowstyle="<|-|>", mutation_scale=10, color="0.15",
                                lw=1.3, shrinkA=4, shrinkB=4, zorder=2)
        arrow.set_gid(f"edge-{names[i]}-{names[j]}")
        ax.add_patch(arrow)
    if sc.edges:
        handles.append(Line2D([], [], color="0.15", lw=1.3, label="formation edge (final)"))
    for i in range(sc.n_agents):
        (ln,) = ax.plot(X[:, i, 0], X[:, i, 1], color=colors[i], lw=1.6, label=f"agent {names[i]}", zorder=3)
        ln.set_gid(f"path-{names[i]}")
        handles.append(ln)
        ax.plot(*X[0, i], "o", mfc="white", mec=colors[i], ms=6, zorder=4)
        ax.plot(*final[i], "o", color=colors[i], ms=6, zorder=4)
        centre = {"final": final[i], "start": X[0, i]}.get(sensing)
        if centre is not None:
            disc = Circle(centre, sc.d, fill=False, ls="--", lw=0.7, color=colors[i], alpha=0.6)
            disc.set_gid(f"sensing-{names[i]}")
            ax.add_patch(disc)
    ext = float(np.ptp(np.vstack([X.reshape(-1, 2), obstacles]), axis=0).max()) + 2 * sc.d
    _label_points(ax, X[0], [f"{n}'" for n in names], base=7.0, extent=ext)
    _label_points(ax, final, names, base=9.0, bold=True, extent=ext)
    handles += [Line2D([], [], marker="o", mfc="white", mec="0.2", ls="", label="start (1', 2', ...)"),
                Line2D([], [], marker="o", color="0.2", ls="", label="end (1, 2, ...)")]
    if sensing in ("final", "start"):
        handles.append(Line2D([], [], ls="--", lw=0.7, color="0.3", label=f"sensing radius d = {sc.d:g} ({sensing})"))
    if sc.n_obstacles:
        (obs,) = ax.plot(obstacles[:, 0], obstacles[:, 1], "ks", ms=5, label="obstacles", zorder=5)
        obs.set_gid("obstacles")
        handles.append(obs)
        for p, name in zip(obstacles, sc.obstacle_names):
            ax.annotate(name, p, xytext=(4, -10), textcoords="offset points", fontsize=8,
                        color="0.2").set_gid(f"obstacle-{name}")
    pts = np.vstack([X.reshape(-1, 2), obstacles]) if sc.n_obstacles else X.reshape(-1, 2)
    lo, hi = pts.min(axis=0) - sc.d, pts.max(axis=0) + sc.d
    extent = float(np.max(np.abs(np.vstack([lo, hi]))))
    if show_boundary is None:
        show_boundary = sc.R <= 1.5 * extent
    if show_boundary:
        b = Circle((0.0, 0.0), sc.R, fill=False, color="0.6", lw=1.0)
        b.set_gid("boundary")
        ax.add_patch(b)
        handles.append(Line2D([], [], color="0.6", lw=1.0, label=f"workspace boundary R = {sc.R:g}"))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel(f"{'xyz'[a0]} (length units of R)")
    ax.set_ylabel(f"{'xyz'[a1]} (length units of R)")
    proj = "" if sc.dim == 2 else f", projection on {'xyz'[a0]}-{'xyz'[a1]}"
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: k = {sc.k:g}, d = {sc.d:g} ({tr.stop_reason} "
                 f"at t = {tr.t_end:.3g}{proj})", fontsize=10)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    return ax


def plot_projections(tr: Trajectory, title: str | None = None):
    """A 3-D run as its three coordinate-plane projections (x-y, x-z, y-z) side by side.

    Parameters
    ----------
    tr : Trajectory
        A run of :func:`navsym.simulate`.
    title : str, optional
        The figure's title (default: the scenario, its k and how the run stopped).

    Returns
    -------
    Figure
    """
    import matplotlib.pyplot as plt

    if tr.scenario.dim != 3:
        raise NavsymError(f"plot_projections is for 3-D runs; this one has dim = {tr.scenario.dim}")
    fig, axs = plt.subplots(1, 3, figsize=(17, 5.2))
    for ax, plane in zip(axs, ((0, 1), (0, 2), (1, 2))):
        plot_trajectories(tr, ax, plane=plane, title=f"projection on {'xyz'[plane[0]]}-{'xyz'[plane[1]]}")
        if plane != (1, 2):
            ax.get_legend().remove()
    fig.suptitle(title if title is not None else f"{tr.scenario.name}: k = {tr.scenario.k:g} ({tr.stop_reason} at "
                 f"t = {tr.t_end:.3g})")
    fig.tight_layout()
    return fig


LARGE_N = 30
"""Above this many agents the figures draw collections without per-agent labels or legends."""


def _trajectories_large(tr: Trajectory, ax: Axes, title: str | None) -> Axes:
    """Paths, start and final points and formation edges of many agents (no labels, no legend)."""
    from matplotlib.collections import LineCollection

    sc, X = tr.scenario, tr.positions
    # At most ~200 points per path (the figure's resolution), always with both ends.
    keep = np.unique(np.r_[np.linspace(0, len(X) - 1, min(len(X), 200)).astype(int), len(X) - 1])
    ax.add_collection(LineCollection(X[keep].transpose(1, 0, 2), colors="C0", lw=0.6, alpha=0.7))
    E = np.array([(i, j) for i, j, _ in sc.edges], dtype=int).reshape(-1, 2)
    ax.add_collection(LineCollection(X[-1][E], colors="0.15", lw=0.5))
    ax.plot(X[0, :, 0], X[0, :, 1], "o", mfc="white", mec="C0", ms=2)
    ax.plot(X[-1, :, 0], X[-1, :, 1], "o", color="C0", ms=2)
    if sc.n_obstacles:
        ax.plot(sc.obstacles[:, 0], sc.obstacles[:, 1], "ks", ms=3)
    pts = X.reshape(-1, 2)
    lo, hi = pts.min(axis=0) - sc.d, pts.max(axis=0) + sc.d
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: {sc.n_agents} agents, k = {sc.k:g} "
                 f"({tr.stop_reason} at t = {tr.t_end:.3g})")
    return ax


def plot_distances(tr: Trajectory, ax: Axes | None = None, *, obstacles: bool = False,
                   title: str | None = None) -> Axes:
    """Every inter-agent distance over time, with lines at d and at the contact tolerance.

    Parameters
    ----------
    tr : Trajectory
        A run of :func:`navsym.simulate`.
    ax : Axes, optional
        Draw into these axes (default: a new figure).
    obstacles : bool
        Also draw each agent's distance to its nearest obstacle (dashed).
    title : str, optional
        The axes' title.

    Returns
    -------
    Axes
        Distance lines have gid "d-<i>-<j>" (and "obs-<agent>"); the reference lines "d" and "contact_tol".
    """
    ax = _axes(ax, figsize=(6.0, 3.8))
    sc = tr.scenario
    names = [mpl_text(nm) for nm in sc.agent_names]  # untrusted: no mathtext
    edge_pairs = {frozenset((i, j)) for i, j, _ in sc.edges}
    if sc.n_agents > LARGE_N:  # one line per pair and a legend are unreadable: the minimum instead
        if tr.pair_distances.size:
            ax.plot(tr.times, tr.pair_distances.min(axis=1), lw=1.5, label="min agent-agent distance")
    for p, (i, j) in enumerate(tr.pairs if sc.n_agents <= LARGE_N else ()):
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
    top = max(float(np.nanmax(tr.pair_distances)) if tr.pair_distances.size else sc.d, sc.d)
    ax.set_ylim(bottom=0.0, top=1.05 * top)  # every curve and both reference lines inside
    ax.set_xlabel("t (time units of 1/K)")
    ax.set_ylabel("distance (length units of R)")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: inter-agent distances (k = {sc.k:g})")
    ax.legend(loc="best", fontsize="small", ncol=2)
    return ax


def plot_clearances(tr: Trajectory, ax: Axes | None = None, *, closest: dict | None = None,
                    title: str | None = None) -> Axes:
    """Smallest agent-agent, agent-obstacle and agent-boundary distances over time (log scale),
    with the closest approach marked.

    Parameters
    ----------
    tr : Trajectory
        The run.
    ax : Axes, optional
        Where to draw (a new figure's axes by default).
    closest : dict, optional
        A closest approach (:func:`navsym.contact.closest_approach` or a
        :meth:`~navsym.contact.ContactCheck.to_dict`); default: the run's own closest approach of
        every kind, localised on its dense output.
    title : str, optional
        The axes' title.

    Returns
    -------
    Axes
        Lines with gid "agent-agent", "agent-obstacle", "agent-boundary"; the marker "closest".
    """
    from .contact import closest_approach

    ax = _axes(ax, figsize=(6.0, 3.8))
    sc = tr.scenario
    series = []
    if tr.pair_distances.size:
        series.append(("agent-agent", tr.pair_distances.min(axis=1)))
    if sc.n_obstacles:
        series.append(("agent-obstacle", tr.obstacle_distances.reshape(len(tr.times), -1).min(axis=1)))
    Q = tr.positions.reshape(len(tr.times), sc.n_agents, sc.dim)
    series.append(("agent-boundary", sc.R - np.linalg.norm(Q, axis=2).max(axis=1)))
    floor = 1e-12  # the log axis: distances below are drawn at the floor
    for label, y in series:
        (ln,) = ax.plot(tr.times, np.maximum(y, floor), lw=1.5, label=f"smallest {label} distance")
        ln.set_gid(label)
    given = closest is not None
    if closest is None:
        try:
            closest = closest_approach(tr, ("agent-agent", "agent-obstacle", "agent-boundary"))
        except Exception:  # noqa: BLE001 - a reloaded run without dense output: no marker
            closest = None
    if closest is not None:
        (mk,) = ax.plot([closest["time"]], [max(closest["distance"], floor)], "kv", ms=8,
                        label=f"closest approach {closest['distance']:.3g} ({mpl_text(closest['label'])}"
                              + ("; confirmed run)" if given else ")"))
        mk.set_gid("closest")
    tol = ax.axhline(tr.contact_tol, color="r", lw=0.8, ls="-.", label=f"contact tol {tr.contact_tol:g}")
    tol.set_gid("contact_tol")
    ax.set_yscale("log")
    ax.set_xlabel("t (time units of 1/K)")
    ax.set_ylabel("distance (length units of R)")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: clearances (k = {sc.k:g})")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_phi(tr: Trajectory, ax: Axes | None = None, *, log: bool = True, title: str | None = None) -> Axes:
    """phi(t) along the run (log scale by default), with its increases (if any) marked.

    Parameters
    ----------
    tr : Trajectory
        A run of :func:`navsym.simulate`.
    ax : Axes, optional
        Draw into these axes (default: a new figure).
    log : bool
        Logarithmic phi axis.
    title : str, optional
        The axes' title.

    Returns
    -------
    Axes
    """
    ax = _axes(ax, figsize=(6.0, 3.5))
    sc = tr.scenario
    (ln,) = ax.plot(tr.times, tr.phi, color="C0", lw=1.5, label="phi")
    ln.set_gid("phi")
    for e in tr.phi_increases():
        span = ax.axvspan(e["t_start"], e["t_end"], color="r", alpha=0.15, lw=0)
        span.set_gid("phi-increase")
    if log and np.all(tr.phi > 0):
        ax.set_yscale("log")
    ax.set_xlabel("t (time units of 1/K)")
    ax.set_ylabel("phi (dimensionless)")
    ax.legend(handles=[ln] + ([ax.patches[0]] if ax.patches else []),
              labels=["phi(t)"] + (["phi increasing"] if ax.patches else []), loc="best", fontsize="small")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: phi(t), monotone: "
                 f"{'yes' if tr.phi_monotone else 'no (increases shaded)'}")
    return ax


def plot_S(tr: Trajectory, ax: Axes | None = None, *, title: str | None = None) -> Axes:
    """S(t) = sum_i <grad_i phi, grad_i phi_i> (phi' = -K S) with the zero line (symlog scale).

    Parameters
    ----------
    tr : Trajectory
        A run of :func:`navsym.simulate`.
    ax : Axes, optional
        Draw into these axes (default: a new figure).
    title : str, optional
        The axes' title.

    Returns
    -------
    Axes
    """
    ax = _axes(ax, figsize=(6.0, 3.5))
    sc = tr.scenario
    (ln,) = ax.plot(tr.times, tr.S, color="C1", lw=1.5, label="S")
    ln.set_gid("S")
    ax.axhline(0.0, color="k", lw=0.8, label="S = 0")
    scale = float(np.nanmax(np.abs(tr.S))) if tr.S.size and np.isfinite(tr.S).any() else 1.0
    # Linear within 1e-3 of the largest |S| (no empty decades around 0, no crowded tick labels).
    ax.set_yscale("symlog", linthresh=max(scale * 1e-3, 1e-300), linscale=0.5)
    neg = tr.S < 0
    if neg.any():
        ax.fill_between(tr.times, 0, 1, where=neg, color="r", alpha=0.12, transform=ax.get_xaxis_transform(),
                        label="S < 0 (phi increasing)")
    ax.set_xlabel("t (time units of 1/K)")
    ax.set_ylabel("S (symlog)")
    ax.legend(loc="best", fontsize="small")
    ax.set_title(title if title is not None else f"{mpl_text(sc.name)}: S(t) = -phi'/K")
    return ax


def plot_summary(tr: Trajectory, trajectories: bool = True):
    """A 2x2 figure: trajectories, distances, phi, S; with ``trajectories=False`` the three time
    series in one row (for a report that shows the paths in a figure of their own).

    Parameters
    ----------
    tr : Trajectory
        A run of :func:`navsym.simulate`.
    trajectories : bool
        Include the trajectories panel.

    Returns
    -------
    Figure
    """
    import matplotlib.pyplot as plt

    if trajectories:
        fig, axs = plt.subplots(2, 2, figsize=(12, 8.5))
        plot_trajectories(tr, axs[0, 0])
        rest = (axs[0, 1], axs[1, 0], axs[1, 1])
    else:
        fig, rest = plt.subplots(1, 3, figsize=(16, 4))
    plot_distances(tr, rest[0])
    plot_phi(tr, rest[1])
    plot_S(tr, rest[2])
    fig.tight_layout()
    return fig


def save_figure(fig_or_ax, path: str | Path, formats: tuple[str, ...] = ("png", "svg"), dpi: int = 150) -> list[Path]:
    """Save a figure (or an Axes' figure) as ``path.<fmt>`` for each format; returns the files.

    Parameters
    ----------
    fig_or_ax : Figure or Axes
        What to save (an Axes saves its whole figure).
    path : str or Path
        The file name without the format's suffix.
    formats : tuple of str
        Matplotlib formats, e.g. ``("png", "svg")``.
    dpi : int
        Resolution of raster formats.

    Returns
    -------
    list of Path
    """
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

    Parameters
    ----------
    tr : Trajectory
        A run of :func:`navsym.simulate`.
    path : str or Path
        The file to write; its suffix (``.gif`` or ``.mp4``) picks the writer.
    fps : int
        Frames per second.
    duration : float
        Length of the animation in seconds.
    dpi : int
        Resolution of the frames.

    Returns
    -------
    Path
        The file written.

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


def plot_configuration(model, q: np.ndarray, ax: Axes | None = None, title: str | None = None,
                       axes: tuple[int, int] = (0, 1)) -> Axes:
    """One configuration with the two gradients the decrease condition compares.

    Agents (named as in the scenario), formation edges, obstacles with their sensing discs of
    radius d, the workspace boundary, and at every agent the arrows -grad_i phi (the centralized
    descent direction) and -grad_i phi_i (the controller's direction), drawn on one common scale
    that the legend states (arrow length per unit of gradient), so lengths compare across agents
    and between the two fields.  3-D scenarios are projected onto the coordinate plane ``axes``.

    Parameters
    ----------
    model : NavModel
        With the k of the configuration (``model.with_k(k)``).
    q : ndarray, shape (N, n)
    ax : matplotlib Axes, optional
    title : str, optional
    axes : (int, int)
        The coordinates drawn (default x, y).

    Returns
    -------
    Axes
        Artist gids: "agents", "edge-<i>-<j>", "obstacles", "sensing-<p>", "boundary",
        "grad_phi", "grad_phi_i".

    Example
    -------
    >>> import navsym
    >>> model = navsym.build_model(navsym.load_scenario("triangle"))
    >>> ax = plot_configuration(model, model.scenario.positions)
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    if ax is None:
        _, ax = plt.subplots(figsize=(5.5, 5.5))
    sc = model.scenario
    a0, a1 = axes
    lab = "xyz"
    Q = np.asarray(q, dtype=float).reshape(sc.n_agents, sc.dim)
    b = Circle((0, 0), sc.R, fill=False, color="0.3", lw=1)
    b.set_gid("boundary")
    ax.add_patch(b)
    handles = [Line2D([], [], color="0.3", lw=1, label=f"workspace boundary ||q|| = R = {sc.R:g}")]
    for name, p in zip(sc.obstacle_names, sc.obstacles):
        disc = Circle((p[a0], p[a1]), sc.d, color="tab:red", alpha=0.08, lw=0)
        disc.set_gid(f"sensing-{name}")
        ax.add_patch(disc)
        ax.annotate(name, (p[a0], p[a1]), textcoords="offset points", xytext=(5, -11), fontsize=8, color="tab:red")
    if sc.n_obstacles:
        (obs,) = ax.plot(sc.obstacles[:, a0], sc.obstacles[:, a1], "x", color="tab:red", ms=7, mew=2)
        obs.set_gid("obstacles")
        handles += [Line2D([], [], color="tab:red", marker="x", ls="", mew=2, label="obstacle"),
                    plt.Rectangle((0, 0), 1, 1, color="tab:red", alpha=0.15,
                                  label=f"obstacle sensing disc (d = {sc.d:g})")]
    for i, j, _ in sc.edges:
        (ln,) = ax.plot([Q[i, a0], Q[j, a0]], [Q[i, a1], Q[j, a1]], "-", color="0.5", lw=1.2)
        ln.set_gid(f"edge-{sc.agent_names[i]}-{sc.agent_names[j]}")
    if sc.edges:
        handles.append(Line2D([], [], color="0.5", lw=1.2, label="formation edge"))
    try:
        g = model.grad_phi(Q)
        gi = np.array([model.grad_phi_i(Q, i) for i in range(sc.n_agents)])
    except NavsymError:
        g = gi = np.zeros_like(Q)
    span = max(float(np.ptp(Q[:, a0])), float(np.ptp(Q[:, a1])), 4 * sc.d)
    biggest = max(float(np.linalg.norm(g[:, [a0, a1]], axis=1).max()),
                  float(np.linalg.norm(gi[:, [a0, a1]], axis=1).max()), 1e-300)
    L = 0.25 * span / biggest  # one scale for both fields: lengths compare
    for vec, color, label, gid in ((-g, "tab:blue", r"$-\nabla_i\varphi$", "grad_phi"),
                                   (-gi, "tab:green", r"$-\nabla_i\varphi_i$", "grad_phi_i")):
        qv = ax.quiver(Q[:, a0], Q[:, a1], vec[:, a0] * L, vec[:, a1] * L, angles="xy", scale_units="xy", scale=1,
                       color=color, width=0.006)
        qv.set_gid(gid)
        handles.append(Line2D([], [], color=color, lw=2, label=label))
    (pts,) = ax.plot(Q[:, a0], Q[:, a1], "o", color="k", ms=6)
    pts.set_gid("agents")
    handles.append(Line2D([], [], color="k", marker="o", ls="", label="agent"))
    pad = 0.2 * span + sc.d
    _label_points(ax, Q[:, [a0, a1]], [mpl_text(nm) for nm in sc.agent_names], extent=span + 2 * pad)
    ax.set_xlim(Q[:, a0].min() - pad, Q[:, a0].max() + pad)
    ax.set_ylim(Q[:, a1].min() - pad, Q[:, a1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{lab[a0]} (length units of R)")
    ax.set_ylabel(f"{lab[a1]} (length units of R)")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7,
              title=f"arrows: {0.25 * span:.2g} length = gradient norm {biggest:.2g}", title_fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def _label_points(ax: Axes, P: np.ndarray, names: list[str], base: float = 6.0, bold: bool = False,
                  extent: float | None = None) -> None:
    """Name every point, pushing labels of points that nearly coincide apart (no collisions).

    Points closer than about a label's size (5 % of the plotted ``extent``, default the points'
    own spread) get offsets fanned out around the circle instead of one shared offset.
    """
    span = extent if extent is not None else max(float(np.ptp(P[:, 0])), float(np.ptp(P[:, 1])), 1e-12)
    close = 0.05 * span
    placed: list[int] = []
    for i, name in enumerate(names):
        crowd = [j for j in placed if np.linalg.norm(P[i] - P[j]) < close]
        angle = np.pi / 4 + 2 * np.pi * len(crowd) / 6
        r = base + 4 * len(crowd)
        ax.annotate(name, P[i], textcoords="offset points", xytext=(r * np.cos(angle), r * np.sin(angle)),
                    fontsize=9, ha="center", va="center", fontweight="bold" if bold else "normal")
        placed.append(i)
