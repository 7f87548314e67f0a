"""The generated controller cross-compiled for a Cortex-M4F and run on an emulated one.

The ARM build runs on QEMU's mps2-an386 machine (Cortex-M4 with FPU), started by the
bare-metal support in examples/embedded/arm/ (vector table, FPU on, semihosting output).
Its outputs on the test vectors are compared with the model and with the host build.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import navsym
from navsym.embedded import (
    CORTEX_M4F_FLAGS,
    arm_footprint,
    controller_inputs,
    generate_controller,
    load_controller,
    strict_flags,
)

ARM_SUPPORT = Path(__file__).resolve().parents[1] / "examples" / "embedded" / "arm"
_MISSING = [t for t in ("arm-none-eabi-gcc", "arm-none-eabi-size", "qemu-system-arm", "cc")
            if shutil.which(t) is None]
pytestmark = pytest.mark.skipif(
    bool(_MISSING),
    reason=f"missing {', '.join(_MISSING)}: apt-get install gcc-arm-none-eabi "
           "libnewlib-arm-none-eabi qemu-system-arm (listed in .ci/apt-packages)",
)

BUILTINS = ("triangle", "triangle_k1.2", "diamond")
RTOL = {"double": 1e-12, "float": 1e-4}


def _vectors(sc, rng, count):
    """(configuration, agent) test cases: near the formation, the start, close encounters."""
    cases = [(np.array(sc.positions), i) for i in range(sc.n_agents)]
    while len(cases) < count:
        q = sc.formation() + rng.normal(0.0, 0.2, (sc.n_agents, sc.dim))
        i = int(rng.integers(sc.n_agents))
        if rng.random() < 0.3:  # an agent or obstacle very close to agent i
            gap = 10.0 ** rng.uniform(-4, -2)
            if sc.n_obstacles and rng.random() < 0.5:
                q[i] = sc.obstacles[int(rng.integers(sc.n_obstacles))] + gap * rng.normal(size=sc.dim)
            else:
                q[(i + 1) % sc.n_agents] = q[i] + gap * rng.normal(size=sc.dim)
        if np.all(np.linalg.norm(q, axis=1) < sc.R - 1e-3):
            cases.append((q, i))
    return cases


def _clearance(sc, q):
    """The smallest distance between agents, agents and obstacles, agents and the boundary."""
    r = list(sc.R - np.linalg.norm(q, axis=1))
    r += [np.linalg.norm(q[i] - q[j]) for i in range(sc.n_agents) for j in range(i)]
    r += [np.linalg.norm(q[i] - p) for i in range(sc.n_agents) for p in sc.obstacles]
    return min(r)


def _c_array(a, precision):
    def lit(x):
        if np.isnan(x):
            return "NAN"
        return repr(float(np.float32(x))) + "f" if precision == "float" else repr(float(x))
    flat = np.asarray(a, dtype=float).ravel()
    return "{" + ", ".join(lit(x) for x in flat) + "}" if flat.size else "{0}"


def _driver(gc, inputs):
    """A C program that calls the controller on every input and prints rc, u, grad."""
    p, n = gc.prefix, gc.dim
    M, A, B = gc.max_neighbours, gc.max_sensed_agents, gc.max_sensed_obstacles
    rows = []
    for key, width in (("q", n), ("nb", M * n), ("off", M * n), ("sa", A * n), ("so", B * n)):
        body = ",\n".join(_c_array(inp[key], gc.precision) for inp in inputs)
        rows.append(f"static const {p}_real v_{key}[NV][{max(width, 1)}] = {{\n{body}\n}};")
    cnt = ",\n".join("{" + ", ".join(str(int(x)) for x in inp["cnt"]) + "}" for inp in inputs)
    rows.append(f"static const int v_cnt[NV][3] = {{\n{cnt}\n}};")
    work = f"static {p}_real work[{max(gc.work_size, 1)}];\n" if gc.work_size else ""
    return f"""#include <math.h>
#include <stdio.h>
#include "{p}.h"
#define NV {len(inputs)}
{chr(10).join(rows)}
{work}
int main(void) {{
  {p}_real u[{n}], g[{n}];
  int v, c, rc;
  for (v = 0; v < NV; ++v) {{
    rc = {p}_u(v_q[v], v_cnt[v][0], v_nb[v], v_off[v], v_cnt[v][1], v_sa[v], v_cnt[v][2], v_so[v],
               u, g, {"work" if gc.work_size else "0"});
    printf("%d", rc);
    for (c = 0; c < {n}; ++c) printf(" %.17g", (double)u[c]);
    for (c = 0; c < {n}; ++c) printf(" %.17g", (double)g[c]);
    printf("\\n");
  }}
  printf("END %d\\n", NV);
  return 0;
}}
"""


def _run_on_qemu(gc, inputs, work: Path) -> np.ndarray:
    gc.write(work)
    (work / "driver.c").write_text(_driver(gc, inputs))
    elf = work / "driver.elf"
    cmd = ["arm-none-eabi-gcc", *strict_flags(gc.precision), *CORTEX_M4F_FLAGS, "-nostartfiles",
           "--specs=nosys.specs", "-T", str(ARM_SUPPORT / "mps2_an386.ld"), "-I", str(work),
           str(ARM_SUPPORT / "startup.c"), str(work / "driver.c"), str(work / f"{gc.prefix}.c"),
           "-lm", "-o", str(elf)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    run = subprocess.run(
        ["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
         "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)],
        capture_output=True, text=True, timeout=300,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    lines = run.stdout.splitlines()
    assert lines[-1] == f"END {len(inputs)}", run.stdout[-500:]
    return np.array([[float(x) for x in line.split()] for line in lines[:-1]])


@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("name", BUILTINS)
def test_controller_on_emulated_cortex_m4f_matches_model(name, precision, get_model, tmp_path):
    sc = navsym.load_scenario(name)
    model = get_model(sc)
    rng = np.random.default_rng(11)
    cases = _vectors(sc, rng, 300)
    inputs = [controller_inputs(sc, q, i, fill=np.nan) for q, i in cases]
    gc = generate_controller(sc, precision=precision, prefix="narm")
    out = _run_on_qemu(gc, inputs, tmp_path / "arm")
    host = load_controller(gc, tmp_path / "host")
    n = sc.dim
    worst_model = worst_host = 0.0
    for (q, i), inp, row in zip(cases, inputs, out, strict=True):
        rc, u, g = int(row[0]), row[1:1 + n], row[1 + n:]
        assert rc == 0
        U, G = model.u(q)[i], model.call("grad_phi_i", q)[i * n:(i + 1) * n]
        if precision == "double" or _clearance(sc, q) >= sc.d / 4:
            worst_model = max(worst_model, np.linalg.norm(u - U) / np.linalg.norm(U),
                              np.linalg.norm(g - G) / np.linalg.norm(G))
        _, hu, hg = host(inp)
        worst_host = max(worst_host, np.linalg.norm(u - hu) / np.linalg.norm(hu))
    print(f"{name} {precision}: ARM vs model {worst_model:.3e}, ARM vs host {worst_host:.3e}")
    assert worst_model <= RTOL[precision], f"ARM vs model: {worst_model:.3e}"
    # Same C, different libm (newlib vs glibc): agreement to a few ulps of the precision.
    assert worst_host <= (1e-13 if precision == "double" else 1e-5), f"ARM vs host: {worst_host:.3e}"


def test_caller_scratch_on_emulated_target(get_model, tmp_path):
    sc = navsym.load_scenario("diamond")
    cases = _vectors(sc, np.random.default_rng(5), 40)
    inputs = [controller_inputs(sc, q, i) for q, i in cases]
    out = _run_on_qemu(generate_controller(sc, prefix="ncaller", scratch="caller"), inputs, tmp_path)
    ref = _run_on_qemu(generate_controller(sc, prefix="nstack"), inputs, tmp_path / "s")
    np.testing.assert_array_equal(out, ref)


@pytest.mark.parametrize("name", BUILTINS)
def test_cortex_m4f_footprint(name, tmp_path):
    sc = navsym.load_scenario(name)
    for precision in ("double", "float"):
        fp = arm_footprint(generate_controller(sc, precision=precision), tmp_path / precision)
        assert fp.data == 0 and fp.bss == 0, fp  # no static state at all
        assert 0 < fp.text < 32_000, fp
        assert 0 < fp.stack_worst < 4096, fp
        if precision == "float":
            # Float throughout: the FPv4-SP unit does it all, no software double routines.
            assert not [s for s in fp.undefined if s.startswith("__aeabi_d")], fp.undefined
            assert set(fp.undefined) <= {"expf", "sqrtf", "powf", "logf"}, fp.undefined
        else:
            assert {"exp", "sqrt"} <= set(fp.undefined)
