"""``navsym simulate SCENARIO``: run the closed loop, write the trajectory, figures and a summary."""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import time
from pathlib import Path

from .. import safeset_report
from ..errors import ParameterError
from ..model import build_model
from ..simulate import DEFAULT_CONTACT_TOL, check_arguments, simulate
from ..validate import LIMITS, check_count
from . import _common

FIGURES = ("trajectories", "distances", "phi", "S")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate a scenario; write trajectory, figures (PNG, SVG) and a summary")
    _common.add_scenario_argument(p)
    p.add_argument("--t-final", type=_common.positive, default=20.0, help="end time (default 20)")
    _common.add_output_options(p, "trajectory.npz, trajectory.csv, the figures (PNG, SVG) and the summary")
    p.add_argument("--animate", action="store_true", help="also write animation.gif (and .mp4 if ffmpeg exists)")
    p.add_argument("--rk4", action="store_true", help="fixed-step classical RK4 instead of adaptive RK45")
    p.add_argument("--dt", type=float, default=None, help="RK4 step (with --rk4; default 0.01)")
    p.add_argument("--max-steps", type=_common.count, default=200_000,
                   help="adaptive: give up after this many attempted steps; RK4: refuse more steps "
                        f"(default 200000; at most {LIMITS['steps'].maximum}, {LIMITS['steps'].why})")
    p.add_argument("--rtol", type=float, default=1e-6, help="adaptive relative tolerance (default 1e-6)")
    p.add_argument("--atol", type=float, default=1e-9, help="adaptive absolute tolerance (default 1e-9)")
    p.add_argument("--contact-tol", type=float, default=DEFAULT_CONTACT_TOL,
                   help=f"stop when a distance falls below this (default {DEFAULT_CONTACT_TOL:g})")
    p.add_argument("--no-stop", action="store_true", help="do not stop when converged; run to --t-final")
    p.add_argument("--interpreted", action="store_true", help="use CasADi's SX VM instead of compiling C")
    safeset_report.add_certificate_option(p)
    _common.add_json_option(p)
    p.set_defaults(func=run)


def _out_files(animate: bool) -> list[str]:
    files = ["trajectory.npz", "trajectory.csv", "summary.txt", "summary.json"]
    files += [f"{name}.{ext}" for name in FIGURES for ext in ("png", "svg")]
    if animate:
        files += ["animation.gif", "animation.mp4"]
    return files


class _Progress:
    """A rich progress bar on stderr that appears only once a run has taken more than a second."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.start = time.perf_counter()
        self.bar = None
        self.task = None

    def __call__(self, t: float, t_final: float) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            if time.perf_counter() - self.start < 1.0:
                return
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.bar = Progress(TextColumn("simulating"), BarColumn(), TextColumn("t = {task.completed:.3g}"),
                                TimeElapsedColumn(), console=_common.console(stderr=True), transient=True)
            self.bar.start()
            self.task = self.bar.add_task("sim", total=t_final)
        self.bar.update(self.task, completed=t)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def run(args: argparse.Namespace) -> int:
    sc = _common.scenario_from_args(args)
    if args.dt is not None and not args.rk4:
        raise ParameterError("--dt needs --rk4")
    method = "rk4" if args.rk4 else "adaptive"
    dt = (0.01 if args.dt is None else args.dt) if args.rk4 else None
    options = dict(method=method, dt=dt, rtol=args.rtol, atol=args.atol, contact_tol=args.contact_tol,
                   max_steps=args.max_steps)
    # Every argument is checked before anything is built or written (no empty --out left behind).
    check_count("--max-steps", args.max_steps, LIMITS["steps"], minimum=1,
                bytes_each=8 * (sc.n_agents * sc.dim * 6 + 4 * sc.n_agents + sc.n_agents ** 2))
    check_arguments(args.t_final, **options)
    header = safeset_report.certificate_for(args.certificate, sc)
    with _common.status("building the model", enabled=not args.json):
        model = build_model(sc, backend="interpreted" if args.interpreted else "compiled")
    # Written into a staging directory, moved into place at the end (two runs never mix files).
    out_ctx = (_common.output_dir(args.out, _out_files(args.animate), force=args.force)
               if args.out is not None else contextlib.nullcontext())
    progress = _Progress(enabled=not args.json)
    with out_ctx as staged:
        try:
            tr = simulate(model, t_final=args.t_final, stop_when_converged=not args.no_stop, progress=progress,
                          **options)
            summary = tr.summary()
            text = tr.summary_text()
            if tr.stop_reason in ("contact", "left_workspace") and tr.contact is not None:
                # honest contact: confirmed by a tight re-integration, or called a near miss
                from ..contact import confirm

                kinds = ("agent-boundary",) if tr.contact["kind"] == "agent-boundary" else \
                    ("agent-agent", "agent-obstacle")
                chk = confirm(model, sc.positions, t_final=args.t_final, kinds=kinds, nominal_tol=args.contact_tol,
                              stop_when_converged=not args.no_stop)
                summary["contact_check"] = chk.to_dict()
                text += chk.text() + "\n"
            if header is not None:
                summary["safe_set"] = safeset_report.start_report(header, tr.positions[0])
                text += safeset_report.report_line(summary["safe_set"])
            notes = _write_outputs(tr, staged.path, text, summary, args.animate) if staged is not None else []
        finally:
            progress.close()
    out_dir = None if staged is None else staged.final
    if args.json:
        if out_dir is not None:
            summary = {**summary, "out": str(out_dir)}
            if notes:
                summary["notes"] = notes
        _common.print_json(summary)
    else:
        con = _common.console()
        con.print(text, end="", markup=False, highlight=False)
        if out_dir is not None:
            con.print(f"wrote {out_dir}/: " + ", ".join(sorted(p.name for p in out_dir.iterdir())), markup=False)
        for note in notes:
            con.print(f"note: {note}", markup=False, highlight=False)
    return 0


def _write_outputs(tr, out_dir: Path, text: str, summary: dict, animate: bool) -> list[str]:
    """Write the trajectory, summary and figures; return notes for the user (skipped outputs)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .. import plot

    tr.save(out_dir / "trajectory.npz")
    tr.to_csv(out_dir / "trajectory.csv")
    (out_dir / "summary.txt").write_text(text)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, default=_common._json_default) + "\n")
    notes = []
    for name in FIGURES:
        if name == "trajectories" and tr.scenario.dim != 2:
            fig = plot.plot_projections(tr)  # 3-D: the three coordinate-plane projections
        else:
            fig = getattr(plot, f"plot_{name}")(tr).figure
        plot.save_figure(fig, out_dir / name)
        plt.close(fig)
    if animate:
        if tr.scenario.dim != 2:
            notes.append(f"no animation: it is planar and this scenario has dim = {tr.scenario.dim}")
        else:
            plot.animate(tr, out_dir / "animation.gif")
            if shutil.which("ffmpeg"):
                plot.animate(tr, out_dir / "animation.mp4")
            else:
                notes.append("animation.mp4 not written: ffmpeg is not on PATH (animation.gif was written)")
    return notes
