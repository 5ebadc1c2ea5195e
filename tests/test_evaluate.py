"""Fixed policies, policy evaluation with common random numbers, and the oracle's search."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import attrs
import msgspec
import pytest
from conftest import LOCKDOWN, MINUTE, household_scenario, run_minisim, with_model

from minisim import events as rec
from minisim.model import policies
from minisim.model.config import Drive, Metrics
from minisim.model.spaces import BEHAVIOURS, N_STATES, PAPER_POLICY, STATE_LABELS
from minisim.runner import policy_value as ev
from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.studies import oracle

SLEEP, WAIT = BEHAVIOURS.index("sleep"), BEHAVIOURS.index("wait")
REST_ABSENT_OFF = STATE_LABELS.index("rest|absent|off")


def known_optimum():
    """A house where the optimum is known by construction: only tiredness drifts (+0.1 per tick,
    0.5 per second), the other drives start at their ideal and nothing moves them; only sleep
    acts on tiredness (-0.5 per tick: net -0.4, D-4's add). Nobody ever comes, perception is
    perfect, so Rest is dominant from its first passing of 20 on (D-3) and the robot lives in
    rest|absent|off (or rest|absent|on if it turns the music on).

    By hand, after the warm-up: always sleeping holds tiredness at 0, so wellbeing is exactly 100;
    never sleeping lets tiredness reach 100 within 200 s and stay, so wellbeing is exactly 75."""
    base = household_scenario(people=(), duration_ms=40 * MINUTE)
    base = attrs.evolve(
        base,
        perception=attrs.evolve(
            base.perception,
            user=attrs.evolve(base.perception.user, miss_rate=0.0, false_rate=0.0),
            music=attrs.evolve(base.perception.music, miss_rate=0.0, false_rate=0.0),
        ),
    )
    drives = (
        Drive(initial=0.0, ideal=0.0, drift=0.1, stimuli=()),
        Drive(initial=0.0, ideal=0.0, drift=0.0, stimuli=("user", "music")),
        Drive(initial=100.0, ideal=100.0, drift=0.0, stimuli=("user",)),
        Drive(initial=100.0, ideal=100.0, drift=0.0, stimuli=()),
    )
    behaviours = tuple(
        attrs.evolve(b, effects=(-0.5, 0.0, 0.0, 0.0) if i == SLEEP else (0.0, 0.0, 0.0, 0.0))
        for i, b in enumerate(base.model.behaviours)
    )
    scenario = with_model(base, drives=drives, behaviours=behaviours)
    return attrs.evolve(scenario, metrics=Metrics(sample_ms=10_000, warmup_ms=10 * MINUTE))


def _everywhere(action: int) -> tuple[int, ...]:
    return (action,) * N_STATES


def test_evaluate_gives_the_values_computed_by_hand():
    scenario = known_optimum()
    table = ev.Table()
    sleep, wait = _everywhere(SLEEP), _everywhere(WAIT)
    ev.evaluate_into(table, scenario, [sleep, wait], [0, 1, 2], ev.run_here)
    rows = ev.compare(table, [("sleep", sleep), ("wait", wait)], [0, 1, 2])
    assert rows[0]["wellbeing"]["mean"] == pytest.approx(100.0)
    assert rows[1]["wellbeing"]["mean"] == pytest.approx(75.0)
    assert rows[1]["vs_reference"]["mean"] == pytest.approx(-25.0)
    assert rows[1]["failure_share"]["mean"] == 0.0


@pytest.mark.slow
def test_the_oracle_finds_the_known_optimum_from_any_start():
    scenario = known_optimum()
    found = oracle.search(
        scenario,
        [0, 1],
        [2, 3],
        ev.run_here,
        starts=[("wait", _everywhere(WAIT))],
        random_starts=2,
        seed=5,
    )
    assert found["policy"]["rest|absent|off"] == "sleep"
    assert found["value"]["mean"] == pytest.approx(100.0)
    for restart in found["restarts"]:
        assert restart["end"][REST_ABSENT_OFF] == SLEEP, restart["label"]
        assert restart["score"] == pytest.approx(100.0)
    labels = [r["label"] for r in found["restarts"]]
    assert "wait" in labels and "random0" in labels and "random1" in labels


def test_skipping_states_a_policy_never_meets_changes_no_climb(house, monkeypatch):
    """The search skips states the current policy was never asked to act in, and takes the
    figures of a policy that provably lives a known run: the climb must be the one the full
    search makes, with fewer evaluations."""
    scenario = attrs.evolve(house, duration_ms=40 * MINUTE)
    scenario = attrs.evolve(scenario, metrics=Metrics(sample_ms=10_000, warmup_ms=5 * MINUTE))
    start = policies.hand_rule(scenario.model)
    simulated = {"pruned": 0, "full": 0}

    def counting(which):
        def run(plan):
            simulated[which] += sum(len(t.policies) for t in plan)
            return ev.run_here(plan)

        return run

    pruned = oracle.Search(scenario, [0, 1], counting("pruned"))
    a = pruned.climb(start, "hand")
    monkeypatch.setattr(ev.Table, "asked", lambda self, policy, seeds: None)
    monkeypatch.setattr(ev.KnownRuns, "find", lambda self, policy, seed: None)
    full = oracle.Search(scenario, [0, 1], counting("full"))
    b = full.climb(start, "hand")
    monkeypatch.undo()
    assert a == b
    assert pruned.evaluations < full.evaluations
    assert simulated["pruned"] < simulated["full"]
    # the masks are what the runs did: a state outside it never appears in a run
    result = simulation.run(ev.evaluation_scenario(scenario, [start]), 0, keep_steps=True)
    states = set(result.robots["policy0"].trajectory.state)
    mask = pruned.table.asked(start, [0])
    assert {s for s in range(N_STATES) if mask >> s & 1} >= states
    assert mask.bit_count() < N_STATES


def test_successive_racing_drops_an_option_only_below_its_margin(house):
    """Racing (D-23): an option goes from household k to k+1 only while its mean over the
    first k is within margin_k of the current policy's (race, then halved, down to race/4);
    the current policy always goes through, and a margin nobody falls below keeps them all."""
    scenario = attrs.evolve(house, duration_ms=40 * MINUTE)
    scenario = attrs.evolve(scenario, metrics=Metrics(sample_ms=10_000, warmup_ms=5 * MINUTE))
    current = policies.hand_rule(scenario.model)
    seeds = [0, 1, 2, 3]
    state = next(s for s in range(N_STATES) if s >> 2 == 0)  # a Rest state, met early
    options = [tuple(a if i == state else x for i, x in enumerate(current)) for a in range(8)]
    search = oracle.Search(scenario, seeds, ev.run_here, race=2.0)
    search._evaluate([current])
    alive = search._raced(options, current)
    assert current in alive and set(alive) <= set(options)
    table = search.table
    margins = [2.0, 1.0, 0.5]
    for option in options:
        if option == current:
            continue
        met = sum(table.has(option, s) for s in seeds)
        assert [table.has(option, s) for s in seeds] == [True] * met + [False] * (4 - met)
        for k in range(1, min(met, 3) + 1):
            behind = table.mean(option, seeds[:k]) - table.mean(current, seeds[:k])
            if option in alive or k < met:  # it went on after household k
                assert behind >= -margins[k - 1]
            else:  # it stopped at household k: below the margin there
                assert behind < -margins[k - 1]
    assert len(alive) < len(options)  # some behaviour loses where the hand rule lives
    everyone = oracle.Search(scenario, seeds, ev.run_here, race=1e9)
    everyone._evaluate([current])
    assert everyone._raced(options, current) == options


def test_a_fixed_policy_is_worth_the_same_alone_or_in_company(house):
    """Each robot of a valuing task lives its own copy of the household: a policy's figures do
    not depend on the task's other policies (so tasks may hold any number of them)."""
    scenario = attrs.evolve(house, duration_ms=30 * MINUTE)
    hand, wait = policies.hand_rule(scenario.model), _everywhere(WAIT)
    together, alone = ev.Table(), ev.Table()
    ev.evaluate_into(together, scenario, [wait, hand], [3], ev.run_here, chunk=2)
    ev.evaluate_into(alone, scenario, [hand], [3], ev.run_here, chunk=1)
    assert together.series(hand, [3], "reward_per_step") == alone.series(
        hand, [3], "reward_per_step"
    )
    assert together.series(hand, [3]) == alone.series(hand, [3])


@pytest.mark.slow
def test_common_random_numbers_two_policies_meet_the_same_household(house):
    """On one seed, the policies' robots meet the same people and the same user-sensor noise
    (the music sensor's truth depends on what the robot does), and pairing narrows the CI."""
    scenario = attrs.evolve(house, duration_ms=6 * 60 * MINUTE)
    hand = policies.hand_rule(scenario.model)
    other = _everywhere(WAIT)
    records: list[rec.Record] = []
    simulation.run(ev.evaluation_scenario(scenario, [hand, other]), 3, subscribers=[records.append])

    def of(robot, kind, keep=lambda r: True):
        return [
            msgspec.structs.replace(r, robot="")
            for r in records
            if isinstance(r, kind) and r.robot == robot and keep(r)
        ]

    presence = of("policy0", rec.Presence)
    assert presence and presence == of("policy1", rec.Presence)
    user = of("policy0", rec.Perception, lambda r: r.sensor == "user")
    assert user and user == of("policy1", rec.Perception, lambda r: r.sensor == "user")
    assert of("policy0", rec.BehaviourEnded) != of("policy1", rec.BehaviourEnded)

    # Pairing narrows the CI of a difference when the households vary more than the policies'
    # own noise: the lockdown house over a day (paper policy against a one-state change).
    lockdown = load_scenario(LOCKDOWN, {"duration": "1d"})
    near = list(PAPER_POLICY)
    near[STATE_LABELS.index("learn|absent|off")] = BEHAVIOURS.index("talk_alone")
    table = ev.Table()
    seeds = list(range(6))
    ev.evaluate_into(table, lockdown, [PAPER_POLICY, tuple(near)], seeds, ev.run_here)
    row = ev.compare(table, [("paper", PAPER_POLICY), ("near", tuple(near))], seeds)[1]
    diff = row["vs_reference"]
    paired = diff["paired_ci"][1] - diff["paired_ci"][0]
    unpaired = diff["unpaired_ci"][1] - diff["unpaired_ci"][0]
    assert 0 < paired < unpaired / 2


def test_evaluations_do_not_depend_on_how_policies_are_grouped():
    scenario = known_optimum()
    candidates = [_everywhere(a) for a in range(len(BEHAVIOURS))]
    alone, grouped = ev.Table(), ev.Table()
    for p in candidates:
        ev.evaluate_into(alone, scenario, [p], [4], ev.run_here)
    ev.evaluate_into(grouped, scenario, candidates, [4], ev.run_here)
    for p in candidates:
        assert alone.series(p, [4], "reward_per_step") == grouped.series(p, [4], "reward_per_step")
        assert alone.series(p, [4]) == grouped.series(p, [4])


def test_the_random_baseline_is_valued_like_a_policy_and_lies_between_the_known_bounds():
    """In the known-optimum house always sleeping is worth 100 and never sleeping 75; a robot
    choosing at random sleeps an eighth of the time, so it lives between the two."""
    scenario = known_optimum()
    table = ev.Table()
    ev.evaluate_into(table, scenario, [ev.RANDOM, _everywhere(SLEEP)], [4, 5], ev.run_here, chunk=1)
    again = ev.Table()
    ev.evaluate_into(again, scenario, [ev.RANDOM], [4, 5], ev.run_here, chunk=1)
    assert table.series(ev.RANDOM, [4, 5]) == again.series(ev.RANDOM, [4, 5])
    assert 75.0 < table.mean(ev.RANDOM, [4, 5]) < table.mean(_everywhere(SLEEP), [4, 5]) == 100.0
    assert ev.policy_digest(ev.RANDOM) == "random"


def test_a_fixed_policy_never_learns_and_its_greedy_policy_is_itself(house):
    scenario = attrs.evolve(house, duration_ms=2 * 60 * MINUTE)
    result = simulation.run(ev.evaluation_scenario(scenario, [PAPER_POLICY]), 0)
    learner = result.robots["policy0"].learners["policy0"]
    assert learner.policy == list(PAPER_POLICY) and learner.planning_updates == 0
    assert learner.real_updates == result.robots["policy0"].tally.actions > 0
    assert learner.q.sum() == N_STATES


def test_policy_tables_and_files_are_checked_with_located_messages(tmp_path):
    table = policies.to_table(PAPER_POLICY)
    assert policies.from_table(table) == PAPER_POLICY
    with pytest.raises(policies.PolicyError, match="unknown state 'rest|home|off'"):
        policies.from_table({**table, "rest|home|off": "sleep"})
    with pytest.raises(policies.PolicyError, match="expected a behaviour"):
        policies.from_table({**table, "rest|absent|off": "nap"})
    with pytest.raises(policies.PolicyError, match="missing 1 of the 16 states"):
        policies.from_table({k: v for k, v in table.items() if k != "learn|present|on"})
    summary = tmp_path / "run.mcap.summary.json"
    summary.write_text(json.dumps({"learners": {"dyna_q_plus": {"policy": table}}}))
    assert policies.from_file(f"{summary}#dyna_q_plus") == (PAPER_POLICY, "run#dyna_q_plus")
    with pytest.raises(policies.PolicyError, match="no learner 'q_x'"):
        policies.from_file(f"{summary}#q_x")
    hashed = tmp_path / "d#1 ü"  # a '#' in a folder's name is not a learner's
    hashed.mkdir()
    (hashed / "s.json").write_text(summary.read_text())
    assert policies.from_file(f"{hashed}/s.json#dyna_q_plus")[0] == PAPER_POLICY
    (hashed / "whole#name.json").write_text(json.dumps({"policy": table}))
    assert policies.from_file(f"{hashed}/whole#name.json")[0] == PAPER_POLICY
    with pytest.raises(policies.PolicyError, match="expected a policy: paper, hand_rule"):
        policies.from_file("")
    with pytest.raises(policies.PolicyError, match='did you mean "paper"'):
        policies.from_file("PAPER")
    odd = tmp_path / "odd.summary.json"  # a learner that is not an object: no traceback
    odd.write_text(json.dumps({"learners": {"x": [1, 2]}}))
    with pytest.raises(policies.PolicyError, match="expected learner 'x' to be an object"):
        policies.from_file(f"{odd}#x")
    toml = tmp_path / "mine.toml"
    toml.write_text("[policy]\n" + "\n".join(f'"{k}" = "{v}"' for k, v in table.items()))
    assert policies.from_file(str(toml))[0] == PAPER_POLICY


# --------------------------------------------------------------------------------------------
# From the command line


def _fixed_paper(*extra):
    return (
        "--set",
        "learners.fixed_paper.kind=fixed",
        "--set",
        "learners.fixed_paper.policy=paper",
        "--set",
        "learning.acting=fixed_paper",
        "--set",
        'learning.learners=["fixed_paper"]',
        *extra,
    )


@pytest.mark.slow
def test_evaluate_gives_the_value_minisim_run_reports_for_the_same_policy(tmp_path):
    p = run_minisim(
        "evaluate",
        LOCKDOWN,
        "--policy",
        "paper",
        "--seeds",
        2,
        "--duration",
        "3h",
        "--out",
        tmp_path / "e.json",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    report = json.loads((tmp_path / "e.json").read_text())
    per_seed = report["policies"][0]["per_seed"]
    for seed in (0, 1):
        out = tmp_path / f"paper{seed}.mcap"
        p = run_minisim(
            "run",
            LOCKDOWN,
            "--seed",
            seed,
            "--duration",
            "3h",
            "--out",
            out,
            "--quiet",
            *_fixed_paper(),
            cwd=tmp_path,
        )
        assert p.returncode == 0, p.stderr
        summary = json.loads(Path(f"{out}.summary.json").read_text())
        assert summary["value"]["wellbeing"] == pytest.approx(per_seed[seed], abs=1e-12)
        assert summary["learners"]["fixed_paper"]["policy_agreement"] == 16


@pytest.mark.slow
def test_a_fixed_learner_with_a_bad_policy_is_a_located_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        f'extends = "{LOCKDOWN}"\n[learners.mine]\nkind = "fixed"\ngamma = 0.5\n'
        '[learners.mine.policy]\n"rest|home|off" = "sleep"\n'
    )
    p = run_minisim("run", bad, "--quiet", cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "learners.mine.gamma" in p.stderr and "learns nothing" in p.stderr
    assert "unknown state 'rest|home|off'" in p.stderr
    assert not (tmp_path / "traces").exists()


@pytest.mark.slow
def test_the_same_inputs_give_the_same_oracle_json(tmp_path):
    args = (
        "--seeds",
        2,
        "--duration",
        "90m",
        "--random-starts",
        1,
        "--quiet",
        "--set",
        "metrics.warmup=30m",
    )
    outs = []
    for name in ("a", "b"):
        p = run_minisim("oracle", LOCKDOWN, *args, "--out", tmp_path / name, cwd=tmp_path)
        assert p.returncode == 0, p.stderr
        outs.append((tmp_path / name / "oracle-wellbeing.json").read_bytes())
    assert outs[0] == outs[1]
    found = json.loads(outs[0])
    assert found["seeds"] == [0, 1] and found["fresh_seeds"] == [2, 3]
    assert {r["label"] for r in found["restarts"]} >= {"paper = hand_rule", "random0"}
    assert found["value"]["mean"] == found["fresh"][0]["wellbeing"]["mean"]
    # Running it again reuses the evaluations (a cache keyed by what was evaluated): nothing new
    # is evaluated and the same oracle is written.
    p = run_minisim("oracle", LOCKDOWN, *args, "--out", tmp_path / "a", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "a" / "oracle-wellbeing.json").read_bytes() == outs[0]
    lines = (tmp_path / "a" / "evaluations.jsonl").read_text().splitlines()
    assert len(lines) == len({json.loads(line)["run"] for line in lines})


def test_judging_stops_at_a_stop_request_and_gives_no_partial_figures():
    scenario = load_scenario(LOCKDOWN, {"duration": "2h", "metrics.judge_households": 6})
    asked = []

    def stop_after(n):
        def should_stop():
            asked.append(n)
            return len(asked) > n

        return should_stop

    greedy = {"paper": PAPER_POLICY}
    whole = ev.judge(scenario, 0, greedy)
    assert whole["paper"]["greedy_value"]["mean"] is not None
    # Asked before every household's run, and at the end: never true, the same figures.
    assert ev.judge(scenario, 0, greedy, should_stop=stop_after(10**6)) == whole
    assert len(asked) == 6 + 1
    # True after three households: no figures at all, not those of three households.
    asked.clear()
    assert ev.judge(scenario, 0, greedy, should_stop=stop_after(3)) is None
    assert len(asked) == 3 + 1 + 1  # three runs, the refusal of the fourth, the final check


@pytest.mark.slow
def test_tables_into_a_pipe_are_not_cut_to_80_columns(tmp_path):
    # A long policy label, the output to a pipe (a log file), no COLUMNS: rich would lay the
    # table out in 80 columns and cut the CIs short ("19.2 [18.5, 2…").
    table = policies.to_table(PAPER_POLICY)
    mine = tmp_path / f"{'a-policy-file-whose-name-says-where-it-came-from-' * 2}v1.toml"
    mine.write_text("[policy]\n" + "\n".join(f'"{k}" = "{v}"' for k, v in table.items()))
    args = ["evaluate", LOCKDOWN, "--policy", "hand_rule", "--policy", mine, "--seeds", 2]
    args += ["--duration", "2h", "--out", tmp_path / "e.json"]
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    p = subprocess.run(
        [sys.executable, "-m", "minisim", *map(str, args)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    rows = [line for line in p.stdout.splitlines() if mine.stem in line]
    assert len(rows) == 1 and "…" not in p.stdout
    report = json.loads((tmp_path / "e.json").read_text())
    mean, (low, high) = (report["policies"][1]["wellbeing"][k] for k in ("mean", "ci"))
    assert f"{mean:.1f} [{low:.1f}, {high:.1f}]" in rows[0]
