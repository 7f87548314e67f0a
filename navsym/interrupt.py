"""SIGINT / SIGTERM: stop a command promptly, also when the signal arrives inside IPOPT or CasADi.

The CLI installs :func:`install` once.  Both signals then

1. record themselves (:func:`pending`), and
2. raise in the main thread: :class:`KeyboardInterrupt` for SIGINT, :class:`Terminated` (a
   ``KeyboardInterrupt`` subclass, so every ``except KeyboardInterrupt`` also handles it) for SIGTERM.

CasADi calls Python's signal check inside IPOPT's iterations and swallows the exception (it logs
``KeyboardInterruptException`` and returns the iterate as if the solve had ended).  The record
survives: :func:`check` raises again, and navsym calls it right after every solver call and between
stages, so the command stops within about a second.  Python runs a signal handler only when the
main thread is back in the interpreter: a long C computation that holds it (CasADi building the
model of a large formation) delays the stop until it returns.  The first signal therefore restores
the system default, so a second SIGINT or SIGTERM ends the process at once (its staging folder is
then removed by the next run, see :mod:`navsym.fsout`).  The CLI turns the interruption into one line
and exit 130 (SIGINT) or 143 (SIGTERM); staging folders are removed by the ``finally`` blocks of
:mod:`navsym.fsout` on the way out, so no result is written.  ``navsym certify`` keeps its documented
answer (undecided, exit 3, no certificate): the certifier catches the interruption itself.

Example
-------
>>> check()          # nothing pending: returns
>>> pending() is None
True
"""

from __future__ import annotations

import signal
import threading

__all__ = ["Terminated", "check", "exit_code", "install", "pending", "reset"]

_PENDING: list[int] = []


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C (every handler of KeyboardInterrupt handles it)."""


def _handler(signum: int, frame) -> None:
    _PENDING.append(signum)
    # A second signal acts at once (the system default: the process ends), also when the first one
    # is still waiting for a long C computation (a model build) to give the interpreter back.
    try:
        signal.signal(signum, signal.SIG_DFL)
    except (ValueError, OSError):  # pragma: no cover - not the main thread
        pass
    if signum == signal.SIGTERM:
        raise Terminated()
    raise KeyboardInterrupt()


def install() -> bool:
    """Install the handlers for SIGINT and SIGTERM (main thread only; False elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    return True


def pending() -> int | None:
    """The first signal received since :func:`reset` (None if none)."""
    return _PENDING[0] if _PENDING else None


def check() -> None:
    """Raise the recorded interruption again (after a solver that swallowed it); no-op otherwise."""
    if _PENDING:
        if _PENDING[0] == signal.SIGTERM:
            raise Terminated()
        raise KeyboardInterrupt()


def exit_code(exc: BaseException | None = None) -> int:
    """128 + the signal number: 130 for SIGINT, 143 for SIGTERM."""
    if isinstance(exc, Terminated) or pending() == signal.SIGTERM:
        return 128 + signal.SIGTERM
    return 128 + signal.SIGINT


def reset() -> None:
    """Forget recorded signals (the CLI does it at the start of each command)."""
    _PENDING.clear()
