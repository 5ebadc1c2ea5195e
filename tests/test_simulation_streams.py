"""Independent random streams in whole runs: the household and perception noise do not depend on
the robot, twins (D-13) meet the same people, each source has its own stream, and calendars
(D-26) and a person's own perception (D-28) hold end to end."""

from __future__ import annotations

import collections

import attrs
import pytest
from conftest import household_scenario
from simulation_helpers import _collect

from minisim import events as ev
from minisim.model.config import DAY, HOUR, Learning
from minisim.sim import simulation


def _presence(records):
    return [(r.t_ms, r.person, r.present) for r in records if isinstance(r, ev.Presence)]


def _user_noise(records):
    return [
        (r.t_ms, r.perceived, r.truth)
        for r in records
        if isinstance(r, ev.Perception) and r.sensor == "user"
    ]


@pytest.mark.slow
def test_changing_the_learner_leaves_the_household_unchanged():
    scenario = household_scenario(duration_ms=DAY)
    acting_q = attrs.evolve(scenario, learning=attrs.evolve(scenario.learning, acting="q_learning"))
    _, ra = _collect(scenario, 5)
    rb_result, rb = _collect(acting_q, 5)
    assert _presence(ra) and _presence(ra) == _presence(rb)
    # The user sensor's truth and noise do not depend on the robot either.
    assert _user_noise(ra) == _user_noise(rb)
    # ... while the robot's life did change.
    assert ra != rb


@pytest.mark.slow
def test_changing_false_detections_leaves_people_and_misses_unchanged():
    scenario = household_scenario(duration_ms=DAY)
    noisier = attrs.evolve(
        scenario,
        perception=attrs.evolve(
            scenario.perception,
            user=attrs.evolve(scenario.perception.user, false_rate=0.2),
        ),
    )
    _, ra = _collect(scenario, 5)
    _, rb = _collect(noisier, 5)
    assert _presence(ra) == _presence(rb)

    def misses(rs):
        return [
            r.t_ms
            for r in rs
            if isinstance(r, ev.Perception) and r.sensor == "user" and r.error == "miss"
        ]

    assert misses(ra) == misses(rb)


@pytest.mark.slow
def test_twins_meet_the_same_people_and_perception_noise():
    scenario = household_scenario(duration_ms=DAY)
    result, records = _collect(scenario, 9, mode="twins")
    assert set(result.robots) == {"q_learning", "q_lambda", "dyna_q_plus"}
    by_robot = {
        name: [r for r in records if getattr(r, "robot", None) == name] for name in result.robots
    }
    presences = [_presence(rs) for rs in by_robot.values()]
    assert presences[0] and all(p == presences[0] for p in presences)
    noise = [_user_noise(rs) for rs in by_robot.values()]
    assert all(n == noise[0] for n in noise)
    actions = [result.robots[n].trajectory.action for n in result.robots]
    assert actions[0] != actions[1] != actions[2]
    for robot in result.robots.values():
        (lid,) = robot.learners
        assert robot.learners[lid].real_updates == len(robot.trajectory)


def test_a_random_agent_acts_uniformly_in_the_same_household():
    from minisim.model.config import Learner

    base = household_scenario(duration_ms=DAY)
    learners = (("q_learning", Learner(kind="q_learning")), ("coin", Learner(kind="random")))
    twins = attrs.evolve(base, learning=Learning(mode="twins", learners=learners))
    a, ra = _collect(twins, 5)
    b, _ = _collect(twins, 5)
    coin = a.robots["coin"]
    actions = collections.Counter(coin.trajectory.action)
    n = coin.tally.actions
    assert n > 400 and set(actions) == set(range(8))
    # every behaviour near n/8 (a 5-sigma band of a binomial)
    sd = (n * (1 / 8) * (7 / 8)) ** 0.5
    assert all(abs(c - n / 8) < 5 * sd for c in actions.values())
    assert coin.trajectory.action == b.robots["coin"].trajectory.action
    assert coin.learners["coin"].policy == [0] * 16 and coin.learners["coin"].kind == "random"
    # the twins meet the same people as a run with two real learners
    two = attrs.evolve(
        base,
        learning=Learning(
            mode="twins", learners=(learners[0], ("q_lambda", Learner(kind="q_lambda")))
        ),
    )
    _, rb = _collect(two, 5)
    assert _presence(ra) == _presence(rb)


def test_each_source_has_its_own_stream_and_no_two_sources_share_one():
    """rng.Streams hands every component its stream by what it is for: distinct sources give
    distinct numbers, the same source the same numbers, whatever else was asked for first."""
    from minisim.rng import Streams

    a, b = Streams(7), Streams(7)
    draws = {
        "durations": a.durations().uniform(),
        "ana": a.person("ana").uniform(),
        "ben": a.person("ben").uniform(),
        "user miss": a.perception("user", "miss").uniform(),
        "user false": a.perception("user", "false").uniform(),
        "music miss": a.perception("music", "miss").uniform(),
        "q_learning": float(a.learner("q_learning").random()),
    }
    assert len(set(draws.values())) == len(draws)
    assert b.person("ben").uniform() == draws["ben"]  # asked first this time
    assert float(b.learner("q_learning").random()) == draws["q_learning"]
    assert Streams(8).person("ben").uniform() != draws["ben"]


def test_a_weekend_visitor_comes_on_the_weekend_of_the_scenarios_calendar():
    """D-26 end to end: the run's start date decides the weekdays (2020-09-14 is a Monday)."""
    import datetime as dt

    from minisim.scenario import parse_scenario

    scenario = parse_scenario(
        'start = "2020-09-14T08:00"\nduration = "7d"\n'
        '[[person]]\nname = "Eva"\nvisits = [{ at = "10:00-12:00", days = "weekends" }]\n',
        "weekend.toml",
    )
    records = []
    simulation.run(scenario, 1, subscribers=[records.append], mode="shared")
    start = dt.datetime(2020, 9, 14, 8)
    arrivals = [
        start + dt.timedelta(milliseconds=r.t_ms)
        for r in records
        if isinstance(r, ev.Presence) and r.present
    ]
    assert [(a.strftime("%a"), a.hour) for a in arrivals] == [("Sat", 10), ("Sun", 10)]


def test_a_person_the_detector_sees_less_well_is_perceived_for_the_rest_of_their_time():
    """D-28: with a perfect sensor, a person with miss_rate 0.2 of their own is perceived for
    80 % of their presence (per-day fractions over 20 days, within 3 standard errors), and the
    other person's presence does not move."""
    import numpy as np

    from minisim.scenario import parse_scenario

    def house(perception: str):
        return parse_scenario(
            'start = "2020-09-14T00:00"\nduration = "20d"\n'
            '[[person]]\nname = "Ana"\nvisits = ["08:00-20:00"]\n' + perception + "\n"
            '[[person]]\nname = "Ben"\nvisits = ["21:00-23:00"]\njitter = "10m"\n',
            "h.toml",
        )

    records = []
    simulation.run(
        house('perception = { miss_rate = 0.2, miss_length = "5s" }'),
        2,
        subscribers=[records.append],
    )
    plain = []
    simulation.run(house(""), 2, subscribers=[plain.append])
    assert [r for r in records if isinstance(r, ev.Presence) and r.person == "Ben"] == [
        r for r in plain if isinstance(r, ev.Presence) and r.person == "Ben"
    ]
    changes = [
        (r.t_ms, r.perceived)
        for r in records
        if isinstance(r, ev.Perception) and r.sensor == "user"
    ]
    fractions = []
    for day in range(20):
        lo, hi = day * DAY + 8 * HOUR, day * DAY + 20 * HOUR
        seen, state, t = 0, False, lo
        for when, perceived in changes:
            if when >= hi:
                break
            if when > lo:
                seen += (when - max(t, lo)) * state
                t = when
            state = perceived
        seen += (hi - max(t, lo)) * state
        fractions.append(seen / (hi - lo))
    mean = float(np.mean(fractions))
    se = float(np.std(fractions, ddof=1) / np.sqrt(len(fractions)))
    assert abs(mean - 0.8) < 3 * se + 1e-3, (mean, se)
