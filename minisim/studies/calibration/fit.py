"""Calibration: fit a scenario's open parameters to some of the paper's claims, on common random
numbers, and validate the fit on the claims held out, on fresh households.

Method (documented in docs/model.md §13):

- A *point* is one value per free parameter. It is evaluated by running the scenario with those
  values for the search seeds (the same households at every point: common random numbers, so
  two points differ by the parameters, not by who came home) and computing the claims table of
  :func:`minisim.studies.reproduction.claims.claims` over the runs' summaries.
- Each target claim has a band (the paper's figure, e.g. "< 30" or "60-85"). Its *gap* is how far
  the mean over the seeds lies outside the band, relative to the band's largest finite end (0
  inside): the same measure as the reproduction's ``closeness``. A target is *met* when the
  whole 95 % CI lies in the band.
- The loss mixes the targets as ``Σ w_t · gap_t²`` (weights from the file, default 1). The search
  minimises ``J = 100 · Σ_{priority} w_t gap_t² + Σ_{others} w_t gap_t²``: when the targets
  cannot all be met, the priority targets (by default all of them) come first, so the search
  does not settle on a compromise that meets none.
- The search: a scrambled Sobol design of ``initial`` points over the box (every point batched on
  the executor at once), then Nelder–Mead (scipy, bounded) from the design's best point with the
  remaining budget, or, for five or more parameters (``method = "tpe"``), Optuna's TPE, told
  the design and asked ``batch`` points at a time. Nelder–Mead needs no gradients (the
  objective is piecewise constant in the seeds' discrete events) and, on common random
  numbers, the objective is a deterministic function, so the simplex is not misled by
  sampling noise. Everything is deterministic for a
  given file, and the evaluations are cached by run key: a stopped calibration resumes by
  replaying the same points.
- The shipped point: among the evaluated points, the lowest loss of those that meet every target;
  if none does, of those that meet the priority targets; if none does, the lowest ``J``. The
  Pareto front (no other point is at least as close to every target and closer to one) is kept
  and reported, so a trade-off between targets is visible rather than averaged away.
- Validation: the shipped point and the base scenario (no parameter changed) run on the
  validation seeds, which the search never saw, and every claim is tabulated with its 95 % CI:
  targets (fitted, so their validation is only a check against over-fitting the search seeds)
  and held-out claims (the real test).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import attrs
import numpy as np

from minisim.model.config import Scenario
from minisim.studies.calibration.file import Calibration
from minisim.studies.calibration.frontier import first_window, frontier
from minisim.studies.reproduction.claims import claims

#: How much more a priority target's squared gap weighs in the search objective.
PRIORITY_WEIGHT = 100.0


@attrs.frozen
class PointTask:
    """One run of a calibration point: the scenario with the point's overrides, one seed. Its row
    carries the run's summary (without the Q tables: the claims need none)."""

    key: str
    point: Mapping[str, float]
    seed: int
    scenario: Scenario
    overrides: Mapping[str, object]

    def identity(self) -> dict[str, Any]:
        return {"run": self.key, "point": dict(self.point), "seed": self.seed}

    def __call__(self) -> dict[str, Any]:
        from minisim import runner

        spec = runner.RunSpec(self.scenario, self.seed, overrides=self.overrides, judge=False)
        return runner.execute_row(self.identity(), spec, _claims_summary)


def _claims_summary(output: Any) -> dict[str, Any]:
    """The run's summary without the Q tables (the claims need none; rows stay small)."""
    summary = dict(output.summary)
    summary["learners"] = {
        lid: {k: v for k, v in entry.items() if k != "q_table"}
        for lid, entry in summary["learners"].items()
    }
    return {"summary": summary}


class RunFailed(RuntimeError):
    """A run of the calibration raised in its worker (the message says which and why)."""


Runner = Callable[[list[PointTask]], list[Mapping[str, Any]]]


def gap(mean: float | None, band: tuple[float, float]) -> float:
    """How far ``mean`` lies outside ``band``, relative to the band's largest finite end."""
    if mean is None:
        return math.inf
    low, high = band
    outside = max(low - mean, mean - high, 0.0)
    scale = max((abs(v) for v in band if math.isfinite(v)), default=1.0) or 1.0
    return float(outside / scale)


def met(ci: Sequence[float | None], mean: float | None, band: tuple[float, float]) -> bool:
    """Whether the whole 95 % CI (the mean, for one run) lies in the band."""
    low, high = ci
    if low is None:
        low = high = mean
    return bool(low is not None and band[0] <= low and high <= band[1])


def point_tasks(
    cal: Calibration, values: Mapping[str, float], seeds: Sequence[int]
) -> list[PointTask]:
    """The runs of one point on ``seeds`` (``{}``: the base scenario); a task's key is its
    resolved scenario's run key, so the same scenario and seed are one run wherever asked."""
    from minisim.runner.keys import run_key
    from minisim.scenario import load_scenario

    overrides = cal.overrides(values)
    scenario = load_scenario(cal.scenario_path, overrides)
    return [
        PointTask(f"{run_key(scenario, s)}/seed{s}", dict(values), s, scenario, overrides)
        for s in seeds
    ]


class Search:
    """One calibration's evaluations and the points' scores."""

    def __init__(self, calibration: Calibration, run: Runner, on_point=None) -> None:
        self.cal = calibration
        self.run = run
        self.on_point = on_point
        self.points: list[dict[str, Any]] = []
        self._by_values: dict[tuple[float, ...], dict[str, Any]] = {}

    # ----------------------------------------------------------------- evaluation
    def values_at(self, u: Sequence[float]) -> dict[str, float]:
        return {p.key: p.at(x) for p, x in zip(self.cal.parameters, u, strict=True)}

    def evaluate(self, many: Sequence[Mapping[str, float]], stage: str) -> list[dict[str, Any]]:
        """Score the points not scored yet (their runs batched together); every point's record."""
        todo: dict[tuple[float, ...], Mapping[str, float]] = {}
        for values in many:
            key = tuple(values[p.key] for p in self.cal.parameters)
            if key not in self._by_values:
                todo.setdefault(key, values)
        plans = {key: point_tasks(self.cal, values, self.cal.seeds) for key, values in todo.items()}
        if plans:
            rows = self.run([t for tasks in plans.values() for t in tasks])
            by_key = {r["run"]: r for r in rows}
            for key, values in todo.items():
                record = self._score(values, [by_key.get(t.key) for t in plans[key]])
                record.update(index=len(self.points), stage=stage)
                self.points.append(record)
                self._by_values[key] = record
                if self.on_point is not None:
                    self.on_point(record)
        return [self._by_values[tuple(v[p.key] for p in self.cal.parameters)] for v in many]

    def _score(self, values: Mapping[str, float], rows: list[Mapping[str, Any] | None]):
        cal = self.cal
        failed = [r for r in rows if r is None or r.get("status") != "ok"]
        if failed:
            first = failed[0]
            error = "missing" if first is None else first.get("error")
            raise RunFailed(f"a run of the point {dict(values)} failed: {error}")
        table = {r["id"]: r for r in claims([r["summary"] for r in rows], "search")}
        targets = {}
        for t in cal.targets:
            row = table[t]
            targets[t] = {
                "mean": row["ours_mean"],
                "ci": row["ours_ci"],
                "gap": gap(row["ours_mean"], cal.bands[t]),
                "met": met(row["ours_ci"], row["ours_mean"], cal.bands[t]),
            }
        loss = sum(cal.weights[t] * targets[t]["gap"] ** 2 for t in cal.targets)
        naive = first_window([r["summary"] for r in rows])
        objective = sum(
            cal.weights[t] * targets[t]["gap"] ** 2 * (PRIORITY_WEIGHT if t in cal.priority else 1)
            for t in cal.targets
        )
        return {
            "values": dict(values),
            "targets": targets,
            "loss": loss,
            "objective": objective,
            "meets_all": all(targets[t]["met"] for t in cal.targets),
            "meets_priority": all(targets[t]["met"] for t in cal.priority),
            "first_window": naive,
        }

    # ----------------------------------------------------------------- the search
    def design(self) -> list[dict[str, float]]:
        """The scrambled Sobol design's points (deterministic for the file's design seed)."""
        from scipy.stats import qmc

        d = len(self.cal.parameters)
        sampler = qmc.Sobol(d, scramble=True, seed=np.random.default_rng(self.cal.design_seed))
        n = self.cal.initial
        m = max(0, math.ceil(math.log2(n)))
        u = sampler.random_base2(m)[:n]  # a power of two keeps Sobol's balance; the rest dropped
        return [self.values_at(row) for row in u]

    def refine(self) -> dict[str, Any]:
        """Nelder–Mead from the best design point, with what is left of the budget."""
        from scipy.optimize import minimize

        cal = self.cal
        left = cal.budget - len(self.points)
        start = min(self.points, key=lambda r: (r["objective"], r["index"]))
        u0 = np.array([p.position(start["values"][p.key]) for p in cal.parameters])
        d = len(u0)
        if left < d + 1:
            return {"ran": False, "reason": f"{left} evaluations left, a simplex needs {d + 1}"}
        simplex = [u0]
        for i in range(d):
            step = np.zeros(d)
            step[i] = 0.15 if u0[i] <= 0.85 else -0.15
            simplex.append(np.clip(u0 + step, 0, 1))
        calls = 0

        def objective(u: np.ndarray) -> float:
            nonlocal calls
            calls += 1
            (record,) = self.evaluate([self.values_at(u)], "nelder-mead")
            return record["objective"]

        result = minimize(
            objective,
            u0,
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * d,
            options={
                "maxfev": left,
                "initial_simplex": np.array(simplex),
                "xatol": 1e-3,
                "fatol": 1e-9,
            },
        )
        return {
            "ran": True,
            "from": start["index"],
            "calls": calls,
            "message": str(result.message),
            "converged": bool(result.success),
        }

    def tpe(self) -> dict[str, Any]:
        """Optuna's TPE over the unit box, told every point so far (the design), then asked
        ``batch`` points at a time (run together; the "constant liar" keeps a batch's points
        apart) until the budget is spent. Seeded by the design seed, the sampler asks the same
        points again when told the same values: a stopped calibration replays them from the run
        cache, so a finished point is never run twice."""
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        cal = self.cal
        names = [f"u{i}" for i in range(len(cal.parameters))]
        space = {n: optuna.distributions.FloatDistribution(0.0, 1.0) for n in names}
        sampler = optuna.samplers.TPESampler(
            seed=cal.design_seed, n_startup_trials=0, multivariate=True, constant_liar=True
        )
        study = optuna.create_study(direction="minimize", sampler=sampler)
        for record in self.points:
            u = [p.position(record["values"][p.key]) for p in cal.parameters]
            study.add_trial(
                optuna.trial.create_trial(
                    params=dict(zip(names, u, strict=True)),
                    distributions=space,
                    value=_finite(record["objective"]),
                )
            )
        rounds = stalled = 0
        while len(self.points) < cal.budget and stalled < 3:
            before = len(self.points)
            trials = [study.ask(space) for _ in range(min(cal.batch, cal.budget - before))]
            many = [self.values_at([t.params[n] for n in names]) for t in trials]
            for trial, record in zip(trials, self.evaluate(many, "tpe"), strict=True):
                study.tell(trial, _finite(record["objective"]))
            rounds += 1
            stalled = stalled + 1 if len(self.points) == before else 0  # only points seen before
        return {
            "ran": True,
            "method": "tpe",
            "rounds": rounds,
            "batch": cal.batch,
            "message": "budget spent" if len(self.points) >= cal.budget else "no new points",
        }


def _finite(x: float) -> float:
    """An objective Optuna can be told (a point with no mean has an infinite gap)."""
    return x if math.isfinite(x) else 1e12


def pareto(points: Sequence[Mapping[str, Any]], targets: Sequence[str]) -> list[int]:
    """Indices of the points no other point dominates on the targets' gaps."""
    front = []
    for p in points:
        gp = [p["targets"][t]["gap"] for t in targets]
        dominated = False
        for q in points:
            gq = [q["targets"][t]["gap"] for t in targets]
            if all(a <= b for a, b in zip(gq, gp, strict=True)) and gq != gp:
                dominated = True
                break
        if not dominated:
            front.append(p["index"])
    return front


def choose(points: Sequence[Mapping[str, Any]]) -> tuple[Mapping[str, Any], str]:
    """The shipped point and why it was chosen (module docstring)."""
    every = [p for p in points if p["meets_all"]]
    if every:
        return min(every, key=lambda p: (p["loss"], p["index"])), "meets every target"
    priority = [p for p in points if p["meets_priority"]]
    if priority:
        return (
            min(priority, key=lambda p: (p["loss"], p["index"])),
            "no point meets every target; this one meets the priority targets with the lowest "
            "loss on all of them",
        )
    return (
        min(points, key=lambda p: (p["objective"], p["index"])),
        "no point meets the priority targets; this one has the lowest search objective",
    )


def calibrate(calibration: Calibration, run: Runner, on_point=None) -> dict[str, Any]:
    """The whole search (module docstring); returns the ``calibration.json`` record without the
    validation (:func:`validate`)."""
    search = Search(calibration, run, on_point)
    search.evaluate(search.design(), "design")
    refinement = search.tpe() if calibration.method == "tpe" else search.refine()
    best, reason = choose(search.points)
    targets = calibration.targets
    trade = None
    if len(targets) == 2:  # the priority target's band is cut into levels (x), the other is y
        x = calibration.priority[0] if len(calibration.priority) == 1 else targets[0]
        y = targets[1] if x == targets[0] else targets[0]
        trade = frontier(search.points, x, y, calibration.bands)
    return {
        "name": calibration.name,
        "parameters": [attrs.asdict(p) for p in calibration.parameters],
        "targets": {
            t: {
                "band": list(calibration.bands[t]),
                "weight": calibration.weights[t],
                "priority": t in calibration.priority,
            }
            for t in calibration.targets
        },
        "held_out": list(calibration.held_out),
        "seeds": list(calibration.seeds),
        "loss": "sum over targets of weight * gap^2; gap = distance of the seeds' mean from the "
        "band relative to its largest finite end (0 inside)",
        "objective": f"{PRIORITY_WEIGHT:g} * (priority targets' weighted gap^2) + (the others')",
        "best": {"index": best["index"], "values": best["values"], "reason": reason},
        "refinement": refinement,
        "pareto": pareto(search.points, calibration.targets),
        "frontier": trade,
        "points": search.points,
    }


def validate(
    calibration: Calibration, values: Mapping[str, float], run: Runner
) -> list[dict[str, Any]]:
    """Every claim under the fitted point and under the base scenario, on the validation seeds."""
    rows_by = {}
    for label, point in (("fitted", values), ("base", {})):
        tasks = point_tasks(calibration, point, calibration.validation_seeds)
        rows = run(tasks)
        by_key = {r["run"]: r for r in rows}
        summaries = []
        for t in tasks:
            r = by_key.get(t.key)
            if r is None or r.get("status") != "ok":
                raise RunFailed(f"a validation run failed: {None if r is None else r['error']}")
            summaries.append(r["summary"])
        rows_by[label] = {r["id"]: r for r in claims(summaries, label)}
    out = []
    for claim_id, fitted in rows_by["fitted"].items():
        role = (
            "target"
            if claim_id in calibration.targets
            else "held out"
            if claim_id in calibration.held_out
            else "not used"
        )
        base = rows_by["base"][claim_id]
        entry = {
            "id": claim_id,
            "claim": fitted["claim"],
            "role": role,
            "paper": fitted["paper"],
            "fitted": {k: fitted[k] for k in ("ours_mean", "ours_ci", "holds")},
            "base": {k: base[k] for k in ("ours_mean", "ours_ci", "holds")},
        }
        if claim_id in calibration.bands:
            entry["band"] = list(calibration.bands[claim_id])
            entry["fitted"]["holds"] = met(
                fitted["ours_ci"], fitted["ours_mean"], calibration.bands[claim_id]
            )
            entry["base"]["holds"] = met(
                base["ours_ci"], base["ours_mean"], calibration.bands[claim_id]
            )
        out.append(entry)
    return out
