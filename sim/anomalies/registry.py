"""The anomaly table: `@register_anomaly(name, cls=...)` registers a type with typed, ranged parameters.

An anomaly type is a function `apply(bs, rng, **args) -> Injected` that changes the simulation at once (and
may leave an Effect that ends later, e.g. a noise window). Classes follow the paper (Table 2): predictable,
recoverable, complex. Parameters are the bus's ParamSpec (shared.params builds and checks them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from shared.messages import ParamSpec
from shared.params import check_names, check_values, description
from sim.errors import InjectionRefused, ParamError

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

CLASSES = ("predictable", "recoverable", "complex")


@dataclass
class Effect:
    """Something an injection leaves running: end() is called once sim time reaches `until`.

    end() may return a later time to be called again then (e.g. pads not clear of the object yet).
    """

    until: float
    end: Callable[[], float | None]


@dataclass
class Injected:
    """What an anomaly did: the object it concerns, its magnitudes, and what it leaves running.

    `concerns`: every object the anomaly is about (an obstacle and what it obstructs, say), for pairing a
    detection with it; empty means just `object` (or, with no object, the whole view, as sensor noise).
    """

    object: str | None
    details: dict
    effect: Effect | None = None
    applied: bool = True
    concerns: tuple[str, ...] = ()

    def objects(self) -> list[str]:
        return list(dict.fromkeys(self.concerns)) or ([self.object] if self.object else [])


@dataclass(frozen=True)
class AnomalyType:
    name: str
    cls: str
    description: str
    params: tuple[ParamSpec, ...]  # an object parameter left out (None) stands for a default choice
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
                    "range": [p.minimum, p.maximum],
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
    params: tuple[ParamSpec, ...] = (),
    applicable: Callable[[SimBrainstem], str | None] = _always,
    free_object: bool = False,
) -> Callable[[Callable[..., Injected]], Callable[..., Injected]]:
    """Function decorator: `@register_anomaly("object_displacement", cls="predictable")`."""
    if cls not in CLASSES:
        raise ValueError(f"anomaly class must be one of {CLASSES}, got {cls!r}")

    def deco(fn: Callable[..., Injected]) -> Callable[..., Injected]:
        if name in ANOMALIES and ANOMALIES[name].apply is not fn:
            raise ValueError(f"anomaly {name!r} registered twice")
        ANOMALIES[name] = AnomalyType(name, cls, description(fn), params, fn, applicable, free_object)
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
    w = bs.world
    try:
        check_names(at.params, params, at.name)
        why = at.applicable(bs)
        if why:
            raise InjectionRefused(f"{at.name} does not apply to scene {bs.scene.name}: {why}")
        args = check_values(at.params, params, at.name, w.objects)
    except ParamError as e:
        raise InjectionRefused(e.reason) from None
    for p in at.params:
        v = args[p.name]
        if p.type == "object" and at.free_object and v is not None and v not in w.free:
            raise InjectionRefused(f"{at.name} needs a free (movable) object; {v} is fixed in place")
    return args


def rounded(v: np.ndarray | list) -> list[float]:
    return [round(float(x), 4) for x in v]
