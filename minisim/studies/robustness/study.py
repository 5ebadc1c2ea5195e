"""Running a study: the learners' runs, then per cell its oracle, baselines and checkpoint
values, then the analysis (the stages of :mod:`minisim.studies.robustness`).

Every unit is a task of the shared executor with its row in a results file of the study's
folder (``runs.jsonl``: learning runs; ``values.jsonl``: policy values, the oracle's search
included), so a study killed and rerun finishes every unit exactly once; the oracle's climbs
are kept by their start (:mod:`.oracle`), in the folder and in the user cache.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import attrs

from minisim.model import policies
from minisim.model.spaces import N_ACTIONS, N_STATES, PAPER_POLICY
from minisim.runner import outputs
from minisim.runner.backends import Backend
from minisim.runner.executor import Stopped, rows_runner, run_all
from minisim.runner.keys import key_of, scenario_digest
from minisim.runner.policy_value import RANDOM, Policy, policy_digest
from minisim.runner.results import ResultsFile
from minisim.studies.robustness import oracle as oracle_search
from minisim.studies.robustness.analysis import analyse_cell
from minisim.studies.robustness.file import Cell, Study
from minisim.studies.robustness.households import Households
from minisim.studies.robustness.learning import LearningTask, policy_of
from minisim.studies.robustness.values import (
    VALUES,
    Values,
    raced_best,
    value_all,
    valuing_scenario,
)

MANIFEST = "study.json"
RUNS = "runs.jsonl"
ORACLES = "oracles"


class StudyFolderError(Exception):
    """The output folder holds something else (a usage error: exit status 2)."""


def study_digest(study: Study) -> str:
    """What the study's results depend on (a report names it): its settings and every cell's
    resolved scenario, calendars and model revisions included (``Cell.run_digest``,
    ``world_digest``), not the file's comments, layout or description. An edited world's
    scenario is a new study; a new comment is not."""
    what = {
        "learners": study.learners,
        "reference": study.reference,
        "households": [study.seeds, study.search_households, study.households, study.seed],
        "timing": [study.duration_ms, study.checkpoint_ms, study.epsilon],
        "cells": [
            [c.world, c.index, c.run_digest, c.world_digest, repr(sorted(c.settings.items()))]
            for c in study.cells
        ],
    }
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def _text_digest(study: Study) -> str:
    """The digest a folder's manifest held before :func:`study_digest` read the scenarios: the
    study file's text. Such a folder is resumed while that text is unchanged."""
    return hashlib.sha256(study.text.encode()).hexdigest()[:16]


def prepare(study: Study, out: Path) -> None:
    """Claim ``out`` for ``study``: a new or empty folder, or one holding this study, the same
    :func:`study_digest` (resume). Another study's folder, one of this study's name that ran
    something else (a changed setting, an edited scenario or calendar of a world: its report
    would be replaced, not resumed), or a folder of other files is refused."""
    manifest = out / MANIFEST
    if manifest.exists():
        try:
            held = json.loads(manifest.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            held = None
        if not isinstance(held, dict) or held.get("name") != study.name:
            other = held.get("name") if isinstance(held, dict) else "unreadable"
            raise StudyFolderError(
                f"{out} holds another study ({other}): choose another --out, or remove it"
            )
        if held.get("digest") not in (study_digest(study), _text_digest(study)):
            # the same name, another study: its report would be replaced by a different one's
            raise StudyFolderError(
                f"{out} holds study {study.name} from another version of its file or of its "
                f"worlds' scenarios (digest {held.get('digest')}, this one "
                f"{study_digest(study)}): choose another --out (the oracles it searched are "
                "reused from the user cache)"
            )
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        what = "is not a folder" if not out.is_dir() else "holds files that are not a study's"
        raise StudyFolderError(f"{out} {what}: choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    outputs.write_json(
        manifest, {"name": study.name, "source": study.source, "digest": study_digest(study)}
    )


def learning_tasks(study: Study, households: Households) -> list[LearningTask]:
    """Every (cell, learning household), seed-major so a stopped study covers its cells
    evenly; a task's key is its run's digest, seed and checkpoint period."""
    out = []
    for i, seed in enumerate(households.learning):
        for cell in study.cells:
            key = "learn-" + key_of(f"{cell.run_digest}:{study.checkpoint_ms}", seed)
            out.append(
                LearningTask(
                    key, cell.world, cell.index, i, seed, cell.scenario, study.checkpoint_ms
                )
            )
    return out


@attrs.define
class Progress:
    """What a face shows while a study runs (all callbacks optional)."""

    on_stage: Callable[[str, int, int], None] = lambda name, total, done: None
    on_unit: Callable[[Mapping[str, Any]], None] = lambda row: None
    on_cell: Callable[[Cell, Mapping[str, Any]], None] = lambda cell, summary: None
    #: units a stage needed that an earlier (killed or finished) run of the study had made
    on_reused: Callable[[int], None] = lambda n: None
    #: a results file opened to continue it had a half-written last line: (file, bytes cut)
    on_dropped: Callable[[Path, int], None] = lambda path, n: None


def _results(path: Path, backend: Backend, progress: Progress) -> ResultsFile:
    """One of the study's results files, resumed (a half-written last line it cut off is
    reported); the backend is closed if it cannot be opened."""
    try:
        results = ResultsFile.open(path, None, resume=True)
    except BaseException:
        backend.close()
        raise
    if results.dropped:
        progress.on_dropped(results.path, results.dropped)
    return results


def run_study(
    study: Study,
    out: Path,
    backend: Backend,
    *,
    should_stop: Callable[[], bool] = lambda: False,
    should_abandon: Callable[[], bool] = lambda: False,
    progress: Progress | None = None,
) -> dict[str, Any] | None:
    """Run ``study`` into ``out`` (after :func:`prepare`); the analysed cells and curves (and
    the wall time of each stage, ``timings``), or None when a stop request ended it
    (everything finished is kept: rerun to resume)."""
    progress = progress or Progress()
    households = Households.of(study.seed, study.seeds, study.search_households, study.households)
    tasks = learning_tasks(study, households)
    runs = _results(out / RUNS, backend, progress)
    try:
        done = {r["run"] for r in runs.rows}
        already = sum(t.key in done for t in tasks)
        progress.on_stage("learning runs", len(tasks), already)
        progress.on_reused(already)
        wall0 = time.perf_counter()
        outcome = run_all(
            tasks,
            runs,
            backend,
            should_stop=should_stop,
            should_abandon=should_abandon,
            on_row=progress.on_unit,
            keep_open=True,
        )
        rows = {r["run"]: r for r in runs.rows}
        timings: dict[str, Any] = {"learning_s": time.perf_counter() - wall0, "cells": []}
    finally:
        runs.close()
    if outcome.interrupted:
        backend.close(abandon=should_abandon())
        return None
    failed = [rows[t.key] for t in tasks if rows[t.key].get("status") != "ok"]
    if failed:
        backend.close()
        raise RuntimeError(f"{len(failed)} learning runs failed; first: {failed[0].get('error')}")
    values_file = _results(out / VALUES, backend, progress)
    try:
        made = [0]

        def on_row(row: Mapping[str, Any]) -> None:
            made[0] += 1
            progress.on_unit(row)

        run_here = rows_runner(
            values_file,
            backend,
            should_stop=should_stop,
            should_abandon=should_abandon,
            on_row=on_row,
        )

        def run(plan: list[Any]) -> list[dict[str, Any]]:
            before = made[0]
            rows = run_here(plan)
            progress.on_reused(len(plan) - (made[0] - before))
            return rows

        values = Values(values_file.rows)
        progress.on_stage("cells", len(study.cells), 0)
        cells, curves = [], []
        previous: dict[str, Policy] = {}
        for cell in study.cells:
            cell_rows = [
                rows[t.key] for t in tasks if (t.world, t.cell) == (cell.world, cell.index)
            ]
            spent: dict[str, Any] = {"world": cell.world, "cell": cell.index}
            summary, cell_curves = _cell(
                study,
                cell,
                cell_rows,
                households,
                values,
                run,
                out,
                previous.get(cell.world),
                spent,
            )
            timings["cells"].append(spent)
            previous[cell.world] = tuple(summary["oracle"]["policy_indices"])
            cells.append(summary)
            curves += [
                {"world": cell.world, "cell": cell.index, **c, **cell.settings} for c in cell_curves
            ]
            progress.on_cell(cell, summary)
    except Stopped:
        backend.close(abandon=should_abandon())
        return None
    finally:
        values_file.close()
    backend.close()
    return {"households": households, "cells": cells, "curves": curves, "timings": timings}


def _constants() -> list[Policy]:
    return [(a,) * N_STATES for a in range(N_ACTIONS)]


def _cell(
    study: Study,
    cell: Cell,
    rows: list[Mapping[str, Any]],
    households: Households,
    values: Values,
    run: Callable[[list[Any]], list[Mapping[str, Any]]],
    out: Path,
    neighbour: Policy | None,
    spent: dict[str, Any],
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """One cell: its oracle and baselines, its checkpoints valued, its analysis; ``spent``
    gets the wall time of the oracle (with the best constant policy) and of the values."""
    wall0 = time.perf_counter()
    scenario = valuing_scenario(cell.scenario)
    world = scenario_digest(scenario)
    search, evaluation = households.search, households.evaluation
    # the best constant policy, chosen on the search households
    race = oracle_search.RACE
    best_constant = raced_best(values, scenario, _constants(), search, run, race)
    hand = policies.hand_rule(scenario.model)
    starts: list[tuple[str, Policy]] = [
        ("paper", PAPER_POLICY),
        ("hand_rule", hand),
        ("best_constant", best_constant),
    ]
    if neighbour is not None:
        starts.append(("neighbour", neighbour))
    # each learner's best final greedy policy on the search households
    finals = {
        lid: [policy_of(r["learners"][lid]["policies"][-1]) for r in rows] for lid in study.learners
    }
    for lid, ps in finals.items():
        starts.append((f"{lid} final", raced_best(values, scenario, ps, search, run, race)))
    climbs = oracle_search.Climbs(
        oracle_search.cache_key(scenario, search), out / ORACLES, oracle_search.user_cache()
    )
    # random restarts in a world's first cell; the next cells start from its oracle instead
    randoms = 2 if neighbour is None else 0
    found = oracle_search.find(
        scenario, search, run, starts, climbs, seed=study.seed, random_starts=randoms
    )
    best = found["policy"]
    baselines: dict[str, Policy] = {
        "random": RANDOM,
        "best_constant": best_constant,
        "paper": PAPER_POLICY,
        "oracle": best,
    }
    ends = [tuple(c["end"]) for c in found["climbs"]]
    met = {
        policy_of(d) for r in rows for lid in study.learners for d in r["learners"][lid]["policies"]
    }
    wall1 = time.perf_counter()
    value_all(values, scenario, [*baselines.values(), *ends, *sorted(met)], evaluation, run)
    spent.update(oracle_s=wall1 - wall0, values_s=time.perf_counter() - wall1)
    summary, curves = analyse_cell(
        learners=study.learners,
        reference=study.reference,
        checkpoints_h=study.checkpoints_h(cell),
        epsilon_fraction=study.epsilon,
        rows=rows,
        values=values,
        world=world,
        evaluation=evaluation,
        baselines=baselines,
        seed=study.seed,
    )
    oracle_value = summary["baselines"]["oracle"]
    half = _half(oracle_value["ci"])
    restarts = []
    for c in found["climbs"]:
        end = tuple(c["end"])
        v = values.mean(world, evaluation, end)
        restarts.append(
            {
                "label": c["label"],
                "start": policy_digest(tuple(c["start"])),
                "end": policy_digest(end),
                "search_value": c["score"],
                "value": v,
                "apart": half is not None and abs(v - oracle_value["value"]) > half,
            }
        )
    summary["oracle"] = {
        "value": oracle_value["value"],
        "ci": oracle_value["ci"],
        "policy": policies.to_table(best),
        "policy_indices": list(best),
        "search_value": found["search_value"],
        "search_seeds": list(search),
        "evaluation_seeds": list(evaluation),
        "restarts": restarts,
        "climbs_from_cache": climbs.from_cache,
    }
    summary = {"world": cell.world, "cell": cell.index, "settings": dict(cell.settings), **summary}
    return summary, curves


def _half(ci: list[float | None]) -> float | None:
    low, high = ci
    return None if low is None or high is None else (high - low) / 2
