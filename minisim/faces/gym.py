"""A Gymnasium environment: any agent in Mini's place, in the household ``minisim run`` simulates.

``import minisim.faces.gym`` registers ``minisim/Household-v0``::

    import gymnasium
    import minisim.faces.gym  # noqa: F401
    # (or gymnasium.make("minisim.faces.gym:minisim/Household-v0", ...))

    env = gymnasium.make(
        "minisim/Household-v0",
        scenario="scenarios/lockdown-house.toml",
        duration="1d",                                  # any top-level scenario key
        perception__user__miss_rate=0.1,                # "__" stands for "." in a dotted key
        overrides={"person[0].jitter": "5m"},           # or dotted keys as they are
    )

One step is one behaviour (docs/model.md §5): :meth:`HouseholdEnv.step` runs it in the SimPy
household until it succeeds, fails at its start or loses what it needs (D-6), and returns Eq. 9's
reward and the next perceived state (§IV-B). The household is built by the same code as
``minisim run`` (a :class:`minisim.runner.Run` with ``external=True``): same people, same
perception noise, same behaviour durations for the same seed, and the robot's life is the one
the built-in learners live in (:class:`minisim.sim.agent.RobotLife`), paused at each decision point.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from minisim import events as ev
from minisim.model.config import DAY, Scenario
from minisim.model.spaces import BEHAVIOURS, N_ACTIONS, N_STATES
from minisim.runner import Run, RunSpec
from minisim.scenario import load_scenario, parse_scenario
from minisim.sim.agent import ExternalAgent
from minisim.sim.results import Trajectory
from minisim.sim.robot import Robot
from minisim.sim.simulation import Simulation, start_time_of_day_ms

__all__ = ["ENV_ID", "UNFINISHED", "HouseholdEnv", "observation_space"]

ENV_ID = "minisim/Household-v0"

#: ``info["outcome"]`` of the step the scenario's end cuts short (``truncated=True``): the
#: behaviour had not ended, so there is no Eq. 9 reward (0.0) and no transition to learn from;
#: ``minisim run``'s learners never see that step either.
UNFINISHED = "unfinished"


def observation_space(scenario: Scenario, observation: str = "state") -> spaces.Space:
    """The observation space: ``Discrete(16)``, or with ``"full"`` a ``Dict`` of the perceived
    state, the four drives, both stimulus intensities, the perceived flags and the time of day."""
    if observation == "state":
        return spaces.Discrete(N_STATES)
    if observation != "full":
        raise ValueError(f'observation must be "state" or "full", got {observation!r}')
    model = scenario.model
    return spaces.Dict(
        {
            "state": spaces.Discrete(N_STATES),
            "drives": spaces.Box(
                np.array([d.low for d in model.drives]),
                np.array([d.high for d in model.drives]),
                dtype=np.float64,
            ),
            "stimuli": spaces.Box(
                np.array([s.low for s in model.stimuli]),
                np.array([s.high for s in model.stimuli]),
                dtype=np.float64,
            ),
            "perceived": spaces.MultiBinary(2),
            "time_of_day": spaces.Box(0.0, DAY / 1000, shape=(1,), dtype=np.float64),
        }
    )


def _load(
    scenario: str | Path | Scenario, overrides: Mapping[str, object] | None, keys: Mapping
) -> Scenario:
    """The scenario with its overrides: dotted keys from ``overrides``, and keyword arguments
    whose ``__`` stands for ``.`` (``perception__user__miss_rate`` = ``perception.user.miss_rate``).
    """
    merged = dict(overrides or {})
    for key, value in keys.items():
        dotted = key.replace("__", ".")
        if dotted in merged:
            raise ValueError(f"scenario key {dotted} given twice")
        merged[dotted] = value
    if not isinstance(scenario, Scenario):
        return load_scenario(scenario, merged)
    if not merged:
        return scenario
    if not scenario.source_text:
        raise ValueError("overrides need a scenario read from a file (use attrs.evolve instead)")
    return parse_scenario(scenario.source_text, scenario.source_path, merged)


class HouseholdEnv(gymnasium.Env):
    """Mini's household as a Gymnasium environment (see the module docstring).

    ``scenario``: a scenario file (or a loaded :class:`~minisim.model.config.Scenario`);
    ``overrides``
    and any other keyword argument: scenario keys, as ``minisim run``'s overrides.
    ``observation``: ``"state"`` (the built-in learners' 16 states) or ``"full"``.
    ``trace``: write each episode's MCAP trace there, as ``minisim run`` does (``{seed}`` and
    ``{episode}`` in the path are filled in). ``subscribers``: callables that receive every
    event record (:mod:`minisim.events`), as ``simulation.run``'s.

    The task never terminates; an episode is the scenario's duration (``truncated=True`` on the
    step that reaches it, see :data:`UNFINISHED`). ``reset(seed=N)`` simulates the household of
    ``minisim run --seed N``; ``reset()`` draws that seed from :attr:`np_random`.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: str | Path | Scenario,
        *,
        overrides: Mapping[str, object] | None = None,
        observation: str = "state",
        trace: str | Path | None = None,
        subscribers: Iterable[Callable[[ev.Record], None]] = (),
        render_mode: str | None = None,
        **keys: object,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"no render modes (the trace is the picture), got {render_mode!r}")
        self.scenario = _load(scenario, overrides, keys)
        self.observation_space = observation_space(self.scenario, observation)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self._full = observation == "full"
        self._trace = trace
        self._subscribers = list(subscribers)
        self._tod0 = start_time_of_day_ms(self.scenario)
        self.simulation: Simulation | None = None
        self.run_seed: int | None = None
        self.episode = -1
        self._run: Run | None = None
        self._external: ExternalAgent | None = None
        self._robot: Robot | None = None
        self._trajectory: Trajectory | None = None

    # ------------------------------------------------------------------ reading
    @property
    def trajectory(self) -> Trajectory:
        """The current episode's steps and wellbeing samples (as in a ``RunResult``)."""
        if self._trajectory is None:
            raise RuntimeError("call reset() first")
        return self._trajectory

    @property
    def robot(self) -> Robot:
        """The simulated robot of the current episode (drives, sensors, music player)."""
        if self._robot is None:
            raise RuntimeError("call reset() first")
        return self._robot

    def _observe(self, state: int) -> int | dict[str, Any]:
        if not self._full:
            return state
        robot = self._robot
        values = robot.values()
        now = robot.env.now
        return {
            "state": state,
            "drives": np.array(values[:4]),
            "stimuli": np.array(values[4:]),
            "perceived": np.array([robot.user.perceived, robot.music_sensor.perceived], np.int8),
            "time_of_day": np.array([(self._tod0 + now) % DAY / 1000]),
        }

    def _info(self) -> dict[str, Any]:
        robot = self._robot
        return {
            "t_ms": robot.env.now,
            "wellbeing": robot.wellbeing(),
            "present": robot.present,
            "music_on": robot.music.on,
        }

    # ------------------------------------------------------------------ the API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int | dict[str, Any], dict[str, Any]]:
        """A new household from t = 0 to the robot's first decision point (D-3: once a
        motivation has first passed the threshold)."""
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        self._end_episode(interrupted=True)
        run_seed = seed if seed is not None else int(self.np_random.integers(2**63 - 1))
        self.episode += 1
        self.run_seed = run_seed
        path = None
        if self._trace is not None:
            path = Path(str(self._trace).format(seed=run_seed, episode=self.episode))
        spec = RunSpec(
            self.scenario, run_seed, trace=path, summarize=False, force=True, keep_steps=True
        )
        self._run = Run(spec, subscribers=self._subscribers, external=True)
        sim = self._run.simulation
        world = sim.worlds["robot"]
        self.simulation, self._external = sim, world.external
        self._robot, self._trajectory = world.robot, world.trajectory
        if not self._external.start():
            self._end_episode(interrupted=False)
            raise ValueError(
                "the scenario ends before the robot's first decision (D-3): lengthen its duration"
            )
        info = self._info()
        info["seed"] = run_seed
        return self._observe(self._external.state), info

    def step(self, action: int) -> tuple[int | dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Run behaviour ``action`` to its end: (next state, Eq. 9 reward, False, truncated, info).

        ``info``: ``behaviour`` (its name), ``outcome`` (``success``, ``failed``, ``lost`` or
        :data:`UNFINISHED`), ``duration_ms``, and at the step's end ``t_ms`` (simulated time
        since the start), ``wellbeing`` (Eq. 10), ``present`` (how many people are truly with
        the robot) and ``music_on`` (the player's truth).
        """
        external = self._external
        if external is None or external.ended:
            raise RuntimeError("the episode is over (or never began): call reset()")
        a = int(action)
        if not 0 <= a < N_ACTIONS or a != action:
            raise ValueError(f"action must be an integer in [0, {N_ACTIONS}), got {action!r}")
        start = self._robot.env.now
        if external.act(a):
            trajectory = self._trajectory
            state, reward, truncated = external.state, trajectory.reward[-1], False
            outcome, duration = trajectory.outcome[-1], trajectory.duration_ms[-1]
        else:
            state, reward, truncated = self._robot.peek_state(), 0.0, True
            outcome, duration = UNFINISHED, external.end_ms - start
        self.simulation.bus.slice_ended(self._robot.env.now)  # the trace takes its records
        info = self._info()
        info.update(behaviour=BEHAVIOURS[a], outcome=outcome, duration_ms=duration)
        observation = self._observe(state)
        if truncated:
            self._end_episode(interrupted=False)
        return observation, reward, False, truncated, info

    def close(self) -> None:
        """End the episode (its trace is finished and marked interrupted if it was not over)."""
        self._end_episode(interrupted=True)
        super().close()

    def _end_episode(self, interrupted: bool) -> None:
        """Tell the subscribers the episode ended (``interrupted`` unless it reached its end)
        and finish its trace; the episode's robot and trajectory stay readable."""
        external, self._external = self._external, None
        if external is None:
            return
        run, self._run = self._run, None
        run.finish(interrupted=interrupted)


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="minisim.faces.gym:HouseholdEnv")


_register()
