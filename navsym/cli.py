"""The ``navsym`` command: a thin layer over the API.

Each subcommand lives in a module of :mod:`navsym.commands` that defines
``register(subparsers)``; the parser is assembled from whatever modules exist.
Bad input prints one line (``navsym: error: ...``) naming the flag or the file and field, and
exits 2; other navsym errors exit 1; no traceback and no numpy warning reaches the user.  A
command's own exit status follows its verdict: 0 holds (or no violation found) / certified,
1 violated / refuted, 3 undecided.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from . import commands, interrupt
from .commands import _common
from .errors import NavsymError, ScenarioError

EXIT_BAD_INPUT = 2
EXIT_FAILURE = 1


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse prints usage too)
        self.exit(EXIT_BAD_INPUT, f"navsym: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="navsym", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        importlib.import_module(f"{commands.__name__}.{info.name}").register(sub)
    return parser


def _version() -> str:
    from . import __version__

    return f"navsym {__version__}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad flags (exit 2, one line already printed), --help, --version (0)
        return int(exc.code or 0)
    _common._CREATED.clear()
    interrupt.reset()
    import signal

    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    interrupt.install()
    try:
        code = _run(args)
    finally:
        for sig, h in old.items():
            try:
                signal.signal(sig, h)
            except (ValueError, TypeError):  # pragma: no cover - not the main thread / foreign handler
                pass
    if code != 0:  # a failed command leaves no empty output directories behind
        _common.remove_empty_created()
    _common._CREATED.clear()
    return code


def _run(args: argparse.Namespace) -> int:
    # Overflow or 0/0 inside numpy is either handled (NaN rows are classified "undefined") or
    # reported as a navsym error: RuntimeWarnings never reach stderr around the one-line message.
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return _dispatch(args)


def _dispatch(args: argparse.Namespace) -> int:
    try:
        return _dispatch_reported(args)
    except Exception:
        # Any other failure while an interruption is recorded is its consequence (a signal inside a
        # C extension's import surfaces as ImportError): one line, 130 / 143, like the interruption.
        if interrupt.pending() is None:
            raise
        return _interrupted(None)


def _interrupted(exc: BaseException | None) -> int:
    code = interrupt.exit_code(exc)
    what = "SIGTERM" if code == 143 else "SIGINT"
    print(f"navsym: interrupted ({what}): stopped, no result written", file=sys.stderr)
    return code


def _dispatch_reported(args: argparse.Namespace) -> int:
    try:
        code = int(args.func(args) or 0)
        # A signal that a solver swallowed and nothing re-raised: never report success after it
        # (certify answers an interruption itself: undecided, exit 3).
        if interrupt.pending() is not None and code == 0:
            interrupt.check()
        return code
    except ScenarioError as exc:
        if interrupt.pending() is not None:  # a consequence of the interruption
            return _interrupted(None)
        print(f"navsym: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except NavsymError as exc:
        if interrupt.pending() is not None:  # a consequence of the interruption
            return _interrupted(None)
        first, *rest = str(exc).splitlines() or [""]
        print(f"navsym: error: {first}", file=sys.stderr)
        if rest and getattr(args, "verbose", False):
            print("\n".join(rest), file=sys.stderr)
        return EXIT_FAILURE if not isinstance(exc, ValueError) else EXIT_BAD_INPUT
    except OSError as exc:  # a file system problem (disk full, permissions): one line, not a traceback
        if interrupt.pending() is not None:  # a consequence of the interruption
            return _interrupted(None)
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        print(f"navsym: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return EXIT_FAILURE
    except (OverflowError, ZeroDivisionError) as exc:
        if interrupt.pending() is not None:  # a consequence of the interruption
            return _interrupted(None)
        # a value so large (or small) that arithmetic on it fails: bad input that no flag check caught
        print(f"navsym: error: a value is out of the range navsym can compute with ({type(exc).__name__}: "
              f"{str(exc)[:120]}); use smaller numbers", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (BrokenProcessPool, MemoryError) as exc:
        if interrupt.pending() is not None:  # a consequence of the interruption
            return _interrupted(None)
        # a worker killed by the system (out of memory, most often) or this process out of memory
        what = "a worker process died" if isinstance(exc, BrokenProcessPool) else "out of memory"
        print(f"navsym: error: {what} (most likely out of memory): use fewer --workers or a smaller "
              "search space (e.g. falsify --around R on a large formation)", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt as exc:
        return _interrupted(exc)


if __name__ == "__main__":  # pragma: no cover
    from navsym._entry import main as _entry  # the console entry point (signals handled, a clean end)

    sys.exit(_entry())
