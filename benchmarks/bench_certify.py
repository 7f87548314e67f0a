"""Benchmark of ``navsym certify`` against the targets of issue 9 (one core, this process).

Prints, per case: verdict, boxes, boxes/s, wall seconds and CPU seconds of this process, and the
target.  The machine may be shared: CPU seconds (``time.process_time``) are what one core spent;
wall seconds include waiting for the CPU.  Each case has a cap in CPU seconds of this process
(``--cap``, ``--cap-find-k``); a capped case reports ``undecided`` with the share of the domain left.

Cases
-----
1. ``triangle_complete``, k = 100, epsilon 0.02, boundary clearance 0.2 (4 relative coordinates);
   target <= 3 s.
2. ``triangle_complete --find-k`` bracket to 15 %; target <= 60 s.
3. one obstacle, full 6-D: ``triangle_complete`` with an obstacle at (0, -0.45) (navsym's choice,
   the prototype's position is not recorded), boundary clearance 0.2, k = 300; target <= 60 s.
4. ``triangle`` and ``diamond`` at epsilon 0.02 with the boundary term active (boundary clearance
   = epsilon, absolute coordinates), k = the scenario's and ``--k-active`` (default 25.3, 100),
   within the cap.

0. (``--cases 0``) ``triangle_complete`` at ``--k-variants`` (default 1000): the enclosure variants
   side by side in one run (same machine load): no constraint propagation (the squared distances
   not clamped to the region), clamp, clamp + log-derivative form (the default), log-derivative
   form alone, and the default with the mean-value form; boxes and CPU seconds, and the ratio to
   the default.

5. (``--cases 5``) issue 18, the user's region (absolute coordinates, boundary term active, epsilon
   0.02): ``triangle`` k = 100, ``square_obs`` k = 150 (between its empirical 74.5 and the aggregate
   3196), ``diamond`` k = 100, each with today's code (``interior_rule=False``), with rule 4, and with
   rule 4 plus chain subdivision 16 and the mean-value form, in the same run and under the same cap;
   the reference ``triangle_complete --find-k`` and the arb re-check of its certificate (target:
   re-check <= certify); the box walk of ``triangle`` k = 100 for a fixed box budget on this
   process, 2 local workers and a Dask LocalCluster of 2 (same verdict and the same undecided
   volume; the speed-up in wall seconds).

Run: ``python benchmarks/bench_certify.py [--cap 120] [--cases 0 1 2 3 4 5]``.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import time

import navsym
from navsym import Region
from navsym.certify import certify, find_k


def _row(name, verdict, boxes, wall, cpu, target, extra=""):
    rate = boxes / cpu if cpu > 0 else float("nan")
    t = "-" if target is None else f"{target:g} s"
    ok = "" if target is None else ("meets" if cpu <= target and verdict != "undecided" else "MISSES")
    print(f"{name:<44} {verdict:<10} {boxes:>9} {rate:>10,.0f} {wall:>8.1f} {cpu:>8.1f} {t:>7} {ok:<7} {extra}",
          flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cap", type=float, default=120.0, help="CPU-seconds cap per case")
    ap.add_argument("--cap-find-k", type=float, default=300.0, help="CPU-seconds cap of the --find-k case")
    ap.add_argument("--cases", type=int, nargs="*", default=[1, 2, 3, 4])
    ap.add_argument("--k-active", type=float, nargs="*", default=[25.3, 100.0],
                    help="case 4: k tried besides the scenario's (default 25.3 100)")
    ap.add_argument("--k-variants", type=float, default=1000.0, help="case 0: the k of the variant comparison")
    args = ap.parse_args()
    print(f"bench_certify: {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, cap {args.cap:g} CPU s per case, "
          f"{args.cap_find_k:g} CPU s for --find-k")
    print(f"{'case':<44} {'verdict':<10} {'boxes':>9} {'boxes/s':>10} {'wall s':>8} {'cpu s':>8} "
          f"{'target':>7} {'':<7} notes")
    tc = navsym.load_scenario("triangle_complete")
    inactive = Region(epsilon=0.02, boundary_clearance=0.2)
    if 0 in args.cases:
        _variants(tc, inactive, args.k_variants, args.cap)
    if 1 in args.cases:
        c0, t0 = time.process_time(), time.monotonic()
        r = certify(tc, inactive, k=100, time_limit=args.cap, clock="cpu")
        _row("triangle_complete k=100 (4-D relative)", r.verdict, r.boxes, time.monotonic() - t0,
             time.process_time() - c0, 3.0, _note(r))
    if 2 in args.cases:
        c0, t0 = time.process_time(), time.monotonic()
        fk = find_k(tc, inactive, rel_width=0.15, time_limit=args.cap_find_k, clock="cpu")
        boxes = sum(x["boxes"] for x in fk.runs)
        _row("triangle_complete --find-k (15 %)", fk.status, boxes, time.monotonic() - t0,
             time.process_time() - c0, 60.0, fk.summary())
        for x in fk.runs:
            v = "no witness" if x.get("witness_only") and x["verdict"] == "undecided" else x["verdict"]
            how = "witness search" if x.get("witness_only") else "branch and bound"
            print(f"    k = {x['k']:<10.4g} {v:<10} {x['boxes']:>9} boxes {x['seconds']:>8.1f} s "
                  f"(left {x['undecided_fraction']:.3g}; {how})")
    if 3 in args.cases:
        d = tc.to_dict()
        d["name"] = "triangle_complete_obstacle"
        d["obstacles"] = [[0.0, -0.45]]
        sc = navsym.Scenario.from_dict(d)
        c0, t0 = time.process_time(), time.monotonic()
        r = certify(sc, inactive, k=300, time_limit=args.cap, clock="cpu")
        _row("one obstacle, 6-D, k=300", r.verdict, r.boxes, time.monotonic() - t0,
             time.process_time() - c0, 60.0, _note(r))
    if 5 in args.cases:
        _issue18(args.cap)
    if 4 in args.cases:
        for name in ("triangle", "diamond"):
            sc = navsym.load_scenario(name)
            for k in [sc.k, *args.k_active]:
                c0, t0 = time.process_time(), time.monotonic()
                r = certify(sc, Region(epsilon=0.02), k=k, time_limit=args.cap, clock="cpu")
                _row(f"{name} k={k:g}, boundary active ({sc.n_agents * sc.dim}-D)", r.verdict, r.boxes,
                     time.monotonic() - t0, time.process_time() - c0, None, _note(r))


SQUARE_OBS = "/work/shared/scenarios/square_obs.toml"


def _issue18(cap: float) -> None:
    """Case 5: the targets of issue 18 against today's code (rule 4 off) in the same run."""
    import os

    from navsym.certify import recheck_certificate
    from navsym.executor import get_executor

    region = Region(epsilon=0.02)
    cases = [("triangle", 100.0, 600.0, "bracket within 15 % in <= 600 s"),
             (SQUARE_OBS, 150.0, 1800.0, "certified k <= 2 x 74.5 in <= 1800 s"),
             ("diamond", 100.0, 3600.0, "certified k <= 2 x empirical in <= 3600 s on 2 cores")]
    for name, k, target, what in cases:
        if name == SQUARE_OBS and not os.path.exists(name):
            print(f"{name}: not found, skipped", flush=True)
            continue
        sc = navsym.load_scenario(name)
        variants = (("today", False, 4, False), ("rule 4", True, 4, False),
                    ("rule 4, subdivide 16, mean value", True, 16, True))
        for label, interior, sub, mv in variants:
            w0, c0 = time.perf_counter(), time.process_time()
            r = certify(sc, region, k=k, time_limit=cap, clock="cpu", interior_rule=interior, subdivide=sub,
                        mean_value=mv)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            held = "" if not r.held_by else r.held_by["summary"]
            _row(f"{sc.name} k={k:g} absolute [{label}]", r.verdict, r.boxes, wall, cpu, target,
                 f"{what}; left {r.undecided_fraction:.3g}; rules {r.rule_counts}; {held}")
    # the reference bracket and the re-check of its certificate
    import tempfile

    tc = navsym.load_scenario("triangle_complete")
    with tempfile.TemporaryDirectory() as tmp:
        w0, c0 = time.perf_counter(), time.process_time()
        fk = find_k(tc, Region(epsilon=0.02, boundary_clearance=0.2), time_limit=max(cap, 60.0), clock="cpu",
                    out=tmp)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        _row("triangle_complete --find-k", fk.status, sum(r["boxes"] for r in fk.runs), wall, cpu, 60.0,
             f"({fk.k_refuted}, {fk.k_certified}]")
        if fk.certificate:
            w1, c1 = time.perf_counter(), time.process_time()
            chk = recheck_certificate(fk.certificate)
            _row("  re-check of its certificate (arb)", "accepted" if chk.ok else "REJECTED", chk.leaves,
                 time.perf_counter() - w1, time.process_time() - c1, cpu,
                 f"{chk.leaves / max(chk.seconds, 1e-9):,.0f} leaves/s; target <= certify's {cpu:.1f} CPU s")
    # executors: the same box budget on this process, 2 local workers, a Dask LocalCluster of 2
    tri = navsym.load_scenario("triangle")
    budget = 400_000
    base = None
    for label in ("this process", "2 local workers", "Dask LocalCluster(2)"):
        cluster = None
        if label.startswith("Dask"):
            try:
                from dask.distributed import LocalCluster
            except ImportError:
                print("dask.distributed not installed: Dask case skipped", flush=True)
                continue
            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
            ex = get_executor(None, cluster)
        else:
            ex = get_executor(1 if label == "this process" else 2)
        try:
            w0, c0 = time.perf_counter(), time.process_time()
            r = certify(tri, region, k=100.0, max_boxes=budget, executor=ex, interior_rule=False,
                        witness_samples=0)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        finally:
            ex.close()
            if cluster is not None:
                cluster.close()
        base = wall if base is None else base
        _row(f"triangle k=100, {budget} boxes, {label}", r.verdict, r.boxes, wall, cpu, None,
             f"left {r.undecided_fraction:.6g}; wall speed-up {base / wall:.2f}x (cpu s: this process only)")


def _variants(tc, region, k, cap) -> None:
    """Case 0: one k, the enclosure variants of navsym.certify.problem.Spec in one run."""
    engine = importlib.import_module("navsym.certify.engine")
    from navsym.certify.problem import Spec

    variants = [("default (clamp + log form + model graph)", {}, {}),
                ("no clamp, model graph only (before)", {"clamp": False, "log_form": False}, {}),
                ("clamp, model graph only", {"log_form": False}, {}),
                ("clamp, log form only", {"model_form": False}, {}),
                ("default + mean-value form", {}, {"mean_value": True})]
    base = None
    original = engine.Spec
    try:
        for name, spec_kw, kw in variants:
            engine.Spec = functools.partial(Spec, **spec_kw)
            c0, t0 = time.process_time(), time.monotonic()
            r = certify(tc, region, k=k, time_limit=cap, clock="cpu", **kw)
            cpu = time.process_time() - c0
            if base is None:
                base = (cpu, r.boxes)
            _row(f"k={k:g}: {name}", r.verdict, r.boxes, time.monotonic() - t0, cpu, None,
                 f"x{cpu / base[0]:.2f} CPU, x{r.boxes / base[1]:.2f} boxes of the default; " + _note(r))
    finally:
        engine.Spec = original


def _note(r) -> str:
    if r.verdict == "undecided":
        return f"{r.undecided_fraction:.3g} of the domain left ({r.undecided_boxes} boxes): {r.reason}"
    if r.verdict == "refuted":
        return f"witness S <= {r.witness['S_upper']:.3g} ({r.reason or 'box search'})"
    return f"{r.leaves} leaves, rules {r.rule_counts}"


if __name__ == "__main__":
    main()
