"""The Gymnasium environment (issue 6): the same world as ``minisim run``, Gymnasium's API and
seeding, truncation, info, the optional trace and the example. Real SimPy throughout."""

from __future__ import annotations

import subprocess
import sys
import time
import warnings
from pathlib import Path

import attrs
import gymnasium
import msgspec
import numpy as np
import pytest
from conftest import LOCKDOWN, fixed_durations, household_scenario
from gymnasium.utils.env_checker import check_env
from trace_helpers import HOUSEHOLD_TOPICS, read_all

import minisim.faces.gym
from minisim import events as ev
from minisim.faces.gym import ENV_ID, UNFINISHED, HouseholdEnv
from minisim.model.config import DAY, HOUR, Learner, Learning
from minisim.model.spaces import BEHAVIOURS, N_STATES, decode_state
from minisim.scenario import ScenarioError, load_scenario
from minisim.sim import simulation

ROOT = Path(__file__).resolve().parent.parent
ONLY_Q = {"learning.learners": ["q_learning"], "learning.acting": "q_learning"}
COLUMNS = ("t_ms", "state", "action", "outcome", "reward", "duration_ms", "next_state")
SAMPLES = ("sample_t_ms", "sample_wellbeing")


def make(**kwargs) -> gymnasium.Env:
    kwargs.setdefault("scenario", LOCKDOWN)
    return gymnasium.make(ENV_ID, **kwargs)


def drive_q_learning(env: gymnasium.Env, scenario, seed: int, lid: str = "q_learning"):
    """The built-in learner in the agent's seat: its own select/update around step()."""
    cfg = dict(scenario.learning.learners)[lid]
    learner = simulation.make_learner(cfg, simulation.learner_rng(seed, lid))
    s, _ = env.reset(seed=seed)
    while True:
        a = learner.select(s)
        s2, r, terminated, truncated, _ = env.step(a)
        assert not terminated
        if truncated:  # the run's end cut the behaviour short: no transition (UNFINISHED)
            return learner
        learner.update(s, a, r, s2)
        s = s2


def columns(trajectory, names=COLUMNS + SAMPLES):
    return {name: getattr(trajectory, name) for name in names}


# ------------------------------------------------------------------ the proof: the same world


@pytest.mark.parametrize("seed", [0, 7])
def test_q_learning_through_the_env_learns_the_q_table_of_minisim_run(seed):
    scenario = load_scenario(LOCKDOWN, {**ONLY_Q, "duration": "1d"})
    run = simulation.run(scenario, seed, keep_steps=True).robots["robot"]
    env = make(overrides=ONLY_Q, duration="1d")
    learner = drive_q_learning(env, scenario, seed)
    expected = run.learners["q_learning"]
    assert np.array_equal(learner.q, expected.q)
    assert learner.real_updates == expected.real_updates == len(run.trajectory) > 3000
    # ... because it lived the very same steps, to the millisecond and the last bit of reward.
    assert columns(env.unwrapped.trajectory) == columns(run.trajectory)


def _world_records(records):
    """Everything but what only the built-in learners emit (their updates, their Q tables, and
    the run header naming them), in order; the drives as the path they give, each instant's
    values and the rates from there (the built-in learners' life leaves a behaviour's idle
    rates to the next begin() at its end's instant, Robot.conclude: one record instead of two
    there)."""
    skip = (ev.QTable, ev.RunStarted, ev.Drives)
    path = {(r.robot, r.t_ms): (r.values_fp, r.rates_fp) for r in records if type(r) is ev.Drives}
    kept = [
        msgspec.structs.replace(r, updates=()) if type(r) is ev.BehaviourEnded else r
        for r in records
        if not isinstance(r, skip)
    ]
    return kept, path


def _coincidences():
    """A household where events coincide with decision points: every behaviour lasts 120 s, so
    the music switches itself off (D-7) exactly when the behaviour after turn_on_music ends."""
    scenario = fixed_durations(household_scenario(duration_ms=12 * HOUR), 120_000)
    q_only = Learning(learners=(("q_learning", Learner("q_learning")),), acting="q_learning")
    return attrs.evolve(scenario, learning=q_only)


@pytest.mark.parametrize("which", ["lockdown", "coincidences"])
def test_the_env_emits_the_records_of_the_simulation(which):
    # The order of same-instant events matters (a decision is taken before anything else at its
    # instant happens, as in the built-in learners' life): every record of the household, the
    # drives and the behaviours comes out identical and in the same order.
    if which == "lockdown":
        scenario = load_scenario(LOCKDOWN, {**ONLY_Q, "duration": "12h"})
    else:
        scenario = _coincidences()
    sim_records, env_records = [], []
    run = simulation.run(scenario, 3, subscribers=[sim_records.append])
    env = make(scenario=scenario, subscribers=[env_records.append])
    learner = drive_q_learning(env, scenario, 3)
    assert np.array_equal(learner.q, run.robots["robot"].learners["q_learning"].q)
    assert _world_records(env_records) == _world_records(sim_records)
    kinds = {type(r) for r in env_records}
    assert {ev.Presence, ev.Music, ev.Perception, ev.BehaviourEnded, ev.Drives} <= kinds
    if which == "coincidences":
        offs = {r.t_ms for r in env_records if isinstance(r, ev.Music) and not r.on}
        assert sum(isinstance(r, ev.BehaviourEnded) and r.t_ms in offs for r in env_records) > 10


# ------------------------------------------------------------------ Gymnasium's API


@pytest.mark.parametrize("observation", ["state", "full"])
def test_check_env_passes_without_warnings(observation):
    env = make(duration="2h", observation=observation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_registration_and_spaces():
    assert ENV_ID in gymnasium.registry
    env = make(duration="1h")
    assert env.action_space == gymnasium.spaces.Discrete(8)
    assert env.observation_space == gymnasium.spaces.Discrete(N_STATES)
    full = make(duration="1h", observation="full").observation_space
    assert set(full) == {"state", "drives", "stimuli", "perceived", "time_of_day"}
    assert full["drives"].shape == (4,) and full["stimuli"].shape == (2,)
    with pytest.raises(ValueError, match="observation"):
        make(observation="pixels")


def test_sync_vector_env_runs_episodes_and_autoresets():
    envs = gymnasium.vector.SyncVectorEnv(
        [lambda: make(duration="30m", observation="full") for _ in range(2)]
    )
    obs, info = envs.reset(seed=[1, 2])
    assert obs["drives"].shape == (2, 4) and list(info["seed"]) == [1, 2]
    envs.action_space.seed(0)
    truncations = np.zeros(2, dtype=int)
    for _ in range(400):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert not terminated.any()
        truncations += truncated
    assert (truncations >= 2).all()  # each sub-environment ran out of time and started again
    envs.close()


def _play(env, seed, actions):
    out = [env.reset(seed=seed)]
    for a in actions:
        step = env.step(a)
        out.append(step)
        if step[3]:
            break
    return tuple(out)


def test_same_seed_same_actions_same_trajectory_and_another_seed_differs():
    actions = np.random.default_rng(42).integers(0, 8, size=600).tolist()
    env = make(duration="3h", observation="full")
    a, b = _play(env, 5, actions), _play(env, 5, actions)
    other = _play(env, 6, actions)
    assert gymnasium.utils.env_checker.data_equivalence(a, b)
    assert not gymnasium.utils.env_checker.data_equivalence(a, other)


def test_reset_without_a_seed_draws_it_from_np_random():
    env = make(duration="1h")
    drawn = []
    for _ in range(2):
        env.reset(seed=11)
        drawn.append(env.reset()[1]["seed"])
    assert drawn[0] == drawn[1] != 11
    # The drawn seed is minisim's own: reset(seed=drawn) gives the same household.
    actions = [1, 4, 6, 0, 5, 3, 2, 7] * 4
    env.reset(seed=11)
    env.reset()
    unseeded = tuple(env.step(a) for a in actions)
    assert gymnasium.utils.env_checker.data_equivalence(unseeded, _play(env, drawn[0], actions)[1:])


def test_truncated_exactly_at_the_duration():
    env = make(duration="2h")
    env.reset(seed=0)
    steps = []
    while not steps or not steps[-1][3]:
        steps.append(env.step(env.action_space.sample()))
    *lived, (obs, reward, terminated, truncated, info) = steps
    assert info["t_ms"] == 2 * HOUR and info["outcome"] == UNFINISHED and reward == 0.0
    assert not terminated and obs in env.observation_space
    assert all(s[4]["t_ms"] < 2 * HOUR and not s[3] for s in lived)
    assert len(env.unwrapped.trajectory) == len(lived)  # the cut step is no transition
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_info_follows_the_script_and_the_observation_tells_the_perceived_truth(tmp_path):
    # One scripted person, no jitter, no perception noise: what the robot perceives is the truth.
    path = tmp_path / "script.toml"
    path.write_text(
        'start = "2020-09-14T08:00"\nduration = "5h"\n'
        '[[person]]\nname = "ana"\nvisits = ["09:00-10:00", "11:30-12:15"]\n'
    )
    env = make(scenario=path, observation="full")
    obs, info = env.reset(seed=3)
    env.action_space.seed(3)
    seen = set()
    while True:
        tod_ms = (8 * HOUR + info["t_ms"]) % DAY
        scripted = 9 * HOUR <= tod_ms < 10 * HOUR or 11.5 * HOUR <= tod_ms < 12.25 * HOUR
        assert info["present"] == int(scripted)
        assert obs["perceived"][0] == int(scripted) == int(decode_state(obs["state"])[1])
        assert obs["perceived"][1] == int(info["music_on"])
        assert obs["time_of_day"][0] == tod_ms / 1000
        robot = env.unwrapped.robot
        assert obs["drives"].tolist() == robot.values()[:4]
        assert info["wellbeing"] == pytest.approx(100 - np.mean(robot.deficits()))
        seen.add(info["present"])
        action = env.action_space.sample()
        obs, reward, _, truncated, info = env.step(action)
        assert info["behaviour"] == BEHAVIOURS[action]
        if truncated:
            break
        assert info["outcome"] in ("success", "failed", "lost")
        assert info["duration_ms"] == env.unwrapped.trajectory.duration_ms[-1]
        assert reward == env.unwrapped.trajectory.reward[-1]
        if info["outcome"] != "success":
            assert reward == -1.0
    assert seen == {0, 1}


def test_scenario_overrides_as_keywords():
    env = make(
        duration="1h", perception__user__miss_rate=0.2, overrides={"model.effects": "replace"}
    )
    scenario = env.unwrapped.scenario
    assert scenario.perception.user.miss_rate == 0.2 and scenario.model.effects == "replace"
    assert scenario.duration_ms == HOUR
    with pytest.raises(ValueError, match="twice"):
        make(duration="1h", overrides={"duration": "2h"})
    with pytest.raises(ScenarioError, match="miss_rat"):
        make(perception__user__miss_rat=0.2)
    # A loaded Scenario works too, with overrides re-read from its file's text.
    loaded = load_scenario(LOCKDOWN)
    assert make(scenario=loaded, duration="2h").unwrapped.scenario.duration_ms == 2 * HOUR
    assert HouseholdEnv(household_scenario(duration_ms=HOUR)).scenario.name == "test-house"


def test_bad_actions_and_steps_before_reset_are_errors():
    env = HouseholdEnv(LOCKDOWN, duration="1h")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (8, -1, 2.5):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    env.step(np.int64(3))


# ------------------------------------------------------------------ the trace


def test_trace_is_the_trace_of_minisim_run(tmp_path):
    scenario = load_scenario(LOCKDOWN, {**ONLY_Q, "duration": "3h"})
    env = make(overrides=ONLY_Q, duration="3h", trace=tmp_path / "ep{episode}-seed{seed}.mcap")
    drive_q_learning(env, scenario, 2)  # truncated: the trace is finished there
    path = tmp_path / "ep0-seed2.mcap"
    assert path.exists() and not path.with_name(path.name + ".part").exists()
    messages, _, _ = read_all(path)
    assert {t for t, *_ in messages} >= HOUSEHOLD_TOPICS
    ends = [m["ended"] for t, _, m, _ in messages if t == "/behaviour" and m["ended"]["outcome"]]
    assert [m["behaviour"] for m in ends] == env.unwrapped.trajectory.action

    # minisim run's trace of the same run: the same messages on every topic of the world.
    from minisim.trace.writer import TraceWriter

    reference = tmp_path / "run.mcap"
    with TraceWriter(reference, scenario, seed=2, mode="shared") as writer:
        simulation.run(scenario, 2, subscribers=[writer])

    def header(text):
        return "started:" in text

    def world(messages):
        # Not the learners' topics, nor the header line naming the learners (in /log, and in
        # the history of /log/recent).
        out = []
        for topic, t, m, _ in messages:
            if topic.startswith("/learner") or header(m.get("message", "")):
                continue
            if topic == "/log/recent":
                m = {"lines": [line for line in m["lines"] if not header(line["message"])]}
            out.append((topic, t, m))
        return out

    assert world(messages) == world(read_all(reference)[0])
    assert len(world(messages)) == len(messages) - 1

    # An episode left unfinished is finished by close() (or the next reset) and says so.
    env.reset(seed=4)
    env.step(0)
    env.close()
    logs = [m["message"] for t, _, m, _ in read_all(tmp_path / "ep1-seed4.mcap")[0] if t == "/log"]
    assert logs[-1] == "run interrupted"


# ------------------------------------------------------------------ the example


@pytest.mark.slow
def test_example_hand_rule_vs_learners_runs():
    script = ROOT / "examples" / "hand_rule_vs_learners.py"
    out = subprocess.run(
        [sys.executable, str(script), "--duration", "6h", "--seeds", "2"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr
    for name in ("hand rule", "q_learning", "q_lambda", "dyna_q_plus", "16/16"):
        assert name in out.stdout


def test_the_module_registers_on_import():
    assert minisim.faces.gym.ENV_ID == "minisim/Household-v0" in gymnasium.registry


def _size_beyond(path: Path, size: int, timeout_s: float = 30.0) -> int:
    """The file's size once it has grown past ``size`` (0 if it did not in time)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        now = path.stat().st_size if path.exists() else 0
        if now > size:
            return now
        time.sleep(0.05)
    return 0


def test_an_episode_s_trace_is_written_while_it_runs(tmp_path):
    # The trace writer takes its records at the end of each step (the bus's slice hook), so
    # its process flushes every flush period of the episode, as in a minisim run.
    overrides = {**ONLY_Q, "trace.flush_every": "10m"}
    env = make(overrides=overrides, duration="1d", trace=tmp_path / "ep.mcap")
    part = tmp_path / "ep.mcap.part"
    env.reset(seed=3)
    header = _size_beyond(part, 0)  # the file's header, metadata and scenario
    assert header > 0
    t_ms = 0
    while t_ms < HOUR:
        _, _, _, truncated, info = env.step(0)
        assert not truncated
        t_ms = info["t_ms"]
    assert _size_beyond(part, header) > header + 10_000  # the first hour's chunks
    env.close()
    times = [t for _, t, *_ in read_all(tmp_path / "ep.mcap")[0]]
    assert max(times) - min(times) >= HOUR * 1_000_000  # ns: the whole hour, finished
