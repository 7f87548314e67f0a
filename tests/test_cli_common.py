"""CLI plumbing shared by every command: output directories and file-system errors."""

from __future__ import annotations

import pytest

from navsym.cli import main
from navsym.commands._common import OutputExistsError, prepare_out_dir


def test_prepare_out_dir_refuses_clobber_and_unusable_paths(tmp_path):
    out = prepare_out_dir(tmp_path / "a" / "b", ["x.txt"])
    assert out.is_dir()
    (out / "x.txt").write_text("keep")
    with pytest.raises(OutputExistsError, match="already holds x.txt"):
        prepare_out_dir(out, ["x.txt", "y.txt"])
    assert prepare_out_dir(out, ["x.txt"], force=True) == out and (out / "x.txt").read_text() == "keep"
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(OutputExistsError, match="not a directory"):
        prepare_out_dir(afile, [])
    with pytest.raises(OutputExistsError, match="cannot create --out"):
        prepare_out_dir(afile / "sub", [])


@pytest.mark.parametrize("args", [["simulate", "triangle", "--out"], ["codegen", "triangle", "--out"],
                                  ["verify", "--quick", "--out"]])
def test_unusable_out_is_one_line_exit_2(args, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    assert main([*args, str(afile / "sub")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot create --out" in err[0]


@pytest.mark.parametrize("args", [["kbound", "triangle", "--epsilon", "5"], ["check", "triangle", "--delta", "100"]])
def test_a_failed_command_leaves_no_empty_out_dir(args, tmp_path, capsys):
    out = tmp_path / "new" / "sub"
    assert main([*args, "--out", str(out)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "new").exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    assert main([*args, "--out", str(kept)]) == 2
    assert kept.is_dir()  # a directory that existed before is never removed


def test_audit_rejects_bad_bound_parameters_and_out_before_computing(tmp_path, capsys):
    assert main(["audit", "--epsilon", "100"]) == 2
    assert "epsilon must be in (0, R" in capsys.readouterr().err
    assert main(["audit", "--out", str(tmp_path / "missing" / "r.md")]) == 2
    assert "is not a directory" in capsys.readouterr().err
