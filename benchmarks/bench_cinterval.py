"""Benchmark: the numpy interval evaluator against its generated-C backend, same run, same boxes.

For triangle_complete's certifier functions (``navsym.certify.problem.Problem`` in relative
coordinates, epsilon 0.02, boundary clearance 0.2, k = 100, every enclosure form on: ``f_box``
with its 16 monotone chains and 3 clamps, ``f_log``, ``f_exp``, ``f_point``) on B boxes (default
4096) around the formation: boxes/s of each backend, and the ratio.  ``--compile-times`` also
compiles ``f_box`` at -O1 and -O2 into a temporary cache and prints gcc's seconds and the speed of
each.

Run: ``python benchmarks/bench_cinterval.py [--boxes 4096] [--repeat 20] [--compile-times]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np

import navsym
from navsym import Region
from navsym.certify import cinterval
from navsym.certify.cinterval import CIntervalFunction
from navsym.certify.problem import Problem, Spec


def _rate(F, args, repeat) -> float:
    F(*args)
    best = np.inf
    for _ in range(3):  # best of three blocks: the machine may be shared
        t0 = time.process_time()
        for _ in range(repeat):
            F(*args)
        best = min(best, (time.process_time() - t0) / repeat)
    return len(args[0][0]) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boxes", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--compile-times", action="store_true")
    args = ap.parse_args()
    tc = navsym.load_scenario("triangle_complete")
    region = Region(epsilon=0.02, boundary_clearance=0.2)
    spec = Spec(json.dumps(tc.to_dict(), sort_keys=True), json.dumps(region.to_dict(), sort_keys=True),
                "S", "relative", False, mean_value=False, monotone=True, log_form=True, model_form=True,
                backend="numpy")
    pb = Problem(spec)
    rng = np.random.default_rng(0)
    q0 = tc.formation().reshape(tc.n_agents, tc.dim)
    c = (q0[1:] - q0[0]).reshape(-1) + rng.uniform(-0.3, 0.3, (args.boxes, pb.Dq))
    w = rng.uniform(0.0, 0.02, (args.boxes, pb.Dq))
    k = np.full((args.boxes, 1), 100.0)
    lanes = cinterval.target()[0]
    print(f"bench_cinterval: {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, B = {args.boxes}, "
          f"{lanes} boxes per vector ({' '.join(cinterval.compile_flags())}); CPU seconds, best of 3 blocks")
    print(f"{'function':<10} {'instr':>6} {'chains':>6} {'numpy boxes/s':>14} {'C boxes/s':>12} {'ratio':>7}")
    tot_n = tot_c = 0.0
    for name in ("f_box", "f_log", "f_exp", "f_point"):
        F = getattr(pb, name, None)
        if F is None:
            continue
        C = CIntervalFunction(F)
        a = ([c - w, k], [c + w, k])
        rn, rc = _rate(F, a, max(1, args.repeat // 4)), _rate(C, a, args.repeat)
        tot_n += args.boxes / rn
        tot_c += args.boxes / rc
        print(f"{name:<10} {len(F._prog):>6} {len(F.chains):>6} {rn:>14,.0f} {rc:>12,.0f} {rc / rn:>7.1f}")
    print(f"{'all':<10} {'':>6} {'':>6} {args.boxes / tot_n:>14,.0f} {args.boxes / tot_c:>12,.0f} "
          f"{tot_n / tot_c:>7.1f}")
    if args.compile_times:
        for opt in ("-O1", "-O2"):
            flags = [opt, *cinterval.compile_flags()[1:]]
            with tempfile.TemporaryDirectory() as tmp:
                src = cinterval.generate_c(pb.f_box)
                t0 = time.perf_counter()
                lib, _, _ = cinterval.compile_c(src, tmp, flags)
                dt = time.perf_counter() - t0
                orig = cinterval.compile_c
                cinterval.compile_c = lambda s, cache=None, flags=None, lib=lib: (lib, "bench", True)
                try:
                    C = CIntervalFunction(pb.f_box)
                finally:
                    cinterval.compile_c = orig
                r = _rate(C, ([c - w, k], [c + w, k]), args.repeat)
            print(f"compile f_box at {opt}: {dt:.2f} s wall (gcc), then {r:,.0f} boxes/s")


if __name__ == "__main__":
    main()
