"""Share of known-violating cases that ``falsify`` finds, against the simulations it may use.

Known-violating cases (each has a contact confirmed by a tight re-integration; thin sets near
symmetric configurations, searched over the whole collision-free workspace, clearance d/4):

* ``swap_k1.2``: two agents that must swap sides on a line (start x = -0.3 / +0.3, edge offset
  (0.1, 0), k = 1.2): the exactly head-on starts and a thin set around them make contact;
* ``swap_k1.6``: the same at k = 1.6;
* ``triangle_k1.2``: the built-in 2-edge triangle at k = 1.2: a finite-time collision of agents
  2 and 3 on the Prop. IV.3 invariant line and near it.

Strategies (same budgets and seeds for each):

* ``DE only``: differential evolution on the nominal robustness, no local stage;
* ``DE + shooting 25%`` (the default): 25 % of the budget for DE, the rest near-miss shooting
  (Gauss-Newton on the closest approach with AD sensitivities, restarts around stalled near
  misses; navsym.shooting);
* ``DE + shooting 50%``.

A case counts as found only with a confirmed contact.  The scenario's own start (which passes
in every case) is one candidate.  Prints the share found per strategy and budget, and the mean
simulations used by the successful searches; measured CPU seconds.

    .venv/bin/python benchmarks/bench_falsify.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import navsym
from navsym.falsify import DEFAULT_BUDGET, falsify


def swap(k: float) -> navsym.Scenario:
    return navsym.Scenario(positions=[[-0.3, 0.05], [0.3, 0.0]], edges=[(0, 1, (0.1, 0.0))], R=1.0, d=0.2, k=k,
                           name=f"swap_k{k:g}")


def cases() -> dict[str, navsym.Scenario]:
    return {"swap_k1.2": swap(1.2), "swap_k1.6": swap(1.6), "triangle_k1.2": navsym.load_scenario("triangle_k1.2")}


STRATEGIES = {"DE only": {"local": False, "global_share": 1.0},
              "DE + shooting 25% (default)": {"local": True, "global_share": 0.25},
              "DE + shooting 50%": {"local": True, "global_share": 0.5}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--budgets", type=int, nargs="+", default=sorted({100, 200, DEFAULT_BUDGET}))
    args = ap.parse_args()
    models = {name: navsym.build_model(sc) for name, sc in cases().items()}
    for name, m in models.items():
        start = navsym.contact.confirm(m, m.scenario.positions)
        print(f"{name}: the scenario's own start: {start.text()}")
    print(f"\nshare of (case, seed) searches with a confirmed contact; {args.seeds} seeds x {len(models)} cases")
    print(f"{'strategy':30s} " + "  ".join(f"budget {b:4d}" for b in args.budgets) + "   (mean runs when found; CPU s)")
    for label, opts in STRATEGIES.items():
        cells = []
        for b in args.budgets:
            found, runs = 0, []
            t0 = time.process_time()
            for m in models.values():
                for seed in range(args.seeds):
                    r = falsify(m, "collision", budget=b, seed=seed, neighbourhood=(), workers=1, **opts)
                    if r.falsified:
                        found += 1
                        runs.append(r.runs)
            total = len(models) * args.seeds
            cells.append(f"{found:2d}/{total} ({np.mean(runs) if runs else float('nan'):5.0f} runs, "
                         f"{time.process_time() - t0:5.1f} s)")
        print(f"{label:30s} " + "  ".join(cells))
    print("\nper case at the default budget (default strategy): found / seeds")
    for name, m in models.items():
        ok = sum(falsify(m, "collision", seed=s, neighbourhood=(), workers=1).falsified for s in range(args.seeds))
        print(f"  {name:14s} {ok}/{args.seeds}")


if __name__ == "__main__":
    main()
