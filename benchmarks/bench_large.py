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


def median_time(f, q, min_time: float = 0.5, max_reps: int = 200) -> float:
    ts = []
    t_start = time.perf_counter()
    while len(ts) < 3 or (time.perf_counter() - t_start < min_time and len(ts) < max_reps):
        t0 = time.perf_counter()
        f(q)
        ts.append(time.perf_counter() - t0)
    return float(np.min(ts))  # the least disturbed run (the machine is shared)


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
    print(f"{'N':>7} {'scenario s':>10} {'build s':>8} {'reused':>6} {'slots':>10} {'within d':>8} "
          f"{'u ms':>8} {'u us/agent':>10} {'S ms':>8}")
    rows = []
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
        t_u = median_time(lambda x: (setattr(m, "_last_q", None), m.u(x)), q)
        t_S = median_time(lambda x: (setattr(m, "_last_q", None), m.S(x)), q, min_time=0.3)
        reused = m.build_info.reused
        rows.append((N, t_u))
        print(f"{N:>7} {t_sc:>10.2f} {t_build:>8.2f} {str(reused):>6} {str(m.capacities):>10} {within:>8.2f} "
              f"{t_u * 1e3:>8.3f} {t_u / N * 1e6:>10.3f} {t_S * 1e3:>8.3f}")
    big = [(N, t) for N, t in rows if 1000 <= N <= 100_000]
    if len(big) >= 2:
        slope = np.polyfit(np.log([N for N, _ in big]), np.log([t for _, t in big]), 1)[0]
        print(f"fitted exponent of t_u(N) for {big[0][0]} <= N <= {big[-1][0]}: {slope:.3f} (target <= 1.1)")
    t4 = dict(rows).get(10_000)
    if t4 is not None:
        print(f"u at N = 10^4: {t4 * 1e3:.2f} ms (target <= 10 ms; measured under the machine's current load)")


if __name__ == "__main__":
    main()
