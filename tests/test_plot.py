"""``minisim plot`` and ``minisim run --plot`` on real runs: a PNG that is not blank, with the
named panels, the same numbers from the summary and from the trace, and bad input refused."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import attrs
import matplotlib.image
import numpy as np
import pytest
from conftest import LOCKDOWN, run_minisim

from minisim.model.spaces import BEHAVIOURS
from minisim.report import run_plot

FAST = ("--duration", "1d", "--set", "metrics.judge_households=0", "--quiet")


@pytest.fixture(scope="module")
def shared_run(tmp_path_factory) -> Path:
    """A one-day traced lockdown run with ``--plot``: its folder."""
    root = tmp_path_factory.mktemp("shared")
    p = run_minisim("run", LOCKDOWN, *FAST, "--out", root / "run.mcap", "--plot", cwd=root)
    assert p.returncode == 0, p.stderr
    return root


@pytest.fixture(scope="module")
def twins_summary(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("twins")
    p = run_minisim("run", LOCKDOWN, *FAST, "--mode", "twins", "--out", root / "tw.mcap", cwd=root)
    assert p.returncode == 0, p.stderr
    return root / "tw.mcap.summary.json"


def _assert_not_blank(png: Path) -> None:
    pixels = matplotlib.image.imread(png)
    assert pixels.shape[0] > 800 and pixels.shape[1] > 800
    grey = pixels[..., :3].mean(axis=2)
    assert grey.std() > 0.1, grey.std()  # lines, bands and a table, not an empty canvas
    assert len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 100


def _drawn(ax) -> dict:
    """The labelled series of a panel (steps over the hours), by label."""
    return {a.get_label(): a for a in ax.patches if not a.get_label().startswith("_")}


def _titles(fig) -> list[str]:
    return [ax.get_title() for ax in fig.axes]


@pytest.mark.slow
def test_run_plot_writes_the_png_beside_the_summary(shared_run):
    png = shared_run / "run.mcap.png"
    _assert_not_blank(png)
    assert png.read_bytes().startswith(b"\x89PNG")


@pytest.mark.slow
@pytest.mark.parametrize("source", ["run.mcap.summary.json", "run.mcap"])
def test_plot_of_a_summary_and_of_a_trace_has_the_named_panels(shared_run, source, tmp_path):
    out = tmp_path / "picture.png"
    p = run_minisim("plot", shared_run / source, "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"plot: {out}" in p.stdout
    _assert_not_blank(out)
    fig = run_plot.figure(run_plot.load(shared_run / source))
    titles = _titles(fig)
    for title in (
        run_plot.TITLE_WELLBEING,
        run_plot.TITLE_BEHAVIOURS,
        run_plot.TITLE_TEMPERATURE,
        run_plot.TITLE_FAILURES,
        run_plot.TITLE_POLICY,
    ):
        assert sum(t.startswith(title) for t in titles) == 1, (title, titles)
    wellbeing = next(ax for ax in fig.axes if ax.get_title().startswith(run_plot.TITLE_WELLBEING))
    values, edges, _ = _drawn(wellbeing)["mean in the hour"].get_data()
    assert len(values) == 24 and np.all(np.isfinite(values)) and edges[-1] == 24  # hours


@pytest.mark.slow
def test_the_summary_and_the_trace_give_the_same_hourly_numbers(shared_run):
    """The summary's series come from the run's trajectory, the trace's from its messages: two
    independent roads to the same figure."""
    a = run_plot.load(shared_run / "run.mcap.summary.json")
    b = run_plot.load(shared_run / "run.mcap")
    assert a.end_s == b.end_s == 86400 and a.mode == b.mode == "shared"
    assert a.acting == b.acting == "dyna_q_plus"  # the trace names it in /learners/hour
    ha, hb = a.robots["robot"], b.robots["robot"]
    assert len(ha["failures"]) == 24 and ha["failures"] == hb["failures"]
    assert (
        sum(ha["failures"])
        == json.loads((shared_run / "run.mcap.summary.json").read_text())["failures"]
    )
    for key in ("mean", "min", "max"):
        assert np.allclose(ha["wellbeing"][key], hb["wellbeing"][key], atol=0.011)
    for name in BEHAVIOURS:
        assert np.allclose(ha["behaviours"][name], hb["behaviours"][name], atol=1e-4)
    busy = np.sum([ha["behaviours"][n] for n in BEHAVIOURS], axis=0)
    assert np.all(busy <= 1.0005) and np.all(busy > 0.5)  # rounded to 1e-4 each
    assert (
        set(ha["temperature"])
        == set(hb["temperature"])
        == {
            "q_learning",
            "q_lambda",
            "dyna_q_plus",
        }
    )
    for lid, temps in ha["temperature"].items():
        assert np.allclose(temps, hb["temperature"][lid], rtol=1e-3)
    assert a.policies == b.policies and set(a.policies) == set(ha["temperature"])


@pytest.mark.slow
def test_twins_has_one_wellbeing_panel_per_learner_on_one_y_axis(twins_summary, tmp_path):
    picture = run_plot.load(twins_summary)
    assert list(picture.robots) == ["q_learning", "q_lambda", "dyna_q_plus"]
    fig = run_plot.figure(picture)
    panels = [ax for ax in fig.axes if ax.get_title().startswith(run_plot.TITLE_WELLBEING)]
    assert [ax.get_title() for ax in panels] == [
        f"{run_plot.TITLE_WELLBEING}: {lid}'s robot" for lid in picture.robots
    ]
    first = panels[0]
    assert all(first.get_shared_y_axes().joined(first, ax) for ax in panels[1:])
    assert all(ax.get_ylim() == (0, 100) for ax in panels)
    temperature = next(ax for ax in fig.axes if ax.get_title() == run_plot.TITLE_TEMPERATURE)
    assert set(_drawn(temperature)) == set(picture.robots)
    # The default name, beside the summary, and the same bytes every time.
    png = twins_summary.with_name("tw.mcap.png")
    digests = []
    for _ in range(2):
        p = run_minisim("plot", twins_summary, cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        digests.append(hashlib.sha256(png.read_bytes()).hexdigest())
    _assert_not_blank(png)
    assert digests[0] == digests[1]


@pytest.mark.slow
def test_a_twins_trace_gives_its_summary_s_robots_in_order_and_numbers(twins_summary):
    a = run_plot.load(twins_summary)
    b = run_plot.load(twins_summary.with_name("tw.mcap"))
    assert list(a.robots) == list(b.robots) and a.policies == b.policies
    for robot, ha in a.robots.items():
        hb = b.robots[robot]
        assert ha["failures"] == hb["failures"] and list(hb["temperature"]) == [robot]
        assert np.allclose(ha["wellbeing"]["mean"], hb["wellbeing"]["mean"], atol=0.011)
        assert np.allclose(ha["temperature"][robot], hb["temperature"][robot], rtol=1e-3)


@pytest.mark.slow
def test_an_untraced_run_s_plot_is_named_after_its_summary(tmp_path):
    p = run_minisim(
        "run", LOCKDOWN, *FAST[2:], "--duration", "2h", "--no-trace", "--plot", cwd=tmp_path
    )
    assert p.returncode == 0, p.stderr
    _assert_not_blank(tmp_path / "traces" / "lockdown-house-seed0.png")
    assert (tmp_path / "traces" / "lockdown-house-seed0.summary.json").exists()


def _tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def workspace(tmp_path, shared_run):
    summary = json.loads((shared_run / "run.mcap.summary.json").read_text())
    (tmp_path / "run.summary.json").write_text(json.dumps(summary))
    old = {k: v for k, v in summary.items() if k != "hourly"}
    (tmp_path / "old.summary.json").write_text(json.dumps(old))
    short = json.loads(json.dumps(summary))
    short["hourly"]["failures"] = short["hourly"]["failures"][:3]
    (tmp_path / "short.summary.json").write_text(json.dumps(short))
    nan = json.loads(json.dumps(summary))
    nan["hourly"]["wellbeing"]["mean"][2] = float("nan")
    (tmp_path / "nan.summary.json").write_text(json.dumps(nan))
    huge = json.loads(json.dumps(summary))
    huge["sim_seconds"] = 1e308  # finite, and past every hour of its series
    (tmp_path / "huge.summary.json").write_text(json.dumps(huge))
    (tmp_path / "other.json").write_text('{"scenario": "x", "seed": 0}')
    (tmp_path / "broken.json").write_text('{"scenario": "x",\n "seed": }')
    (tmp_path / "notes.png").write_text("my notes, not a plot")
    trace = (shared_run / "run.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(trace[: len(trace) // 2])  # like a killed run's .part
    (tmp_path / "sc.toml").write_text(LOCKDOWN.read_text())
    (tmp_path / "folder").mkdir()
    return tmp_path


BAD = [
    (["plot", "missing.json"], "missing.json: no such file"),
    (["plot", "folder"], "folder: a folder"),
    (["plot", "sc.toml"], "sc.toml: line 1 column 1: not JSON"),
    (["plot", "broken.json"], "broken.json: line 2 column 10: not JSON"),
    (["plot", "other.json"], "not a summary of minisim run (no mode, learners)"),
    (["plot", "old.summary.json"], "no per-hour series (written by an older minisim?"),
    (["plot", "short.summary.json"], "hourly.failures: expected 24 values (one per hour), not 3"),
    (["plot", "nan.summary.json"], "hourly.wellbeing.mean[2]: expected a number or null"),
    (["plot", "huge.summary.json"], "sim_seconds: expected at most the 86400 s its hourly"),
    (["plot", "cut.mcap"], "cut.mcap: cannot read the trace"),
    (["plot", "run.summary.json", "--out", "picture.jpg"], "a plot's name ends in .png"),
    (["plot", "run.summary.json", "--out", "notes.png"], "not a plot written by minisim"),
    (["plot", "run.summary.json", "--out", "notes.png/y.png"], "not a folder"),
    (["run", "sc.toml", "--duration", "1h", "--out", "notes.mcap", "--plot"], "notes.mcap.png"),
]


@pytest.mark.slow
@pytest.mark.parametrize("args, words", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_located_message_exit_2_and_nothing_written(workspace, args, words):
    if args[0] == "run":  # the plot's place is taken: refused before the run, nothing written
        (workspace / "notes.mcap.png").write_text("my notes")
    before = _tree(workspace)
    p = run_minisim(*args, cwd=workspace)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert words in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""
    assert _tree(workspace) == before


@pytest.mark.slow
def test_force_replaces_a_file_minisim_did_not_write_and_its_own_plot_needs_no_force(workspace):
    out = workspace / "notes.png"
    p = run_minisim("plot", "run.summary.json", "--out", out, "--force", "--quiet", cwd=workspace)
    assert p.returncode == 0 and p.stdout == "", p.stderr
    _assert_not_blank(out)
    p = run_minisim("plot", "run.summary.json", "--out", out, cwd=workspace)
    assert p.returncode == 0, p.stderr
    assert not list(workspace.glob("*.tmp"))


def test_a_figure_interrupted_while_drawn_leaves_the_old_file_and_no_temporary(tmp_path):
    from matplotlib.artist import Artist
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from minisim.runner import outputs

    class Interrupted(Artist):
        def draw(self, renderer):
            raise KeyboardInterrupt  # Ctrl-C in the middle of drawing

    path = tmp_path / "robustness.png"
    fig = Figure()
    FigureCanvasAgg(fig)
    fig.subplots().plot([0, 1], [0, 1])
    outputs.write_figure(fig, path, dpi=50)
    before = path.read_bytes()
    assert before[:8] == b"\x89PNG\r\n\x1a\n"
    fig.add_artist(Interrupted())
    with pytest.raises(KeyboardInterrupt):
        outputs.write_figure(fig, path, dpi=50)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robustness.png"]


@pytest.mark.slow
def test_equal_temperatures_in_shared_mode_are_one_line_naming_every_learner(shared_run):
    picture = run_plot.load(shared_run / "run.mcap.summary.json")
    temps = picture.robots["robot"]["temperature"]
    assert picture.mode == "shared" and len(temps) == 3
    assert all(v == temps[picture.acting] for v in temps.values())  # same schedule and visits

    def labels(pic):
        fig = run_plot.figure(pic)
        ax = next(ax for ax in fig.axes if ax.get_title() == run_plot.TITLE_TEMPERATURE)
        return sorted(_drawn(ax))

    others = [lid for lid in temps if lid != picture.acting]
    assert labels(picture) == [" = ".join([f"{picture.acting} (acting)", *others])]
    # A learner whose temperatures differ (another schedule) keeps a line of its own.
    changed = {**temps, others[0]: [None if t is None else 2 * t for t in temps[others[0]]]}
    robot = {**picture.robots["robot"], "temperature": changed}
    apart = attrs.evolve(picture, robots={"robot": robot})
    assert labels(apart) == sorted([f"{picture.acting} (acting) = {others[1]}", others[0]])
