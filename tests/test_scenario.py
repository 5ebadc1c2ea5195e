"""Scenario files: the bundled ones load as documented, defaults come from minisim.model.config,
merges of the model, the learners and overrides are partial, and durations round-trip."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import attrs
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenario_helpers import PERSON, issues, parse

import minisim.scenario as scenario_package
from minisim.model import config
from minisim.model.config import (
    Exponential,
    Fixed,
    Learner,
    Learning,
    LogNormal,
    Metrics,
    Model,
    Perception,
    Poisson,
    Scripted,
    Uniform,
)
from minisim.model.spaces import BEHAVIOURS, DRIVES, LEARNER_IDS
from minisim.scenario import (
    ScenarioError,
    learning,
    load_scenario,
    model,
    parse_scenario,
    people,
    records,
    top,
)
from minisim.units import DAY, HOUR, MINUTE, SECOND, format_duration, parse_duration

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
BUNDLED = sorted(SCENARIOS.glob("*.toml"))


# --- bundled files -----------------------------------------------------------------------------


def test_bundled_scenarios_exist() -> None:
    names = {p.stem for p in BUNDLED}
    assert {"lockdown-house", "poisson-household", "noisy-perception"} <= names


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_bundled_scenario_loads(path: Path) -> None:
    loaded = load_scenario(path)
    assert loaded.name == path.stem
    assert loaded.source_path == str(path)
    assert loaded.source_text == path.read_text(encoding="utf-8")
    assert loaded.people and loaded.description


def test_lockdown_house_is_the_paper_with_default_model() -> None:
    house = load_scenario(SCENARIOS / "lockdown-house.toml")
    assert house.model == Model() and house.learning == Learning()
    assert house.start == attrs.fields(config.Scenario).start.default
    assert house.duration_ms == 5 * DAY and len(house.people) == 2
    assert all(isinstance(p.schedule, Scripted) and p.schedule.jitter_ms for p in house.people)
    assert 0 < house.perception.user.miss_rate < 0.1


def test_noisy_perception_differs_from_the_lockdown_house_only_in_perception() -> None:
    # noisy-perception.toml extends lockdown-house.toml: the household, model, learners, start
    # and duration are the parent's, so a comparison of the two isolates perception noise.
    house = load_scenario(SCENARIOS / "lockdown-house.toml")
    noisy = load_scenario(SCENARIOS / "noisy-perception.toml")
    assert "extends" in noisy.source_text and "[[person]]" not in noisy.source_text
    intended = ("name", "description", "perception", "source_path", "source_text")
    differ = [
        f.name
        for f in attrs.fields(config.Scenario)
        if f.name != "extends_sources" and getattr(noisy, f.name) != getattr(house, f.name)
    ]
    assert differ == list(intended)
    assert noisy.extends_sources == ((str(SCENARIOS / "lockdown-house.toml"), house.source_text),)
    for sensor in ("user", "music"):
        heavy, mild = getattr(noisy.perception, sensor), getattr(house.perception, sensor)
        assert heavy.miss_rate > mild.miss_rate and heavy.false_rate > mild.false_rate


def test_poisson_household_has_a_night_shift_crossing_midnight() -> None:
    home = load_scenario(SCENARIOS / "poisson-household.toml")
    kinds = [type(p.schedule) for p in home.people]
    assert kinds.count(Poisson) >= 2 and kinds.count(Scripted) == 1
    (worker,) = (p for p in home.people if isinstance(p.schedule, Scripted))
    assert any(v.end_ms > DAY for v in worker.schedule.visits)


def test_readme_example_loads_and_every_key_is_documented() -> None:
    readme = (SCENARIOS / "README.md").read_text(encoding="utf-8")
    example = re.search(r"```toml\n(.*?)```", readme, re.S)
    assert example is not None
    parse_scenario(example.group(1), "README.md")
    row_keys = {  # every key has a row in a table of the README
        *top.TOP_FIELDS,
        *model.MODEL_SCALARS,
        *model.DRIVE_FIELDS,
        *model.STIMULUS_FIELDS,
        *learning.LEARNER_FIELDS,
        *(k for spec in learning.EXPLORATION_FIELDS.values() for k in spec),
        *people.PERSON_KEYS,
        *records.SENSOR_FIELDS,
        *records.METRICS_FIELDS,
        *records.TRACE_FIELDS,
        *("range", "effects", "needs", "duration", "kind", "exploration", "extends"),
    }
    assert [k for k in sorted(row_keys) if f"| `{k}` |" not in readme] == []
    assert [s for s in top.SECTIONS if f"[{s}" not in readme] == []
    assert "{ between = " in readme and "per_hour = " in readme


def test_the_scenario_package_is_small_modules_without_import_cycles() -> None:
    package = Path(scenario_package.__file__).parent
    imports: dict[str, set[str]] = {}
    for module in package.glob("*.py"):
        assert len(module.read_text(encoding="utf-8").splitlines()) <= 400, module.name
        tree = ast.parse(module.read_text(encoding="utf-8"))
        imports[module.stem] = {
            (node.module or "").removeprefix("minisim.scenario.")
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom)
            and (node.module or "").startswith("minisim.scenario.")
        } | {
            alias.name
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.module == "minisim.scenario"
            for alias in node.names
        }
    done: set[str] = set()

    def visit(module: str, path: tuple[str, ...]) -> None:
        assert module not in path, " -> ".join((*path, module))
        if module not in done:
            for other in imports.get(module, ()):
                visit(other, (*path, module))
            done.add(module)

    for module in imports:
        visit(module, ())
    # submodules import one another, never the package's API (which would import them all)
    used = set().union(*(names for module, names in imports.items() if module != "__init__"))
    assert used <= set(imports) - {"__init__", "loading"}


# --- defaults and merges ----------------------------------------------------------------------


def test_empty_file_is_all_defaults() -> None:
    loaded = parse_scenario("", "some/dir/my-run.toml")
    expected = config.Scenario(name="my-run", source_path="some/dir/my-run.toml", source_text="")
    assert loaded == expected
    assert loaded.model == Model() and loaded.learning == Learning()
    assert loaded.perception == Perception() and loaded.metrics == Metrics()
    assert loaded.people == ()


def test_top_level_keys() -> None:
    loaded = parse(
        'name = "x"\ndescription = "d"\nstart = 2021-01-02T03:04:00\nduration = "1d"\n'
        '[metrics]\nwindow = "1h"\nsample_every = "10s"\n'
    )
    assert (loaded.name, loaded.description, loaded.duration_ms) == ("x", "d", DAY)
    assert loaded.start.isoformat() == "2021-01-02T03:04:00"
    assert loaded.metrics == Metrics(sample_ms=10 * SECOND, window_ms=HOUR)
    assert parse('start = "2021-01-02T03:04"').start == loaded.start


def test_model_scalars() -> None:
    loaded = parse(
        '[model]\ntick = "0.1s"\neffects = "replace"\ndrift_unit = "second"\n'
        "music_restart = false\nfailure_time = 3\nstimulus_scale = 1\n"
    )
    assert loaded.model == attrs.evolve(
        Model(),
        tick_ms=100,
        effects="replace",
        drift_per_ms=1000,
        music_restart=False,
        failure_ms=3 * SECOND,
        stimulus_scale=1.0,
    )


def test_partial_drive_override_merges() -> None:
    loaded = parse('[model.drives.boredom]\ndrift = 0.5\nstimuli = ["music"]\n')
    base = Model().drives
    boredom = DRIVES.index("boredom")
    assert loaded.model.drives[boredom] == attrs.evolve(
        base[boredom], drift=0.5, stimuli=("music",)
    )
    assert [d for i, d in enumerate(loaded.model.drives) if i != boredom] == [
        d for i, d in enumerate(base) if i != boredom
    ]


def test_drive_range_and_stimulus() -> None:
    loaded = parse(
        "[model.drives.social]\nrange = [0, 200]\n[model.stimuli.music]\ngain = 3\nrange = [0, 50]"
    )
    social = loaded.model.drives[DRIVES.index("social")]
    assert (social.low, social.high) == (0.0, 200.0)
    assert loaded.model.stimuli[1] == attrs.evolve(Model().stimuli[1], gain=3.0, high=50.0)


def test_partial_behaviour_override_merges() -> None:
    loaded = parse('[model.behaviours.dance]\neffects = { boredom = -1 }\nduration = "45s"\n')
    dance = BEHAVIOURS.index("dance")
    default = Model().behaviours[dance]
    expected_effects = list(default.effects)
    expected_effects[DRIVES.index("boredom")] = -1.0
    assert loaded.model.behaviours[dance] == attrs.evolve(
        default, effects=tuple(expected_effects), duration=Fixed(45 * SECOND)
    )
    others = [b for i, b in enumerate(loaded.model.behaviours) if i != dance]
    assert others == [b for i, b in enumerate(Model().behaviours) if i != dance]


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ('"30s"', Fixed(30 * SECOND)),
        ("12", Fixed(12 * SECOND)),
        ('{ dist = "fixed", value = "1m" }', Fixed(MINUTE)),
        ('{ dist = "uniform", low = "0s", high = "2m" }', Uniform(0, 2 * MINUTE)),
        ('{ dist = "lognormal", median = "30s", sigma = 0.4 }', LogNormal(30 * SECOND, 0.4)),
        ('{ dist = "exponential", mean = "20m" }', Exponential(20 * MINUTE)),
    ],
)
def test_distributions(value: str, expected: object) -> None:
    loaded = parse(f"[model.behaviours.sleep]\nduration = {value}\n")
    assert loaded.model.behaviours[BEHAVIOURS.index("sleep")].duration == expected


def test_needs_become_a_frozenset() -> None:
    loaded = parse('[model.behaviours.wait]\nneeds = ["user", "music"]\n')
    assert loaded.model.behaviours[BEHAVIOURS.index("wait")].needs == frozenset({"user", "music"})


def test_learners_merge_and_new_ids_are_appended() -> None:
    loaded = parse(
        "[learners.q_lambda]\nlam = 0.5\nalpha = 0.1\n"
        '[learners.dyna_no_bonus]\nkind = "dyna_q_plus"\nkappa = 0\n'
        '[learners.eps]\nkind = "q_learning"\nexploration = { kind = "epsilon_greedy" }\n'
    )
    base = dict(Learning().learners)
    ids = [lid for lid, _ in loaded.learning.learners]
    assert ids == [*LEARNER_IDS, "dyna_no_bonus", "eps"]
    got = dict(loaded.learning.learners)
    assert got["q_lambda"] == attrs.evolve(base["q_lambda"], lam=0.5, alpha=0.1)
    assert got["q_learning"] == base["q_learning"]
    assert got["dyna_no_bonus"] == attrs.evolve(Learner(kind="dyna_q_plus"), kappa=0.0)
    assert got["eps"].exploration == attrs.evolve(
        Learner(kind="q_learning").exploration, kind="epsilon_greedy"
    )
    assert loaded.learning.acting == Learning().acting


def test_a_learner_id_may_not_be_a_key_of_the_learners_step_message() -> None:
    # The trace's /learners/step message keys each learner's update by its id, beside its own
    # keys: a learner called "reward" would take the reward's place.
    found = issues('[learners.reward]\nkind = "q_learning"')
    assert "learners.reward" in found
    assert "next_state" in found["learners.reward"] and '"reward"' in found["learners.reward"]
    # A near name is fine.
    assert dict(parse('[learners.rewarded]\nkind = "q_learning"').learning.learners)["rewarded"]


def test_planning_choice_is_a_dyna_q_plus_key() -> None:
    # D-17: how a planning step picks its action; uniform (today's behaviour) by default.
    assert Learner(kind="dyna_q_plus").planning_choice == "uniform"
    loaded = parse(
        '[learners.dyna_q_plus]\nplanning_choice = "boltzmann"\n'
        '[learners.dyna_uniform]\nkind = "dyna_q_plus"\nplanning_choice = "uniform"\n'
    )
    learners = dict(loaded.learning.learners)
    assert learners["dyna_q_plus"].planning_choice == "boltzmann"
    assert learners["dyna_uniform"].planning_choice == "uniform"
    assert learners["q_lambda"] == Learner(kind="q_lambda")
    # the same message as the other Dyna-Q+-only keys on another kind
    kappa = issues("[learners.q_lambda]\nkappa = 0")["learners.q_lambda.kappa"]
    choice = issues('[learners.q_lambda]\nplanning_choice = "uniform"')
    assert choice["learners.q_lambda.planning_choice"] == kappa.replace("kappa", "planning_choice")


def test_a_random_learner_takes_only_its_kind() -> None:
    loaded = parse(
        '[learners.coin]\nkind = "random"\n[learning]\nmode = "twins"\n'
        'learners = ["q_learning", "coin"]\n'
    )
    assert dict(loaded.learning.learners)["coin"] == Learner(kind="random")


def test_learning_selects_and_orders_learners() -> None:
    loaded = parse(
        '[learning]\nmode = "twins"\nacting = "q_lambda"\nlearners = ["q_lambda", "mine"]\n'
        '[learners.mine]\nkind = "q_learning"\nalpha = "1/n"\ngamma = 0.9\n'
    )
    assert loaded.learning.mode == "twins" and loaded.learning.acting == "q_lambda"
    assert [lid for lid, _ in loaded.learning.learners] == ["q_lambda", "mine"]
    assert dict(loaded.learning.learners)["mine"] == Learner(kind="q_learning", gamma=0.9)


def test_twins_mode_does_not_need_the_acting_learner_to_run() -> None:
    loaded = parse('[learning]\nmode = "twins"\nlearners = ["q_learning"]\n')
    assert [lid for lid, _ in loaded.learning.learners] == ["q_learning"]


# --- overrides --------------------------------------------------------------------------------


def test_overrides_apply_before_validation() -> None:
    loaded = load_scenario(
        SCENARIOS / "lockdown-house.toml",
        {
            "duration": "1d",
            "perception.user.miss_rate": 0.2,
            "learning.mode": "twins",
            "model.drives.boredom.drift": 0.5,
            "person[0].jitter": "5m",
            "learners.dyna_no_bonus.kind": "dyna_q_plus",
        },
    )
    assert loaded.duration_ms == DAY and loaded.learning.mode == "twins"
    assert loaded.perception.user.miss_rate == 0.2
    assert loaded.model.drives[DRIVES.index("boredom")].drift == 0.5
    assert loaded.people[0].schedule.jitter_ms == 5 * MINUTE
    assert loaded.learning.learners[-1][0] == "dyna_no_bonus"
    # source_text stays the file's text: the overrides are not in it
    assert "dyna_no_bonus" not in loaded.source_text


def test_overrides_into_an_empty_file_create_tables() -> None:
    loaded = parse("", {"perception.music.false_rate": 0.1, "metrics.window": "1h"})
    assert loaded.perception.music.false_rate == 0.1 and loaded.metrics.window_ms == HOUR


@pytest.mark.parametrize(
    ("path", "value", "key", "expected"),
    [
        ("model.tik", "1s", "model.tik", "from override model.tik"),
        ("perception.user.mis_rate", 0.1, "perception.user.mis_rate", 'did you mean "miss_rate"'),
        ("model.drives.boredum.drift", 1, "model.drives.boredum", "from override"),
        ("learning.mode", "twin", "learning.mode", "from override learning.mode = 'twin'"),
        ("person[3].jitter", "1m", "person[3].jitter", "no [3]"),
        ("person[0].name.x", 1, "person[0].name.x", "not a table"),
        ("duration.x", 1, "duration", "found {'x': 1} (from override duration.x = 1)"),
        ("model..tick", 1, "model..tick", "dotted key path"),
    ],
)
def test_bad_override_names_the_override(path: str, value: object, key: str, expected: str) -> None:
    found = issues(PERSON, {path: value})
    assert key in found, found
    assert expected in found[key]
    assert path in found[key]


def test_a_bad_value_in_the_file_is_named_though_an_override_replaces_it() -> None:
    text = 'duration = "-5d"\n' + PERSON.replace('"08:00-09:00"', '"09:00-08:00x"')
    overrides = {"duration": "1h", "person[0].visits": ["08:00-09:00"]}
    with pytest.raises(ScenarioError) as caught:
        parse_scenario(text, "test.toml", overrides, own_values=True)
    found = {i.key: i.message for i in caught.value.issues}
    assert found["duration"] == (
        'expected a duration that is not negative, found "-5d" '
        "(the file's own value; this run takes it from override duration = '1h')"
    )
    assert "the file's own value" in found["person[0].visits[0]"], found
    # a file whose values are right loads as before, overridden or not; without own_values (a
    # sweep's or a study's cells, which name their own keys) the file's replaced value is not
    # checked
    assert parse_scenario(PERSON, "t.toml", {"duration": "1h"}, own_values=True).duration_ms == HOUR
    assert parse(text, overrides).duration_ms == HOUR


# --- round trip -------------------------------------------------------------------------------

duration_strings = st.builds(
    lambda parts, sep: sep.join(parts),
    st.lists(
        st.sampled_from(["d", "h", "m", "s", "ms"]), min_size=1, max_size=5, unique=True
    ).flatmap(
        lambda used: st.tuples(
            *(
                st.integers(1, 99).map(lambda n, u=u: f"{n}{u}")
                for u in ("d", "h", "m", "s", "ms")
                if u in used
            )
        ).map(list)
    ),
    st.sampled_from(["", " "]),
)


@settings(max_examples=40, deadline=None)
@given(duration_strings)
def test_any_valid_duration_string_round_trips(text: str) -> None:
    ms = parse_duration(text)
    loaded = parse(f'duration = "{text}"\n[metrics]\nwindow = "{text}"\nsample_every = "1ms"\n')
    assert loaded.duration_ms == ms == loaded.metrics.window_ms
    again = parse(f'duration = "{format_duration(ms)}"\n[metrics]\nwindow = "1ms"\n')
    assert again.duration_ms == ms


def test_a_run_shorter_than_the_default_window_loads():
    # Both summary windows then cover the whole run; only an explicit window must fit.
    loaded = parse('duration = "1h"')
    assert loaded.duration_ms == HOUR and loaded.metrics == Metrics()
