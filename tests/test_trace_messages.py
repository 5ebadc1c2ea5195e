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
