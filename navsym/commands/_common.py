"""Helpers shared by the CLI subcommands, and the options every command spells the same way.

The shared options are defined here once (:data:`OPTIONS`): ``--epsilon``, ``--delta``,
``--grad-floor``, ``--samples``, ``--starts``, ``--seed``, ``--k``, ``--out``, ``--force``,
``--json``.  A command adds the groups it uses (:func:`add_scenario_argument`,
:func:`add_region_options`, :func:`add_search_options`, :func:`add_output_options`,
:func:`add_json_option`); names, defaults, help and meaning are then the same in every command,
and ``tests/test_options.py`` checks it over all of them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console

from .. import interrupt
from ..errors import ScenarioError
from ..fsout import (  # noqa: F401  (re-exported: the commands' one atomic writer)
    _CREATED,
    OutputExistsError,
    StagedDir,
    output_dir,
    output_file,
    prepare_out_dir,
    remove_empty_created,
)
from ..scenario import Scenario, load_scenario
from ..validate import LIMITS, MAX_SECONDS, check_count, check_seed, sample_bytes

#: Defaults of the shared options (None: derived from the scenario, as the help says).
DEFAULT_SAMPLES = 4096
DEFAULT_STARTS = 8
DEFAULT_SEED = 0

#: Seconds one IPOPT start costs at most on the built-ins (for the estimate in --starts errors).
SECONDS_PER_START = 0.1


def count(text: str) -> int:
    """argparse type: a non-negative integer, also written as 1e3 (bounds come later, by flag)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not (math.isfinite(v) and v.is_integer()):
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return int(v)


def number(text: str) -> float:
    """argparse type: a finite real number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def nonnegative(text: str) -> float:
    """argparse type: a finite number >= 0."""
    v = number(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    v = number(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return v


def add_region_options(p: argparse.ArgumentParser, scenario_free: bool = False) -> None:
    """--epsilon, --delta, --grad-floor (and --gamma-floor, --box): the region searched.

    ``scenario_free`` (audit: every built-in at once) states the default as the number d / 10
    is for the built-ins (d = 0.2), since no single scenario fixes d.
    """
    if scenario_free:
        p.add_argument("--epsilon", type=positive, default=0.02,
                       help="clearance between agents, to obstacles and to the boundary (default d/10 = 0.02, "
                            "d = 0.2 in every built-in)")
    else:
        p.add_argument("--epsilon", type=nonnegative, default=None,
                       help="clearance between agents, to obstacles and to the boundary (default d/10)")
        p.add_argument("--delta", type=positive, default=None,
                       help="floor delta^2 on every edge label ||q_i - q_j - c_ij||^2 (default: no floor)")
        p.add_argument("--grad-floor", type=positive, default=None,
                       help="floor on ||grad_i gamma_di|| for every agent with edges (default: no floor)")
        p.add_argument("--gamma-floor", type=positive, default=None, help="floor on gamma_d (default: no floor)")
        p.add_argument("--box", type=number, nargs=2, metavar=("LO", "HI"), default=None,
                       help="every coordinate in [LO, HI] (default: no box)")
        p.add_argument("--boundary-clearance", type=nonnegative, default=None, metavar="B",
                       help="every agent at least B inside the workspace boundary (default: epsilon; B >= d "
                            "switches the boundary term off, so the certifier works in relative coordinates)")


def seconds(text: str) -> float:
    """argparse type: a time budget in seconds, 0 <= S <= MAX_SECONDS (a week)."""
    v = nonnegative(text)
    if v > MAX_SECONDS:
        raise argparse.ArgumentTypeError(f"at most {MAX_SECONDS:g} s (a week), got {text}")
    return v


def add_certify_time_option(p: argparse.ArgumentParser, default: float) -> None:
    """--certify-time S: the budget of the certifier (navsym certify's find-k) inside another command."""
    p.add_argument("--certify-time", type=seconds, default=default, metavar="S",
                   help=f"seconds for the certifier's proved / refuted bracket of k (default {default:g}; 0 skips "
                        f"it; at most {MAX_SECONDS:g})")


def add_search_options(p: argparse.ArgumentParser) -> None:
    """--samples, --starts, --seed: the budget of the worst-case search."""
    p.add_argument("--samples", type=count, default=DEFAULT_SAMPLES,
                   help=f"configurations sampled from the region (default {DEFAULT_SAMPLES}; at most "
                        f"{LIMITS['samples'].maximum}, {LIMITS['samples'].why})")
    p.add_argument("--starts", type=count, default=DEFAULT_STARTS,
                   help=f"IPOPT starts for S at each k (default {DEFAULT_STARTS}; 0 for sampling only; at most "
                        f"{LIMITS['starts'].maximum}, {LIMITS['starts'].why})")
    p.add_argument("--seed", type=count, default=DEFAULT_SEED, help=f"sampling seed (default {DEFAULT_SEED})")


def add_output_options(p: argparse.ArgumentParser, what: str, default: str | None = None) -> None:
    """--out DIR and --force."""
    p.add_argument("--out", metavar="DIR", default=None,
                   help=f"write {what} into DIR" + (f" (default {default})" if default else ""))
    p.add_argument("--force", action="store_true", help="replace files of an earlier run in --out")


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """--workers W | --scheduler ADDR: where the independent tasks of a sweep run (navsym.executor)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=count, default=None, metavar="W",
                   help="local worker processes (default: the cores this process may use; 1 = this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="a Dask distributed scheduler address (start one with `dask scheduler`, workers with "
                        "`dask worker ADDR`) instead of local processes")


def write_results(out_dir: Path, stem: str, data: dict, text: str) -> None:
    """``STEM.json`` (the result, JSON) and ``summary.txt`` (the human summary) into ``out_dir``."""
    (out_dir / f"{stem}.json").write_text(json.dumps(data, indent=1, default=_json_default) + "\n")
    (out_dir / "summary.txt").write_text(text)


def print_results(args: argparse.Namespace, data: dict, text: str, final: Path) -> None:
    """--json: the result on stdout; otherwise the summary and the files written into ``final``."""
    if args.json:
        print_json(data)
        return
    con = console()
    con.print(text, end="", markup=False, highlight=False)
    con.print(f"wrote {final}/: " + ", ".join(sorted(p.name for p in final.iterdir())), markup=False)


def add_json_option(p: argparse.ArgumentParser) -> None:
    """--json: one JSON object on stdout, progress on stderr."""
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout (progress goes to stderr)")


def check_search_budget(args: argparse.Namespace, scenario: Scenario) -> None:
    """Bounds on --samples / --starts / --seed, with the cost of a value that is too large."""
    if hasattr(args, "samples"):
        check_count("--samples", args.samples, LIMITS["samples"], minimum=1,
                    bytes_each=sample_bytes(scenario.n_agents, scenario.dim))
    if hasattr(args, "starts"):
        check_count("--starts", args.starts, LIMITS["starts"], seconds_each=SECONDS_PER_START)
    if hasattr(args, "seed"):
        check_seed("--seed", args.seed)


def region_from_args(args: argparse.Namespace, scenario: Scenario):
    """The Region of the shared region options (defaults: clearance d / 10, no floors)."""
    import numpy as np

    from ..region import RegionError, default_region

    region = default_region(scenario, epsilon=args.epsilon, delta=args.delta, gamma_floor=args.gamma_floor,
                            grad_floor=args.grad_floor, box=None if args.box is None else tuple(args.box),
                            boundary_clearance=getattr(args, "boundary_clearance", None))
    if region.epsilon >= scenario.R:
        raise RegionError(f"argument --epsilon: {region.epsilon:g} leaves no room in a workspace of "
                          f"R = {scenario.R:g}")
    # Floors beyond what any configuration of the workspace reaches leave an empty region: refused
    # before any arithmetic on them (||q_i - q_j - c_ij|| <= 2 R + |c_ij|).
    reach = 2 * scenario.R + max((float(np.linalg.norm(c)) for _, _, c in scenario.edges), default=0.0)
    if region.delta is not None and region.delta > reach:
        raise RegionError(f"argument --delta: {region.delta:g} exceeds every edge label's reach 2 R + |c_ij| = "
                          f"{reach:g}: empty region")
    if region.gamma_floor is not None and region.gamma_floor > len(scenario.edges) * reach ** 2:
        raise RegionError(f"argument --gamma-floor: {region.gamma_floor:g} exceeds the largest gamma_d in the "
                          f"workspace (at most {len(scenario.edges) * reach ** 2:g}): empty region")
    if region.grad_floor is not None and region.grad_floor > 2 * scenario.n_agents * reach:
        raise RegionError(f"argument --grad-floor: {region.grad_floor:g} exceeds the largest goal gradient in the "
                          f"workspace (at most {2 * scenario.n_agents * reach:g}): empty region")
    if region.boundary_clearance is not None and region.boundary_clearance >= scenario.R:
        raise RegionError(f"argument --boundary-clearance: {region.boundary_clearance:g} leaves no room in a "
                          f"workspace of R = {scenario.R:g}")
    return region


@contextmanager
def progress(description: str, enabled: bool = True, every: float = 2.0) -> Iterator[Callable[[str, float], None]]:
    """Progress on stderr; yields ``update(stage, fraction)``.

    On a terminal a rich bar (stage, fraction, elapsed time); otherwise (piped, captured, CI) a
    plain line at most every ``every`` seconds, starting after one second, so short runs and
    one-line errors stay clean.
    """
    err = console(stderr=True)
    if not enabled:
        yield lambda msg, f: interrupt.check()
        return
    t0 = time.perf_counter()
    if not err.is_terminal:
        last = [t0]

        def line(msg: str, fraction: float) -> None:
            interrupt.check()  # between stages: an interruption a solver swallowed stops here
            now = time.perf_counter()
            if now - t0 >= 1.0 and now - last[0] >= every:
                last[0] = now
                print(f"{description}: {msg} ({100 * max(0.0, min(1.0, fraction)):.0f} %, {now - t0:.0f} s)",
                      file=sys.stderr, flush=True)

        yield line
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ..textsafe import escape_markup

    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                   TimeElapsedColumn(), console=err, transient=True)
    with bar:
        task = bar.add_task(escape_markup(description), total=1.0)

        def update(msg: str, fraction: float) -> None:
            interrupt.check()
            bar.update(task, completed=max(0.0, min(1.0, fraction)),
                       description=escape_markup(f"{description}: {msg}"))

        yield update


def console(stderr: bool = False) -> Console:
    """A rich console (stderr for progress, so --json stdout stays clean)."""
    # emoji=False: ":name:" in a scenario name or note is text, not an emoji code.
    c = Console(stderr=stderr, highlight=False, emoji=False)
    if not c.is_terminal:  # piped or captured: do not squeeze tables into 80 columns
        c = Console(stderr=stderr, highlight=False, emoji=False, width=160)
    return c


def add_scenario_argument(p: argparse.ArgumentParser, default: str | None = None) -> None:
    """SCENARIO positional (built-in name or TOML path) and --k to override k."""
    if default is None:
        p.add_argument("scenario", metavar="SCENARIO", help="built-in name or path to a .toml file")
    else:
        p.add_argument("scenario", metavar="SCENARIO", nargs="?", default=default,
                       help=f"built-in name or path to a .toml file (default: {default})")
    p.add_argument("--k", type=positive, default=None, help="tuning parameter k > 0 (default: the scenario's)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario)
    if getattr(args, "k", None) is not None:
        sc = sc.replace(k=args.k)
    return sc


def print_json(obj: Any) -> None:
    """Write one JSON object to stdout and nothing else."""
    json.dump(obj, sys.stdout, indent=1, default=_json_default, allow_nan=False)
    sys.stdout.write("\n")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


@contextmanager
def status(message: str, enabled: bool = True) -> Iterator[None]:
    """A spinner on stderr while a step runs (silent when disabled or not a TTY)."""
    if not enabled:
        yield
        return
    from ..textsafe import literal

    with console(stderr=True).status(literal(message)):  # names in the message are text, not markup
        yield


__all__ = [
    "OutputExistsError", "ScenarioError", "StagedDir", "add_certify_time_option",
    "add_executor_options", "add_json_option", "add_output_options", "add_region_options",
    "add_scenario_argument", "add_search_options", "check_search_budget", "console", "count", "number",
    "output_dir", "output_file", "positive", "prepare_out_dir", "print_json", "print_results", "progress",
    "region_from_args",
    "scenario_from_args", "status", "write_results",
]
