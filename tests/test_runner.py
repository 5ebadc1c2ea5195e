"""The runner: one run from a spec (real SimPy, real MCAP files read back) and its output policy."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from conftest import LOCKDOWN, household_scenario, run_minisim
from mcap.reader import make_reader

from minisim import events as ev
from minisim import runner
from minisim.runner import outputs
from minisim.scenario import load_scenario


def _spec(tmp_path: Path, **changes) -> runner.RunSpec:
    scenario = load_scenario(LOCKDOWN, {"duration": "2h"})
    fields = {"trace": tmp_path / "t.mcap", "overrides": {"duration": "2h"}, **changes}
    return runner.RunSpec(scenario, 1, **fields)


def _messages(path: Path) -> int:
    with path.open("rb") as f:
        return make_reader(f).get_summary().statistics.message_count


# --------------------------------------------------------------------------------------------
# One run


def test_execute_writes_the_trace_and_its_summary_which_record_what_ran(tmp_path):
    out = runner.execute(_spec(tmp_path))
    assert out.trace == tmp_path / "t.mcap" and out.trace.exists()
    assert out.summary_path == tmp_path / "t.mcap.summary.json"
    on_disk = json.loads(out.summary_path.read_text())
    assert on_disk == json.loads(json.dumps(out.summary))
    assert on_disk["overrides"] == {"duration": "2h"} and on_disk["trace"] == "t.mcap"
    assert on_disk["sim_seconds"] == 7200 and on_disk["mode"] == "shared"
    assert _messages(out.trace) == out.messages > 0
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob("*.part"))


def test_the_mode_is_resolved_once_for_the_simulation_and_the_trace(tmp_path):
    out = runner.execute(_spec(tmp_path, mode="twins"))
    assert out.summary["mode"] == "twins" and len(out.summary["learners"]) == 3
    with out.trace.open("rb") as f:
        metadata = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert any(m.get("mode") == "twins" for m in metadata.values())


def test_a_stop_request_ends_the_run_interrupted_with_a_finished_trace(tmp_path):
    out = runner.execute(_spec(tmp_path), should_stop=lambda: True)
    assert out.summary["interrupted"] is True and out.summary["sim_seconds"] == 0
    assert out.trace.name == "t.mcap" and _messages(out.trace) > 0


def test_a_run_that_raises_keeps_a_readable_part_and_writes_no_summary(tmp_path):
    seen = []

    def explode(record: ev.Record) -> None:
        seen.append(record)
        if isinstance(record, ev.BehaviourEnded) and len(seen) > 200:
            raise RuntimeError("subscriber failed")

    with pytest.raises(RuntimeError, match="subscriber failed"):
        runner.execute(_spec(tmp_path), subscribers=[explode])
    part = tmp_path / "t.mcap.part"
    assert part.exists() and not (tmp_path / "t.mcap").exists()
    assert not (tmp_path / "t.mcap.summary.json").exists()
    assert _messages(part) > 0  # finished (footer and summary written), though kept as .part


def test_results_and_trace_are_those_of_the_simulation_alone(tmp_path):
    """The runner adds nothing to a run: the summary's figures equal a bare simulation's."""
    from minisim.runner.summary import summarize
    from minisim.sim import simulation

    spec = _spec(tmp_path, trace=None)
    out = runner.execute(spec)
    bare = summarize(simulation.run(spec.scenario, spec.seed))
    for key in ("actions", "failures", "outcomes", "wellbeing"):
        assert out.summary[key] == bare[key]
    for lid, entry in bare["learners"].items():  # the runner only adds its judgement
        assert {k: out.summary["learners"][lid][k] for k in entry} == entry
        assert "greedy_value" in out.summary["learners"][lid]


def test_the_figure_series_come_with_the_run_and_leave_its_results_alone(tmp_path):
    plain = runner.execute(_spec(tmp_path, trace=None))
    with_series = runner.execute(_spec(tmp_path, trace=None, series=True))
    assert plain.series is None and with_series.series is not None
    assert with_series.series["robots"]["robot"]["wellbeing_tail"]["t_s"]
    assert with_series.summary["learners"] == plain.summary["learners"]


def test_add_process_and_end_serve_an_outside_agent(tmp_path):
    spec = runner.RunSpec(household_scenario(), 0, trace=tmp_path / "x.mcap", summarize=False)
    seen: list[str] = []

    def watcher(name, env, robot):
        seen.append(name)
        yield env.timeout(1)

    with runner.Run(spec, external=True) as run:
        run.simulation.add_process(watcher)
        external = run.simulation.worlds["robot"].external
        assert external.start()
        external.act(0)
        out = run.finish(interrupted=True)
    assert seen == ["robot"] and out.summary == {} and out.summary_path is None
    assert run.simulation.interrupted and run.simulation.done_ms > 0
    assert out.trace.exists() and _messages(out.trace) > 0


# --------------------------------------------------------------------------------------------
# The output policy


def test_safe_component_keeps_a_derived_name_inside_its_folder():
    for name in ("../../x", "/etc/passwd", "a/b\\c", "..", "", "x\x00y", "." * 300):
        part = outputs.safe_component(name)
        assert part and "/" not in part and "\\" not in part and part not in (".", "..")
        assert not part.startswith(".") and len(part) <= 100 and "\x00" not in part
    assert outputs.safe_component("lockdown-house") == "lockdown-house"


def test_check_refuses_what_minisim_did_not_write_and_accepts_its_own(tmp_path):
    notes = tmp_path / "notes.mcap"
    notes.write_text("my notes")
    with pytest.raises(outputs.OutputError, match="not a trace written by minisim"):
        outputs.check_trace(notes)
    outputs.check_trace(notes, force=True)  # the user means it
    own = runner.execute(_spec(tmp_path)).trace
    outputs.check_trace(own)
    outputs.check_output(own.with_name(own.name + ".summary.json"), outputs.SUMMARY)
    with pytest.raises(outputs.OutputError, match="not a summary written by minisim"):
        outputs.check_output(notes, outputs.SUMMARY)
    with pytest.raises(outputs.OutputError, match="is a folder"):
        outputs.check_output(tmp_path, outputs.SUMMARY)
    with pytest.raises(outputs.OutputError, match="not a regular file"):
        outputs.check_output(Path(os.devnull), outputs.SUMMARY)
    with pytest.raises(outputs.OutputError, match="an input of the run"):
        outputs.check_output(LOCKDOWN, outputs.SUMMARY, inputs=[LOCKDOWN], force=True)
    with pytest.raises(outputs.OutputError, match=r"longer than 243 bytes \(this file system"):
        outputs.check_trace(tmp_path / ("x" * 300 + ".mcap"))
    # a name that fits but leaves no room for its temporary copy is refused before the run
    with pytest.raises(outputs.OutputError, match="a temporary copy 12 bytes longer"):
        outputs.check_output(tmp_path / ("x" * 240 + ".json"), outputs.SUMMARY)
    with pytest.raises(outputs.OutputError, match="longer than this file system allows"):
        outputs.check_output(tmp_path / ("x" * 300) / "summary.json", outputs.SUMMARY)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(outputs.OutputError, match="is not a folder"):
        outputs.check_trace(blocker / "sub" / "t.mcap")


def test_a_killed_runs_part_is_never_replaced_without_force(tmp_path):
    part = tmp_path / "t.mcap.part"
    part.write_bytes(b"partial")
    with pytest.raises(outputs.OutputError, match="minisim recover"):
        runner.check(_spec(tmp_path))
    assert part.read_bytes() == b"partial"


@pytest.mark.slow
def test_cli_refuses_bad_outputs_before_the_run_and_writes_nothing(tmp_path):
    scenario = tmp_path / "sc.mcap"  # a scenario file that happens to be named like a trace
    scenario.write_text(LOCKDOWN.read_text())
    notes = tmp_path / "notes.mcap"
    notes.write_text("keep me")
    (tmp_path / "folder.mcap").mkdir()
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    cases = [
        (["run", scenario, "--out", scenario], "an input of the run"),
        (["run", LOCKDOWN, "--out", notes], "not a trace written by minisim"),
        (["run", LOCKDOWN, "--out", tmp_path / "folder.mcap"], "is a folder"),
        (["run", LOCKDOWN, "--out", tmp_path / "x.txt"], "ends in .mcap"),
        (["run", LOCKDOWN, "--out", notes / "t.mcap"], "not a folder"),
    ]
    for args, message in cases:
        p = run_minisim(*args, "--duration", "1h", "--quiet", cwd=tmp_path)
        assert p.returncode == 2, (args, p.stderr)
        assert message in p.stderr and "Traceback" not in p.stderr, p.stderr
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before


@pytest.mark.slow
def test_a_scenario_name_never_leads_outside_the_traces_folder(tmp_path):
    text = LOCKDOWN.read_text()
    (tmp_path / "evil.toml").write_text('name = "../../escaped"\n' + text)
    p = run_minisim("run", "evil.toml", "--duration", "1h", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    written = sorted(str(x.relative_to(tmp_path)) for x in tmp_path.rglob("*") if x.is_file())
    assert written == [
        "evil.toml",
        "traces/escaped-seed0.mcap",
        "traces/escaped-seed0.mcap.summary.json",
    ]


@pytest.mark.slow
def test_workers_find_the_package_from_a_folder_holding_one_named_minisim(tmp_path):
    """Run from the folder that holds a clone (a folder named ``minisim`` in the working
    directory): with an editable install the workers imported that folder as an empty
    namespace package and every task failed to unpickle. The console script, as a user runs
    it, with a process pool."""
    import shutil
    import subprocess
    import sys

    # What `git clone .../minisim` leaves beside the user: a folder named minisim, holding a
    # folder named like one of the package's (the shipped studies/).
    (tmp_path / "minisim" / "studies").mkdir(parents=True)
    script = Path(sys.executable).with_name("minisim")
    command = [str(script)] if script.exists() else [shutil.which("minisim") or "minisim"]
    cal = tmp_path / "tiny.toml"
    lockdown = Path(__file__).resolve().parent.parent / "scenarios" / "lockdown-house.toml"
    cal.write_text(
        f'scenario = "{lockdown}"\n'
        '[set]\nduration = "1h"\n"metrics.window" = "30min"\n'
        '[parameters."model.drift_per"]\nlow = "0.2s"\nhigh = "1s"\n'
        '[targets]\nclaims = ["fig8a_naive"]\n'
        "[validation]\nseeds = 2\n[search]\nseeds = 2\ninitial = 2\nbudget = 2\n"
    )
    p = subprocess.run(
        [
            *command,
            "calibrate",
            str(cal),
            "--out",
            str(tmp_path / "out"),
            "--workers",
            "2",
            "--quiet",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr and (tmp_path / "out" / "calibration.json").exists()


def test_leaving_out_the_hourly_series_changes_nothing_else():
    """A sweep's untraced runs skip the per-hour series (a tenth of a run's time): the summary
    is the same but for its ``hourly``, in shared and in twins mode."""
    import attrs

    scenario = load_scenario(LOCKDOWN, {"duration": "3h"})
    for mode in ("shared", "twins"):
        spec = runner.RunSpec(scenario, 2, mode=mode)
        full = runner.execute(spec).summary
        lean = runner.execute(attrs.evolve(spec, hourly=False)).summary
        for summary in (full, lean):
            summary.pop("wall_seconds")
        entries = [lean] if mode == "shared" else list(lean["learners"].values())
        assert all(e.pop("hourly") is None for e in entries)
        kept = [full] if mode == "shared" else list(full["learners"].values())
        assert all(e.pop("hourly")["wellbeing"] for e in kept)
        assert lean == full


def test_the_oracle_file_and_the_calendars_are_inputs_no_output_replaces(tmp_path):
    """--oracle's file and a person's calendar are read by the run: --force or not, no output
    of the run may be one of them."""
    oracle = tmp_path / "o.summary.json"
    oracle.write_text("{}")
    spec = runner.RunSpec(
        load_scenario(LOCKDOWN, {"duration": "1h"}),
        0,
        trace=None,
        summary=oracle,
        force=True,
        oracle=tuple([0] * 16),
        oracle_source={"path": str(oracle)},
    )
    with pytest.raises(outputs.OutputError, match="an input of the run"):
        runner.check(spec)
    family = load_scenario("scenarios/shift-worker.toml")
    calendars = [Path(p.calendar.path) for p in family.people if p.calendar is not None]
    assert calendars and set(calendars) <= set(runner.run.input_files(family))
