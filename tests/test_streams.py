"""Random streams by name: two people or two learners whose names give one spawn key would draw
the same numbers, so a scenario naming both is refused (minisim.rng.same_key)."""

from __future__ import annotations

import pytest

from minisim import rng
from minisim.scenario import ScenarioError, parse_scenario

# Two names with the same CRC32 (1306201125): found by search, a pair in about four billion.
A, B = "plumless", "buckeroo"


def test_the_pair_shares_a_key_and_so_a_stream() -> None:
    """Why the refusal exists: the two names draw the very same numbers."""
    assert rng.name_key(A) == rng.name_key(B)
    streams = rng.Streams(7)
    first, second = streams.person(A), streams.person(B)
    assert [first.uniform() for _ in range(5)] == [second.uniform() for _ in range(5)]
    assert streams.learner(A).random(3).tolist() == streams.learner(B).random(3).tolist()
    other = streams.person("Ana")
    assert other.uniform() != rng.Streams(7).person(A).uniform()


def test_same_key_names_the_first_colliding_pair_in_order() -> None:
    assert rng.same_key(["Ana", A, "Luis", B]) == (A, B)
    assert rng.same_key([B, "Ana", A]) == (B, A)
    assert rng.same_key(["Ana", "Luis", "Ana"]) is None  # a repeated name is not a collision
    assert rng.same_key([]) is None


def _person(name: str, visit: str) -> str:
    return f'[[person]]\nname = "{name}"\nvisits = ["{visit}"]\n'


def test_two_people_of_one_stream_are_refused_by_name() -> None:
    text = _person("Ana", "07:00-07:30") + _person(A, "08:00-09:00") + _person(B, "10:00-11:00")
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "house.toml")
    message = str(err.value)
    assert f'person "{B}"' in message and f'that of "{A}"' in message and "rename one" in message


def test_two_learners_of_one_stream_are_refused_by_id() -> None:
    text = (
        _person("Ana", "08:00-09:00")
        + f'[learners.{A}]\nkind = "q_learning"\n[learners.{B}]\nkind = "q_learning"\n'
        + f'[learning]\nmode = "twins"\nlearners = ["{A}", "{B}"]\n'
    )
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, "house.toml")
    assert f"learners.{B}" in str(err.value) and f'that of "{A}"' in str(err.value)


def test_one_of_the_pair_alone_runs_its_own_stream() -> None:
    """The refusal is of the pair, not of either name."""
    text = _person(A, "08:00-09:00") + f'[learners.{B}]\nkind = "q_learning"\n'
    parse_scenario(text + f'[learning]\nmode = "twins"\nlearners = ["{B}"]\n', "house.toml")
