"""Which global stage, and does the local stage help?  Same problems, budgets and seeds for each.

Problems:
* ``headon``: two agents that must swap sides on a line (offset 0.1 < d, k = 1.2), search box
  +-0.06 around a passing start; a contact exists (exactly head-on starts and a thin set around
  them).  Reported: falsified or not and the simulations used, per seed.
* ``triangle_k1.2``, property collision over the whole workspace (clearance d/4): no contact is
  known; reported: the best robustness reached (smaller is closer to a contact).

Methods: differential evolution (scipy, the population evaluated as one batch) and dual annealing
(scipy, one run at a time), each with and without the local stage (L-BFGS-B with fixed-step AD
sensitivities).  A CMA-ES package (``cma`` on PyPI) was not added: DE already evaluates in
parallel batches on the executor and, below, reaches the headon contact within the budget.

    .venv/bin/python benchmarks/bench_falsify.py
"""

from __future__ import annotations

import time

import numpy as np

import navsym
from navsym.falsify import SearchSpace, falsify


def headon() -> navsym.Scenario:
    return navsym.Scenario(positions=[[-0.3, 0.05], [0.3, 0.0]], edges=[(0, 1, (0.1, 0.0))], R=1.0, d=0.2, k=1.2,
                           name="headon")


def main(seeds=(0, 1, 2)) -> None:
    configs = [("de", False), ("de", True), ("annealing", False), ("annealing", True)]
    sc = headon()
    m = navsym.build_model(sc)
    print("headon, collision, box +-0.06, budget 60: falsified? (simulations used) per seed")
    for method, local in configs:
        cells, t0 = [], time.perf_counter()
        for seed in seeds:
            r = falsify(m, "collision", SearchSpace(sc, around=0.06), budget=60, seed=seed, method=method,
                        local=local, neighbourhood=(), workers=1)
            cells.append(f"{'yes' if r.falsified else 'no '} ({r.runs:3d}, {r.stage})")
        print(f"  {method:9s} local={'on ' if local else 'off'}  " + "  ".join(cells)
              + f"   {time.perf_counter() - t0:.1f} s")
    tri = navsym.load_scenario("triangle_k1.2")
    mt = navsym.build_model(tri)
    print("\ntriangle_k1.2, collision, whole workspace, budget 120: best robustness per seed (min distance - 1e-3)")
    for method, local in configs:
        vals, stages, t0 = [], [], time.perf_counter()
        for seed in seeds:
            r = falsify(mt, "collision", budget=120, seed=seed, method=method, local=local, neighbourhood=(),
                        workers=1)
            vals.append(r.robustness)
            stages.append(r.stage)
        print(f"  {method:9s} local={'on ' if local else 'off'}  " + "  ".join(f"{v:9.3g}" for v in vals)
              + f"   median {np.median(vals):.3g}   best found by {','.join(stages)}"
              + f"   {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
