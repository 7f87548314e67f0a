"""How fast navsym stops on SIGINT / SIGTERM (issue 23: "within about a second").

For each command: start it, send the signal after a fixed delay (the command is then inside its main
work: IPOPT for verify, the box loop or a witness search for certify, a pool of workers for
montecarlo), and print the seconds from the signal to the process's exit, its exit code and the CPU
seconds of the run.  Run: ``.venv/bin/python benchmarks/bench_interrupt.py [DELAY [COMMAND,...]]``.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = {
    "simulate": ["simulate", "triangle", "--t-final", "1e5", "--max-steps", "10000000"],
    "verify": ["verify", "triangle", "--quick"],
    "montecarlo": ["montecarlo", "triangle", "--runs", "400", "--workers", "2"],
    "certify": ["certify", "triangle", "--k", "40", "--time-limit", "120", "--workers", "2"],
    "certify --find-k": ["certify", "triangle", "--find-k", "--time-limit", "120", "--workers", "1"],
}


def main() -> None:
    delay = float(sys.argv[1]) if len(sys.argv) > 1 else 6.0
    only = set(sys.argv[2].split(",")) if len(sys.argv) > 2 else set(COMMANDS)
    print(f"signal sent {delay:g} s after the start; seconds from the signal to the exit")
    print(f"{'command':18} {'signal':8} {'exit':>5} {'stop s':>7} {'CPU s':>7}")
    for name, argv in COMMANDS.items():
        if name not in only:
            continue
        for sig in (signal.SIGINT, signal.SIGTERM):
            with tempfile.TemporaryDirectory() as tmp:
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                p = subprocess.Popen([sys.executable, "-m", "navsym", *argv, "--out", str(Path(tmp) / "o")],
                                     cwd=tmp, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                time.sleep(delay)
                p.send_signal(sig)
                t0 = time.perf_counter()
                code = p.wait()
                stop = time.perf_counter() - t0
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
                print(f"{name:18} {signal.Signals(sig).name:8} {code:>5} {stop:>7.2f} {cpu:>7.1f}", flush=True)


if __name__ == "__main__":
    main()
