"""The ``navsym`` command's entry point: SIGINT / SIGTERM handled from the first instruction on.

``import navsym`` itself is cheap (its names are lazy), so this module can live in the package; the
command's modules (numpy, scipy, CasADi) take a few seconds to import, and a Ctrl-C or SIGTERM in that time would
otherwise print Python's traceback of the import (or end the process without a word).  This module
imports nothing heavy: it installs handlers that end the process with one line and exit 130 / 143
(nothing has begun, so nothing is written), then hands over to :func:`navsym.cli.main`, which
installs navsym's own handlers (:mod:`navsym.interrupt`).  After an interruption the process ends
with ``os._exit`` once the command has cleaned up, so no exit handler can keep it alive.
"""

from __future__ import annotations

import os
import signal
import sys


def _early(signum: int, frame) -> None:
    name = "SIGTERM" if signum == signal.SIGTERM else "SIGINT"
    sys.stderr.write(f"navsym: interrupted ({name}) while starting: nothing done\n")
    sys.stderr.flush()
    os._exit(128 + signum)


def main() -> int:
    signal.signal(signal.SIGINT, _early)
    signal.signal(signal.SIGTERM, _early)
    # multiprocessing's resource tracker (a process of its own, started with these warning options)
    # unlinks the pool's semaphores after an interrupted run ends with os._exit: it need not say so.
    sys.warnoptions.append("ignore:resource_tracker:UserWarning")
    from navsym import interrupt
    from navsym.cli import main as navsym_main

    code = navsym_main()
    if interrupt.pending() is not None:
        # Interrupted: the staging folders are gone and the answer is printed.  End here: the exit
        # handlers of concurrent.futures would join the pool's threads, which can wait for ever on the
        # pipes of the workers navsym killed.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


__all__ = ["main"]
