"""The workcell's object catalogue: what the RGB-D pipeline may know of each object before it sees it.

Per object: its name, colour (rgba) and size (half extents), as a real workcell is configured, plus, for a
fixture whose reference part has a colour of its own (the drawer's dark handle on its white front), that
part's colour and size. The pipeline's catalogue is the known-objects file (shared/known_objects.json:
`from_known`), the same for every scene; `entry` builds the same entry from a scene's model, to check the file
against the simulator's objects. Nothing here says where anything is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from shared import known_objects
from shared.known_objects import KnownObject
from sim import fixtures
from sim import robot_model as rm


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
    locate: str  # "centre" | "opening" | "handle" | "top" (sim.vision.geometry)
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


def _rgb(rgba: tuple | np.ndarray) -> tuple[float, float, float]:
    return (float(rgba[0]), float(rgba[1]), float(rgba[2]))


def entry(spec: Any, model: mujoco.MjModel) -> Entry:
    """The catalogue entry of one scene object (a free ObjectSpec or a fixture: anything with a name and rgba)."""
    name = str(spec.name)
    rgba = _rgb(spec.rgba)
    locate = str(getattr(spec, "locate", "centre"))
    if isinstance(spec, rm.ObjectSpec):
        hx, hy, hz = spec.half_size
        return Entry(name, rgba, (hx, hy, hz), locate, 2 * hz, hz)
    if isinstance(spec, fixtures.Container | fixtures.Port):
        (hx, hy), h = spec.outer_half, spec.height
        return Entry(name, rgba, (hx, hy, h / 2), locate, h, 0.0, fixed=True)
    if isinstance(spec, fixtures.Button):
        r, h = spec.CAP_RADIUS, 2 * spec.HOUSING_HALF + 2 * spec.CAP_HALF + 0.002
        housing = model.geom(f"{name}_housing").id
        body = Part(f"{name}_housing", _rgb(model.geom_rgba[housing]), _rgb(model.geom_size[housing]))
        return Entry(name, rgba, (r, r, spec.CAP_HALF), locate, h, 0.0, fixed=True, body=body)
    if isinstance(spec, fixtures.Drawer):
        g = model.geom(spec.anchor_geom).id
        size = model.geom_size[g]
        part = Part(spec.anchor_geom, _rgb(model.geom_rgba[g]), (float(size[0]), float(size[1]), float(size[2])))
        # The white drawer: as wide as its front, as deep as its tray pulled fully out.
        half = (spec.HALF_X, spec.HALF_Y + spec.travel / 2, spec.HEIGHT / 2)
        top = model.geom("cabinet_top").id
        body = Part(f"{name}_cabinet", _rgb(model.geom_rgba[top]), (spec.HALF_X, spec.HALF_Y, spec.HEIGHT / 2))
        return Entry(name, rgba, half, locate, spec.HEIGHT, part.half[2], part, fixed=True, body=body)
    hs = [float(v) for v in getattr(spec, "half_size", (0.05, 0.05, 0.05))]
    return Entry(name, rgba, (hs[0], hs[1], hs[2]), locate, 2 * hs[2], hs[2])


def table_rgb(model: mujoco.MjModel) -> tuple[float, float, float]:
    """The table top's colour (the workcell's own surface: the white-balance reference)."""
    return _rgb(model.geom_rgba[model.geom(rm.TABLE_GEOM).id])
