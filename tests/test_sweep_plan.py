"""A sweep's plan, before anything runs: the shipped sweep files, one spawned seed per seed
index shared by every cell, and bad sweep files refused with their key (exit status 2, nothing
written)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import LOCKDOWN, run_minisim
from sweep_helpers import SMALL, _flat, _write

from minisim import cli
from minisim.studies.sweep.file import SweepError, load_sweep, parse_sweep, run_seeds

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "scenarios" / "sweeps"


# --------------------------------------------------------------------------------------------
# Sweep files and seeds


def test_shipped_sweeps_are_valid_and_as_documented():
    # the perception grid is a study now (studies/perception-robustness.toml)
    assert not (SHIPPED / "perception-robustness.toml").exists()
    routines = load_sweep(SHIPPED / "household-routines.toml")
    assert routines.scenario_path.resolve() == LOCKDOWN
    assert routines.seeds >= 20
    assert any(a.path.startswith("person[") for a in routines.axes)
    assert "office hours" in routines.axes[1].labels
    documented = (SHIPPED / "README.md").read_text()
    for key in ("name", "description", "scenario", "seeds", "seed", "learners", "mode"):
        assert f"`{key}`" in documented
    for table in ("[set]", "[grid]", "[labels]"):
        assert table in documented


def test_every_seed_index_has_one_spawned_seed_shared_by_every_cell(tmp_path):
    sweep = load_sweep(_write(tmp_path, SMALL))
    children = np.random.SeedSequence(0).spawn(3)
    expected = [int(c.generate_state(1, np.uint64)[0]) >> 1 for c in children]
    assert list(sweep.run_seeds) == expected
    assert len(set(expected)) == 3
    runs = sweep.runs()
    assert len(runs) == len({r.key for r in runs}) == 6
    for run in runs:  # common random numbers: seed index i is the same run seed in every cell
        assert run.seed == expected[run.seed_index]
    # More seeds keep the earlier ones (and so the earlier runs' keys); another root does not.
    assert run_seeds(0, 5)[:3] == sweep.run_seeds
    assert not set(run_seeds(1, 3)) & set(sweep.run_seeds)
    # The same file gives the same plan, whatever it is called.
    again = load_sweep(_write(tmp_path, SMALL, "copy.toml"))
    assert [r.key for r in again.runs()] == [r.key for r in runs]


BAD_FILES = [
    ("seeds = 0\n", "seeds", "expected an integer from 1 to 100,000"),
    ("seeds = 2\nsedes = 3\n", "sedes", 'did you mean "seeds"'),
    ('seeds = 2\nmode = "twin"\n', "mode", '"shared", "twins"'),
    (
        'seeds = 2\n[grid]\n"perception.user.miss_rat" = [0, 0.1]\n',
        'grid."perception.user.miss_rat": the scenario rejects every value',
        'did you mean "miss_rate"',
    ),
    (
        'seeds = 2\n[grid]\n"perception.user.miss_rate" = [0, 1.5]\n',
        'grid."perception.user.miss_rate"[1]',
        "expected a number in [0, 1)",
    ),
    ('seeds = 2\n[grid]\n"model.effects" = "add"\n', 'grid."model.effects"', "array of values"),
    (
        'seeds = 2\n[set]\n"learners.q_learning.lam" = 0.5\n',
        'set."learners.q_learning.lam"',
        "rejects this override",
    ),
    (
        'seeds = 2\n[grid]\n"metrics.window" = ["1h", "3d"]\nduration = ["1d", "5d"]\n',
        "grid",
        "metrics.window = 3d, duration = 1d",
    ),
    (
        'seeds = 2\n[grid]\n"perception.user.miss_rate" = [0, 0.0]\n',
        'grid."perception.user.miss_rate"[1]',
        "the same value as [0]",
    ),
    (
        'seeds = 2\n[grid]\n"duration" = ["1d"]\n[labels]\nduration = ["a", "b"]\n',
        'labels."duration"',
        "array of 1",
    ),
]


@pytest.mark.parametrize(("body", "key", "message"), BAD_FILES)
def test_a_bad_sweep_file_is_a_located_error_exit_2_and_nothing_written(
    tmp_path, capsys, body, key, message
):
    path = _write(tmp_path, f'scenario = "{LOCKDOWN}"\n' + body)
    with pytest.raises(SweepError) as caught:
        load_sweep(path)
    lines = str(caught.value).splitlines()
    assert any(line.startswith(f"{path}: {key}: ") and message in line for line in lines), lines
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out)]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert str(path.name) in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.slow
def test_bad_sweep_files_from_the_command_line(tmp_path):
    """As a user sees it: the file, the key, no traceback, exit 2, nothing written."""
    bad = _write(tmp_path, 'scenario = "missing.toml"\nseeds = 2\n[grid\n', "broken.toml")
    p = run_minisim("sweep", bad, cwd=tmp_path)
    assert p.returncode == 2
    assert "broken.toml:3:" in p.stderr and "invalid TOML" in p.stderr
    missing = _write(tmp_path, 'scenario = "missing.toml"\nseeds = 2\n', "missing-base.toml")
    p = run_minisim("sweep", missing, cwd=tmp_path)
    assert p.returncode == 2
    assert "missing-base.toml: scenario: cannot use" in _flat(p.stderr)
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "sweeps").exists()


def test_parse_sweep_reads_toml_dotted_keys_as_paths(tmp_path):
    text = f'scenario = "{LOCKDOWN}"\nseeds = 1\n[grid]\nperception.user.miss_rate = [0, 0.1]\n'
    sweep = parse_sweep(text, tmp_path / "dotted.toml")
    assert [a.path for a in sweep.axes] == ["perception.user.miss_rate"]
    assert sweep.name == "dotted"
