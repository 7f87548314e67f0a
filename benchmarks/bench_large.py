"""Large formations: build time, u time from N = 10^2 to 10^5, and the scaling exponent.

Scenario: a generated 2-D ring (``navsym.formations.ring``) with spacing 0.5 d and a 10 %
perturbation, so each agent has about three others within d (printed).  For every N the
sparse model is built (the per-agent kernel is compiled once, in a fresh cache, and reused
for every N) and ``u`` is timed (repeated calls, each a full neighbour search, packing
and kernel pass, on one core; the minimum over repeats, as the machine is shared).  The
exponent is the least-squares slope of log t_u against log N for 10^3 <= N <= 10^5.

Targets (issue 12): build <= 10 s for every N; u(N = 10^4) <= 10 ms; exponent <= 1.1.

    python benchmarks/bench_large.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from navsym import formations
from navsym.sparse import SparseModel


def min_times(f, q, min_time: float = 1.0, min_reps: int = 10, max_reps: int = 300) -> tuple[float, float]:
    """(wall, CPU) seconds of one call: the minimum over repeats (the machine is shared, and CPU
    time of this process is not inflated by waiting for a core)."""
    wall, cpu = [], []
    t_start = time.perf_counter()
    while len(wall) < min_reps or (time.perf_counter() - t_start < min_time and len(wall) < max_reps):
        t0, c0 = time.perf_counter(), time.process_time()
        f(q)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.min(wall)), float(np.min(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N up to 10^4 only")
    args = ap.parse_args()
    Ns = [100, 300, 1000, 3000, 10_000, 30_000, 100_000]
    if args.quick:
        Ns = Ns[:5]
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cache = tempfile.mkdtemp(prefix="navsym-bench-large-")
    d = 0.2
    print(f"cache {cache} (fresh: the first build compiles the kernel)")
    print(f"{'N':>7} {'scenario s':>10} {'build s':>8} {'kernel':>8} {'slots':>10} {'within d':>8} "
          f"{'u ms':>8} {'u cpu ms':>9} {'us/agent':>8} {'S ms':>8}")
    rows = []
    seen: set[int] = set()
    for N in Ns:
        t0 = time.perf_counter()
        sc = formations.ring(N, spacing=0.5 * d, d=d, perturbation=0.1, seed=1)
        t_sc = time.perf_counter() - t0
        t0 = time.perf_counter()
        m = SparseModel(sc, cache=cache)
        t_build = time.perf_counter() - t0
        q = np.array(sc.positions)
        within = 2 * len(m.close_pairs(q)) / N
        m.u(q)
        w_u, c_u = min_times(lambda x: (setattr(m, "_last_q", None), m.u(x)), q)
        w_S, _ = min_times(lambda x: (setattr(m, "_last_q", None), m.S(x)), q, min_time=0.3, min_reps=3)
        # "compiled": built here; "reused": the same kernel object as a smaller N (one compiled
        # kernel per map width, 512 agents for every N >= 512).
        how = "reused" if id(m._kernel) in seen else ("cached" if m.build_info.reused else "compiled")
        seen.add(id(m._kernel))
        t_u = c_u if c_u > 0 else w_u
        rows.append((N, t_u))
        print(f"{N:>7} {t_sc:>10.2f} {t_build:>8.2f} {how:>8} {str(m.capacities):>10} {within:>8.2f} "
              f"{w_u * 1e3:>8.3f} {c_u * 1e3:>9.3f} {t_u / N * 1e6:>8.3f} {w_S * 1e3:>8.3f}")
    big = [(N, t) for N, t in rows if 1000 <= N <= 100_000]
    if len(big) >= 2:
        slope = np.polyfit(np.log([N for N, _ in big]), np.log([t for _, t in big]), 1)[0]
        print(f"fitted exponent of the u CPU time for {big[0][0]} <= N <= {big[-1][0]}: {slope:.3f} (target <= 1.1)")
    t4 = dict(rows).get(10_000)
    if t4 is not None:
        print(f"u at N = 10^4: {t4 * 1e3:.2f} ms CPU (target <= 10 ms on one core); load average now "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
