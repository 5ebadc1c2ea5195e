"""``[learning]`` and ``[learners.<id>]``: which learners run and their parameters (docs/model.md
§7-8). The three built-in ids keep their kind; a new id is a variant that names its kind, and a
key of another kind is an error that says which kind it belongs to."""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

import attrs

from minisim.model.config import Exploration, Learner, Learning
from minisim.rng import same_key
from minisim.scenario import convert as cv
from minisim.scenario.checker import BAD, Checker, alternatives, found, join, suggest
from minisim.trace.schemas import STEP_KEYS

__all__ = ["EXPLORATION_FIELDS", "KIND_ONLY", "LEARNER_FIELDS", "learning"]

LEARNER_FIELDS: dict[str, tuple[str, cv.Convert]] = {
    # gamma < 1: the task never ends, so gamma = 1 would let Q-values grow without bound.
    "gamma": ("gamma", cv.number(0, 1, high_open=True)),
    "alpha": ("alpha", cv.alpha),  # D-10
    "q_init": ("q_init", cv.number()),  # D-15
    "lam": ("lam", cv.number(0, 1)),
    "planning_steps": ("planning_steps", cv.whole(0, 10_000)),  # backups per real step
    "min_samples": ("min_samples", cv.whole(1, 1_000_000)),
    "kappa": ("kappa", cv.number(0)),  # D-11
    "count_planning": ("count_planning", cv.boolean),  # D-10
    "planning_choice": (  # D-17
        "planning_choice",
        cv.choice(cv.options(Learner, "planning_choice")),
    ),
}

#: The parameters each kind has beyond gamma, alpha, q_init and exploration.
KIND_ONLY: dict[str, tuple[str, ...]] = {
    "q_learning": (),
    "q_lambda": ("lam",),
    "dyna_q_plus": (
        "lam",
        "planning_steps",
        "min_samples",
        "kappa",
        "count_planning",
        "planning_choice",
    ),
    "fixed": ("policy",),
    "random": (),
}
_COMMON = ("gamma", "alpha", "q_init")
#: A fixed policy learns nothing: it takes its policy and no learning parameter.
_FIXED_ALLOWED = ("policy",)

EXPLORATION_FIELDS: dict[str, dict[str, tuple[str, cv.Convert]]] = {
    "boltzmann": {
        "t0": ("t0", cv.number(0, low_open=True)),
        "dr": ("dr", cv.number(high=0)),  # a cooling schedule (D-9)
        "t_min": ("t_min", cv.number(0, low_open=True)),
    },
    "epsilon_greedy": {"epsilon": ("epsilon", cv.number(0, 1))},
}


def _misplaced(
    ck: Checker,
    table: Mapping[str, object],
    key: str,
    owners: Mapping[str, Collection[str]],
    kind: str,
    noun: str,
) -> None:
    """Report keys that belong to another kind, saying which kind they belong to."""
    for name in table:
        kinds = [k for k, keys in owners.items() if name in keys]
        if kinds and kind not in kinds:
            ck.error(
                join(key, name),
                f"{name} applies to {noun} {alternatives(kinds)} only, not to {kind}",
            )


def _exploration(ck: Checker, raw: object, key: str, default: Exploration) -> Exploration:
    table = ck.table(raw, key)
    kind = default.kind
    if "kind" in table:
        kind = ck.value(table["kind"], f"{key}.kind", cv.choice(cv.options(Exploration, "kind")))
        if kind is BAD:
            return default
    owners = {k: tuple(spec) for k, spec in EXPLORATION_FIELDS.items()}
    _misplaced(ck, table, key, owners, kind, "kind")
    others = [n for k, names in owners.items() if k != kind for n in names]
    changes = ck.fields(table, key, EXPLORATION_FIELDS[kind], extra=("kind", *others))
    return attrs.evolve(default, kind=kind, **changes)


def _learner(ck: Checker, raw: object, key: str, lid: str, default: Learner | None) -> Learner:
    if lid in STEP_KEYS:
        # A learner's update is keyed by its id in the trace's /learners/step message.
        ck.error(
            key,
            f"a learner id may not be {alternatives(STEP_KEYS)} (the trace's /learners/step "
            f'message has those keys); found "{lid}"',
        )
        return BAD
    table = ck.table(raw, key)
    kinds = cv.options(Learner, "kind")
    if "kind" in table:
        kind = ck.value(table["kind"], f"{key}.kind", cv.choice(kinds))
        if kind is BAD:
            return BAD
        if default is not None and kind != default.kind:
            ck.error(
                f"{key}.kind",
                f'the built-in learner {lid} is always of kind "{default.kind}"; found "{kind}": '
                f'define a new id for a variant, e.g. [learners.my_{kind}] kind = "{kind}"',
            )
            return BAD
    elif default is not None:
        kind = default.kind
    else:
        ck.error(f"{key}.kind", f"missing: a new learner id needs kind = {alternatives(kinds)}")
        return BAD
    base = default if default is not None else Learner(kind=kind)
    if kind == "fixed":
        return _fixed(ck, table, key, base)
    if kind == "random":
        for name in table:
            if name != "kind":
                ck.error(join(key, name), "a random agent learns nothing: it takes only kind")
        return base
    _misplaced(ck, table, key, KIND_ONLY, kind, "learners of kind")
    allowed = {n: LEARNER_FIELDS[n] for n in (*_COMMON, *KIND_ONLY[kind])}
    others = [n for n in LEARNER_FIELDS if n not in allowed]
    changes = ck.fields(table, key, allowed, extra=("kind", "exploration", *others))
    if "exploration" in table:
        changes["exploration"] = _exploration(
            ck, table["exploration"], f"{key}.exploration", base.exploration
        )
    return attrs.evolve(base, **changes)


def _fixed(ck: Checker, table: Mapping[str, object], key: str, base: Learner) -> Learner:
    """``kind = "fixed"``: an agent acting by ``policy`` (a name, a table of the 16 states, or a
    policy file relative to the scenario file); it takes no learning parameter."""
    from minisim.model import policies

    for name in table:
        if name not in ("kind", *_FIXED_ALLOWED):
            hint = (
                "a fixed policy learns nothing: it takes only policy"
                if name in (*LEARNER_FIELDS, "exploration")
                else f"unknown key; a fixed policy takes only policy{suggest(name, ['policy'])}"
            )
            ck.error(join(key, name), hint)
    if "policy" not in table:
        ck.error(
            f"{key}.policy",
            f"missing: a fixed learner needs policy = {alternatives(policies.NAMED)}, a table "
            "of the 16 states or a policy file",
        )
        return BAD
    raw = table["policy"]
    where = f"{key}.policy"
    try:
        if isinstance(raw, str) and raw in policies.NAMED:
            policy: object = raw  # resolved against the model when the run is built
        elif isinstance(raw, str):
            path = Path(raw)
            if not path.is_absolute():
                path = Path(ck.source_of(where)).parent / path
            policy = policies.from_file(str(path))[0]
            base = attrs.evolve(base, policy_source=policies.split_spec(str(path))[0])
        elif isinstance(raw, Mapping):
            policy = policies.from_table(raw, "")
        else:
            ck.error(
                where,
                f"expected {alternatives(policies.NAMED)}, a table of the 16 states or a "
                f"policy file, found {found(raw)}",
            )
            return BAD
    except policies.PolicyError as exc:
        ck.error(where, str(exc))
        return BAD
    return attrs.evolve(base, policy=policy)


def learning(
    ck: Checker, table: Mapping[str, object], learners_table: Mapping[str, object]
) -> Learning:
    """``[learning]`` with the learners of ``[learners]`` merged onto the built-in ones."""
    base = Learning()
    builtin = dict(base.learners)
    defined = dict(builtin)
    for lid, raw in learners_table.items():
        learner = _learner(ck, raw, f"learners.{lid}", lid, builtin.get(lid))
        if learner is not BAD:
            defined[lid] = learner
    known = [*builtin, *(lid for lid in learners_table if lid not in builtin)]

    changes = ck.fields(
        table,
        "learning",
        {"mode": ("mode", cv.choice(cv.options(Learning, "mode")))},  # D-13
        extra=("acting", "learners"),
    )
    ids: Sequence[str] = known
    if "learners" in table:
        ids = ck.value(table["learners"], "learning.learners", cv.names(known, "learner"))
        if ids is not BAD and not ids:
            ck.error("learning.learners", "expected at least one learner, found an empty array")
        if ids is BAD or not ids:
            ids = ()
    changes["learners"] = tuple((lid, defined[lid]) for lid in ids if lid in defined)
    if pair := same_key(lid for lid, _ in changes["learners"]):
        ck.error(
            f"learners.{pair[1]}",
            f'expected an id of its own random stream, found "{pair[1]}", whose stream key '
            f'(a CRC32 of the id) is that of "{pair[0]}": the two would explore alike; '
            "rename one",
        )
    acting = _acting(ck, table, known, ids, changes.get("mode", base.mode), base.acting)
    if acting is not BAD:
        changes["acting"] = acting
    return attrs.evolve(base, **changes)


def _acting(
    ck: Checker,
    table: Mapping[str, object],
    known: Sequence[str],
    ids: Sequence[str],
    mode: str,
    default: str,
) -> str:
    """The acting learner: a known id that runs (checked in shared mode only, D-13: in twins
    mode every learner acts in its own household)."""
    given = "acting" in table
    acting = ck.value(table["acting"], "learning.acting", cv.choice(known)) if given else default
    if acting is BAD or mode != "shared" or not ids or acting in ids:
        return acting
    ck.error(
        "learning.acting",
        f"expected one of the learners that run ({alternatives(ids)}), found "
        + (f'"{acting}"' if given else f'the default "{acting}": set learning.acting'),
    )
    return BAD
