"""Scenario files: defaults come from minisim.model.config, merges are partial, every error is
located."""

from __future__ import annotations

import ast
import pickle
import re
from pathlib import Path

import attrs
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


def parse(text: str, overrides: dict[str, object] | None = None) -> config.Scenario:
    return parse_scenario(text, "test.toml", overrides)


def issues(text: str, overrides: dict[str, object] | None = None) -> dict[str, str]:
    """Key path -> messages (one per line) of every issue the text raises."""
    with pytest.raises(ScenarioError) as caught:
        parse(text, overrides)
    found: dict[str, str] = {}
    for issue in caught.value.issues:
        assert issue.source == "test.toml"
        found[issue.key] = "\n".join(filter(None, [found.get(issue.key), issue.message]))
    return found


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


def test_a_person_may_carry_how_well_the_detector_sees_them() -> None:
    loaded = parse(
        '[[person]]\nname = "Ana"\nvisits = ["08:00-09:00"]\n'
        'perception = { miss_rate = 0.1, miss_length = "5s" }\n'
        '[[person]]\nname = "Ben"\nvisits = ["08:00-09:00"]\nperception = { miss_rate = 0.2 }\n'
        '[[person]]\nname = "Eva"\nvisits = ["08:00-09:00"]\n'
    )
    ana, ben, eva = loaded.people
    assert ana.perception == (0.1, 5 * SECOND) and ben.perception == (0.2, 3 * SECOND)
    assert eva.perception is None


def test_people_by_weekday_and_date() -> None:
    import datetime as dt

    loaded = parse(
        '[[person]]\nname = "Ana"\n'
        'visits = ["08:00-09:00", { at = "18:00-19:00", days = "mon-fri" }, '
        '{ at = "18:00-23:00", days = "sat,sun" }]\n'
        'away = ["2020-09-16", "2020-09-20..2020-09-22"]\nfrom = "2020-09-15"\n'
        'until = "2020-10-01"\n'
        '[[person]]\nname = "Luis"\n'
        'arrivals = [{ between = "10:00-12:00", per_hour = 1, days = "fri-mon" }]\n'
    )
    ana, luis = loaded.people
    assert [v.days for v in ana.schedule.visits] == [
        frozenset(range(7)),
        frozenset(range(5)),
        frozenset({5, 6}),
    ]
    assert ana.away == (
        (dt.date(2020, 9, 16), dt.date(2020, 9, 16)),
        (dt.date(2020, 9, 20), dt.date(2020, 9, 22)),
    )
    assert (ana.from_date, ana.until_date) == (dt.date(2020, 9, 15), dt.date(2020, 10, 1))
    assert luis.schedule.arrivals[0].days == frozenset({4, 5, 6, 0})


@pytest.mark.parametrize(
    ("text", "key", "says"),
    [
        (
            'visits = [{ at = "18:00-19:00", days = "funday" }]',
            "person[0].visits[0].days",
            "no day",
        ),
        (
            'visits = [{ at = "18:00-19:00", days = "weekday" }]',
            "person[0].visits[0].days",
            'no day: did you mean "weekdays"?',
        ),
        ('visits = [{ days = "mon" }]', "person[0].visits[0]", "missing at"),
        ('visits = [{ at = "18:00-19:00", when = "mon" }]', "person[0].visits[0].when", "unknown"),
        ('visits = ["08:00-09:00"]\naway = ["2020-13-01"]', "person[0].away[0]", "a date"),
        ('visits = ["08:00-09:00"]\naway = "2020-09-16"', "person[0].away", "an array"),
        (
            'visits = ["08:00-09:00"]\nfrom = "2020-09-20"\nuntil = "2020-09-19"',
            "person[0].until",
            "on or after from",
        ),
        ('visits = ["08:00-09:00"]\nfrom = "2020-09-20..2020-09-21"', "person[0].from", "one date"),
        (
            'visits = ["08:00-09:00"]\nperception = { miss_length = "5s" }',
            "person[0].perception",
            "missing miss_rate",
        ),
        (
            'visits = ["08:00-09:00"]\nperception = { miss_rate = 8 }',
            "person[0].perception.miss_rate",
            "0.08",
        ),
        (
            'visits = ["08:00-09:00"]\nperception = { false_rate = 0.1, miss_rate = 0.1 }',
            "person[0].perception.false_rate",
            "unknown",
        ),
    ],
)
def test_bad_days_and_dates_are_located(text: str, key: str, says: str) -> None:
    found = issues('[[person]]\nname = "Ana"\n' + text + "\n")
    assert key in found and says in found[key], found


def test_visits_on_different_days_may_share_hours_but_not_on_a_shared_day() -> None:
    ok = parse(
        '[[person]]\nname = "A"\nvisits = [{ at = "18:00-19:00", days = "mon" }, '
        '{ at = "18:00-19:00", days = "tue" }]\n'
    )
    assert len(ok.people[0].schedule.visits) == 2
    found = issues(
        '[[person]]\nname = "A"\nvisits = [{ at = "18:00-19:00", days = "mon-wed" }, '
        '{ at = "18:30-20:00", days = "wed,thu" }]\n'
    )
    assert "overlaps visits[0]" in found["person[0].visits[1]"]


def test_people_scripted_and_poisson() -> None:
    loaded = parse(
        '[[person]]\nname = "Ana"\nvisits = ["22:30-06:45", "08:15-09:00"]\njitter = "10m"\n'
        '[[person]]\nname = "visitor"\n'
        'arrivals = [{ between = "18:00-21:00", per_hour = 1 }, '
        '{ between = "09:00-12:00", per_hour = 0.5 }]\n'
        '[[person]]\nname = "friend"\narrivals = [{ between = "23:00-01:00", per_hour = 2 }]\n'
        'stay = { dist = "uniform", low = "5m", high = "10m" }\n'
    )
    ana, visitor, friend = loaded.people
    assert ana.name == "Ana"
    assert ana.schedule == Scripted(
        visits=(
            config.Visit(8 * HOUR + 15 * MINUTE, 9 * HOUR),  # sorted by start
            config.Visit(22 * HOUR + 30 * MINUTE, DAY + 6 * HOUR + 45 * MINUTE),
        ),
        jitter_ms=10 * MINUTE,
    )
    assert visitor.schedule == Poisson(
        arrivals=(
            config.RateWindow(9 * HOUR, 12 * HOUR, 0.5),
            config.RateWindow(18 * HOUR, 21 * HOUR, 1.0),
        )
    )
    assert visitor.schedule.stay == attrs.fields(Poisson).stay.default
    assert friend.schedule.arrivals == (config.RateWindow(23 * HOUR, DAY + HOUR, 2.0),)
    assert friend.schedule.stay == Uniform(5 * MINUTE, 10 * MINUTE)
    no_jitter = parse('[[person]]\nname = "B"\nvisits = ["08:00-09:00"]\n').people[0]
    assert no_jitter.schedule.jitter_ms == attrs.fields(Scripted).jitter_ms.default


def test_perception_partial() -> None:
    loaded = parse('[perception.music]\nfalse_rate = 0.1\nfalse_length = "4s"\n')
    base = Perception()
    assert loaded.perception == attrs.evolve(
        base, music=attrs.evolve(base.music, false_rate=0.1, false_ms=4 * SECOND)
    )


# --- errors -----------------------------------------------------------------------------------

PERSON = '[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\n'

ERRORS = [
    # (toml, key, part of the message)
    ('nmae = "x"', "nmae", 'did you mean "name"'),
    ('extnds = "x.toml"', "extnds", 'did you mean "extends"'),
    ("duration = 0", "duration", "> 0"),
    ('duration = "5"', "duration", "unit is missing"),
    ('start = "yesterday"', "start", "date-time"),
    ("start = 2020-09-14T08:00:00+02:00", "start", "time zone"),
    ("name = 3", "name", "non-empty string"),
    ('[model]\ntik = "1s"', "model.tik", 'did you mean "tick"'),
    ('[model]\ntick = "0.0001s"', "model.tick", "whole milliseconds"),
    ('[model]\ntick = "0s"', "model.tick", "> 0"),
    ("[model]\ntick = true", "model.tick", "expected a duration"),
    ('[model]\nintegrator = "exakt"', "model.integrator", '"exact" or "tick"'),
    ("[model]\nstimulus_scale = true", "model.stimulus_scale", "found true (a boolean)"),
    ("[model]\nstimulus_scale = 0", "model.stimulus_scale", "> 0"),
    ('[model]\nfailure_time = "0s"', "model.failure_time", "> 0"),
    ('[model]\nmusic_restart = "yes"', "model.music_restart", "true or false"),
    ("[model]\nmodel = nan", "model.model", "unknown key"),
    ("[model.drives.boredum]\ndrift = 1", "model.drives.boredum", 'did you mean "boredom"'),
    ('[model.drives.boredom]\ndrift = "fast"', "model.drives.boredom.drift", "number"),
    ("[model.drives.social]\ninitial = 120", "model.drives.social.initial", "[0, 100]"),
    ("[model.drives.social]\nrange = [0, 50]", "model.drives.social.range", "default initial"),
    ("[model.drives.boredom]\nideal = -1", "model.drives.boredom.ideal", "range"),
    ("[model.drives.boredom]\nrange = [50, 10]", "model.drives.boredom.range", "low < high"),
    ('[model.drives.boredom]\nrange = [0, "x"]', "model.drives.boredom.range[1]", "number"),
    (
        '[model.drives.boredom]\nstimuli = ["user", "musik"]',
        "model.drives.boredom.stimuli[1]",
        'did you mean "music"',
    ),
    ("[model.stimuli.user]\ngain = -2", "model.stimuli.user.gain", ">= 0"),
    ("[model.stimuli.smell]\ngain = 2", "model.stimuli.smell", "unknown stimulus"),
    ("[model.behaviours.fly]", "model.behaviours.fly", "unknown behaviour"),
    (
        "[model.behaviours.dance]\neffects = { bordom = 1 }",
        "model.behaviours.dance.effects.bordom",
        "unknown drive",
    ),
    (
        "[model.behaviours.dance]\neffects = { boredom = false }",
        "model.behaviours.dance.effects.boredom",
        "number",
    ),
    ('[model.behaviours.dance]\nneeds = ["dj"]', "model.behaviours.dance.needs[0]", "stimulus"),
    (
        '[model.behaviours.dance]\nduration = { dist = "uniform", low = "60s", high = "20s" }',
        "model.behaviours.dance.duration.low",
        "low <= high",
    ),
    (
        '[model.behaviours.dance]\nduration = { dist = "uniform", low = "1s", high = "0s" }',
        "model.behaviours.dance.duration.high",
        "> 0",
    ),
    (
        '[model.behaviours.dance]\nduration = { dist = "gauss", mean = "1s" }',
        "model.behaviours.dance.duration.dist",
        '"uniform"',
    ),
    (
        '[model.behaviours.dance]\nduration = { low = "1s" }',
        "model.behaviours.dance.duration",
        "missing dist",
    ),
    (
        '[model.behaviours.sleep]\nduration = { dist = "lognormal", median = "9s" }',
        "model.behaviours.sleep.duration",
        "missing sigma",
    ),
    (
        '[model.behaviours.sleep]\nduration = { dist = "fixed", value = "9s", mean = "1s" }',
        "model.behaviours.sleep.duration.mean",
        "unknown key",
    ),
    ('[model.behaviours.sleep]\nduration = "0s"', "model.behaviours.sleep.duration", "> 0"),
    ('[learning]\nmode = "twin"', "learning.mode", 'did you mean "twins"'),
    ('[learning]\nacting = "dyna"', "learning.acting", "expected"),
    ('[learning]\nlearners = ["q_learning"]', "learning.acting", "the default"),
    (
        '[learning]\nacting = "q_lambda"\nlearners = ["q_learning"]',
        "learning.acting",
        "learners that run",
    ),
    ('[learning]\nlearners = ["sarsa"]', "learning.learners[0]", "learner"),
    ('[learning]\nlearners = ["q_lambda", "q_lambda"]', "learning.learners[1]", "twice"),
    ("[learning]\nlearners = []", "learning.learners", "at least one"),
    ("[learners.q_learning]\nlam = 0.5", "learners.q_learning.lam", "q_lambda"),
    ("[learners.q_lambda]\nkappa = 0", "learners.q_lambda.kappa", "dyna_q_plus"),
    ('[learners.q_learning]\nkind = "q_lambda"', "learners.q_learning.kind", "always of kind"),
    ("[learners.mine]\nkappa = 0", "learners.mine.kind", "needs kind"),
    ('[learners.mine]\nkind = "sarsa"', "learners.mine.kind", '"q_learning"'),
    ('[learners.mine]\nkind = "random"\ngamma = 0.5', "learners.mine.gamma", "only kind"),
    ("[learners.q_learning]\ngamma = 1", "learners.q_learning.gamma", "[0, 1)"),
    ("[learners.q_learning]\nalpha = 0", "learners.q_learning.alpha", '"1/n"'),
    ('[learners.q_learning]\nalpha = "1/N"', "learners.q_learning.alpha", '"1/n"'),
    (
        "[learners.dyna_q_plus]\nplanning_steps = 2.5",
        "learners.dyna_q_plus.planning_steps",
        "whole number",
    ),
    ("[learners.dyna_q_plus]\nmin_samples = 0", "learners.dyna_q_plus.min_samples", ">= 1"),
    ("[learners.dyna_q_plus]\nkappa = -1", "learners.dyna_q_plus.kappa", ">= 0"),
    (
        '[learners.dyna_q_plus]\nplanning_choice = "boltzman"',
        "learners.dyna_q_plus.planning_choice",
        'did you mean "boltzmann"',
    ),
    (
        "[learners.dyna_q_plus]\nplanning_choice = true",
        "learners.dyna_q_plus.planning_choice",
        '"uniform" or "boltzmann"',
    ),
    (
        '[learners.q_lambda]\nplanning_choice = "boltzmann"',
        "learners.q_lambda.planning_choice",
        'applies to learners of kind "dyna_q_plus" only, not to q_lambda',
    ),
    (
        '[learners.mine]\nkind = "q_learning"\nplanning_choice = "uniform"',
        "learners.mine.planning_choice",
        'applies to learners of kind "dyna_q_plus" only, not to q_learning',
    ),
    (
        '[learners.q_learning]\nexploration = { kind = "epsilon_greedy", epsilon = 2 }',
        "learners.q_learning.exploration.epsilon",
        "[0, 1]",
    ),
    (
        '[learners.q_learning]\nexploration = { kind = "epsilon_greedy", t0 = 2 }',
        "learners.q_learning.exploration.t0",
        "boltzmann",
    ),
    (
        "[learners.q_learning]\nexploration = { dr = 0.1 }",
        "learners.q_learning.exploration.dr",
        "<= 0",
    ),
    ('person = "Ana"', "person", "[[person]]"),
    ('[[person]]\nvisits = ["08:00-09:00"]', "person[0].name", "needs a non-empty name"),
    ('[[person]]\nname = ""\nvisits = ["08:00-09:00"]', "person[0].name", "non-empty"),
    (PERSON + PERSON, "person[1].name", "already used by person[0]"),
    ('[[person]]\nname = "A"', "person[0]", "visits"),
    (
        '[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\n'
        'arrivals = [{ between = "09:00-10:00", per_hour = 1 }]',
        "person[0]",
        "never both",
    ),
    ('[[person]]\nname = "A"\nvisits = []', "person[0].visits", "non-empty"),
    ('[[person]]\nname = "A"\nvisits = ["08:00-08:00"]', "person[0].visits[0]", "zero length"),
    ('[[person]]\nname = "A"\nvisits = ["08:00-24:00"]', "person[0].visits[0]", "00:00"),
    (
        PERSON + '[[person]]\nname = "B"\nvisits = ["07:00-08:00", "07:30-09:00"]',
        "person[1].visits[1]",
        'overlaps visits[0] ("07:00-08:00")',
    ),
    (
        '[[person]]\nname = "A"\nvisits = ["07:00-08:00", "23:00-07:30"]',
        "person[0].visits[1]",
        "modulo 24 h",
    ),
    (
        '[[person]]\nname = "A"\nvisits = ["22:00-02:00", "01:00-03:00"]',
        "person[0].visits[1]",
        "overlap",
    ),
    ('[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\njitter = -1', "person[0].jitter", ""),
    (
        '[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\nstay = "1h"',
        "person[0].stay",
        "Poisson",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-10:00", per_hour = 1 }]\n'
        'jitter = "1m"',
        "person[0].jitter",
        "scripted",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-10:00", per_hour = -1 }]',
        "person[0].arrivals[0].per_hour",
        "in [0, 3600]",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-12:00", per_hour = 1 }, '
        '{ between = "11:00-13:00", per_hour = 1 }]',
        "person[0].arrivals[1].between",
        'overlaps arrivals[0] ("09:00-12:00")',
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ per_hour = 1 }]',
        "person[0].arrivals[0]",
        "missing between",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-10:00", per_hour = 1 }]\n'
        'stay = { dist = "exponential", mean = 0 }',
        "person[0].stay.mean",
        "> 0",
    ),
    ("[perception.user]\nmiss_rate = 1", "perception.user.miss_rate", "[0, 1)"),
    ("[perception.music]\nfalse_rate = -0.1", "perception.music.false_rate", "[0, 1)"),
    ('[perception.user]\nmiss_length = "0s"', "perception.user.miss_length", "> 0"),
    ("[perception.camera]", "perception.camera", "unknown sensor"),
    ('duration = "1h"\n[metrics]\nwindow = "2h"', "metrics.window", "no longer than the duration"),
    ('[metrics]\nsample_every = "0s"', "metrics.sample_every", "> 0"),
]


@pytest.mark.parametrize(("text", "key", "expected"), ERRORS, ids=[e[1] for e in ERRORS])
def test_validation_error_names_file_key_and_expectation(
    text: str, key: str, expected: str
) -> None:
    found = issues(text)
    assert key in found, found
    assert expected in found[key]
    assert str(ScenarioError("test.toml", key, found[key])).startswith(f"test.toml: {key}: ")


def test_all_errors_are_reported_together() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse('duration = -1\n[model]\ntick = "x"\n[perception.user]\nmiss_rate = 2\n')
    err = caught.value
    assert [i.key for i in err.issues] == ["duration", "model.tick", "perception.user.miss_rate"]
    assert (err.source, err.key) == ("test.toml", "duration")
    lines = str(err).splitlines()
    assert len(lines) == 3 and all(line.startswith("test.toml: ") for line in lines)
    assert lines[1].startswith("test.toml: model.tick: expected a duration")


def test_error_pickles() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse("duration = true\n[model]\ntick = 0")
    copy = pickle.loads(pickle.dumps(caught.value))
    assert copy.issues == caught.value.issues and str(copy) == str(caught.value)


def test_toml_syntax_error_has_line_and_column() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse('name = "x"\n[model]\ntick = = 1\n')
    err = caught.value
    assert (err.line, err.key) == (3, "")
    assert str(err).startswith("test.toml:3:") and "invalid TOML" in str(err)


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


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


# --- checks that scale (issue 14 item 11) ------------------------------------------------------


def _clock(ms: int) -> str:
    s = (ms // SECOND) % (DAY // SECOND)
    return f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"


def test_eight_thousand_visits_are_checked_quickly_and_an_overlap_is_still_found() -> None:
    import time

    spans = [(i * 10 * SECOND, i * 10 * SECOND + 5 * SECOND) for i in range(8000)]
    visits = [f"{_clock(a)}-{_clock(b)}" for a, b in spans]
    head = '[[person]]\nname = "A"\nvisits = ['
    text = head + ", ".join(f'"{v}"' for v in visits) + "]\n"
    began = time.perf_counter()
    loaded = parse(text)
    assert time.perf_counter() - began < 5  # a regression guard (was 18.7 s), not a benchmark
    assert len(loaded.people[0].schedule.visits) == 8000
    clash = f"{_clock(spans[4321][0] + 2 * SECOND)}-{_clock(spans[4321][1] + 2 * SECOND)}"
    began = time.perf_counter()
    found = issues(head + ", ".join(f'"{v}"' for v in [*visits, clash]) + "]\n")
    assert time.perf_counter() - began < 5
    assert found == {
        "person[0].visits[8000]": (
            f'expected visits that do not overlap (modulo 24 h), found "{clash}", '
            f'which overlaps visits[4321] ("{visits[4321]}")'
        )
    }


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 47), st.integers(1, 47)), min_size=1, max_size=12))
def test_the_overlap_check_reports_what_the_pairwise_check_did(slots) -> None:
    # The earlier all-pairs rule: an entry overlapping a kept one is reported against the
    # first such, and not kept.
    spans = [(a * 30 * MINUTE, a * 30 * MINUTE + n * 30 * MINUTE) for a, n in slots]
    texts = [f"{_clock(a)[:5]}-{_clock(b)[:5]}" for a, b in spans]
    expected: dict[str, str] = {}
    kept: list[int] = []
    for j, span in enumerate(spans):
        clash = next((k for k in kept if people._overlaps(span, spans[k])), None)
        if clash is None:
            kept.append(j)
        else:
            expected[f"person[0].visits[{j}]"] = (
                f'expected visits that do not overlap (modulo 24 h), found "{texts[j]}", '
                f'which overlaps visits[{clash}] ("{texts[clash]}")'
            )
    text = '[[person]]\nname = "A"\nvisits = [' + ", ".join(f'"{v}"' for v in texts) + "]\n"
    if expected:
        assert issues(text) == expected
    else:
        assert len(parse(text).people[0].schedule.visits) == len(spans)


def test_a_file_with_hundreds_of_problems_prints_the_first_twenty_and_a_count() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse("\n".join(f"bad{i} = 1" for i in range(500)))
    error = caught.value
    assert len(error.issues) == 500
    lines = str(error).splitlines()
    assert lines[:20] == [str(issue) for issue in error.issues[:20]]
    assert lines[20:] == ["… and 480 more problems"]
    assert lines[0].startswith('test.toml: bad0: unknown key "bad0"')
    # Twenty or fewer: every one, as before.
    with pytest.raises(ScenarioError) as caught:
        parse("\n".join(f"bad{i} = 1" for i in range(20)))
    assert len(str(caught.value).splitlines()) == 20 and "more problem" not in str(caught.value)


def test_messages_name_a_person_by_name_and_hint_at_the_fix() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse(
            '[[person]]\nname = "Ana"\nvisits = ["08:00-09:00"]\njitter = "15"\n'
            '[[person]]\nname = "Luis"\nvisits = ["08:00-09:00", "08:30-10:00"]\n'
            "[perception.user]\nmiss_rate = 8\n"
        )
    text = str(caught.value)
    assert 'person "Ana": jitter:' in text and '"15s"?' in text
    assert 'person "Luis": visits[1]: ' in text and 'overlaps visits[0] ("08:00-09:00")' in text
    assert "found 8 (a fraction: did you mean 0.08?)" in text
    # the keys stay the paths, for callers that match on them
    assert {i.key for i in caught.value.issues} >= {"person[0].jitter", "person[1].visits[1]"}


def test_perception_by_the_time_of_day() -> None:
    loaded = parse(
        "[perception.user]\nmiss_rate = 0.03\nby_time = [\n"
        '  { between = "20:00-07:00", miss_rate = 0.2 },\n'
        '  { between = "12:00-13:00", false_rate = 0.1, false_length = "5s" },\n]\n'
    )
    night, noon = loaded.perception.user.by_time
    assert (night.start_ms, night.end_ms, night.miss_rate) == (20 * HOUR, 31 * HOUR, 0.2)
    assert (night.miss_ms, night.false_rate) == (3 * SECOND, 0.0)  # the sensor's own values
    assert (noon.miss_rate, noon.false_rate, noon.false_ms) == (0.03, 0.1, 5 * SECOND)


@pytest.mark.parametrize(
    ("text", "key", "says"),
    [
        ("by_time = [{ miss_rate = 0.2 }]", "perception.user.by_time[0]", "missing between"),
        ('by_time = [{ between = "20:00-07:00" }]', "perception.user.by_time[0]", "at least one"),
        (
            'by_time = [{ between = "20:00-07:00", miss_rate = 0.2 }, '
            '{ between = "06:00-08:00", miss_rate = 0.1 }]',
            "perception.user.by_time[1].between",
            "overlaps by_time[0]",
        ),
        (
            'by_time = [{ between = "20:00-07:00", miss_rate = 2 }]',
            "perception.user.by_time[0].miss_rate",
            "[0, 1)",
        ),
        (
            'by_time = [{ between = "20:00-07:00", colour = 1 }]',
            "perception.user.by_time[0].colour",
            "unknown",
        ),
        ("by_time = []", "perception.user.by_time", "non-empty"),
    ],
)
def test_bad_perception_windows_are_located(text: str, key: str, says: str) -> None:
    found = issues("[perception.user]\n" + text + "\n")
    assert key in found and says in found[key], found
