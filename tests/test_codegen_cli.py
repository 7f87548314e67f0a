"""``navsym codegen``: a thin layer over generate_controller."""

from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from navsym.cli import main
from navsym.embedded import strict_flags


def test_codegen_diamond_writes_compilable_c(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert main(["codegen", "diamond", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["navctrl.c", "navctrl.h", "navctrl_scenario.h"]
    said = capsys.readouterr().out
    assert "navctrl_u" in said and "2 neighbours, 3 agents, 7 obstacles" in said
    header = (out / "navctrl.h").read_text()
    assert "#define NAVCTRL_MAX_SENSED_OBSTACLES 7" in header and "typedef double navctrl_real;" in header
    # navsym needs a C compiler (README: a fresh machine with Python and a C compiler): no skip.
    assert shutil.which("cc"), "no C compiler on PATH"
    res = subprocess.run(["cc", *strict_flags("double"), "-c", str(out / "navctrl.c"), "-o",
                          str(tmp_path / "n.o")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_codegen_refuses_to_overwrite_unless_forced(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert main(["codegen", "triangle", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["codegen", "triangle", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    assert main(["codegen", "triangle", "--out", str(out), "--force", "--precision", "float"]) == 0
    assert "typedef float navctrl_real;" in (out / "navctrl.h").read_text()


def test_codegen_options_and_json(tmp_path, capsys):
    out = tmp_path / "c"
    rc = main(["codegen", "diamond", "--out", str(out), "--json", "--prefix", "robot",
               "--max-neighbours", "3", "--max-sensed-agents", "5", "--max-sensed-obstacles", "2",
               "--constants", "runtime", "--scratch", "caller", "--k", "3"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["max_neighbours"], summary["max_sensed_agents"], summary["max_sensed_obstacles"]) == (3, 5, 2)
    assert summary["work_size"] > 0 and summary["operations"]["total"] > 0
    header = (out / "robot.h").read_text()
    assert "#define ROBOT_N_PARAMS 4" in header and f"#define ROBOT_WORK_SIZE {summary['work_size']}" in header
    assert (out / "robot_scenario.h").exists()


@pytest.mark.parametrize("bad, message", [
    (["--max-neighbours", "1"], "too small"),
    (["--prefix", "2fast"], "prefix"),
    (["--max-sensed-agents", "-3"], "--max-sensed-agents: must be >= 0"),
])
def test_codegen_bad_options_exit_2_with_one_line(bad, message, tmp_path, capsys):
    assert main(["codegen", "diamond", "--out", str(tmp_path / "x"), *bad]) == 2
    err = capsys.readouterr().err
    assert err.startswith("navsym: error:") and message in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()
