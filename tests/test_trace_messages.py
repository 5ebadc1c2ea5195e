"""The trace's Struct-built messages (minisim.trace.messages) are the messages of their schemas."""

from __future__ import annotations

import orjson
import pytest
from hypothesis import given
from hypothesis import strategies as st

from minisim.trace import messages as msg
from minisim.trace import schemas as sc

STEP = sc.learners_step_schema(["q_learning", "dyna_q_plus"])
# Keys from a scenario need not be Python names: a learner [learners.my-q], a person "Ana María".
ODD = sc.learners_step_schema(["my-q", "class", "_private", "field_7", "Ana María"])
CASES = [
    (msg.DrivePoint, sc.DRIVES_SCHEMA),
    (msg.StimuliPoint, sc.STIMULI_SCHEMA),
    (msg.Motivations, sc.MOTIVATIONS_SCHEMA),
    (msg.Behaviour, sc.BEHAVIOUR_SCHEMA),
    (msg.Perception, sc.PERCEPTION_SCHEMA),
    (msg.QTableRow, sc.QTABLE_SCHEMA["properties"]["rows"]["items"]),
    (msg.Stats, sc.overview_schema([])["properties"]["wellbeing"]),
    (msg.Shares, sc.overview_schema([])["properties"]["share"]),
    (msg.PerceptionErrors, sc.overview_schema([])["properties"]["perception"]),
    (msg.LearnerPeriod, sc.LEARNERS_OVERVIEW_SCHEMA),
    (
        msg.people_struct(["Ana María", "Luis"]),
        sc.overview_schema(["Ana María", "Luis"])["properties"]["people"],
    ),
    (msg.BehaviourEnd, sc.BEHAVIOUR_SCHEMA["properties"]["ended"]),
    (msg.Update, sc.UPDATE_SCHEMA),
    (msg.struct_of(STEP), STEP),
    (msg.struct_of(ODD), ODD),
]


@pytest.mark.parametrize(("struct", "schema"), CASES)
def test_fields_are_the_schema_properties_in_order(struct, schema):
    assert struct.__struct_encode_fields__ == tuple(schema["properties"])


def test_large_numbers_are_the_same_json_numbers_spelt_otherwise():
    big = msg.StimuliPoint(1e16, 2.5e20)
    assert msg.encode(big) == b'{"user":1e16,"music":2.5e20}'
    assert orjson.loads(msg.encode(big)) == orjson.loads(
        orjson.dumps({"user": 1e16, "music": 2.5e20})
    )


# Below 1e16 in magnitude (drives, stimuli and motivations are 0-200): above, msgspec spells
# the same number 1e16 where orjson spells it 1e+16.
VALUE = st.one_of(
    st.floats(min_value=-1e16, max_value=1e16, exclude_min=True, exclude_max=True),
    st.integers(-(2**53), 2**53),
    st.booleans(),
    st.text(max_size=12),
)


@pytest.mark.slow
@pytest.mark.parametrize(("struct", "schema"), CASES)
@given(data=st.data())
def test_a_message_encodes_as_the_dict_with_the_same_keys(struct, schema, data):
    keys = list(schema["properties"])
    values = [data.draw(VALUE) for _ in keys]
    expected = orjson.dumps(dict(zip(keys, values, strict=True)))
    assert msg.encode(struct(*values)) == expected
    # A batch: one line per message, newlines inside strings escaped.
    batch = [struct(*values), struct(*reversed(values))]
    assert msg.json_lines(batch) == [
        expected,
        orjson.dumps(dict(zip(keys, reversed(values), strict=True))),
    ]


def _same_double(a: float, b: float) -> bool:
    return orjson.dumps(a) == orjson.dumps(b)  # -0.0 and 0.0 apart


# Halves at the 9th decimal (where half-to-even decides), around the float path's limit
# (2**51 / 1e9), beyond it, and whatever hypothesis finds.
HALVES = [(k + 0.5) / 1e9 for k in range(-3, 3)] + [2.5e-9, 0.5e-9, -1.5e-9, 12.0000000005]
EDGES = [2.25e6, 2.251799813685248e6, 2.2517998136852485e6, -2.2517998136852485e6, 1e12, -0.0]


@pytest.mark.parametrize("x", HALVES + EDGES)
def test_nine_decimals_is_round_to_nine_decimals(x):
    assert _same_double(msg.nine_decimals(x), round(x * 1e9) / 1e9)


@given(st.floats(min_value=-1e13, max_value=1e13, allow_nan=False))
def test_nine_decimals_is_round_to_nine_decimals_anywhere(x):
    assert _same_double(msg.nine_decimals(x), round(x * 1e9) / 1e9)
