"""Reading scenario text in the scenario tests (test_scenario*.py): parse it as ``test.toml``,
or collect the issues it raises by key path; PERSON is the smallest valid person."""

from __future__ import annotations

import pytest

from minisim.model import config
from minisim.scenario import ScenarioError, parse_scenario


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


PERSON = '[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\n'
