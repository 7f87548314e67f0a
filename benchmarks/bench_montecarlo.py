"""Monte Carlo throughput on one core: diamond runs per second and the time for 10^4 runs.

Each run is a full ``navsym.simulate`` of a random collision-free start (t in [0, 20], stop at
convergence / contact / leaving; compiled loop) plus its robustness measurements (smallest distance
along the dense output, largest rise of phi), in this process (``workers=1``), as
``navsym montecarlo diamond --runs N --workers 1`` does.  Target: 10^4 runs <= 60 s on one core.

    .venv/bin/python benchmarks/bench_montecarlo.py [RUNS]     (default 10000)
"""

from __future__ import annotations

import sys
import time

import numpy as np

import navsym


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(runs: int = 10_000) -> None:
    model = navsym.build_model(navsym.load_scenario("diamond"))
    navsym.montecarlo(model, 5, seed=0, workers=1)  # warm: build the compiled loop once
    t0 = time.perf_counter()
    res = navsym.montecarlo(model, runs, seed=0, workers=1)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()
    navsym.montecarlo(model, min(runs, 200), seed=1, workers=1, phi_rise=False)
    wall_nophi = (time.perf_counter() - t0) / min(runs, 200)
    # The machine is shared: one plain simulate of the diamond, measured now, puts the figure in proportion.
    one = min(_timed(lambda: navsym.simulate(model)) for _ in range(20))
    print(f"diamond Monte Carlo, {runs} runs on one core: {wall:.1f} s ({1e3 * wall / runs:.2f} ms per run, "
          f"{runs / wall:.0f} runs/s)")
    print(f"  projected for 10^4 runs: {1e4 * wall / runs:.1f} s (target <= 60 s); without the phi-rise measurement "
          f"{1e4 * wall_nophi:.1f} s")
    print(f"  one simulate of the scenario's own start measured in this run: {1e3 * one:.2f} ms; a Monte Carlo run "
          f"costs {wall / runs / one:.1f} of those (random starts take more steps; plus the measurements)")
    # Per-run times of the same tasks (simulate + measurements, as the Monte Carlo task runs them): on a
    # loaded machine the mean carries scheduling stalls of the whole process; the median does not.
    from navsym.montecarlo import _run_task

    spec = {"scenario_toml": model.scenario.to_toml(), "backend": model.backend,
            "cache": str(model.build_info.path.parent.parent), "t_final": 20.0, "contact_tol": 1e-3,
            "phi_rise": True, "simulate": {}}
    per = np.array([_timed(lambda q=q: _run_task((spec, [q.ravel().tolist()]))) for q in res.starts[:500]])
    print(f"  per run over {per.size} of these starts: median {1e3 * np.median(per):.2f} ms, mean "
          f"{1e3 * per.mean():.2f} ms, max {1e3 * per.max():.1f} ms -> 10^4 runs from the median: "
          f"{1e4 * np.median(per):.1f} s")
    print("  counts: " + ", ".join(f"{k} {v}" for k, v in res.counts.items()))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10_000)
