"""Helpers shared by the CLI subcommands."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console

from ..errors import NavsymError, ScenarioError
from ..scenario import Scenario, load_scenario


class OutputExistsError(NavsymError, ValueError):
    """An output file already exists (and --force was not given), or --out cannot be created."""


def console(stderr: bool = False) -> Console:
    """A rich console (stderr for progress, so --json stdout stays clean)."""
    c = Console(stderr=stderr, highlight=False)
    if not c.is_terminal:  # piped or captured: do not squeeze tables into 80 columns
        c = Console(stderr=stderr, highlight=False, width=160)
    return c


def add_scenario_argument(p: argparse.ArgumentParser, default: str | None = None) -> None:
    """SCENARIO positional (built-in name or TOML path) and --k to override k."""
    if default is None:
        p.add_argument("scenario", metavar="SCENARIO", help="built-in name or path to a .toml file")
    else:
        p.add_argument("scenario", metavar="SCENARIO", nargs="?", default=default,
                       help=f"built-in name or path to a .toml file (default: {default})")
    p.add_argument("--k", type=float, default=None, help="override the scenario's k")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    sc = load_scenario(args.scenario)
    if getattr(args, "k", None) is not None:
        sc = sc.replace(k=args.k)
    return sc


def prepare_out_dir(path: str | Path, files: Iterable[str], force: bool = False) -> Path:
    """Create ``path`` if needed; refuse (OutputExistsError) if any of ``files`` exists there."""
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
    "OutputExistsError", "ScenarioError", "add_scenario_argument", "console", "prepare_out_dir",
    "print_json", "scenario_from_args", "status",
]
