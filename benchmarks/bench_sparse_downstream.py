"""Wall time of ``navsym check``, ``kbound`` and ``falsify`` on generated rings (the sparse model).

Usage: ``python benchmarks/bench_sparse_downstream.py [--n 40 200 1000] [--commands check kbound falsify]
[--falsify-budget 10]``.  Each command runs as a subprocess at its default options (falsify with the
given ``--budget``, its default being 200 adaptive runs); the script prints one line per run: N, the
command, the wall and CPU seconds (CPU of the command and its worker processes), the exit status and
the verdict line.  Absolute times depend on the machine and its load (CPU seconds much less so).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[40, 200, 1000])
    ap.add_argument("--commands", nargs="+", default=["check", "kbound", "falsify"])
    ap.add_argument("--falsify-budget", type=int, default=10)
    args = ap.parse_args()
    navsym = [str(Path(sys.executable).with_name("navsym"))]  # the console script next to this Python
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.n:
            path = Path(tmp) / f"ring{n}.toml"
            subprocess.run([*navsym, "scenario", "new", "ring", "--n", str(n), "--out", str(path)], check=True,
                           capture_output=True)
            for cmd in args.commands:
                extra = ["--budget", str(args.falsify_budget), "--property", "collision",
                         "--out", str(Path(tmp) / f"f{n}")] if cmd == "falsify" else []
                t0 = time.perf_counter()
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                p = subprocess.run([*navsym, cmd, str(path), *extra], capture_output=True, text=True, cwd=tmp)
                dt = time.perf_counter() - t0
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
                lines = [ln for ln in p.stdout.splitlines() if any(w in ln for w in (
                    "VIOLATED", "no violation", "empirical k =", "empirical k:", "verdict:", "not attempted"))]
                print(f"N = {n:5d}  {cmd:8s} {dt:8.1f} s wall {cpu:8.1f} s CPU  exit {p.returncode}  "
                      f"{' | '.join(ln.strip()[:110] for ln in lines[:3]) or p.stderr.strip()[-200:]}", flush=True)


if __name__ == "__main__":
    main()
