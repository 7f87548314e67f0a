"""Safe-set certificates (navsym certify --safe-set): the level found and the time, triangle and diamond
at their default k (target: 10 min each on 2 cores).

    python benchmarks/bench_safeset.py [--cases triangle,diamond] [--time-limit 600] [--workers 2]

Prints, per scenario: the largest level certified by the bisection (and min g_ij / e, the ceiling of
the statement), the drift D, the leaves, the wall seconds and the CPU seconds of this process
(workers' CPU is not included when --workers > 1; the first level compiles the interval walk,
about 5-10 s of gcc).  On a shared machine wall time is inflated: say "measured under load".
"""

from __future__ import annotations

import argparse
import time

from navsym import load_scenario
from navsym.certify.safeset import certify_safe_set


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="triangle,diamond")
    ap.add_argument("--time-limit", type=float, default=600.0)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    for name in args.cases.split(","):
        sc = load_scenario(name)
        w0, c0 = time.perf_counter(), time.process_time()
        r = certify_safe_set(sc, time_limit=args.time_limit, workers=args.workers)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        lvl = "none" if r.level is None else f"{r.level:.6g}"
        print(f"{name:10s} k = {r.k:g}: {r.verdict}, level {lvl} (ceiling min g_ij / e = {r.level_max:.6g}, "
              f"ratio {0 if r.level is None else r.level / r.level_max:.2f}), drift D = "
              f"{'-' if r.drift is None else format(r.drift, '.3g')}, centroid margin "
              f"{'-' if r.centroid_margin is None else format(r.centroid_margin, '.3g')}, {r.leaves} leaves, "
              f"{r.boxes} boxes; {wall:.1f} s wall, {cpu:.1f} s CPU (this process); target 600 s: "
              f"{'met' if wall <= 600 else 'MISSED'}")
        for t in r.tried:
            print(f"    level {t['level']:.6g}: {t['verdict']} ({t['boxes']} boxes, {t['seconds']} s)")


if __name__ == "__main__":
    main()
