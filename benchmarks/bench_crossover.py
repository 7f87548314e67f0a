"""Where the sparse model beats the dense one: build time and u time of both, small N.

Scenario: generated 2-D rings (``navsym.formations.ring``, spacing 1.5 d).  Dense: the
compiled NavModel (fresh cache, so its build includes compiling); sparse: the SparseModel
(its kernel compiled once in a fresh cache, reused for every N).  The figures decide
``navsym.model.SPARSE_ABOVE`` (build_model's automatic choice).

    python benchmarks/bench_crossover.py [--max-n 16]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from navsym import build_model, formations
from navsym.sparse import SparseModel


def _t(f, q, reps=200):
    f(q)
    t0 = time.perf_counter()
    for _ in range(reps):
        f(q)
    return (time.perf_counter() - t0) / reps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-n", type=int, default=16)
    args = ap.parse_args()
    dense_cache = tempfile.mkdtemp(prefix="navsym-bench-dense-")
    sparse_cache = tempfile.mkdtemp(prefix="navsym-bench-sparse-")
    print(f"{'N':>4} {'dense build s':>13} {'dense u us':>10} {'sparse build s':>14} {'sparse u us':>11} "
          f"{'build ratio':>11}")
    for N in range(4, args.max_n + 1, 4):
        sc = formations.ring(N, seed=1)
        q = np.array(sc.positions)
        t0 = time.perf_counter()
        dm = build_model(sc, cache=dense_cache, form="dense")
        tb_d = time.perf_counter() - t0
        t0 = time.perf_counter()
        sm = SparseModel(sc, cache=sparse_cache)
        tb_s = time.perf_counter() - t0
        tu_d = _t(dm.u, q)
        tu_s = _t(lambda x: (setattr(sm, "_last_q", None), sm.u(x)), q)
        print(f"{N:>4} {tb_d:>13.2f} {tu_d * 1e6:>10.1f} {tb_s:>14.2f} {tu_s * 1e6:>11.1f} {tb_d / tb_s:>11.1f}")


if __name__ == "__main__":
    main()
