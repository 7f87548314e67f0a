"""Cost of calling the model from Python, per path (issue 2: <= ~1 us overhead per call).

Run:  .venv/bin/python benchmarks/bench_call_overhead.py [SCENARIO]

Prints, for u and S on the scenario (default diamond): the plain casadi call, the raw
buffer() trigger (the floor: the evaluation itself plus CasADi's dispatch), the NavModel
numpy method, and the overhead of the numpy method over the raw trigger, for the compiled
and the interpreted (SX VM) backends, all measured in this one run.
"""

from __future__ import annotations

import sys
import timeit

import numpy as np

import navsym


def per_call_us(fn, number: int) -> float:
    """Best of 5 repeats, microseconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main(name: str = "diamond") -> None:
    sc = navsym.load_scenario(name)
    q = np.array(sc.positions)
    print(f"scenario {name}: N = {sc.n_agents}, n = {sc.dim}, s = {sc.n_obstacles}")
    print(f"{'backend':12s} {'fn':3s} {'plain f(q,p)':>13s} {'buffer()':>10s} {'numpy method':>13s} "
          f"{'overhead':>9s} {'plain/method':>13s}")
    for backend in ("compiled", "interpreted"):
        m = navsym.build_model(sc, backend=backend)
        for fname, method in (("u", m.u), ("S", m.S)):
            f = m.functions[fname]
            qf, p = q.reshape(-1), m.params
            plain = per_call_us(lambda: f(qf, p), 2000)
            method(q)
            trig = m._calls[fname].trigger
            raw = per_call_us(trig, 100000)
            meth = per_call_us(lambda: method(q), 50000)
            print(f"{backend:12s} {fname:3s} {plain:10.2f} us {raw:7.3f} us {meth:10.3f} us "
                  f"{meth - raw:6.3f} us {plain / meth:12.1f}x")
    print("target: overhead (numpy method - raw buffer call) about 1 us or less")


if __name__ == "__main__":
    main(*sys.argv[1:])
