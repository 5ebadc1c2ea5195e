"""A sweep's figures (--plot) are outputs like any other: a file of the user's in their place is
refused before the first run, and the files planned are the files written."""

from __future__ import annotations

from pathlib import Path

from conftest import LOCKDOWN

from minisim.cli import main
from minisim.studies.sweep.file import load_sweep
from minisim.studies.sweep.plot import planned_outputs

TINY = f"""
name = "tiny"
scenario = "{LOCKDOWN}"
seeds = 2
[set]
duration = "1h"
[grid]
"perception.user.miss_rate" = [0, 0.2]
"""


def test_a_users_file_where_a_figure_goes_is_refused_before_any_run(tmp_path, capsys):
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY)
    out = tmp_path / "out"
    out.mkdir()
    (out / "robustness.json").write_text("my notes")
    assert main(["sweep", str(sweep), "--out", str(out), "--plot", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "robustness.json: exists and is not a sweep's figure numbers written by minisim" in err
    assert sorted(p.name for p in out.iterdir()) == ["robustness.json"]  # no run was made
    assert (out / "robustness.json").read_text() == "my notes"
    (out / "robustness.json").write_text("[]")  # JSON, but no figure's numbers: still theirs
    assert main(["sweep", str(sweep), "--out", str(out), "--plot", "--quiet"]) == 2
    assert (out / "robustness.json").read_text() == "[]"


def test_the_planned_figures_are_the_ones_written_and_a_rerun_may_replace_them(tmp_path):
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(TINY)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--plot", "--quiet"]) == 0
    planned = planned_outputs(load_sweep(sweep), out)
    assert {p.name for p in out.iterdir()} == {"results.jsonl", *(p.name for p in planned)}
    # its own figures: a rerun replaces them without --force
    args = ["sweep", str(sweep), "--out", str(out), "--plot", "--quiet", "--resume"]
    assert main(args) == 0
    Path(planned[1]).write_bytes(b"not minisim's")
    assert main(args) == 2
    assert main([*args, "--force"]) == 0
