"""Name → Scene class registry with a decorator for registration."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from sim.errors import UnknownScene
from sim.scenes.base import Scene

_SCENES: dict[str, type[Scene]] = {}
S = TypeVar("S", bound=type[Scene])


def register_scene(name: str) -> Callable[[S], S]:
    """Class decorator: `@register_scene("block_picking")`."""

    def deco(cls: S) -> S:
        if name in _SCENES and _SCENES[name] is not cls:
            raise ValueError(f"scene {name!r} registered twice")
        cls.name = name
        _SCENES[name] = cls
        return cls

    return deco


def scene_names() -> list[str]:
    return sorted(_SCENES)


def get_scene(name: str) -> type[Scene]:
    try:
        return _SCENES[name]
    except KeyError:
        raise UnknownScene(f"unknown scene {name!r}; known scenes: {', '.join(scene_names()) or '(none)'}") from None
