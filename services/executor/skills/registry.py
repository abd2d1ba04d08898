"""The skill table: `@skill(name, *params)` registers a skill's start function under its bus spec.

A start function `(arm, **args)` validates synchronously (SkillRefused with a reason, before anything moves) and
returns a generator that yields requests (a primitive, or LOOK; see arm.py), is sent their replies, and returns
Done, (status, reason, data). The first paragraph of its docstring is the skill's description: what the planner
is told the skill does.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Generator
from dataclasses import dataclass
from typing import Any, TypeVar

from shared.errors import ParamError, SkillRefused
from shared.messages import ParamSpec, SkillSpec
from shared.params import check_params, description, entity

# A skill generator yields requests, is sent their replies (arm.py) and returns (status, reason, data).
Done = tuple[str, str, dict]
SkillGen = Generator[Any, Any, Done]
Start = TypeVar("Start", bound=Callable[..., SkillGen])

OBJECT = entity()  # the scene object a skill works on


@dataclass(frozen=True)
class Skill:
    """A registered skill: what the bus and the planner know of it (`spec`), and how it starts."""

    spec: SkillSpec
    start: Callable[..., SkillGen]  # (arm, **validated params) -> generator; may raise SkillRefused

    @property
    def name(self) -> str:
        return self.spec.name


SKILLS: dict[str, Skill] = {}


def skill(name: str, *params: ParamSpec) -> Callable[[Start], Start]:
    """Function decorator: `@skill("lift", number("height", 0.15, "rise (m)"))` on a function documented
    "Raise the tool straight up."."""

    def register(start: Start) -> Start:
        if name in SKILLS and SKILLS[name].start is not start:
            raise ValueError(f"skill {name!r} registered twice")
        spec = SkillSpec(name=name, description=description(start), params=list(params))
        SKILLS[name] = Skill(spec, start)
        return start

    return register


def skill_specs() -> list[SkillSpec]:
    """Every skill's bus spec, in the order they were registered."""
    return [s.spec for s in SKILLS.values()]


def validate_params(s: Skill, params: dict, objects: Collection[str]) -> dict:
    """Check params against the skill's spec; the full argument dict with defaults filled in, or SkillRefused."""
    try:
        return check_params(s.spec.params, params, f"skill {s.name!r}", objects)
    except ParamError as e:
        raise SkillRefused(e.reason) from None


def ok(data: dict | None = None) -> Done:
    return ("succeeded", "", data or {})


def fail(reason: str, data: dict | None = None) -> Done:
    return ("failed", reason, data or {})


def in_range(name: str, v: float, lo: float, hi: float, unit: str = "m") -> None:
    """SkillRefused unless lo <= v <= hi: a skill's own range check, once its other checks have passed."""
    if not lo <= v <= hi:
        raise SkillRefused(f"{name}={v:g} {unit} is out of range [{lo:g}, {hi:g}] {unit}")
