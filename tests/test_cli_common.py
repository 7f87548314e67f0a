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
