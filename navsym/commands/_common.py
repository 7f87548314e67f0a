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
import errno
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console

from ..errors import NavsymError, ScenarioError
from ..scenario import Scenario, load_scenario
from ..textsafe import one_line
from ..validate import LIMITS, check_count, check_seed, sample_bytes

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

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


def add_certify_time_option(p: argparse.ArgumentParser, default: float) -> None:
    """--certify-time S: the budget of the certifier (navsym certify's find-k) inside another command."""
    p.add_argument("--certify-time", type=nonnegative, default=default, metavar="S",
                   help=f"seconds for the certifier's proved / refuted bracket of k (default {default:g}; 0 skips it)")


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
    from ..region import RegionError, default_region

    region = default_region(scenario, epsilon=args.epsilon, delta=args.delta, gamma_floor=args.gamma_floor,
                            grad_floor=args.grad_floor, box=None if args.box is None else tuple(args.box),
                            boundary_clearance=getattr(args, "boundary_clearance", None))
    if region.epsilon >= scenario.R:
        raise RegionError(f"argument --epsilon: {region.epsilon:g} leaves no room in a workspace of "
                          f"R = {scenario.R:g}")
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
        yield lambda msg, f: None
        return
    t0 = time.perf_counter()
    if not err.is_terminal:
        last = [t0]

        def line(msg: str, fraction: float) -> None:
            now = time.perf_counter()
            if now - t0 >= 1.0 and now - last[0] >= every:
                last[0] = now
                print(f"{description}: {msg} ({100 * max(0.0, min(1.0, fraction)):.0f} %, {now - t0:.0f} s)",
                      file=sys.stderr, flush=True)

        yield line
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                   TimeElapsedColumn(), console=err, transient=True)
    with bar:
        task = bar.add_task(description, total=1.0)

        def update(msg: str, fraction: float) -> None:
            bar.update(task, completed=max(0.0, min(1.0, fraction)), description=f"{description}: {msg}")

        yield update


class OutputExistsError(NavsymError, ValueError):
    """An output file already exists (and --force was not given), or --out cannot be created."""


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


def prepare_out_dir(path: str | Path, files: Iterable[str], force: bool = False) -> Path:
    """Create ``path`` if needed; refuse (OutputExistsError) if any of ``files`` exists there.

    Not atomic (two runs can mix files): commands use :func:`output_dir`; this stays for
    callers that write into a directory they own.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"--out {str(out)!r} exists and is not a directory")
    clash = [f for f in files if (out / f).exists()]
    if clash and not force:
        raise OutputExistsError(
            f"{str(out)!r} already holds {', '.join(sorted(clash))}; choose another --out or pass --force"
        )
    missing = [p for p in (out, *out.parents) if not p.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        _CREATED.extend(missing)
    except OSError as exc:
        raise OutputExistsError(f"cannot create --out {str(out)!r}: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK):
        raise OutputExistsError(f"cannot write to --out {str(out)!r}: permission denied")
    return out


class StagedDir:
    """What :func:`output_dir` yields: write into ``path``; the files appear at ``final`` on success.

    Attributes
    ----------
    path : Path
        The private staging directory (a hidden sibling of ``final``) to write into.
    final : Path
        The output directory the staged files are moved to when the ``with`` block succeeds.
    """

    __slots__ = ("path", "final")

    def __init__(self, path: Path, final: Path):
        self.path = path
        self.final = final

    def __repr__(self) -> str:
        return f"StagedDir(path={str(self.path)!r}, final={str(self.final)!r})"


_STAGING_TAG = ".navsym-"
_STALE_SECONDS = 60.0


def _lock(path: Path) -> int | None:
    """An exclusive, non-blocking flock on directory ``path``: its fd, or None if another process holds it.

    flock is released by the kernel when the holder dies, so a killed run never leaves a
    lock that blocks the next one (and nothing is written to the directory for it).
    """
    if fcntl is None:  # pragma: no cover - not POSIX: no locking, rename still decides
        return -1
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _unlock(fd: int | None) -> None:
    if fd is not None and fd >= 0:
        os.close(fd)


def _clean_stale(parent: Path, name: str) -> None:
    """Remove staging/trash siblings of ``name`` left by killed runs (unlocked and older than a minute)."""
    prefix = f".{name}{_STAGING_TAG}"
    try:
        entries = [e for e in os.scandir(parent) if e.name.startswith(prefix)]
    except OSError:
        return
    now = time.time()
    for e in entries:
        try:
            if not e.is_dir(follow_symlinks=False) or now - e.stat(follow_symlinks=False).st_mtime < _STALE_SECONDS:
                continue
            fd = _lock(Path(e.path))
        except OSError:
            continue
        if fd is None:  # a live run is using it
            continue
        try:
            shutil.rmtree(e.path, ignore_errors=True)
        finally:
            _unlock(fd)


def _check_target(target: Path, files: Iterable[str], force: bool, flag: str, shown: str) -> list[str]:
    """Entries of an existing output directory (after the refusals); [] if absent or empty."""
    if target.is_symlink() and not target.exists():
        raise OutputExistsError(f"{flag} {shown} is a dangling symbolic link")
    if not target.exists():
        return []
    if not target.is_dir():
        raise OutputExistsError(f"{flag} {shown} exists and is not a directory")
    try:
        entries = sorted(os.listdir(target))
    except OSError as exc:
        raise OutputExistsError(f"cannot read {flag} {shown}: {exc.strerror or exc}") from None
    clash = [f for f in files if f in entries]
    if clash and not force:
        raise OutputExistsError(
            f"{shown} already holds {', '.join(sorted(clash))}; choose another {flag} or pass --force"
        )
    return entries


@contextmanager
def output_dir(path: str | Path, files: Iterable[str], force: bool = False,
               flag: str = "--out") -> Iterator[StagedDir]:
    """Write a command's output directory atomically: every command that writes a directory uses this.

    The files are written into a private staging directory (a hidden sibling of ``path``,
    so on the same file system) and moved into place only when the ``with`` block succeeds:
    a failure or an interrupt leaves nothing at ``path``, and two concurrent runs can never
    mix their files.

    * ``path`` absent (or an empty directory): the staging directory is renamed to ``path``
      in one step.  If ``path`` appeared meanwhile (another run finished first), this run's
      output is discarded and :class:`OutputExistsError` says so (the CLI exits 2): one wins.
    * ``path`` an existing non-empty directory: an exclusive lock (``flock`` on the directory,
      released by the kernel if the process dies) is taken at once; a second run fails
      immediately.  Without ``force`` any of ``files`` already there is refused.  With
      ``force`` the command's outputs are replaced as a whole: if the directory holds only
      files of ``files`` it is swapped for the staging directory; if it holds other files too,
      those stay, the staged files replace theirs, and outputs of ``files`` this run did not
      write are deleted, so every navsym output in the directory comes from this run.

    Everything that can be refused is refused on entry, before any work: a file in the way,
    a clash, a parent that cannot be created, a place that cannot be written.

    Parameters
    ----------
    path : str or Path
        The output directory.
    files : iterable of str
        Every file name the command may write there (for clashes and stale outputs).
    force : bool
        Replace existing outputs (see above).
    flag : str
        The option named in error messages.

    Yields
    ------
    StagedDir
        ``.path`` to write into, ``.final`` where the files will be.

    Raises
    ------
    OutputExistsError
        (exit 2) on any refusal above.

    Example
    -------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with output_dir(root / "out", ["a.txt"]) as out:
    ...     _ = (out.path / "a.txt").write_text("x")
    >>> sorted(p.name for p in (root / "out").iterdir())
    ['a.txt']
    """
    files = list(files)
    target = Path(path)
    shown = repr(one_line(str(target), 200))
    if not target.name or target.name in (".", ".."):
        target = Path(os.path.abspath(target))
    if not target.name:
        raise OutputExistsError(f"{flag} {shown} cannot be replaced (it is a root directory)")
    entries = _check_target(target, files, force, flag, shown)
    parent = target.parent
    missing = [p for p in (parent, *parent.parents) if not p.exists()]
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputExistsError(f"cannot create {flag} {shown}: {exc.strerror or exc}") from None
    _CREATED.extend(missing)
    lock = None
    if entries:
        lock = _lock(target)
        if lock is None:
            raise OutputExistsError(f"{flag} {shown} is being written by another navsym run; wait for it or "
                                    f"choose another {flag}")
    try:
        if entries:  # re-check under the lock: a run that finished meanwhile may have added files
            entries = _check_target(target, files, force, flag, shown)
        _clean_stale(parent, target.name)
        try:
            staging = Path(tempfile.mkdtemp(prefix=f".{target.name}{_STAGING_TAG}", dir=parent))
        except OSError as exc:
            raise OutputExistsError(f"cannot write to {flag} {shown}: {exc.strerror or exc}") from None
        _umask = os.umask(0)
        os.umask(_umask)
        os.chmod(staging, 0o777 & ~_umask)  # mkdtemp's 0700 would become the output's mode
        staging_lock = _lock(staging)  # marks it live for _clean_stale of concurrent runs
        try:
            yield StagedDir(staging, target)
            _install(staging, target, entries, files, force, flag, shown)
        finally:
            _unlock(staging_lock)
            if staging.exists():
                shutil.rmtree(staging, ignore_errors=True)
    finally:
        _unlock(lock)


def _install(staging: Path, target: Path, entries: list[str], files: list[str], force: bool, flag: str,
             shown: str) -> None:
    """Move the staged outputs into place (see output_dir)."""
    if not entries:
        try:
            os.rename(staging, target)  # atomic; replaces only an empty directory
        except OSError as exc:
            if exc.errno in (errno.EEXIST, errno.ENOTEMPTY, errno.EISDIR, errno.ENOTDIR):
                raise OutputExistsError(
                    f"{flag} {shown} appeared while this run was writing it (another run?); this run's "
                    "output was discarded") from None
            raise OutputExistsError(f"cannot write {flag} {shown}: {exc.strerror or exc}") from None
        return
    produced = sorted(os.listdir(staging))
    if force and set(entries) <= set(files):
        # Only outputs of this command there: swap the whole directory.
        trash = Path(tempfile.mkdtemp(prefix=f".{target.name}{_STAGING_TAG}trash-", dir=target.parent))
        os.rename(target, trash / "old")
        try:
            os.rename(staging, target)
        except OSError:
            os.rename(trash / "old", target)
            shutil.rmtree(trash, ignore_errors=True)
            raise OutputExistsError(f"{flag} {shown} appeared while this run was replacing it (another "
                                    "run?); the old directory was kept and this run's output discarded") from None
        shutil.rmtree(trash, ignore_errors=True)
        return
    for name in produced:
        os.replace(staging / name, target / name)
    if force:
        for name in files:
            if name not in produced and name in entries:
                try:
                    (target / name).unlink()
                except OSError:
                    pass


@contextmanager
def output_file(path: str | Path, force: bool = False, flag: str = "--out") -> Iterator[Path]:
    """Write one output file atomically: yields a temporary path beside it, moved into place on success.

    Refused on entry (before any work): ``path`` exists without ``force``, is a directory, or
    its parent is not a directory or not writable.  Without ``force`` the file is linked into
    place, never over a file that appeared meanwhile.

    Example
    -------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with output_file(root / "r.md") as tmp:
    ...     _ = tmp.write_text("x")
    >>> (root / "r.md").read_text()
    'x'
    """
    target = Path(path)
    shown = repr(one_line(str(target), 200))
    if target.is_dir():
        raise OutputExistsError(f"{flag} {shown} is a directory")
    if target.exists() and not force:
        raise OutputExistsError(f"{shown} exists; choose another {flag} or pass --force")
    parent = target.resolve().parent
    if not parent.is_dir():
        raise OutputExistsError(f"cannot write {flag} {shown}: {repr(one_line(str(target.parent), 200))} "
                                "is not a directory")
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}{_STAGING_TAG}", dir=parent)
    except OSError as exc:
        raise OutputExistsError(f"cannot write {flag} {shown}: {exc.strerror or exc}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        if force:
            os.replace(tmp, target)
        else:
            try:
                os.link(tmp, target)
            except FileExistsError:
                raise OutputExistsError(f"{shown} appeared while this run was writing it (another run?); "
                                        "this run's output was discarded") from None
    finally:
        if tmp.exists():
            tmp.unlink()


# Directories prepare_out_dir created during this command: removed again if the command fails
# before writing anything into them (see remove_empty_created), so bad input leaves no trace.
_CREATED: list[Path] = []


def remove_empty_created() -> None:
    """Remove the directories this command created and left empty (deepest first)."""
    while _CREATED:
        p = _CREATED.pop(0)
        try:
            p.rmdir()  # only succeeds when empty
        except OSError:
            pass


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
    with console(stderr=True).status(message):
        yield


__all__ = [
    "OutputExistsError", "ScenarioError", "StagedDir", "add_certify_time_option",
    "add_executor_options", "add_json_option", "add_output_options", "add_region_options",
    "add_scenario_argument", "add_search_options", "check_search_budget", "console", "count", "number",
    "output_dir", "output_file", "positive", "prepare_out_dir", "print_json", "print_results", "progress",
    "region_from_args",
    "scenario_from_args", "status", "write_results",
]
