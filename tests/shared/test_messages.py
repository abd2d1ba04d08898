"""Every registered bus message: unique schema, self-describing JSON Schema, JSON round trip, frozen, strict."""

from __future__ import annotations

import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import pytest
from pydantic import BaseModel, ValidationError

from shared import messages
from shared.messages import FoxgloveTime, Message, ParamSpec, SkillSpec, message_type, message_types
from shared.program import HetProgram, parse_het

# Values for fields whose validators the generic sample would not satisfy: one trigger, the event one (never `after`).
OVERRIDES: dict[str, dict[str, Any]] = {
    "InjectSpec": {"at_s": None, "after": None, "on": "region", "count": 2},
    "Perturb": {
        "table_rgb": (0.3, 0.3, 0.35),
        "lighting": 0.5,
        "light_azimuth_deg": 30.0,
        "colour_jitter": 0.1,
        "camera_error_cm": 1.0,
        "camera_error_deg": 1.0,
        "friction_scale": 0.8,
        "mass_scale": 2.0,
        "size_scale": 1.1,
        "distractors": 2,
    },
}


def _sample_value(annotation: Any) -> Any:
    """A value of `annotation` that validates, for building a sample of any message."""
    origin, args = get_origin(annotation), get_args(annotation)
    if annotation is Any:
        return "any"
    if origin is Literal:
        return args[0]
    if origin in (Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        return _sample_value(non_none[0])
    if origin is Annotated:  # a constrained type: its base's sample (OVERRIDES gives one in range where needed)
        return _sample_value(args[0])
    if origin is tuple:
        return tuple(_sample_value(a) for a in args)
    if origin is list:
        return [_sample_value(args[0])]
    if origin is dict:
        key = get_args(args[0])[0] if get_origin(args[0]) is Literal else "k"
        return {key: _sample_value(args[1])}
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return sample(annotation)
    if annotation is bool:
        return True
    if annotation is int:
        return 7
    if annotation is float:
        return 0.25
    if annotation is str:
        return "sample"
    raise AssertionError(f"no sample for {annotation!r}: add one to OVERRIDES")


SAMPLE_PARAMS = [
    ParamSpec(name="object", type="object"),
    ParamSpec(name="h", type="float"),
    ParamSpec(name="n", type="int"),
    ParamSpec(name="b", type="bool"),
]
SAMPLE_PROGRAM = """
@monitor(every=0.1)
def gone():
    return not visible("red")

@handler(gone)
def look_again():
    grasp("red", 0.1, 2, True)

def main():
    for _ in range(2):
        if holding("red"):
            grasp("red", h=0.1, n=2, b=True)
"""


def sample(model: type[BaseModel]) -> BaseModel:
    """A model instance with every field set (optional ones too), so the round trip covers them all."""
    if model is HetProgram:
        return parse_het(SAMPLE_PROGRAM, [SkillSpec(name="grasp", description="grasp", params=SAMPLE_PARAMS)])
    values = {name: _sample_value(field.annotation) for name, field in model.model_fields.items()}
    values.update(OVERRIDES.get(getattr(model, "SCHEMA", "") or model.__name__, {}))
    return model(**values)


TYPES = message_types()


def test_registry_holds_the_messages_defined_in_the_module() -> None:
    defined = {
        cls
        for cls in vars(messages).values()
        if isinstance(cls, type) and issubclass(cls, Message) and cls is not Message
    }
    assert defined == set(TYPES.values())
    assert len(TYPES) >= 30


def test_schema_names_are_unique() -> None:
    assert len({cls.SCHEMA for cls in TYPES.values()}) == len(TYPES)
    assert all(name == cls.SCHEMA for name, cls in TYPES.items())


def test_a_second_model_with_a_used_schema_name_is_refused() -> None:
    with pytest.raises(TypeError, match="used twice"):

        class Again(Message):
            SCHEMA = "fb.TaskEvent"

    assert message_types()["fb.TaskEvent"] is messages.TaskEvent


def test_a_model_without_schema_is_refused() -> None:
    with pytest.raises(TypeError, match="must set SCHEMA"):

        class Nameless(Message):
            x: int = 0


@pytest.mark.parametrize("name", sorted(TYPES))
def test_json_schema_title_is_the_schema_name(name: str) -> None:
    cls = TYPES[name]
    schema = cls.json_schema()
    assert schema["title"] == cls.SCHEMA == name
    assert cls.schema_id() in schema["$comment"]
    assert schema["type"] == "object"
    assert set(schema["properties"]) == set(cls.model_fields)


@pytest.mark.parametrize("name", sorted(TYPES))
def test_round_trip_through_bytes(name: str) -> None:
    cls = TYPES[name]
    msg = sample(cls)
    raw = msg.to_bytes()
    assert isinstance(raw, bytes)
    back = cls.model_validate_json(raw)
    assert back == msg
    assert back.to_bytes() == raw


@pytest.mark.parametrize("name", sorted(TYPES))
def test_messages_are_frozen(name: str) -> None:
    msg = sample(TYPES[name])
    field = next(iter(type(msg).model_fields))
    with pytest.raises(ValidationError):
        setattr(msg, field, getattr(msg, field))


@pytest.mark.parametrize("name", sorted(TYPES))
def test_extra_fields_are_rejected(name: str) -> None:
    cls = TYPES[name]
    data = sample(cls).model_dump(mode="json")
    data["surprise"] = 1
    with pytest.raises(ValidationError, match="surprise"):
        cls.model_validate(data)


@pytest.mark.parametrize("name", sorted(TYPES))
def test_message_type_lookup(name: str) -> None:
    cls = TYPES[name]
    assert message_type(cls.schema_id()) is cls
    assert message_type(cls.SCHEMA) is cls
    assert message_type(f"{cls.SCHEMA}/{cls.VERSION + 1}") is None


def test_message_type_unknown() -> None:
    assert message_type("fb.NoSuchThing/1") is None
    assert message_type("") is None
    assert message_type("fb.TaskEvent/1/2") is None


def test_program_message_carries_a_program() -> None:
    msg = sample(messages.ProgramMessage)
    back = messages.ProgramMessage.model_validate_json(msg.to_bytes())
    assert back.program is not None and back.program == msg.program  # the whole tree survives JSON
    skills = [n for n in back.program.nodes.values() if n.kind == "skill"]
    keyword_call = next(n for n in skills if n.line == 13)
    assert keyword_call.args == {"object": "red", "h": 0.1, "n": 2, "b": True}
    assert [type(v) for v in keyword_call.args.values()] == [str, float, int, bool]
    assert [m.name for m in back.program.monitors] == ["gone"] and set(back.program.handlers) == {"gone"}


def test_diagnosis_must_say_why() -> None:
    with pytest.raises(ValidationError):
        messages.Diagnosis(action="retry", reason="  ")


@pytest.mark.parametrize(
    ("t", "sec", "nsec"),
    [(0.0, 0, 0), (1.5, 1, 500_000_000), (1.9999999999, 2, 0), (1_700_000_000.25, 1_700_000_000, 250_000_000)],
)
def test_foxglove_time_from_seconds(t: float, sec: int, nsec: int) -> None:
    ft = FoxgloveTime.from_seconds(t)
    assert (ft.sec, ft.nsec) == (sec, nsec)
    assert 0 <= ft.nsec < 1_000_000_000
