"""Cost of the proved (arb) k bounds (issue 10 item 1: keep aggregate_k_bound under a couple of seconds).

Run:  .venv/bin/python benchmarks/bench_bounds.py [EPSILON]

Prints, measured in this one run: the time of one float estimate of H_k(epsilon)
(``repulsion_max``, grid + golden section, evidence) and of one proved upper bound
(``repulsion_upper``, arb branch and bound) at a few k, their ratio; then per built-in the
wall time of ``aggregate_k_bound`` and of ``corrected_k_details`` (gradient floor 0.1) with the
number of arb H evaluations of the k certificate and its links.
"""

from __future__ import annotations

import math
import sys
import time

import navsym
from navsym import bounds


def best_of(fn, repeat: int = 3) -> float:
    out = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t)
    return out


def main(epsilon: float = 0.02) -> None:
    bounds.repulsion_upper(2.0, 0.02, 0.2)      # import python-flint once, outside the timings
    print(f"{'k':>8s} {'float H [ms]':>13s} {'arb H [ms]':>11s} {'arb/float':>10s} {'(up-est)/est':>13s}")
    for k in (0.8, 1.5, 2.0, 3.0, 100.0, 1e4, math.inf):
        tf = best_of(lambda k=k: bounds.repulsion_max(k, epsilon, 0.2))
        ta = best_of(lambda k=k: bounds.repulsion_upper(k, epsilon, 0.2))
        est, up = bounds.repulsion_max(k, epsilon, 0.2), bounds.repulsion_upper(k, epsilon, 0.2)
        print(f"{k:8.3g} {tf * 1e3:13.2f} {ta * 1e3:11.2f} {ta / tf:10.2f} {(up - est) / est:13.2e}")
    print()
    print(f"{'scenario':18s} {'aggregate [s]':>13s} {'k':>12s} {'H evals':>8s} {'links':>6s} "
          f"{'per-agent [s]':>14s}")
    for name in ("triangle", "diamond", "triangle_complete"):
        sc = navsym.load_scenario(name)
        ta = best_of(lambda sc=sc: bounds.aggregate_k_bound(sc, epsilon), repeat=2)
        agg = bounds.aggregate_k_bound(sc, epsilon)
        tc = best_of(lambda sc=sc: bounds.corrected_k_details(sc, epsilon, 0.1, floor="gradient"), repeat=2)
        print(f"{name:18s} {ta:13.3f} {agg.k:12.6g} {agg.details['certificate H evaluations']!s:>8s} "
              f"{agg.details['certificate links']!s:>6s} {tc:14.3f}")


if __name__ == "__main__":
    main(*(float(a) for a in sys.argv[1:2]))
