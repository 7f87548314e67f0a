"""Re-check rate of navsym.certify.arb (leaves/s on one core) and the cost of subdivision.

Certificates are built by the plain bisection of tests/test_certify_arb.py (not the
certifier): the two-agent case at k = 60, every k >= 100 at once (t = 1/k a coordinate), and
the same trees coarsened by one and two levels (sibling rule-0 leaves merged), which imitates
a certifier whose enclosures are tighter than the re-check's natural arb extension, so that
the re-check must subdivide.  Also the raw enclosure rate (boxes/s) on triangle_complete.

Run:  .venv/bin/python benchmarks/bench_recheck.py
Prints one line per case: leaves, rule counts, subdivided leaves, evaluations, seconds,
leaves/s, and ratios to the uncoarsened case of the same run.  Timings are of this machine
under the load at the time; ratios within one run are the comparable figures.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_certify_arb import REGION, _pair_scenario, bisect_certificate, coarsen, write_certificate  # noqa: E402

from navsym import load_scenario  # noqa: E402
from navsym.certify import arb as A  # noqa: E402


def run(name, header, arrays, tmp, base=None):
    path = write_certificate(Path(tmp) / f"{name}.npz", header, arrays)
    t0 = time.perf_counter()
    r = A.recheck_certificate(path)
    dt = time.perf_counter() - t0
    rate = r.leaves / dt
    extra = "" if base is None else f"  (x{dt / base:.1f} the time of the fine tree)"
    print(f"{name:<28} ok={r.ok!s:<5} leaves={r.leaves:<6} rules={r.rule_counts} subdivided={r.subdivided:<5} "
          f"evaluations={r.evaluations:<6} {dt:7.2f} s  {rate:8.0f} leaves/s{extra}")
    return dt


def main() -> None:
    sc = _pair_scenario()
    with tempfile.TemporaryDirectory() as tmp:
        print("re-check on one core (serial executor)")
        h, a = bisect_certificate(sc, REGION, k=60.0)
        base = run("pair k=60", h, a, tmp)
        for lv in (1, 2):
            run(f"pair k=60 coarsened {lv}", h, coarsen(a, lv), tmp, base)
        h, a = bisect_certificate(sc, REGION, k=100.0, t_coordinate=True, max_depth=40)
        base = run("pair every k>=100 (t)", h, a, tmp)
        for lv in (1, 2):
            run(f"pair k>=100 coarsened {lv}", h, coarsen(a, lv), tmp, base)

    tc = load_scenario("triangle_complete")
    rng = np.random.default_rng(0)
    boxes = []
    for _ in range(300):
        x2 = rng.uniform(-0.6, 0.6, 2)
        x3 = x2 + rng.uniform(0.05, 0.25) * np.array([1.0, 0.0]) @ np.array([[0, 1], [-1, 0]]) ** rng.integers(2)
        x = np.concatenate([x2, x3])
        boxes.append((x - 1e-3, x + 1e-3))
    t0 = time.perf_counter()
    for lo, hi in boxes:
        A.enclose(tc, "relative", lo, hi, 100.0, 100.0)
    dt = time.perf_counter() - t0
    print(f"enclose triangle_complete (relative, 4 coordinates, k = 100): {len(boxes) / dt:.0f} boxes/s "
          f"({1e3 * dt / len(boxes):.2f} ms per box)")


if __name__ == "__main__":
    main()
