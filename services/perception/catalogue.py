"""The workcell's object catalogue: what the RGB-D pipeline may know of each object before it sees it.

Per object: its name, colour (rgba) and size (half extents), as a real workcell is configured, plus, for a
fixture whose reference part has a colour of its own (the drawer's dark handle on its white front), that
part's colour and size. The pipeline's catalogue is the known-objects file (shared/known_objects.json:
`from_known`), the same for every scene (the simulator checks the file against its objects:
sim.perception.catalogue_entry). Nothing here says where anything is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared import known_objects
from shared.known_objects import KnownObject


@dataclass(frozen=True)
class Part:
    """A differently coloured part of an object that perception locates it by (a drawer's handle)."""

    name: str
    rgba: tuple[float, float, float]
    half: tuple[float, float, float]


@dataclass(frozen=True)
class Entry:
    name: str
    rgba: tuple[float, float, float]
    half: tuple[float, float, float]  # bounding half extents (m)
    locate: str  # "centre" | "opening" | "handle" | "top" (geometry.py)
    rest_top: float  # height of its top standing on the table as it is meant to (m)
    half_z: float  # what geometry.describe subtracts from the top for "centre" / "handle"
    part: Part | None = None
    fixed: bool = False  # a fixture: it stands on the table, so its top never rises above rest_top
    body: Part | None = None  # the rest of it in a colour of its own (a drawer's cabinet): its, never unknown

    @property
    def max_extent(self) -> float:
        """The longest top-face extent it can show, any way up, with a margin for mixed edge pixels (m)."""
        hx, hy, hz = self.half
        return 2.0 * float(np.sqrt(hx * hx + hy * hy + hz * hz)) * 1.05 + 0.012


def from_known(k: KnownObject) -> Entry:
    """The catalogue entry of one known object (shared.known_objects)."""
    part = Part(k.part.name, k.part.rgb, k.part.half) if k.part is not None else None
    body = Part(k.body.name, k.body.rgb, k.body.half) if k.body is not None else None
    return Entry(k.name, k.rgb, k.half, k.locate, k.rest_top, k.half_z, part, fixed=k.fixed, body=body)


def known_catalogue(path: Path | None = None) -> list[Entry]:
    """Every object of the known-objects file, as the pipeline's catalogue."""
    return [from_known(k) for k in known_objects.load(path).objects]
