"""The example firmware loop (examples/embedded): the closed loop in C against navsym.simulate."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import navsym

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "embedded"
NAVSYM = str(Path(sys.executable).with_name("navsym"))


def _make(target: str, build: Path, **vars: str) -> str:
    cmd = ["make", "-s", "-C", str(EXAMPLE), target, f"BUILD={build}", f"NAVSYM={NAVSYM}",
           *[f"{k}={v}" for k, v in vars.items()]]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return res.stdout


def _final_positions(stdout: str, n_agents: int) -> tuple[int, np.ndarray]:
    lines = stdout.strip().splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("steps "))
    steps = int(lines[head].split()[1])
    q = np.array([[float(x) for x in line.split()] for line in lines[head + 1:head + 1 + n_agents]])
    return steps, q


needs_host = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None
                                or not Path(NAVSYM).exists(), reason="needs make, cc and navsym")


@needs_host
@pytest.mark.parametrize("name, dt, t_final", [("diamond", 0.01, 20.0), ("triangle", 0.02, 10.0)])
def test_firmware_loop_reproduces_simulate_rk4(name, dt, t_final, get_model, tmp_path):
    sc = navsym.load_scenario(name)
    out = _make("run", tmp_path / "build", SCENARIO=name, DT=str(dt), T_FINAL=str(t_final))
    steps, q_c = _final_positions(out, sc.n_agents)
    traj = navsym.simulate(get_model(sc), method="rk4", dt=dt, t_final=t_final, stop_when_converged=False)
    q_py = traj.positions[-1]
    assert steps == round(t_final / dt) == len(traj.positions) - 1
    err = float(np.max(np.abs(q_c - q_py)))
    assert err <= 1e-9, f"{name}: C loop vs navsym.simulate differ by {err:.3e}"
    # The run went somewhere: a loop that did nothing would sit at the start.
    assert np.max(np.abs(q_py - sc.positions)) > 1e-2


_ARM = [t for t in ("arm-none-eabi-gcc", "qemu-system-arm") if shutil.which(t) is None]


@needs_host
@pytest.mark.skipif(bool(_ARM), reason=f"missing {', '.join(_ARM)}: apt-get install gcc-arm-none-eabi "
                    "libnewlib-arm-none-eabi qemu-system-arm")
def test_firmware_loop_on_emulated_cortex_m4f(get_model, tmp_path):
    sc = navsym.load_scenario("diamond")
    dt, t_final = 0.01, 5.0
    out = _make("qemu", tmp_path / "build", SCENARIO="diamond", DT=str(dt), T_FINAL=str(t_final))
    steps, q_arm = _final_positions(out, sc.n_agents)
    q_py = navsym.simulate(get_model(sc), method="rk4", dt=dt, t_final=t_final,
                    stop_when_converged=False).positions[-1]
    assert steps == 500
    err = float(np.max(np.abs(q_arm - q_py)))
    assert err <= 1e-9, f"ARM loop vs navsym.simulate differ by {err:.3e}"


@needs_host
def test_changed_scenario_regenerates_the_controller(get_model, tmp_path):
    # One build directory, a scenario file edited between two builds (k 2 -> 3): the second run
    # must use the new controller (the Makefile used to keep the stale generated code), and a
    # rebuild with nothing changed must leave the generated files untouched.
    build = tmp_path / "build"
    path = tmp_path / "mine.toml"
    dt, t_final = 0.02, 4.0
    base = navsym.load_scenario("triangle")
    finals = []
    for k in (2.0, 3.0):
        sc = base.replace(k=k)
        path.write_text(sc.to_toml())
        out = _make("run", build, SCENARIO=str(path), DT=str(dt), T_FINAL=str(t_final))
        _, q_c = _final_positions(out, sc.n_agents)
        q_py = navsym.simulate(get_model(navsym.load_scenario(path)), method="rk4", dt=dt, t_final=t_final,
                               stop_when_converged=False).positions[-1]
        assert float(np.max(np.abs(q_c - q_py))) <= 1e-9, k
        finals.append(q_c)
    assert float(np.max(np.abs(finals[0] - finals[1]))) > 1e-6  # k matters: the check has teeth
    gen = build / "navctrl.c"
    before = gen.stat().st_mtime_ns, gen.read_bytes()
    _make("run", build, SCENARIO=str(path), DT=str(dt), T_FINAL=str(t_final))
    assert (gen.stat().st_mtime_ns, gen.read_bytes()) == before
