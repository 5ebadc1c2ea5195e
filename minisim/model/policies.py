"""Deterministic stationary policies over the 16 perceived states: named ones, tables, files, and
an agent that acts by one and never learns.

A policy is a tuple of 16 behaviour indices, one per state in
:data:`~minisim.model.spaces.STATE_LABELS`
order. It is given as

- a name: ``paper`` (Fig. 7, §VI-B) or ``hand_rule`` (below);
- a table ``{"rest|present|off": "sleep", ...}`` naming all 16 states;
- a file: JSON with a ``"policy"`` table (``oracle.json``, a learner's summary entry), a summary
  JSON with ``#learner`` naming one of its learners (``run.mcap.summary.json#dyna_q_plus``), or
  TOML with a ``[policy]`` table.

The hand rule ("do what reduces the dominant deficit fastest") is computed from the model's
rates alone: for the dominant motivation of the state, the behaviour whose net rate (drift plus
effects as D-4 combines them, per D-16's time base) moves that drive toward its ideal fastest,
ties broken by how fast it reduces all four deficits; only behaviours whose needs are perceived
(D-6), except that when the best needs music that is off it turns the music on first.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from minisim.model import drives as eq
from minisim.model.config import Model
from minisim.model.spaces import (
    BEHAVIOURS,
    N_ACTIONS,
    N_STATES,
    PAPER_POLICY,
    STATE_LABELS,
    decode_state,
)
from minisim.textfile import TextFileError, read_text

NAMED = ("paper", "hand_rule")
_TURN_ON_MUSIC = BEHAVIOURS.index("turn_on_music")


class PolicyError(ValueError):
    """A policy that cannot be read: the message says where and what was expected."""


def hand_rule(model: Model) -> tuple[int, ...]:
    """The hand rule's behaviour for each of the 16 states (see the module docstring)."""
    drift = [d.drift * model.drift_scale for d in model.drives]  # D-16, D-18
    # +1 where a drive's deficit falls as it rises (its ideal in the upper half), else -1.
    toward = [1 if d.ideal > (d.low + d.high) / 2 else -1 for d in model.drives]
    falls = []
    for b in model.behaviours:
        rates = eq.net_rates(drift, b.effects, model.effects)  # D-4
        falls.append([r * t for r, t in zip(rates, toward, strict=True)])
    policy = []
    for s in range(N_STATES):
        motivation, user, music = decode_state(s)
        allowed = [
            b
            for b, behaviour in enumerate(model.behaviours)
            if user or "user" not in behaviour.needs  # the user cannot be summoned
        ]
        best = max(allowed, key=lambda b: (falls[b][motivation], sum(falls[b])))
        if "music" in model.behaviours[best].needs and not music:
            best = _TURN_ON_MUSIC
        policy.append(best)
    return tuple(policy)


def named(name: str, model: Model) -> tuple[int, ...]:
    """A named policy (:data:`NAMED`) in ``model``."""
    if name == "paper":
        return PAPER_POLICY
    if name == "hand_rule":
        return hand_rule(model)
    raise PolicyError(
        f"unknown policy {name!r}; expected one of {', '.join(NAMED)}, a table "
        "of the 16 states or a file"
    )


def from_table(table: Mapping[str, object], where: str = "policy") -> tuple[int, ...]:
    """A policy from ``{state label: behaviour name}`` naming every one of the 16 states."""
    pre = f"{where}: " if where else ""  # "": the caller locates the problems itself
    problems = []
    policy: list[int | None] = [None] * N_STATES
    for state, behaviour in table.items():
        if state not in STATE_LABELS:
            problems.append(
                f"{pre}unknown state {state!r} (states look like "
                f"'rest|present|off': {{rest, play, socialise, learn}}|"
                "{absent, present}|{off, on})"
            )
            continue
        if not isinstance(behaviour, str) or behaviour not in BEHAVIOURS:
            problems.append(
                f"{pre}{state!r}: expected a behaviour, one of "
                f"{', '.join(BEHAVIOURS)}; found {behaviour!r}"
            )
            continue
        policy[STATE_LABELS.index(state)] = BEHAVIOURS.index(behaviour)
    missing = [STATE_LABELS[s] for s, a in enumerate(policy) if a is None]
    if missing and not problems:
        problems.append(
            f"{pre}missing {len(missing)} of the 16 states (first: "
            f"{missing[0]!r}); a policy names every state"
        )
    if problems:
        raise PolicyError("; ".join(problems))
    return tuple(int(a) for a in policy)  # type: ignore[arg-type]


def to_table(policy: Sequence[int]) -> dict[str, str]:
    """``{state label: behaviour name}`` for all 16 states."""
    return {STATE_LABELS[s]: BEHAVIOURS[a] for s, a in enumerate(policy)}


def split_spec(spec: str) -> tuple[str, str]:
    """``FILE#LEARNER`` as (file, learner): the whole of ``spec`` when it names a file (a ``#``
    in a folder's or a file's name), else split at its last ``#``."""
    if "#" not in spec or Path(spec).is_file():
        return spec, ""
    text, _, fragment = spec.rpartition("#")
    return text, fragment


def from_file(spec: str) -> tuple[tuple[int, ...], str]:
    """A policy from a file (see the module docstring) and a short label for it."""
    text, fragment = split_spec(spec)
    if not text.strip():
        raise PolicyError(
            f"expected a policy: {', '.join(NAMED)}, a policy file or SUMMARY.json#LEARNER, "
            f"found {spec!r}"
        )
    path = Path(text)
    try:
        raw = read_text(path).encode("utf-8")
    except TextFileError as exc:
        hint = ""
        if not path.suffix and len(path.parts) == 1:  # a word, not a path: a misspelt name?
            import difflib

            same = [name for name in NAMED if name.lower() == text.lower()]  # "PAPER"
            close = same or difflib.get_close_matches(text, list(NAMED), n=1)
            hint = (f'; did you mean "{close[0]}"?' if close else ";") + (
                f" named policies are {', '.join(NAMED)}"
            )
        where = path if path.is_absolute() else f"{path} (from {Path.cwd()})"
        raise PolicyError(f"{where}: cannot read the policy: {exc}{hint}") from None
    if path.suffix == ".toml":
        try:
            data = tomllib.loads(raw.decode("utf-8-sig"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise PolicyError(f"{path}: not valid TOML: {exc}") from None
    else:
        try:
            data = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            raise PolicyError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise PolicyError(f"{path}: expected a JSON object or TOML table")
    label = path.stem.removesuffix(".mcap.summary").removesuffix(".summary")
    if fragment:
        learners = data.get("learners")
        if not isinstance(learners, dict) or fragment not in learners:
            known = ", ".join(learners) if isinstance(learners, dict) else "none"
            raise PolicyError(
                f"{path}#{fragment}: no learner {fragment!r} in this summary (learners: {known})"
            )
        data, label = learners[fragment], f"{label}#{fragment}"
        if not isinstance(data, dict):
            raise PolicyError(
                f'{spec}: expected learner {fragment!r} to be an object with a "policy" table, '
                f"found {type(data).__name__}"
            )
    table = data.get("policy")
    if not isinstance(table, dict):
        learners = data.get("learners") if not fragment else None
        hint = (
            f"; a run's summary holds one per learner: {spec}#{next(iter(learners))}"
            if isinstance(learners, dict) and learners
            else ""
        )
        raise PolicyError(f'{spec}: expected a "policy" table of the 16 states{hint}')
    return from_table(table, f"{spec}: policy"), label


def resolve(spec: object, model: Model, where: str = "policy") -> tuple[int, ...]:
    """A policy from a name, a table, a file path or 16 behaviour indices."""
    if isinstance(spec, str):
        if spec in NAMED:
            return named(spec, model)
        return from_file(spec)[0]
    if isinstance(spec, Mapping):
        return from_table(spec, where)
    if (
        isinstance(spec, Sequence)
        and len(spec) == N_STATES
        and all(isinstance(a, int) and 0 <= a < N_ACTIONS for a in spec)
    ):
        return tuple(spec)
    raise PolicyError(f"{where}: expected a policy name, a table of the 16 states or a file")


#: A fixed policy's update record: Q (its indicator) of the policy's own action, or of another.
_CHOSEN = (1.0, 1.0, 0.0, 0.0, 0)
_NOT_CHOSEN = (0.0, 0.0, 0.0, 0.0, 0)


class FixedPolicy:
    """An agent that acts by ``policy`` and never learns: a learner for every place a learner
    runs (``minisim run``, twins, sweeps, evaluation).

    It draws no random numbers and changes nothing, so the household it lives in is the one any
    learner meets for the same seed. Its "Q table" is the policy's indicator (1 at the chosen
    action, 0 elsewhere): its greedy policy is the policy, with no ties.
    """

    def __init__(self, policy: Sequence[int]) -> None:
        if len(policy) != N_STATES:
            raise ValueError(f"a policy has {N_STATES} actions, got {len(policy)}")
        self.policy = policy = tuple(int(a) for a in policy)
        #: 1 for each state the agent was asked to act in: the only states whose action can
        #: change its run (the oracle's search skips the others, an exact saving).
        self.asked = asked = bytearray(N_STATES)

        def select(state: int) -> int:
            asked[state] = 1
            return policy[state]

        self.select = select
        self.exploration = None
        self.real_updates = 0
        self.planning_updates = 0

    def update(self, s: int, a: int, r: float, s2: int, terminal: bool = False):
        """Count the step; learn nothing. Returns the (q_before, q_after, α, δ, planning)
        record every learner returns."""
        self.real_updates += 1
        return _CHOSEN if self.policy[s] == a else _NOT_CHOSEN

    def temperature(self, state: int) -> float | None:
        return None

    def greedy_policy(self) -> list[int]:
        return list(self.policy)

    def q_rows(self) -> tuple[tuple[float, ...], ...]:
        """:attr:`q` as a tuple of rows (what a snapshot record holds)."""
        return tuple(map(tuple, self.q.tolist()))

    @property
    def q(self) -> np.ndarray:
        q = np.zeros((N_STATES, N_ACTIONS))
        q[np.arange(N_STATES), self.policy] = 1.0
        return q


class RandomAgent:
    """An agent that picks a behaviour uniformly at random at every decision and never learns
    (D-22): the floor a learner is measured from. It draws from its own stream only, so the
    household it lives in is the one any learner meets for the same seed. Its "Q table" is
    all zeros: every state a tie, its greedy policy sleep everywhere."""

    def __init__(self, rng: np.random.Generator) -> None:
        from minisim.rng import RandomBlocks

        self._blocks = RandomBlocks(rng)
        self.exploration = None
        self.real_updates = 0
        self.planning_updates = 0

    def select(self, state: int) -> int:
        return min(int(self._blocks.uniform() * N_ACTIONS), N_ACTIONS - 1)

    def update(self, s: int, a: int, r: float, s2: int, terminal: bool = False):
        """Count the step; learn nothing (the record every learner returns)."""
        self.real_updates += 1
        return _NOT_CHOSEN

    def temperature(self, state: int) -> float | None:
        return None

    def greedy_policy(self) -> list[int]:
        return [0] * N_STATES

    def q_rows(self) -> tuple[tuple[float, ...], ...]:
        return tuple((0.0,) * N_ACTIONS for _ in range(N_STATES))

    @property
    def q(self) -> np.ndarray:
        return np.zeros((N_STATES, N_ACTIONS))
