"""Each cell's oracle: the best policy a documented search finds in the cell's world (D-23).

The search is :class:`minisim.studies.oracle.Search` (coordinate sweeps on common random
numbers) on the study's *search* households; its winner is valued with everything else on the
*evaluation* households. It climbs from Fig. 7's policy, the hand rule, the best constant
policy, the oracle of the world's previous cell (neighbouring cells warm-start each other) and
two random policies; then from each learner's best final greedy policy (the one scoring highest
on the search households over the seeds). Every climb is kept by its start: a climb already
made, in this study or another (the user cache, :func:`user_cache`), is not made again, so a
changed learner adds climbs from its own policies only and a changed world searches anew.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from minisim.model.config import Scenario
from minisim.runner import outputs
from minisim.runner.keys import scenario_digest
from minisim.runner.policy_value import Policy, policy_digest
from minisim.studies.oracle import Search, random_policies

#: Bump when a climb's meaning changes: older cache entries are then ignored.
VERSION = 2
#: The search's racing margin (:class:`minisim.studies.oracle.Search`), in wellbeing points.
RACE = 2.0


def user_cache() -> Path | None:
    """Where oracles are kept for later studies: ``$MINISIM_CACHE`` (``off`` for none), else
    ``$XDG_CACHE_HOME/minisim`` or ``~/.cache/minisim``."""
    env = os.environ.get("MINISIM_CACHE")
    if env == "off":
        return None
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "minisim"


def cache_key(scenario: Scenario, search_seeds: Sequence[int]) -> str:
    """What a climb depends on: the valuing world and the search households."""
    import hashlib

    text = f"v{VERSION}:race{RACE}:{scenario_digest(scenario)}:" + ",".join(map(str, search_seeds))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Climbs:
    """The climbs made in one world on one set of search households, kept in a JSON file in
    the study's folder and mirrored to the user cache."""

    def __init__(self, key: str, folder: Path, cache: Path | None) -> None:
        self.key = key
        self.paths = [folder / f"{key}.json"]
        if cache is not None:
            self.paths.append(cache / "oracles" / f"{key}.json")
        self.by_start: dict[str, dict[str, Any]] = {}
        self.cached: set[str] = set()  # starts whose climbs only the user cache held
        for i, path in enumerate(self.paths):
            for start, record in _read(path).items():
                if start not in self.by_start:
                    self.by_start[start] = record
                    if i > 0:
                        self.cached.add(start)
        self._in_folder = set(self.by_start) - self.cached
        self.used: set[str] = set()  # the starts asked for (:func:`find`)

    @property
    def from_cache(self) -> int:
        """How many of the climbs asked for came from the user cache."""
        return len(self.used & self.cached)

    def keep(self) -> None:
        """Write the climbs to the study's folder if it lacks some (read from the user cache):
        a study reruns from its own folder, whatever becomes of the cache."""
        if not self._in_folder.issuperset(self.used & set(self.by_start)):
            self.save()

    def save(self) -> None:
        data = {"version": VERSION, "key": self.key, "climbs": self.by_start}
        self._in_folder = set(self.by_start)
        for path in self.paths:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                outputs.write_json(path, data)
            except OSError:
                if path is self.paths[0]:
                    raise  # the study's own folder must hold it; the user cache may not


def _read(path: Path) -> dict[str, dict[str, Any]]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("version") != VERSION:
        return {}
    climbs = data.get("climbs")
    return climbs if isinstance(climbs, dict) else {}


def find(
    scenario: Scenario,
    search_seeds: Sequence[int],
    run: Callable[[list[Any]], list[Mapping[str, Any]]],
    starts: Sequence[tuple[str, Policy]],
    climbs: Climbs,
    *,
    seed: int = 0,
    random_starts: int = 2,
    on_climb: Callable[[str, bool], None] | None = None,
) -> dict[str, Any]:
    """The oracle of ``scenario``: climbs from ``starts`` and ``random_starts`` random
    policies (each made once, see :class:`Climbs`); returns the winner and every climb."""
    search = Search(scenario, search_seeds, run, race=RACE)
    randoms = random_policies(random_starts, seed)
    labelled = [*starts, *[(f"random{i}", p) for i, p in enumerate(randoms)]]
    records = []
    seen: set[Policy] = set()
    for label, policy in labelled:
        policy = tuple(policy)
        if policy in seen:
            continue
        seen.add(policy)
        start = policy_digest(policy)
        climbs.used.add(start)
        record = climbs.by_start.get(start)
        known = record is not None
        if record is None:
            record = search.climb(policy, label)
            record.pop("history", None)
            climbs.by_start[start] = record
            climbs.save()
        if on_climb is not None:
            on_climb(label, known)
        records.append({**record, "label": label})
    climbs.keep()
    best = max(records, key=lambda r: (r["score"], [-a for a in r["end"]]))
    return {
        "policy": tuple(best["end"]),
        "search_value": best["score"],
        "climbs": records,
        "evaluations": search.evaluations,
    }
