"""Each learner's loss from a world's first setting, and the pairs the headline leaves out:
paired over the learning households, from the curves (minisim.studies.robustness.degradation)."""

from __future__ import annotations

import pytest

from minisim.studies.robustness import degradation


def _curve(cell: int, learner: str, seed: int, h: float, value: float) -> dict:
    return {"world": "w", "cell": cell, "learner": learner, "seed": seed, "checkpoint_h": h,
            "greedy_value": value}  # fmt: skip


CELLS = [
    {"world": "w", "cell": 0, "settings": {"miss_rate": 0}, "oracle": {"value": 40.0}},
    {"world": "w", "cell": 1, "settings": {"miss_rate": 0.3}, "oracle": {"value": 35.0}},
    {"world": "other", "cell": 0, "settings": {"miss_rate": 0}, "oracle": {"value": 1.0}},
]
FINAL = {  # (cell, learner) -> the final values of households 11 and 12
    (0, "a"): (30.0, 32.0),
    (1, "a"): (27.0, 30.0),
    (0, "b"): (31.0, 31.0),
    (1, "b"): (31.0, 31.0),
    (0, "c"): (29.0, 33.0),
    (1, "c"): (26.0, 28.0),
}
CURVES = [
    row
    for (cell, lid), (v11, v12) in FINAL.items()
    for row in (
        _curve(cell, lid, 11, 0.0, 0.0),  # an early checkpoint: not the final value
        _curve(cell, lid, 11, 4.0, v11),
        _curve(cell, lid, 12, 4.0, v12),
        _curve(cell, lid, 12, 0.0, 5.0),
    )
] + [_curve(0, "a", 11, 4.0, 99.0) | {"world": "other"}]


def test_final_values_take_each_households_last_checkpoint_of_the_world():
    values = degradation.final_values(CURVES, "w")
    assert values[(0, "a")] == {11: 30.0, 12: 32.0} and values[(1, "c")] == {11: 26.0, 12: 28.0}


def test_losses_are_paired_per_household_from_the_first_setting():
    (row,) = degradation.losses(CELLS, CURVES, "w", ["a", "b", "c"])
    assert row["cell"] == 1 and row["oracle"] == -5.0
    assert row["a"]["mean"] == pytest.approx(-2.5) and row["a"]["households"] == 2  # -3, -2
    assert row["b"]["mean"] == 0.0 and row["b"]["ci"] == [0.0, 0.0]  # no spread: exact
    assert row["c"]["mean"] == pytest.approx(-4.0)  # -3, -5
    assert degradation.losses(CELLS, CURVES, "other", ["a"]) == []  # one setting: nothing


def test_pairs_leave_out_the_reference_and_are_regret_differences():
    found = degradation.pairs(CELLS, CURVES, "w", ["a", "b", "c"], reference="a")
    assert [(p["cell"], p["a"], p["b"]) for p in found] == [(0, "b", "c"), (1, "b", "c")]
    # regret b - regret c = value c - value b: cell 0 (29 - 31, 33 - 31) -> 0; cell 1 -> -4
    assert found[0]["mean"] == pytest.approx(0.0) and found[1]["mean"] == pytest.approx(-4.0)


def test_the_report_section_names_the_first_setting_and_every_learner():
    lines = degradation.markdown(CELLS, CURVES, "w", ["a", "b", "c"], reference="a")
    text = "\n".join(lines)
    assert "### How much each learner loses from `miss_rate=0`" in text
    assert "| miss_rate=0.3 | −5.0 | −2.5 " in text
    assert "| miss_rate=0.3 | b − c | −4.0 " in text
