"""The paper's claims (§VI) and how each is checked against our runs.

Each claim is a test on the 95 % confidence interval of a mean over the seeds, with its id, the
paper's figure and the decisions that may make it fail in simulation (docs/model.md). Pure
functions of the runs' summaries: the calibration (:mod:`minisim.studies.calibration`) scores
its candidates with the same :func:`claims` the report prints.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from minisim.measure.metrics import mean_ci
from minisim.model.spaces import LEARNER_IDS


def _span(values: Sequence[float]) -> tuple[float, float] | None:
    """The 95 % CI of the values' mean, or the mean itself when one value gives no interval."""
    mean, (low, high) = mean_ci(values)
    if mean is None:
        return None
    return (mean, mean) if low is None else (low, high)


def claims(summaries: Sequence[Mapping[str, Any]], reading: str) -> list[dict[str, Any]]:
    """The claims table of one reading (docs/model.md §9's figures to hold against).

    A claim holds when the whole 95 % confidence interval of our mean satisfies it (the mean
    itself for a single run): a difference the seeds cannot resolve does not count as holding.
    """
    rows: list[dict[str, Any]] = []

    def values(lid: str, key: str) -> list[Any]:
        return [s["learners"][lid][key] for s in summaries]

    def row(claim: str, xs: Sequence[float], holds: Callable[[float, float], bool]) -> None:
        mean, ci = mean_ci(xs)
        span = _span(xs)
        rows.append(
            {
                "id": CLAIM_IDS[claim],
                "claim": claim,
                "reading": reading,
                "paper": PAPER_FIGURES[CLAIM_IDS[claim]],
                "ours_mean": mean,
                "ours_ci": list(ci),
                "holds": None if span is None else bool(holds(*span)),
            }
        )

    steps = {lid: _span(values(lid, "convergence_steps_mean")) for lid in LEARNER_IDS}
    known = {lid: span for lid, span in steps.items() if span is not None}

    def below_all(lid: str) -> Callable[[float, float], bool]:
        return lambda low, high: all(high < s[0] for k, s in known.items() if k != lid)

    row(
        "Dyna-Q+ converges in the fewest real steps (D-14)",
        values("dyna_q_plus", "convergence_steps_mean"),
        below_all("dyna_q_plus"),
    )
    row(
        "Q(lambda) converges in fewer steps than Q-learning",
        values("q_lambda", "convergence_steps_mean"),
        lambda low, high: "q_learning" in known and high < known["q_learning"][0],
    )
    row(
        "Q-learning converges in the most steps",
        values("q_learning", "convergence_steps_mean"),
        lambda low, high: all(low > s[1] for k, s in known.items() if k != "q_learning"),
    )
    row(
        "Dyna-Q+ MSE below 0.01",
        values("dyna_q_plus", "mse_mean"),
        lambda low, high: high < 0.01,
    )
    row(
        "Q-learning MSE above 0.015",
        values("q_learning", "mse_mean"),
        lambda low, high: low > 0.015,
    )
    row(
        "Q(lambda) MSE above 0.02",
        values("q_lambda", "mse_mean"),
        lambda low, high: low > 0.02,
    )
    row(
        "Dyna-Q+ learns the paper's policy (Fig. 7)",
        values("dyna_q_plus", "policy_agreement"),
        lambda low, high: low >= 16,
    )
    for lid, state in (("q_learning", "learn|absent|off"), ("q_lambda", "play|absent|off")):
        # The paper's classical learners each get exactly one state wrong: the fraction of runs
        # in which that is so (a mean of 0/1 over the runs' summaries), in most runs.
        exact = [float(w == [state]) for w in values(lid, "wrong_states")]
        row(
            f"{lid} wrong only in {state} (fraction of runs)",
            exact,
            lambda low, high: low >= 0.5,
        )
    first = [next(iter(s["wellbeing"].values())) for s in summaries]
    last = [list(s["wellbeing"].values())[1] for s in summaries]
    row(
        "Wellbeing mostly below 30 while naive (first window)",
        first,
        lambda low, high: high < 30,
    )
    row(
        "Wellbeing 60-85 once learnt (last window)",
        last,
        lambda low, high: low >= 60 and high <= 85,
    )
    return rows


#: Each claim's short id (``claims.json``'s ``id``; a calibration file names its targets by it).
CLAIM_IDS: dict[str, str] = {
    "Dyna-Q+ converges in the fewest real steps (D-14)": "fig5_steps_dyna_fewest",
    "Q(lambda) converges in fewer steps than Q-learning": "fig5_steps_qlambda_lt_qlearning",
    "Q-learning converges in the most steps": "fig5_steps_qlearning_most",
    "Dyna-Q+ MSE below 0.01": "fig5_mse_dyna",
    "Q-learning MSE above 0.015": "fig5_mse_qlearning",
    "Q(lambda) MSE above 0.02": "fig5_mse_qlambda",
    "Dyna-Q+ learns the paper's policy (Fig. 7)": "fig7_dyna_policy",
    "q_learning wrong only in learn|absent|off (fraction of runs)": "vi_qlearning_one_wrong_state",
    "q_lambda wrong only in play|absent|off (fraction of runs)": "vi_qlambda_one_wrong_state",
    "Wellbeing mostly below 30 while naive (first window)": "fig8a_naive",
    "Wellbeing 60-85 once learnt (last window)": "fig8b_learnt",
}


#: The paper's figure for each claim (§VI), as the claims table prints it.
PAPER_FIGURES: dict[str, object] = {
    "fig5_steps_dyna_fewest": 46,
    "fig5_steps_qlambda_lt_qlearning": 68,
    "fig5_steps_qlearning_most": 75,
    "fig5_mse_dyna": "< 0.01",
    "fig5_mse_qlearning": "> 0.015",
    "fig5_mse_qlambda": "> 0.02",
    "fig7_dyna_policy": 16,
    "vi_qlearning_one_wrong_state": 1.0,
    "vi_qlambda_one_wrong_state": 1.0,
    "fig8a_naive": "< 30",
    "fig8b_learnt": "60-85",
}


#: Why a claim may fail in simulation: the decisions that govern it (docs/model.md). The report
#: prints this beside every claim the default reading does not reproduce.
CAUSES: dict[str, str] = {
    "steps": (
        "Steps to converge count real executions of (s, a*) until Q(s, a*) settles (D-14). "
        "Q-learning and Q(λ) share α = 1/n(s,a) (D-10) and, in `shared` mode (D-13), the same "
        "transitions; Watkins's cut zeroes Q(λ)'s traces after every exploratory action, which "
        "is most actions at the printed temperatures (D-9), so the two series stay close."
    ),
    "mse": (
        "D-14's MSE is in squared reward units. Eq. 9's reward is a deficit change per second, "
        "so its scale is set by the behaviours' durations (D-5, not in the paper) and by how "
        "effects combine with the drift (D-4, D-16); the series starts at q_init = 0 (D-15). "
        "A fixed bound such as 0.01 depends on all of these."
    ),
    "policy": (
        "The best behaviour in a state depends on how effects combine with the drift (D-4: under "
        "`add` at most two drives can be held at ideal; under `replace` sleep outscores the "
        "Fig. 7 actions in most states) and on how long the robot explores: with dr = −0.002 "
        "(D-9) the temperature is still ≈ 13.5 after 1000 actions in a state."
    ),
    "naive": (
        "Under `replace` (D-4) and per-second drift (D-16) even near-random behaviour keeps "
        "most drives near ideal, so wellbeing is high from the first hours."
    ),
    "learnt": (
        "docs/model.md D-4: under `add` no share of time among the behaviours holds more "
        "than two of the four drives at ideal, so long-run wellbeing cannot pass about 50; "
        "under `replace` and D-16 sleep alone keeps all four near ideal and wellbeing "
        "saturates near 100. The paper's 60–85 lies between the readings."
    ),
}


def cause_of(claim: str) -> str:
    """The key of the :data:`CAUSES` entry that explains ``claim``."""
    for key, word in (("mse", "MSE"), ("steps", "steps"), ("naive", "naive"), ("learnt", "learnt")):
        if word in claim:
            return key
    return "policy"


def paper_interval(paper: object) -> tuple[float, float] | None:
    """The paper's figure as an interval for the mean ("< 0.01", "60-85", 46)."""
    if isinstance(paper, int | float):
        return float(paper), float(paper)
    text = str(paper).replace(" ", "")
    if text.startswith("<"):
        return -math.inf, float(text[1:])
    if text.startswith(">"):
        return float(text[1:]), math.inf
    if "-" in text:
        low, high = text.split("-")
        return float(low), float(high)
    return None


def closeness(row: Mapping[str, Any]) -> float:
    """How far a row's mean is from the paper's figure, relative to it (0 inside a bound)."""
    target, mean = paper_interval(row["paper"]), row["ours_mean"]
    if target is None or mean is None:
        return math.inf
    low, high = target
    gap = max(low - mean, mean - high, 0.0)
    scale = max(abs(v) for v in target if math.isfinite(v)) or 1.0
    return gap / scale


def verdicts(table: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per claim (in table order): the default reading's row, the readings that reproduce it and,
    when none does, the reading whose mean comes closest to the paper's figure."""
    claims_in_order = list(dict.fromkeys(r["claim"] for r in table))
    out = []
    for claim in claims_in_order:
        rows = [r for r in table if r["claim"] == claim]
        base = next((r for r in rows if r["reading"] == "default"), rows[0])
        holding = [r["reading"] for r in rows if r["holds"]]
        # Only a reading strictly nearer the paper than the default counts as closest.
        nearer = [r for r in rows if closeness(r) < closeness(base)]
        closest = min(nearer, key=closeness)["reading"] if nearer else None
        out.append({"claim": claim, "row": base, "holding": holding, "closest": closest})
    return out
