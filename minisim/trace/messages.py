"""The trace's most frequent messages as msgspec Structs made from their JSON schemas.

A Struct is built and encoded to JSON in C: in a micro-benchmark a drive point cost a fifth
of a dict passed to ``orjson.dumps`` when a batch of them is built with ``map`` and encoded
with :func:`json_lines` (one call, one line per message), and a single message half (in the
whole writer the gain was smaller: about 1% of its instructions for five topics). The fields,
their names and their order are the schema's properties (:mod:`.schemas`, the one source), so
the bytes are those of the dict with the same keys (for numbers below 1e16 in magnitude, as
these are: above, msgspec writes ``1e16`` where orjson writes ``1e+16``, the same number).
"""

from __future__ import annotations

import keyword
from typing import Any

import msgspec

from minisim.trace import schemas as sc


def struct_of(schema: dict[str, Any], name: str = "") -> type[msgspec.Struct]:
    """A Struct whose fields are the top-level properties of ``schema``, in its order (values
    are not checked: the writer builds them, the schema tests check the file). Build it with
    positional arguments: a key that is no Python identifier (a learner ``my-q``, a person
    ``Ana María``) gets a field name of its own and is renamed back on encoding."""
    name = name or schema["title"].rpartition(".")[2]
    keys = list(schema["properties"])
    fields: list[str] = []
    for i, key in enumerate(keys):
        plain = key.isidentifier() and not keyword.iskeyword(key) and not key.startswith("_")
        field = key if plain else f"field_{i}"
        while field in fields or (field != key and field in keys):
            field += "_"
        fields.append(field)
    rename = {f: k for f, k in zip(fields, keys, strict=True) if f != k}
    return msgspec.defstruct(name, [(f, Any) for f in fields], rename=rename or None, gc=False)


DrivePoint = struct_of(sc.DRIVES_SCHEMA)
StimuliPoint = struct_of(sc.STIMULI_SCHEMA)
Motivations = struct_of(sc.MOTIVATIONS_SCHEMA)
#: A ``/last_hour`` point without its clock (a stimuli point is a ``/stimuli`` message).
DrivesWindowPoint = struct_of(sc.LAST_HOUR_POINTS["drives"], "DrivesWindowPoint")
MotivationsWindowPoint = struct_of(sc.LAST_HOUR_POINTS["motivations"], "MotivationsWindowPoint")
Behaviour = struct_of(sc.BEHAVIOUR_SCHEMA)
Perception = struct_of(sc.PERCEPTION_SCHEMA)
BehaviourEnd = struct_of(sc.BEHAVIOUR_SCHEMA["properties"]["ended"], "BehaviourEnd")
#: One learner's update in a ``/learners/step`` message (whose Struct depends on the learners:
#: ``struct_of(schemas.learners_step_schema(learners))``).
Update = struct_of(sc.UPDATE_SCHEMA, "Update")

_ENCODER = msgspec.json.Encoder()
#: One message's JSON.
encode = _ENCODER.encode


#: 1.5 * 2**52: for |v| < 2**51, ``v + _MAGIC - _MAGIC`` is ``v`` rounded to an integer, half
#: to even (the sum's last bit is the units' place), in float arithmetic.
_MAGIC = 6755399441055744.0
_LIMIT = 2.0**51


def nine_decimals(x: float) -> float:
    """``round(x * 1e9) / 1e9``: the double nearest ``x`` to 9 decimals, as ``round(x, 9)``
    gives for these magnitudes, without building the integer ``round`` returns (a fifth of
    the time of ``round``, which stays for |x| >= 2**51 / 1e9, about 2.25e6)."""
    v = x * 1e9
    if -_LIMIT < v < _LIMIT:
        return (v + _MAGIC - _MAGIC) / 1e9
    return round(v) / 1e9


def json_lines(messages: list[msgspec.Struct]) -> list[bytes]:
    """Each message's JSON (JSON text never holds a raw newline: one line each)."""
    return _ENCODER.encode_lines(messages).split(b"\n")[:-1]


# The overview's messages (:mod:`.overview`), a period per Struct, built a column at a time.
_OVERVIEW = sc.overview_schema([])["properties"]
Stats = struct_of(_OVERVIEW["wellbeing"], "Stats")
Shares = struct_of(_OVERVIEW["share"], "Shares")
WithRobot = struct_of(_OVERVIEW["with_robot"], "WithRobot")
PerceptionErrors = struct_of(_OVERVIEW["perception"], "PerceptionErrors")
OverviewPeriod = struct_of(sc.overview_schema([]), "OverviewPeriod")
LearnerPeriod = struct_of(sc.LEARNERS_OVERVIEW_SCHEMA)


def people_struct(people: list[str]) -> type[msgspec.Struct]:
    """The overview's ``people`` object for these people (one share of time each)."""
    return struct_of(sc.overview_schema(people)["properties"]["people"], "People")


QTableRow = struct_of(sc.QTABLE_SCHEMA["properties"]["rows"]["items"], "QTableRow")
QTable = struct_of(sc.QTABLE_SCHEMA)
