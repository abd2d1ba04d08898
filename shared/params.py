"""What skills and anomaly types declare: their parameters (the bus's ParamSpec) and their description.

`number(...)` and `entity(...)` build the specs; `check_params(specs, given, owner, objects)` (or its two halves,
`check_names` and `check_values`) returns the full argument dict with defaults filled in, or raises ParamError,
which the skill and anomaly registries re-raise as SkillRefused and InjectionRefused. `description(fn)` is the
first paragraph of a registered function's docstring, the text the planner (or the injection API) shows.
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Callable, Collection, Mapping, Sequence

from shared.errors import ParamError
from shared.messages import ParamSpec


def description(fn: Callable[..., object]) -> str:
    """The first paragraph of fn's docstring, on one line."""
    return " ".join(inspect.cleandoc(fn.__doc__ or "").split("\n\n")[0].split())


def number(
    name: str,
    default: float | None = None,
    description: str = "",
    minimum: float | None = None,
    maximum: float | None = None,
) -> ParamSpec:
    """A float parameter; required when it has no default."""
    return ParamSpec(
        name=name,
        type="float",
        required=default is None,
        default=default,
        description=description,
        minimum=minimum,
        maximum=maximum,
    )


def entity(name: str = "object", description: str = "scene object name", required: bool = True) -> ParamSpec:
    """A parameter naming an object of the loaded scene (not required: None stands for a default choice)."""
    return ParamSpec(name=name, type="object", required=required, description=description)


def check_names(specs: Sequence[ParamSpec], given: Mapping[str, object], owner: str) -> None:
    """Every given name is a parameter of `owner` (e.g. "skill 'lift'")."""
    extra = sorted(set(given) - {p.name for p in specs})
    if extra:
        allowed = ", ".join(p.name for p in specs) or "none"
        raise ParamError(f"unknown parameter(s) {', '.join(extra)} for {owner} (parameters: {allowed})")


def check_values(
    specs: Sequence[ParamSpec], given: Mapping[str, object], owner: str, objects: Collection[str]
) -> dict[str, object]:
    """Each parameter's value (or its default) checked against its type and range; objects: the scene's names.

    A missing parameter, or None for one whose default is None, takes its default; numbers come back as floats.
    """
    args: dict[str, object] = {}
    for p in specs:
        v = given.get(p.name)
        if p.name not in given or (v is None and p.default is None and not p.required):
            if p.required:
                raise ParamError(f"{owner} needs parameter {p.name!r} ({p.type})")
            args[p.name] = p.default
            continue
        args[p.name] = _value(p, v, owner, objects)
    return args


def check_params(
    specs: Sequence[ParamSpec], given: Mapping[str, object], owner: str, objects: Collection[str]
) -> dict[str, object]:
    """check_names, then check_values: the full argument dict, or ParamError."""
    check_names(specs, given, owner)
    return check_values(specs, given, owner, objects)


def _value(p: ParamSpec, v: object, owner: str, objects: Collection[str]) -> object:
    what = f"parameter {p.name!r} of {owner}"
    if p.type == "object":
        if not isinstance(v, str):
            raise ParamError(f"{what} must be an object name, got {v!r}")
        if v not in objects:
            named = "objects it can name" if owner.startswith("skill") else "objects in this scene"
            raise ParamError(f"unknown object {v!r} for {owner}; {named}: {', '.join(objects)}")
        return v
    if p.type == "str":
        if not isinstance(v, str):
            raise ParamError(f"{what} must be text, got {type(v).__name__} {v!r}")
        return v
    if p.type == "bool":
        if not isinstance(v, bool):
            raise ParamError(f"{what} must be true or false, got {type(v).__name__} {v!r}")
        return v
    x: float
    if p.type == "int":
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            raise ParamError(f"{what} must be an integer, got {type(v).__name__} {v!r}")
        x = int(v)
    else:  # "float"
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ParamError(f"{what} must be a number, got {type(v).__name__} {v!r}")
        x = float(v)
        if not math.isfinite(x):
            raise ParamError(f"{what} must be a finite number, got {x}")
    lo = -math.inf if p.minimum is None else p.minimum
    hi = math.inf if p.maximum is None else p.maximum
    if not lo <= x <= hi:
        raise ParamError(f"{what} = {x:g} is out of range [{lo:g}, {hi:g}]")
    return x
