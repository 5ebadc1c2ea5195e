"""The drive model's equations against hand calculations (docs/model.md §1-3, §6, §9)."""

import numpy as np
import pytest
import simpy
from hypothesis import given
from hypothesis import strategies as st

from minisim import events as ev
from minisim import rng as seeding
from minisim.model import drives as eq
from minisim.model.config import Model
from minisim.sim.robot import Robot


def test_deficits_are_distances_to_the_ideal():
    # Table 1: tiredness 30 (ideal 0), boredom 0, social 70 (ideal 100), knowledge 100.
    assert eq.deficits([30, 0, 70, 100], [0, 0, 100, 100]) == [30, 0, 30, 0]


def test_motivation_eq7_with_scaled_stimuli():
    # Boredom deficit 40 boosted by user 50 and music 100 (D-2 scale 100):
    # m = 40 + 40 * (1/2) * (50 + 100) / 100 = 40 + 30 = 70.
    # Social deficit 10 boosted by the user alone: 10 + 10 * 50/100 = 15. No boost: m = d.
    m = eq.motivations([5, 40, 10, 20], [50, 100], [(), (0, 1), (0,), ()], 100)
    assert m == pytest.approx([5, 70, 15, 20])


def test_motivation_literal_reading_multiplies_by_up_to_101():
    # D-2 literal reading: stimulus_scale = 1.
    m = eq.motivations([0, 2, 0, 0], [100, 100], [(), (0, 1), (), ()], 1)
    assert m[1] == pytest.approx(2 + 2 * 100)


def test_dominant_needs_to_pass_the_threshold():
    assert eq.dominant([10, 25, 21, 3], 20, None) == 1
    assert eq.dominant([10, 20, 19, 3], 20, None) is None  # "above 20": 20 itself is not
    # D-3: below the threshold the last dominant motivation stays.
    assert eq.dominant([10, 20, 19, 3], 20, 2) == 2


def test_dominant_ties_break_rest_play_socialise_learn():
    assert eq.dominant([0, 30, 0, 30], 20, None) == 1
    assert eq.dominant([30, 30, 30, 30], 20, 3) == 0


def test_dominant_hysteresis_reading_keeps_the_current_one_unless_beaten_by_more():
    # D-3 alternative: the current dominant (learn) gets +20.
    assert eq.dominant([0, 35, 0, 20], 20, 3, "hysteresis") == 3
    assert eq.dominant([0, 41, 0, 20], 20, 3, "hysteresis") == 1


@given(st.lists(st.floats(0, 200), min_size=4, max_size=4), st.floats(0, 50))
def test_hysteresis_without_a_current_dominant_is_the_threshold_rule(motivation, threshold):
    # D-3, "hysteresis": at the start there is no current dominant to give the bonus to, so the
    # robot idles like under "threshold" until a motivation passes the threshold.
    assert eq.dominant(motivation, threshold, None, "hysteresis") == eq.dominant(
        motivation, threshold, None, "threshold"
    )


def test_hysteresis_idles_at_the_start_and_never_after():
    assert eq.dominant([0, 0, 0, 0], 20, None, "hysteresis") is None
    assert eq.dominant([0, 21, 0, 21], 20, None, "hysteresis") == 1
    # Once there is a current dominant the rule always names one, below the threshold too.
    assert eq.dominant([0, 1, 0, 0], 20, 3, "hysteresis") == 3


@pytest.mark.parametrize("rule", ["threshold", "hysteresis"])
def test_the_robot_idles_until_a_motivation_passes_the_threshold(rule):
    # Boredom and the knowledge deficit grow 0.3 per tick from 0 (Table 1, no stimuli): both
    # first pass 20 at tick 67 (20.1), t = 13.4 s; play wins the tie (D-3). Under either rule.
    env = simpy.Environment()
    robot = Robot(env, Model(dominance=rule), seeding.stream(np.random.SeedSequence(0)), ev.Bus())
    seen = []

    def life():
        seen.append((yield from robot.wait_for_dominance()))
        seen.append(env.now)

    env.process(life())
    env.run(until=60_000)
    assert seen == [1, 13_400]


def test_wellbeing_eq10():
    assert eq.wellbeing([0, 0, 0, 0]) == 100
    assert eq.wellbeing([30, 10, 0, 20]) == pytest.approx(85)


def test_reward_eq9_hand_calculation():
    # Dominant: play (index 1). Deficits fall from (10, 40, 20, 5) to (12, 30, 18, 5) in 10 s:
    # Δd = (-2, 10, 2, 0), Δd_mot = 10, Σ Δd = 10; r = (0.5*10 + 0.5*10) / 10 = 1.
    r = eq.reward([10, 40, 20, 5], [12, 30, 18, 5], 1, 10.0, True)
    assert r == pytest.approx(1.0)
    # D-8 "rest": the sum leaves out the dominant deficit: (0.5*10 + 0.5*0) / 10 = 0.5.
    assert eq.reward([10, 40, 20, 5], [12, 30, 18, 5], 1, 10.0, True, "rest") == pytest.approx(0.5)


def test_reward_of_a_failure_is_minus_one():
    assert eq.reward([10, 40, 20, 5], [0, 0, 0, 0], 1, 10.0, False) == -1.0


def test_net_rates_add_and_replace():
    drift = [0.1, 0.3, -0.2, -0.3]
    wait = [-0.25, 0.0, 0.0, 0.0]
    # D-4 add: drift + effect. replace: a non-zero effect replaces the drift; zeros keep it.
    assert eq.net_rates(drift, wait, "add") == pytest.approx([-0.15, 0.3, -0.2, -0.3])
    assert eq.net_rates(drift, wait, "replace") == pytest.approx([-0.25, 0.3, -0.2, -0.3])
    assert eq.net_rates(drift, None, "add") == drift


@given(
    x0=st.integers(0, 100_000_000),
    rate=st.integers(-3_000_000, 3_000_000),
    ticks=st.integers(0, 5_000),
)
def test_closed_form_equals_tick_by_tick_clipping(x0, rate, ticks):
    # D-1: clip(x0 + k*rate) is exactly the tick-by-tick clipped sum.
    lo, hi = 0, 100_000_000
    x = x0
    for _ in range(ticks):
        x = min(hi, max(lo, x + rate))
    assert eq.advance(x0, rate, ticks, lo, hi) == x


@given(x0=st.integers(0, 1000), rate=st.integers(-50, 50).filter(bool))
def test_ticks_to_bound_is_the_first_tick_on_the_bound(x0, rate):
    k = eq.ticks_to_bound(x0, rate, 0, 1000)
    bound = 1000 if rate > 0 else 0
    if x0 == bound:
        assert k is None
    else:
        assert eq.advance(x0, rate, k, 0, 1000) == bound
        assert eq.advance(x0, rate, k - 1, 0, 1000) != bound


def test_fixed_point_makes_the_paper_rates_exact():
    # 0.1, 0.25, 0.3 are not exact binary floats; in fixed point they are integers.
    assert [eq.to_fixed(x) for x in (0.1, -0.25, 0.3, 2)] == [100_000, -250_000, 300_000, 2_000_000]
