"""Re-check rates: the python-flint reference (navsym.certify.arb) and the fast C engine
(navsym.certify.fastcheck), leaves/s per core on the same certificate, and the re-check time
against the certify time of the reference ``--find-k`` certificate.

``--engines`` (section 1, the issue-18 figures):
  * builds the reference certificate in this run: ``navsym certify triangle_complete --find-k
    --boundary-clearance 0.2`` (``--rel-width 1`` by default: 279 k leaves; ``--rel-width 0.15``
    is the 2.4 M-leaf one), on ``--workers`` local processes, timing it (wall, and CPU of this
    process and its workers);
  * re-checks it with the fast engine on the same number of workers (wall, CPU), and reports the
    ratio re-check / certify;
  * leaves/s per core (CPU seconds, one process) on the same random sample of ``--sample`` leaves
    for: the python-flint reference, the C engine with arb only (pre-pass off), and the C engine
    as it runs (double-interval pre-pass, then arb);
  * the cost of one arb and one MPFI operation in C (mul + add, and log + exp, on balls/intervals
    of doubles), which is why the engine is built on arb (MPFI is measured only if
    libmpfi-dev is installed).

Without ``--engines``: the older section below (the reference alone on plain-bisection
certificates and their coarsened trees).

Certificates are built by the plain bisection of tests/test_certify_arb.py (not the
certifier): the two-agent case at k = 60, every k >= 100 at once (t = 1/k a coordinate), and
the same trees coarsened by one and two levels (sibling rule-0 leaves merged), which imitates
a certifier whose enclosures are tighter than the re-check's natural arb extension, so that
the re-check must subdivide.  Also the raw enclosure rate (boxes/s) on triangle_complete.

Run:  .venv/bin/python benchmarks/bench_recheck.py [--engines [--rel-width 1] [--workers 2] [--sample 3000]]
Prints one line per case: leaves, rule counts, subdivided leaves, evaluations, seconds,
leaves/s, and ratios to the uncoarsened case of the same run.  Timings are of this machine
under the load at the time; ratios within one run are the comparable figures.
"""

from __future__ import annotations

import math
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


_OPS_C = r"""
#include <stdio.h>
#include <time.h>
#include ARBH
#ifdef WITH_MPFI
#include <mpfi.h>
#endif
static double now(void) { return (double) clock() / CLOCKS_PER_SEC; }
int main(void)
{
    const int n = 400000, m = 40000;
    arb_t x, y, z; arb_init(x); arb_init(y); arb_init(z);
    double t = now();
    for (int i = 0; i < n; i++) { arb_set_d(x, 0.3 + 1e-9 * i); arb_set_d(z, 0.31 + 1e-9 * i);
        arb_union(x, x, z, 128); arb_mul(y, x, x, 128); arb_add(y, y, x, 128); }
    printf("arb 128 bits   mul+add %6.1f ns", 1e9 * (now() - t) / n);
    t = now();
    for (int i = 0; i < m; i++) { arb_set_d(x, 0.3 + 1e-9 * i); arb_set_d(z, 0.31 + 1e-9 * i);
        arb_union(x, x, z, 128); arb_log(y, x, 128); arb_exp(y, y, 128); }
    printf("   log+exp %7.1f ns\n", 1e9 * (now() - t) / m);
#ifdef WITH_MPFI
    mpfi_t a, b; mpfi_init2(a, 128); mpfi_init2(b, 128);
    t = now();
    for (int i = 0; i < n; i++) { mpfi_interv_d(a, 0.3 + 1e-9 * i, 0.31 + 1e-9 * i); mpfi_mul(b, a, a);
        mpfi_add(b, b, a); }
    printf("mpfi 128 bits  mul+add %6.1f ns", 1e9 * (now() - t) / n);
    t = now();
    for (int i = 0; i < m; i++) { mpfi_interv_d(a, 0.3 + 1e-9 * i, 0.31 + 1e-9 * i); mpfi_log(b, a);
        mpfi_exp(b, b); }
    printf("   log+exp %7.1f ns\n", 1e9 * (now() - t) / m);
#endif
    return 0;
}
"""


def _op_costs() -> None:
    import shutil
    import subprocess

    from navsym.certify import fastcheck as F

    fl = F._flavour()
    if isinstance(fl, str):
        print(f"op costs: skipped ({fl})")
        return
    header, libs = fl
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "ops.c"
        src.write_text(_OPS_C.replace("ARBH", header))
        for extra in (["-DWITH_MPFI", "-lmpfi"], []):
            cmd = [shutil.which("gcc") or "cc", "-O2", str(src), "-o", str(Path(tmp) / "ops"), *extra, *libs]
            if subprocess.run(cmd, capture_output=True).returncode == 0:
                break
        print(subprocess.run([str(Path(tmp) / "ops")], capture_output=True, text=True).stdout, end="")
        if not extra:
            print("(MPFI not measured: libmpfi-dev not installed)")


def _cpu_all() -> float:
    import resource

    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def engines(rel_width: float, workers: int, sample: int, certificate: str | None) -> None:
    from navsym.certify import fastcheck as F
    from navsym.certify import find_k
    from navsym.executor import get_executor
    from navsym.region import Region
    from navsym.scenario import Scenario

    print("1. engines (CPU seconds are what the cores spent; wall includes waiting: the machine may be shared)")
    _op_costs()
    tmp = tempfile.mkdtemp(prefix="bench-recheck-")
    if certificate is None:
        sc = load_scenario("triangle_complete")
        w0, c0 = time.perf_counter(), _cpu_all()
        with get_executor(workers) as ex:
            res = find_k(sc, Region(epsilon=0.02, boundary_clearance=0.2), rel_width=rel_width, time_limit=3600,
                         executor=ex, out=Path(tmp), progress=False)
        cert_wall, cert_cpu = time.perf_counter() - w0, _cpu_all() - c0
        certificate = res.certificate
        print(f"certify triangle_complete --find-k --boundary-clearance 0.2 --rel-width {rel_width:g}: "
              f"bracket ({res.k_refuted}, {res.k_certified:.6g}], {workers} workers: {cert_wall:.1f} s wall, "
              f"{cert_cpu:.1f} s CPU")
    else:
        cert_wall = cert_cpu = math.nan
    w0, c0 = time.perf_counter(), _cpu_all()
    with get_executor(workers) as ex:
        r = F.recheck_certificate(certificate, executor=ex)
    rc_wall, rc_cpu = time.perf_counter() - w0, _cpu_all() - c0
    print(f"fast re-check ({r.engine}), {workers} workers: ok={r.ok} {r.leaves} leaves {r.rule_counts}, "
          f"{rc_wall:.1f} s wall, {rc_cpu:.1f} s CPU ({r.leaves / rc_cpu:.0f} leaves per CPU s, all included)")
    if math.isfinite(cert_wall):
        print(f"re-check / certify: wall {rc_wall / cert_wall:.2f}, CPU {rc_cpu / cert_cpu:.2f} "
              "(target: <= 1, the re-check no slower than the proof)")
    cx, LO, HI, rule, bound, info = F._load(Path(certificate), A.DEFAULT_MAX_SUBDIVISION)
    idx = np.sort(np.random.default_rng(0).choice(len(LO), min(sample, len(LO)), replace=False))
    args = (LO[idx], HI[idx], rule[idx], bound[idx], info[idx])
    lib = F.library_for(Scenario.from_dict(cx["scenario"]))
    lib.setup(cx)
    rates = {}
    for name, pre in (("fast C (pre-pass + arb)", True), ("C arb only (pre-pass off)", False)):
        lib.prepass(pre)
        t0 = time.process_time()
        codes, st = lib.check(*args)
        rates[name] = len(idx) / (time.process_time() - t0)
        print(f"{name:<28} {rates[name]:9.0f} leaves/s per core  (sample of {len(idx)}: {int(codes.sum())} "
              f"rejected, {int(st[1])} evaluations, {int(st[2])} closed by the pre-pass)")
    lib.prepass(True)
    t0 = time.process_time()
    out = A._check_batch((cx, 0, *args))
    rates["ref"] = len(idx) / (time.process_time() - t0)
    print(f"{'python-flint reference':<28} {rates['ref']:9.0f} leaves/s per core  (same sample: "
          f"{len(out['failures'])} rejected, {out['evaluations']} evaluations)")
    fast = rates["fast C (pre-pass + arb)"]
    print(f"fast / reference: x{fast / rates['ref']:.1f} per core (target: >= 30 000 leaves/s per core, x20); "
          f"arb-only C / reference: x{rates['C arb only (pre-pass off)'] / rates['ref']:.1f}")


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--engines", action="store_true", help="section 1: both engines, re-check vs certify")
    ap.add_argument("--rel-width", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sample", type=int, default=3000)
    ap.add_argument("--certificate", default=None, help="use this certificate instead of building one")
    a = ap.parse_args()
    if a.engines:
        engines(a.rel_width, a.workers, a.sample, a.certificate)
        return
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
