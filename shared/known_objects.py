"""The objects the brain can name: a file (shared/known_objects.json, or FB_KNOWN_OBJECTS) of names, colours,
sizes and shapes, the same for every task and extended by a user with a line per object.

It is the workcell's configuration, not a scene's: it lists every object FrankenBot has been taught, whether or
not it is on the table now, and it never changes while a task runs. What is on the table the brain learns from
perception; which of these objects a task is about, from its instruction.
"""

from __future__ import annotations

import json
import re
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from shared.errors import ConfigError

DEFAULT_PATH = Path(__file__).with_name("known_objects.json")
Rgb = tuple[float, float, float]
Half = tuple[float, float, float]


class Part(BaseModel):
    """A differently coloured part of an object that perception locates it by (a drawer's handle)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    rgb: Rgb
    half: Half


class KnownObject(BaseModel):
    """One object perception can name: its colour and size as it stands on the table, and how it is located."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str = Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=40)
    kind: Literal["object", "container", "button", "drawer", "port"] = Field(
        description="object: loose, graspable; the rest are fixtures standing on the table"
    )
    rgb: Rgb = Field(description="material colour, each channel 0-1")
    half: Half = Field(description="half extents (m) of its box standing as it is meant to")
    locate: Literal["centre", "opening", "handle", "top"] = Field(
        description="the point perception reports: its centre, a container's opening, a fixture's handle or top"
    )
    rest_top: float = Field(gt=0, description="the height of its top standing on the table (m)")
    half_z: float = Field(ge=0, description="what is subtracted from the top seen for a centre or a handle (m)")
    fixed: bool = Field(default=False, description="a fixture: it stands on the table, its top never rises")
    part: Part | None = Field(default=None, description="the part perception locates it by (a drawer's handle)")
    body: Part | None = Field(
        default=None,
        description="the rest of it, in a colour of its own (a drawer's cabinet, a button's housing): perception "
        "counts what it sees of it as this object's, never as something unknown",
    )


class Surface(BaseModel):
    """The workcell's table top, as calibrated: its colour is perception's white-balance reference."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    rgb: tuple[float, float, float] = Field(description="the table top's material colour (0-1)")


class KnownObjects(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)
    comment: str = Field(default="", alias="$comment")
    table: Surface
    objects: list[KnownObject]

    def names(self) -> list[str]:
        return [o.name for o in self.objects]

    def get(self, name: str) -> KnownObject | None:
        return next((o for o in self.objects if o.name == name), None)

    def named_in(self, text: str) -> list[str]:
        """The known objects a text names (a task's instruction), in the file's order."""
        return [o.name for o in self.objects if re.search(rf"\b{re.escape(o.name)}\b", text)]


def parse(text: str, source: str = "known objects") -> KnownObjects:
    """The file's objects, or ConfigError saying what is wrong with it (names must be unique)."""
    try:
        known = KnownObjects.model_validate(json.loads(text))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{source}: not JSON: {exc}") from None
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"{source}: {exc.error_count()} error(s), the first at {where}: {first['msg']}") from None
    names = known.names()
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"{source}: objects named twice: {', '.join(twice)}")
    return known


@lru_cache(maxsize=4)
def load(path: Path | None = None) -> KnownObjects:
    """The known objects from path (a service passes its FB_KNOWN_OBJECTS; None: shared/known_objects.json)."""
    path = path or DEFAULT_PATH
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"known objects file {path}: {exc.strerror}") from None
    return parse(text, f"known objects file {path}")
