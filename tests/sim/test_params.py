"""The one parameter check of skills and anomaly types (shared.params): names, required, defaults, types, ranges."""

from __future__ import annotations

import math

import pytest

from shared.messages import ParamSpec
from shared.params import check_names, check_params, check_values, description, entity, number
from sim.errors import ParamError

SPECS = (
    entity(),
    entity("other", "a second object", required=False),
    number("height", 0.1, "how high (m)", 0.0, 0.5),
    number("x"),
    ParamSpec(name="n", type="int", required=False, default=2, minimum=1, maximum=5),
    ParamSpec(name="flag", type="bool", required=False, default=False),
    ParamSpec(name="label", type="str", required=False, default="a"),
)
OBJECTS = ["red_block", "blue_block"]


def check(given: dict) -> dict:
    return check_params(SPECS, given, "skill 't'", OBJECTS)


def test_builders_make_the_bus_spec() -> None:
    assert number("x") == ParamSpec(name="x", type="float", required=True)
    assert number("h", 0.1, "m", 0.0, 1.0) == ParamSpec(
        name="h", type="float", required=False, default=0.1, description="m", minimum=0.0, maximum=1.0
    )
    assert entity() == ParamSpec(name="object", type="object", required=True, description="scene object name")


def test_defaults_fill_in_and_numbers_come_back_as_floats() -> None:
    args = check({"object": "red_block", "x": 1})
    assert args == {"object": "red_block", "other": None, "height": 0.1, "x": 1.0, "n": 2, "flag": False, "label": "a"}
    assert isinstance(args["x"], float)
    # None for a parameter whose default is None counts as not given.
    assert check({"object": "red_block", "x": 0, "other": None})["other"] is None


@pytest.mark.parametrize(
    "given, expect",
    [
        ({"object": "red_block", "x": 0, "speed": 1}, "unknown parameter(s) speed for skill 't' (parameters: object,"),
        ({"x": 0}, "skill 't' needs parameter 'object' (object)"),
        ({"object": None, "x": 0}, "parameter 'object' of skill 't' must be an object name, got None"),
        ({"object": "purple", "x": 0}, "unknown object 'purple' for skill 't'; objects it can name: red_block, blue"),
        ({"object": "red_block", "x": "left"}, "parameter 'x' of skill 't' must be a number, got str 'left'"),
        ({"object": "red_block", "x": True}, "must be a number, got bool True"),
        ({"object": "red_block", "x": math.nan}, "parameter 'x' of skill 't' must be a finite number, got nan"),
        (
            {"object": "red_block", "x": 0, "height": 0.6},
            "parameter 'height' of skill 't' = 0.6 is out of range [0, 0.5]",
        ),
        ({"object": "red_block", "x": 0, "n": 2.5}, "parameter 'n' of skill 't' must be an integer"),
        ({"object": "red_block", "x": 0, "n": 9}, "= 9 is out of range [1, 5]"),
        ({"object": "red_block", "x": 0, "flag": 1}, "parameter 'flag' of skill 't' must be true or false"),
        ({"object": "red_block", "x": 0, "label": 3}, "parameter 'label' of skill 't' must be text"),
    ],
)
def test_bad_arguments_are_refused_with_reasons(given: dict, expect: str) -> None:
    with pytest.raises(ParamError) as exc:
        check(given)
    assert expect in exc.value.reason


def test_names_and_values_are_two_halves() -> None:
    check_names(SPECS, {"object": "nope"}, "t")  # names only: the value is not looked at
    with pytest.raises(ParamError, match="unknown parameter"):
        check_names(SPECS, {"y": 0}, "t")
    assert check_values(SPECS, {"object": "red_block", "x": 0, "y": 0}, "t", OBJECTS)["x"] == 0.0  # values only


def test_description_is_the_docstrings_first_paragraph_on_one_line() -> None:
    def f() -> None:
        """Move the tool
        somewhere.

        Not this part."""

    assert description(f) == "Move the tool somewhere."
