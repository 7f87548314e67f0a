"""Share of known violating regions the worst-case search finds, against its budget.

"Known violating": a (scenario, region, k) where a violation exists, witnessed once by a large
reference search (8x the samples and starts of the largest budget below, another seed).  For each
budget the benchmark runs the default search (what ``navsym check`` runs) with several seeds
and prints the share of cases it finds, with the mean wall time.  Cases: the built-ins at k
below their empirical k (including the issue-13 case triangle k = 25, epsilon 0.02) and random
scenarios (tests/conftest.random_scenario's construction) at k = 4.

Run: ``.venv/bin/python benchmarks/bench_search.py [--quick]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests.conftest for random scenarios

import navsym  # noqa: E402
from navsym.check import check_condition  # noqa: E402
from navsym.region import Region  # noqa: E402


def cases(n_random: int) -> list[tuple[str, navsym.Scenario, Region, float]]:
    from tests.conftest import random_scenario

    out = [("triangle k=25 eps=0.02", navsym.load_scenario("triangle"), Region(epsilon=0.02), 25.0),
           ("triangle k=8", navsym.load_scenario("triangle"), Region(epsilon=0.02), 8.0),
           ("diamond k=16", navsym.load_scenario("diamond"), Region(epsilon=0.02), 16.0),
           ("triangle_complete k=8", navsym.load_scenario("triangle_complete"), Region(epsilon=0.02), 8.0)]
    rng = np.random.default_rng(7)
    for j in range(n_random):
        sc = random_scenario(rng, n_agents=int(rng.integers(2, 5)), dim=2, d=0.2)
        out.append((f"random #{j} (N = {sc.n_agents}, s = {sc.n_obstacles}) k=4", sc, Region(epsilon=0.02), 4.0))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer random scenarios and seeds")
    a = ap.parse_args()
    budgets = [(1024, 2), (4096, 8)] if a.quick else [(512, 2), (1024, 4), (4096, 8), (16384, 16)]
    seeds = (0, 1) if a.quick else (0, 1, 2)
    known = []
    for label, sc, region, k in cases(3 if a.quick else 8):
        m = navsym.build_model(sc)
        ref = check_condition(m, region, k=k, samples=8 * budgets[-1][0], n_starts=8 * budgets[-1][1], seed=99,
                              agents=False)
        print(f"reference {label}: {ref.verdict} (S = {ref.worst_value:.3g}, {ref.seconds:.1f} s)", flush=True)
        if ref.violated:
            known.append((label, m, region, k))
    print(f"\n{len(known)} known violating cases")
    print(f"{'samples':>8} {'starts':>6} {'found':>12} {'share':>6} {'mean s':>7}")
    for samples, starts in budgets:
        hits = runs = 0
        t = 0.0
        for _, m, region, k in known:
            for seed in seeds:
                t0 = time.perf_counter()
                r = check_condition(m, region, k=k, samples=samples, n_starts=starts, seed=seed, agents=False)
                t += time.perf_counter() - t0
                hits += r.violated
                runs += 1
        print(f"{samples:8d} {starts:6d} {hits:5d} of {runs:4d} {hits / max(runs, 1):6.2f} {t / max(runs, 1):7.2f}")


if __name__ == "__main__":
    main()
