"""Benchmark of the generated per-agent C controller (issue 6).

Prints, for the three built-in scenarios, measured in this one run:

1. ns per controller call in a tight C loop (gcc -O2 and -O3, inputs cycling over 256
   recorded agent situations so nothing is constant-folded), and per full closed-loop
   evaluation (one call per agent);
2. a lower bound from CasADi's instruction list and the machine's measured cost per
   operation (scalar throughput, 8 independent chains, best of 3): each instruction at
   its cheapest possible realisation (selects, comparisons, negations free; SIMD packing
   of arithmetic; see ``lower_bound``), the busiest resource deciding; the ratio of (1)
   to it; and, for comparison, the earlier scalar-cost estimate (which code can beat:
   it is no bound);
3. the speed-up of the C loop over evaluating the model's u from Python (the buffered
   ``model.call`` path and a plain ``casadi.Function`` call);
4. code size (arm-none-eabi-size text/data/bss) and stack (-fstack-usage) of the
   Cortex-M4F build, double and float, if the cross-compiler is installed.

Run: ``/work/venv/bin/python benchmarks/bench_embedded.py``
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import navsym
from navsym.embedded import arm_footprint, controller_inputs, generate_controller, operation_counts

BUILTINS = ("triangle", "triangle_k1.2", "diamond")
CC = shutil.which("cc") or "gcc"
OPCOST_SRC = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <time.h>
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec; }
volatile double vx = 1e-9, vy = 1.0000000001, vh = 0.5, sink;
#define CH(OP) do { OP(a0); OP(a1); OP(a2); OP(a3); OP(a4); OP(a5); OP(a6); OP(a7); } while (0)
#define RUN(NAME, INIT, OP, REPS) { \
  double best = 1e30; int r; \
  for (r = 0; r < 5; ++r) { \
    double a0 = INIT, a1 = INIT + 0.01, a2 = INIT + 0.02, a3 = INIT + 0.03, a4 = INIT + 0.04, \
           a5 = INIT + 0.05, a6 = INIT + 0.06, a7 = INIT + 0.07, t0; long i; \
    t0 = now(); \
    for (i = 0; i < REPS; ++i) CH(OP); \
    t0 = now() - t0; if (t0 < best) best = t0; \
    sink = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7; } \
  printf("%s %.6g\n", NAME, 1e9 * best / (8.0 * (double)REPS)); }
#define ADD(a) a = a + x
#define MUL(a) a = a * y
#define DIV(a) a = a / y
#define SQRT(a) a = sqrt(a)
#define EXP(a) a = exp(-a)
#define POW(a) a = pow(h, a)
int main(void) {
  const double x = vx, y = vy, h = vh;
  RUN("add", 1.0, ADD, 20000000L)
  RUN("mul", 1.0, MUL, 20000000L)
  RUN("div", 1.0, DIV, 5000000L)
  RUN("sqrt", 2.0, SQRT, 5000000L)
  RUN("exp", 0.5, EXP, 2000000L)
  RUN("pow", 0.5, POW, 1000000L)
  return 0;
}
"""


def _run_c(src: str, work: Path, name: str, flags: list[str], extra: list[str] = ()) -> str:
    c = work / f"{name}.c"
    c.write_text(src)
    exe = work / name
    subprocess.run([CC, "-std=c99", *flags, "-I", str(work), str(c), *extra, "-o", str(exe), "-lm"],
                   check=True, capture_output=True, text=True)
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout


def op_costs(work: Path, opt: str, runs: int = 3) -> dict[str, float]:
    """ns per scalar operation (throughput) on this machine, by class: the best of ``runs``."""
    best: dict[str, float] = {}
    for _ in range(runs):
        out = _run_c(OPCOST_SRC, work, f"opcost{opt[1:]}", [opt, "-fno-tree-vectorize"])
        for line in out.splitlines():
            k, v = line.split()
            best[k] = min(best.get(k, np.inf), float(v))
    simple = 0.5 * (best["add"] + best["mul"])
    return {"add_sub_mul": simple, "compare_select": simple, "div": best["div"],
            "sqrt": best["sqrt"], "exp": best["exp"], "pow": best["pow"], "log": best["exp"]}


def vector_width(opt: str) -> int:
    """Doubles per SIMD register the compiler may use with the benchmark's flags (no -march)."""
    macros = subprocess.run([CC, opt, "-dM", "-E", "-"], input="", capture_output=True, text=True).stdout
    return 4 if "__AVX__" in macros else 2 if "__SSE2__" in macros else 1


# CasADi instruction -> resource class for the lower bound; classes absent here cost nothing.
_ALU_OPS = (ca.OP_ADD, ca.OP_SUB, ca.OP_MUL, ca.OP_SQ, ca.OP_TWICE, ca.OP_FMIN, ca.OP_FMAX,
            ca.OP_CONSTPOW)
_DIVIDER_OPS = (ca.OP_DIV, ca.OP_INV, ca.OP_SQRT)
_LIBM_OPS = {ca.OP_EXP: "exp", ca.OP_LOG: "log", ca.OP_POW: "pow"}


def lower_bound(f, cost: dict[str, float], width: int) -> tuple[float, dict[str, float]]:
    """A lower bound (ns per call) on the controller's time, from its instructions and measured costs.

    Each instruction is charged the least any correct compilation could spend on it, per resource:

    * free: inputs, outputs, constants, copies, negation, fabs, comparisons, logic and
      if_else_zero (they can fold into neighbours, become bit masks or predicted branches);
    * floating-point ALU (add, sub, mul, square, twice, fmin, fmax, and x^c, whose cheapest
      case c = 2 is one multiply): the measured scalar throughput cost divided by the SIMD
      width (the compiler may pack independent operations);
    * divider (div, 1/x, sqrt): likewise, measured cost / SIMD width;
    * libm (exp, log, pow with a variable exponent): the measured scalar call throughput
      (without -ffast-math gcc has no vector libm to call).

    The resources may run concurrently, so the bound is the busiest one, not the sum.  It is a
    bound given the measured costs (best of several runs at full throughput): no schedule can
    issue more operations per ns than the benchmark loops did.

    Returns
    -------
    (bound, work per resource)
    """
    work = {"alu": 0.0, "divider": 0.0, "libm": 0.0}
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in _ALU_OPS:
            work["alu"] += cost["add_sub_mul"] / width
        elif op in _DIVIDER_OPS:
            work["divider"] += cost["sqrt" if op == ca.OP_SQRT else "div"] / width
        elif op in _LIBM_OPS:
            work["libm"] += cost[_LIBM_OPS[op]]
    return max(work.values()), work


def estimate(counts: dict[str, int], cost: dict[str, float]) -> float:
    """A cost *estimate* (not a bound): every instruction at its scalar cost, ALU work and divider
    work overlapped (the busier one).  It charges comparisons, selects and negations as adds and
    every x^c as a pow call, and ignores SIMD, so real code can beat it (triangle_k1.2 did: 0.95).
    """
    alu = sum(counts[k] * cost[k] for k in ("add_sub_mul", "compare_select", "exp", "pow", "log"))
    divider = sum(counts[k] * cost[k] for k in ("div", "sqrt"))
    return max(alu, divider)


def bench_source(gc, inputs) -> str:
    p, n = gc.prefix, gc.dim
    M, A, B = gc.max_neighbours, gc.max_sensed_agents, gc.max_sensed_obstacles

    def arr(key, width):
        rows = ",\n".join("{" + ", ".join(repr(float(v)) for v in np.ravel(i[key])) + "}"
                          if np.size(i[key]) else "{0}" for i in inputs)
        return f"static {p}_real v_{key}[NV][{max(width, 1)}] = {{\n{rows}\n}};\n"

    cnt = ",\n".join("{" + ", ".join(str(int(c)) for c in i["cnt"]) + "}" for i in inputs)
    return (
        "#define _POSIX_C_SOURCE 199309L\n#include <stdio.h>\n#include <time.h>\n"
        f'#include "{p}.h"\n#define NV {len(inputs)}\n'
        + arr("q", n) + arr("nb", M * n) + arr("off", M * n) + arr("sa", A * n) + arr("so", B * n)
        + f"static int v_cnt[NV][3] = {{\n{cnt}\n}};\n"
        + f"""volatile {p}_real sink;
static double now(void) {{ struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec; }}
int main(void) {{
  {p}_real u[{n}], acc = 0;
  long reps = 20000, r; int v, k;
  for (k = 0; k < 7; ++k) {{
    double t0 = now();
    for (r = 0; r < reps; ++r)
      for (v = 0; v < NV; ++v) {{
        {p}_u(v_q[v], v_cnt[v][0], v_nb[v], v_off[v], v_cnt[v][1], v_sa[v], v_cnt[v][2], v_so[v],
              u, 0, 0);
        acc += u[0];
      }}
    printf("%.6g\\n", 1e9 * (now() - t0) / ((double)reps * NV));
  }}
  sink = acc;
  return 0;
}}
""")


def situations(sc, model, rng, count=256):
    """Agent inputs recorded along a simulated run and around the formation."""
    traj = navsym.simulate(model, method="rk4", dt=0.02, t_final=10.0, stop_when_converged=False)
    qs = list(traj.positions[:: max(1, len(traj.positions) // 32)])
    while len(qs) < count // sc.n_agents + 1:
        q = sc.formation() + rng.normal(0, 0.1, (sc.n_agents, sc.dim))
        if np.all(np.linalg.norm(q, axis=1) < sc.R - 1e-3):
            qs.append(q)
    out = [controller_inputs(sc, q, i) for q in qs for i in range(sc.n_agents)]
    return out[:count], qs


def time_python(model, qs) -> tuple[float, float]:
    """Median ns per full u(q) evaluation: buffered model.call, plain casadi.Function call."""
    f, p = model.functions["u"], model.params
    res = []
    for call in (lambda q: model.call("u", q), lambda q: f(q.ravel(), p)):
        per = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(20):
                for q in qs:
                    call(q)
            per.append((time.perf_counter() - t0) / (20 * len(qs)))
        res.append(1e9 * statistics.median(per))
    return res[0], res[1]


def main() -> None:
    rng = np.random.default_rng(3)
    work = Path(tempfile.mkdtemp(prefix="navsym-bench-embedded-"))
    print(f"compiler: {subprocess.run([CC, '--version'], capture_output=True, text=True).stdout.splitlines()[0]}")
    head = (f"{'scenario':14s} {'ops':>5s} {'bound ns':>8s} {'estim ns':>8s} {'C -O2 ns':>9s} "
            f"{'C -O3 ns':>9s} {'/bound':>6s} {'/estim':>6s} {'N calls ns':>10s} {'py call ns':>10s} "
            f"{'py plain ns':>11s} {'speed-up':>8s} {'vs plain':>8s}")
    print(head)
    cost_lines = []
    for name in BUILTINS:
        sc = navsym.load_scenario(name)
        model = navsym.build_model(sc)
        gc = generate_controller(sc, prefix="nb")
        gc.write(work / name)
        counts = operation_counts(gc.function)
        inputs, qs = situations(sc, model, rng)
        # The machine is shared and noisy: time the controller and the operation costs in
        # alternation, three rounds, and keep the best of each (the same moments' machine).
        ns: dict[str, float] = {}
        costs: dict[str, dict[str, float]] = {}
        src = bench_source(gc, inputs)
        for _ in range(3):
            for opt in ("-O2", "-O3"):
                out = _run_c(src, work / name, f"bench{opt[1:]}", [opt], [str(work / name / "nb.c")])
                ns[opt] = min([ns.get(opt, np.inf)] + [float(x) for x in out.split()])
                c = op_costs(work, opt, runs=1)
                costs[opt] = {k: min(v, costs.get(opt, {}).get(k, np.inf)) for k, v in c.items()}
        best_opt = min(ns, key=ns.get)
        width = vector_width(best_opt)
        # The bound uses the cheapest costs measured under either flag set (a bound must not
        # depend on which flags happened to win).
        cheapest = {k: min(costs["-O2"][k], costs["-O3"][k]) for k in costs["-O2"]}
        bound, work_by = lower_bound(gc.function, cheapest, width)
        est = estimate(counts, costs[best_opt])
        py_call, py_plain = time_python(model, qs)
        loop = sc.n_agents * ns[best_opt]
        cost_lines.append(f"  {name:14s} ({best_opt}, SIMD width {width}): " + ", ".join(
            f"{k} {v:.3g}" for k, v in costs[best_opt].items() if k != "log")
            + "; bound work: " + ", ".join(f"{k} {v:.1f}" for k, v in work_by.items()))
        print(f"{name:14s} {counts['total']:5d} {bound:8.1f} {est:8.1f} {ns['-O2']:9.1f} "
              f"{ns['-O3']:9.1f} {ns[best_opt] / bound:6.2f} {ns[best_opt] / est:6.2f} {loop:10.1f} "
              f"{py_call:10.0f} {py_plain:11.0f} {py_call / loop:8.1f} {py_plain / loop:8.1f}")
    print("\nops: CasADi instructions of one controller call (loads/stores/constants included);")
    print("bound: a lower bound (see lower_bound): the busiest resource (ALU / divider / libm) with each")
    print("  instruction at its cheapest realisation (selects, compares, negations free; SIMD packing);")
    print("estim: the earlier estimate, every instruction at scalar cost (not a bound: code can beat it);")
    print("/bound: best C time / bound (target <= 1.5); N calls: one call per agent = the whole closed-loop u;")
    print("speed-up: the model's u(q) from Python (buffered model.call / plain casadi call) / N calls.")
    print("measured ns per scalar operation (throughput, best of 3, timed alongside each scenario):")
    print("\n".join(cost_lines))

    if shutil.which("arm-none-eabi-gcc") is None:
        print("\nARM footprint skipped: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
        return
    print("\nCortex-M4F (-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os), controller object only:")
    print(f"{'scenario':14s} {'precision':9s} {'text':>6s} {'data':>5s} {'bss':>4s} {'stack B':>8s}  needs")
    for name in BUILTINS:
        sc = navsym.load_scenario(name)
        for precision in ("double", "float"):
            fp = arm_footprint(generate_controller(sc, precision=precision), work / f"arm-{name}-{precision}")
            needs = ", ".join(s for s in fp.undefined if not s.startswith("__aeabi_"))
            soft = sum(s.startswith("__aeabi_d") for s in fp.undefined)
            print(f"{name:14s} {precision:9s} {fp.text:6d} {fp.data:5d} {fp.bss:4d} {fp.stack_worst:8d}  "
                  f"{needs}" + (f" + {soft} soft-double routines" if soft else ""))
    print("(stack: the controller's own frame from -fstack-usage, libm excluded)")


if __name__ == "__main__":
    main()
