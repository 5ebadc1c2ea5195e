"""Learning runs in the compiled loop (minisim/sim/kernel/learning.py) against the SimPy path:
the same summary, steps, samples, learners' tables, model and random streams, to the bit, on
every bundled scenario, in both modes, and on learner and world settings drawn at random."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import attrs
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_kernel import crowded_instants, worlds

from minisim.learners import DynaQPlus, QLambda
from minisim.model.config import DAY, HOUR, MINUTE, Exploration, Learner
from minisim.runner import RunSpec, execute
from minisim.runner.summary import summarize
from minisim.scenario import load_scenario
from minisim.sim import kernel
from minisim.sim.kernel import learning
from minisim.sim.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))
LOCKDOWN = ROOT / "scenarios/lockdown-house.toml"


def _learner_state(learner) -> dict:
    """Everything a learner holds (its random blocks are checked by using it: :func:`_go_on`)."""
    out = {
        "q": learner._q,
        "n": learner._n,
        "alpha": learner._alpha,
        "visits": learner._visits,
        "rowmax": learner._rowmax,
        "updates": (learner.real_updates, learner.planning_updates),
    }
    if isinstance(learner, QLambda):
        out["traces"] = list(learner._traces.items())  # the order too
    if isinstance(learner, DynaQPlus):
        m = learner.model
        out["model"] = (m.samples, m._m2, m.outcomes, m.outcome_cdf, m.records, m.plannable)
        out["plan"] = (m.plan, m.plan_version, m.steps)
    return out


def _go_on(learner) -> list:
    """Use a learner after its run (selections, updates with planning, raw draws): a learner
    written back from the loop must go on exactly as the SimPy path's."""
    out = []
    for i in range(40):
        s = (7 * i) % 16
        a = learner.select(s)
        out.append((a, tuple(learner.update(s, a, 0.25 * (i % 5) - 0.5, (s + a) % 16))))
    out += [learner._random.uniform() for _ in range(3)]
    return out + [learner._random.normal() for _ in range(3)]


def _watched(sim) -> dict:
    """What a reader can see of a run between two advances (a copy: the SimPy path's learners
    change their lists in place as the run goes on)."""
    return copy.deepcopy(
        {
            name: (
                w.tally.actions,
                dict(w.tally.outcomes),
                w.tally.value(w.tally.warmup_ms, sim.done_ms),
                [_learner_state(lr) for _, lr in w.learners],
            )
            for name, w in sim.worlds.items()
        }
    )


def _summary(result) -> str:
    summary = summarize(result)
    summary.pop("wall_seconds")
    return json.dumps(summary, sort_keys=True)


def both(scenario, seed, mode=None, warmup_ms=None, pieces=(), keep_steps=True):
    """Run ``scenario`` on both engines (advancing through ``pieces``, looking at what a
    reader sees at each) and assert that everything is the same, then that the learners go
    on the same."""
    runs = []
    for engine in ("simpy", "kernel"):
        sim = Simulation(
            scenario, seed, mode=mode, warmup_ms=warmup_ms, keep_steps=keep_steps, engine=engine
        )
        seen = []
        for t in pieces:
            sim.advance(t)
            seen.append(_watched(sim))
        result = sim.run()
        assert sim.engine == engine  # no fallback: the loop ran it all
        runs.append((sim, result, seen))
    (a, ra, seen_a), (b, rb, seen_b) = runs
    assert seen_b == seen_a
    assert _summary(rb) == _summary(ra)
    for name in a.worlds:
        wa, wb = a.worlds[name], b.worlds[name]
        if keep_steps:
            assert attrs.asdict(wb.trajectory) == attrs.asdict(wa.trajectory)
        for (_, la), (_, lb) in zip(wa.learners, wb.learners, strict=True):
            assert _learner_state(lb) == _learner_state(la)
            assert _go_on(lb) == _go_on(la)
    return ra


@pytest.mark.parametrize("keep_steps", [True, False])
def test_lockdown_house_bit_for_bit(keep_steps):
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=DAY)
    result = both(scenario, 3, keep_steps=keep_steps)
    assert result.robots["robot"].tally.actions > 1000


def test_what_a_reader_sees_at_every_slice_end_bit_for_bit():
    """Advanced every 30 s, so that failed attempts straddle many ends of an advance: the loop
    ends them in the advance SimPy ends them in (run_until's stop, not the run's end)."""
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=6 * HOUR)
    both(scenario, 3, pieces=range(0, 6 * HOUR, 30_000), keep_steps=False)


def test_a_fine_sample_period_bit_for_bit():
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=8 * HOUR)
    scenario = attrs.evolve(scenario, metrics=attrs.evolve(scenario.metrics, sample_ms=100))
    both(scenario, 2, pieces=(HOUR + 1, 3 * HOUR), keep_steps=False)


def test_eight_learners_in_one_world_and_nine():
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=2 * HOUR)
    kinds = ["q_learning", "q_lambda", "dyna_q_plus"]
    configs = tuple((f"l{i}", Learner(kind=kinds[i % 3], lam=0.3)) for i in range(9))
    both(_with(scenario, (configs[:8], "l2", "shared")), 1, keep_steps=False)
    nine = _with(scenario, (configs, "l2", "shared"))
    assert "more than 8" in kernel.learning_unsupported(nine, configs)
    assert Simulation(nine, 1, engine="kernel").engine == "simpy"


def test_greedy_learners_whose_traces_reach_zero_bit_for_bit():
    """ε = 0 and γλ = 0.24: traces live long enough to underflow to 0.0, where the dict still
    visits them (a signed zero each) until the sweep every 1,024 updates drops them."""
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=2 * DAY)
    greedy = Exploration(kind="epsilon_greedy", epsilon=0.0)
    configs = tuple(
        (kind, Learner(kind=kind, gamma=0.8, lam=0.3, exploration=greedy))
        for kind in ("q_lambda", "dyna_q_plus")
    )
    result = both(_with(scenario, (configs, "q_lambda", "shared")), 4, keep_steps=False)
    assert result.robots["robot"].learners["q_lambda"].real_updates > 2 * 1024


def test_twins_and_checkpoints_bit_for_bit():
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=10 * HOUR)
    pieces = [0, 37 * MINUTE, 2 * HOUR, 2 * HOUR + 1, 9 * HOUR]
    result = both(scenario, 1, mode="twins", pieces=pieces)
    assert len(result.robots) == 3


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_bundled_scenario_bit_for_bit(path):
    scenario = load_scenario(path)
    configs = list(scenario.learning.learners)
    assert kernel.learning_unsupported(scenario, configs) is None
    scenario = attrs.evolve(scenario, duration_ms=min(scenario.duration_ms, 2 * DAY))
    for seed, mode in ((0, "shared"), (1, "twins")):
        both(scenario, seed, mode)


def _exploration(draw) -> Exploration:
    return Exploration(
        kind=draw(st.sampled_from(["boltzmann", "epsilon_greedy"])),
        t0=draw(st.sampled_from([100.0, 1.0, 0.05])),
        dr=draw(st.sampled_from([-0.002, -0.05, 0.0])),
        t_min=draw(st.sampled_from([0.1, 0.01])),
        epsilon=draw(st.sampled_from([0.0, 0.1, 1.0])),
    )


@st.composite
def learners(draw):
    """Up to three learners of every compiled kind and setting, one of them acting."""
    kinds = draw(
        st.lists(
            st.sampled_from(["q_learning", "q_lambda", "dyna_q_plus"]),
            min_size=1,
            max_size=3,
            unique=True,
        )
    )
    configs = tuple(
        (
            f"my_{kind}",
            Learner(
                kind=kind,
                gamma=draw(st.sampled_from([0.0, 0.8, 0.99])),
                alpha=draw(st.sampled_from([None, None, 0.1, 1.0])),  # D-10
                q_init=draw(st.sampled_from([0.0, 0.0, 5.0, -1.0])),  # D-15
                lam=draw(st.sampled_from([0.0, 0.3, 0.8, 1.0])),
                planning_steps=draw(st.sampled_from([0, 1, 10, 30])),
                min_samples=draw(st.sampled_from([1, 2, 5])),
                kappa=draw(st.sampled_from([0.0, 0.001, 1.0])),  # D-11
                count_planning=draw(st.booleans()),  # D-10
                exploration=_exploration(draw),
            ),
        )
        for kind in kinds
    )
    acting = draw(st.sampled_from([lid for lid, _ in configs]))
    return configs, acting, draw(st.sampled_from(["shared", "twins"]))


def _with(scenario, drawn):
    configs, acting, mode = drawn
    learning_ = attrs.evolve(scenario.learning, learners=configs, acting=acting, mode=mode)
    return attrs.evolve(scenario, learning=learning_)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds(), learners())
def test_every_rule_and_learner_setting_bit_for_bit(world, drawn):
    scenario, seed, _, warmup = world
    both(_with(scenario, drawn), seed, warmup_ms=warmup)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(crowded_instants(), learners())
def test_events_at_one_instant_bit_for_bit(world, drawn):
    scenario, seed = world[0], world[1]
    both(_with(scenario, drawn), seed)


def test_a_full_record_pauses_and_goes_on(monkeypatch):
    """Steps recorded beyond the record's size: the loop stops between two of its calls, the
    record is replayed, and it goes on where it stopped."""
    monkeypatch.setattr(learning, "STEP_CAP", 3)
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=4 * HOUR)
    both(scenario, 5)


@pytest.mark.parametrize("stop_after", [1, 2, 5, 8, 11])
def test_an_interrupted_run_bit_for_bit(stop_after):
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=12 * HOUR)
    summaries = []
    for engine in ("simpy", "kernel"):
        calls = []
        sim = Simulation(scenario, 3, engine=engine)
        result = sim.run(should_stop=lambda c=calls: c.append(0) or len(c) > stop_after)
        assert result.interrupted and result.sim_ms == stop_after * HOUR
        summaries.append(_summary(result))
    assert summaries[1] == summaries[0]


def test_what_the_loop_does_not_run_falls_back_to_simpy():
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=HOUR)
    configs = dict(scenario.learning.learners)
    boltzmann = attrs.evolve(configs["dyna_q_plus"], planning_choice="boltzmann")  # D-17
    cases = {
        "planning_choice": [("dyna_q_plus", boltzmann)],
        "of kind 'fixed'": [
            ("q_learning", configs["q_learning"]),
            ("p", Learner(kind="fixed", policy="paper")),
        ],
        "tick integrator": list(configs.items()),
    }
    for why, learners_ in cases.items():
        world = _with(scenario, (tuple(learners_), learners_[0][0], "shared"))
        if why == "tick integrator":
            world = attrs.evolve(world, model=attrs.evolve(world.model, integrator="tick"))
        assert why in kernel.learning_unsupported(world, learners_)
        assert Simulation(world, 0, engine="kernel").engine == "simpy"
    # Someone listening, or an outside agent: SimPy, which makes the records.
    assert Simulation(scenario, 0, engine="kernel", subscribers=[print]).engine == "simpy"
    assert Simulation(scenario, 0, engine="kernel", external=True).engine == "simpy"
    sim = Simulation(scenario, 0, engine="kernel")
    with pytest.raises(RuntimeError, match="engine='simpy'"):
        sim.add_process(lambda name, env, robot: None)
    with pytest.raises(ValueError, match="engine must be"):
        Simulation(scenario, 0, engine="numba")


def test_the_runner_uses_the_loop_where_it_pays(monkeypatch, tmp_path):
    """``auto`` runs an untraced run in the loop where numba is loaded; a traced one on SimPy.
    The summaries are the same either way (the judging too)."""
    import minisim.sim.kernel.loop  # noqa: F401  (numba loaded: auto uses it)
    from minisim.runner.run import Run

    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=6 * HOUR)
    out = {}
    for variable in ("simpy", "kernel"):
        monkeypatch.setenv("MINISIM_ENGINE", variable)
        with Run(RunSpec(scenario, 4, summary=tmp_path / f"{variable}.json")) as run:
            assert run.simulation.engine == variable
            run.advance()
            summary = run.finish().summary
        summary.pop("wall_seconds")
        out[variable] = summary
    assert out["kernel"] == out["simpy"]
    monkeypatch.delenv("MINISIM_ENGINE")
    for spec, engine in (
        (RunSpec(scenario, 4), "kernel"),
        (RunSpec(scenario, 4, series=True), "kernel"),
        (RunSpec(scenario, 4, trace=tmp_path / "t.mcap"), "simpy"),
    ):
        run = Run(spec)
        assert run.simulation.engine == engine
        run.abort()


@pytest.mark.parametrize("hours", [3, 0.05])
def test_figure_series_bit_for_bit(monkeypatch, hours):
    """The reproduction's figure series (its per-step figures and the extra sampler of the last
    five minutes, or of a whole run shorter than that) are the same on both engines."""
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=int(hours * HOUR))
    out = {}
    for variable in ("simpy", "kernel"):
        monkeypatch.setenv("MINISIM_ENGINE", variable)
        output = execute(RunSpec(scenario, 7, series=True, judge=False))
        summary = output.summary
        summary.pop("wall_seconds")
        out[variable] = (summary, output.series)
    assert out["kernel"] == out["simpy"]
    tail = out["kernel"][1]["robots"]["robot"]["wellbeing_tail"]["t_s"]
    assert len(tail) == min(300, int(hours * 3600)) and tail == sorted(tail)


@pytest.mark.slow
def test_a_change_in_another_file_recompiles_the_loop(tmp_path):
    """numba checks a cached function against its own file only: a constant changed in a third
    file leaves the cached rule and loop as they were; freshness.keep_fresh compiles them
    again."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "const.py").write_text("K = 1\n")
    (pkg / "rule.py").write_text(
        "from numba import njit\nfrom pkg.const import K\n\n"
        "@njit(cache=True)\ndef rule(x):\n    return x + K\n"
    )
    (pkg / "loop.py").write_text(
        textwrap.dedent(
            """
            import os
            import sys
            from pathlib import Path
            from numba import njit
            from pkg import rule as rules
            from pkg.rule import rule
            from minisim.sim.kernel.freshness import keep_fresh

            @njit(cache=True)
            def loop(x):
                return rule(x) * 10

            if os.environ.get("FRESH"):
                keep_fresh([sys.modules[__name__], rules], Path(__file__).parent)
            """
        )
    )

    def answer(fresh: bool) -> int:
        env = {k: v for k, v in os.environ.items() if k != "FRESH"}
        if fresh:
            env["FRESH"] = "1"
        done = subprocess.run(
            [sys.executable, "-c", "from pkg.loop import loop; print(loop(1))"],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        return int(done.stdout)

    assert answer(True) == 20
    (pkg / "const.py").write_text("K = 2\n")
    assert answer(False) == 20  # numba's own check: both compiled with the old constant
    assert answer(True) == 30


@pytest.mark.parametrize(("heap", "falls_at_0"), [(2, True), (12, False)])
def test_a_full_event_queue_falls_back_to_simpy(monkeypatch, heap, falls_at_0):
    """More events at once than the loop's queue holds, at the start or hours in: the run goes
    on SimPy, from the start, the same run."""
    from minisim.sim.kernel import inputs

    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=DAY)
    reference = Simulation(scenario, 6)
    reference.advance(2 * HOUR)
    seen = _watched(reference)
    reference = reference.run()
    monkeypatch.setattr(inputs, "HEAP", heap)  # 2: three people start at once; 12: hours in
    sim = Simulation(scenario, 6, engine="kernel")
    sim.advance(2 * HOUR)
    assert (sim.engine == "simpy") == falls_at_0
    assert _watched(sim) == seen
    result = sim.run()
    assert sim.engine == "simpy"
    assert _summary(result) == _summary(reference)


def _wild(scenario, median_ms, sigma):
    """The wait behaviour's duration a lognormal of this median and sigma."""
    from minisim.model.distributions import LogNormal
    from minisim.model.spaces import BEHAVIOURS

    wait = BEHAVIOURS.index("wait")
    behaviours = list(scenario.model.behaviours)
    duration = LogNormal(median_ms=median_ms, sigma=sigma)
    behaviours[wait] = attrs.evolve(behaviours[wait], duration=duration)
    model = attrs.evolve(scenario.model, behaviours=tuple(behaviours))
    return attrs.evolve(scenario, model=model)


@pytest.mark.parametrize(("median", "sigma"), [(20_000, 5000.0), (1e307, 10.0)])
def test_a_duration_the_simpy_path_cannot_draw_raises_the_same(median, sigma):
    """``math.exp`` out of range (sigma 5000), or a finite exp times a huge median rounded from
    infinity: the compiled loop raises what the SimPy path raises, learning or acting by a
    fixed policy."""
    from minisim.model.spaces import BEHAVIOURS
    from minisim.runner import policy_value as pv

    scenario = _wild(attrs.evolve(load_scenario(LOCKDOWN), duration_ms=DAY), median, sigma)
    errors = {}
    for seed in range(20):  # a household whose first long wait overflows (else it outlasts)
        for engine in ("simpy", "kernel"):
            try:
                Simulation(scenario, seed, engine=engine).run()
            except OverflowError as exc:
                errors[engine] = str(exc)
        if errors:
            break
    assert errors["kernel"] == errors["simpy"]
    errors = [errors["simpy"]]
    assert errors[0] == (
        "math range error" if sigma > 1000 else "cannot convert float infinity to integer"
    )
    policy = (BEHAVIOURS.index("wait"),) * 16
    evaluation = pv.evaluation_scenario(scenario, [policy])
    with pytest.raises(OverflowError, match=errors[0]):
        pv.simpy_runs(evaluation, 0)
    with pytest.raises(OverflowError, match=errors[0]):
        kernel.fixed_run(scenario, 0, policy)


def test_a_duration_beyond_int64_ends_after_the_run():
    """A finite duration too long for int64 (a Python integer on the SimPy path): the behaviour
    outlasts the run on both paths."""
    scenario = _wild(attrs.evolve(load_scenario(LOCKDOWN), duration_ms=6 * HOUR), 1e20, 0.1)
    result = both(scenario, 0)
    assert result.robots["robot"].tally.actions >= 1


def test_compiled_reads_the_stamp_beside_the_cache(tmp_path, monkeypatch):
    from minisim.sim.kernel import freshness

    folder = tmp_path / "kernel"
    (folder / "__pycache__").mkdir(parents=True)
    (folder / "loop.py").write_text("X = 1\n")
    monkeypatch.setattr(freshness, "FOLDER", folder)
    monkeypatch.setattr(freshness, "EXTRA", ())
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert freshness.compiled() is False  # no stamp
    (folder / "__pycache__" / freshness.STAMP).write_text(freshness.source_digest(folder))
    assert freshness.compiled() is False  # no compiled loop
    (folder / "__pycache__" / "loop.run-160.py311.nbi").write_bytes(b"")
    assert freshness.compiled() is True
    (folder / "loop.py").write_text("X = 2\n")
    assert freshness.compiled() is False  # compiled from other sources
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert freshness.compiled() is None


@pytest.mark.parametrize("quiet", [False, True])
def test_a_pool_that_will_compile_says_so(tmp_path, monkeypatch, capsys, quiet):
    """The first pool after an install compiles the loop for half a minute: the command says
    so first (not with --quiet), rather than seem to hang."""
    from minisim.cli import main
    from minisim.sim.kernel import freshness

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(freshness, "compiled", lambda: False)
    argv = ["evaluate", str(LOCKDOWN), "--seeds", "1", "--duration", "2h", "--workers", "1"]
    assert main([*argv, *(["--quiet"] if quiet else [])]) == 0
    err = capsys.readouterr().err
    assert ("compiling the simulation loop" in err) != quiet
