"""Anomaly registry: `@register_anomaly(name, cls=...)` types with typed, ranged parameters.

An anomaly type is a function `apply(bs, rng, **args) -> Injected` that changes the simulation
at once (and may leave an Effect that ends later, e.g. a noise window). Classes follow the paper
(Table 2): predictable, recoverable, complex. The ten types live in sim.anomaly_* modules,
imported at the bottom; sim.injection schedules them and writes the ground-truth labels.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.errors import InjectionRefused

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

CLASSES = ("predictable", "recoverable", "complex")


@dataclass(frozen=True)
class AParam:
    name: str
    type: str  # "float" | "object" (a present scene object's name, or None for the default)
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    description: str = ""


@dataclass
class Effect:
    """Something an injection leaves running: end() is called once sim time reaches `until`.

    end() may return a later time to be called again then (e.g. pads not clear of the object yet).
    """

    until: float
    end: Callable[[], float | None]


@dataclass
class Injected:
    """What an anomaly did: the object it concerns, its magnitudes, and what it leaves running."""

    object: str | None
    details: dict
    effect: Effect | None = None
    applied: bool = True


@dataclass(frozen=True)
class AnomalyType:
    name: str
    cls: str
    description: str
    params: tuple[AParam, ...]
    apply: Callable[..., Injected]
    applicable: Callable[[SimBrainstem], str | None]  # None, or why the scene does not allow it
    free_object: bool = False  # the object parameter must name a free (graspable) object
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "class": self.cls,
            "description": self.description,
            "parameters": [
                {
                    "name": p.name,
                    "type": p.type,
                    "default": p.default,
                    "range": [p.lo, p.hi],
                    "description": p.description,
                }
                for p in self.params
            ],
        }


ANOMALIES: dict[str, AnomalyType] = {}


def _always(bs: SimBrainstem) -> str | None:
    return None


def register_anomaly(
    name: str,
    cls: str,
    params: tuple[AParam, ...] = (),
    applicable: Callable[[SimBrainstem], str | None] = _always,
    free_object: bool = False,
) -> Callable[[Callable[..., Injected]], Callable[..., Injected]]:
    """Function decorator: `@register_anomaly("object_displacement", cls="predictable")`."""
    if cls not in CLASSES:
        raise ValueError(f"anomaly class must be one of {CLASSES}, got {cls!r}")

    def deco(fn: Callable[..., Injected]) -> Callable[..., Injected]:
        if name in ANOMALIES and ANOMALIES[name].apply is not fn:
            raise ValueError(f"anomaly {name!r} registered twice")
        doc = (fn.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        ANOMALIES[name] = AnomalyType(name, cls, doc, params, fn, applicable, free_object)
        return fn

    return deco


def anomaly_names() -> list[str]:
    return sorted(ANOMALIES)


def anomaly_specs() -> list[dict]:
    return [ANOMALIES[n].to_dict() for n in anomaly_names()]


def get_anomaly(name: object) -> AnomalyType:
    if not isinstance(name, str) or name not in ANOMALIES:
        raise InjectionRefused(f"unknown anomaly type {name!r}; known types: {', '.join(anomaly_names())}")
    return ANOMALIES[name]


def validate_args(at: AnomalyType, params: object, bs: SimBrainstem) -> dict:
    """Check params against the type and the loaded scene; the full argument dict, or InjectionRefused."""
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise InjectionRefused(f"params of {at.name} must be a mapping, got {type(params).__name__}")
    known = {p.name for p in at.params}
    extra = sorted(set(params) - known)
    if extra:
        allowed = ", ".join(sorted(known)) or "none"
        raise InjectionRefused(f"unknown parameter(s) {', '.join(extra)} for {at.name} (parameters: {allowed})")
    why = at.applicable(bs)
    if why:
        raise InjectionRefused(f"{at.name} does not apply to scene {bs.scene.name}: {why}")
    w = bs.world
    args: dict = {}
    for p in at.params:
        v = params.get(p.name, p.default)
        if p.type == "object":
            if v is not None:
                if not isinstance(v, str) or v not in w.objects:
                    raise InjectionRefused(
                        f"unknown object {v!r} for {at.name}; objects in this scene: {', '.join(w.objects)}"
                    )
                if at.free_object and v not in w.free:
                    raise InjectionRefused(f"{at.name} needs a free (movable) object; {v} is fixed in place")
        elif p.type == "float":
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise InjectionRefused(f"parameter {p.name!r} of {at.name} must be a number, got {v!r}")
            v = float(v)
            if not math.isfinite(v):
                raise InjectionRefused(f"parameter {p.name!r} of {at.name} must be a finite number, got {v}")
            if (p.lo is not None and v < p.lo) or (p.hi is not None and v > p.hi):
                raise InjectionRefused(
                    f"parameter {p.name!r} of {at.name} = {v:g} is out of range [{p.lo:g}, {p.hi:g}]"
                )
        args[p.name] = v
    return args


def rounded(v: np.ndarray | list) -> list[float]:
    return [round(float(x), 4) for x in v]


# The anomaly types register themselves on import.
from sim import anomaly_grasp, anomaly_objects, anomaly_obstacles, anomaly_perception  # noqa: E402,F401
