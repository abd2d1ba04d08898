"""The workcell's object catalogue: what the RGB-D pipeline may know of each object before it sees it.

Per object: its name, colour (rgba) and size (half extents), as a real workcell is configured, plus, for a
fixture whose reference part has a colour of its own (the drawer's dark handle on its white front), that
part's colour and size from the fixture's model. Nothing here says where anything is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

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

    @property
    def max_extent(self) -> float:
        """The longest top-face extent it can show, any way up, with a margin for mixed edge pixels (m)."""
        hx, hy, hz = self.half
        return 2.0 * float(np.sqrt(hx * hx + hy * hy + hz * hz)) * 1.05 + 0.012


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
        return Entry(name, rgba, (r, r, spec.CAP_HALF), locate, h, 0.0, fixed=True)
    if isinstance(spec, fixtures.Drawer):
        g = model.geom(spec.anchor_geom).id
        size = model.geom_size[g]
        part = Part(spec.anchor_geom, _rgb(model.geom_rgba[g]), (float(size[0]), float(size[1]), float(size[2])))
        # The white drawer: as wide as its front, as deep as its tray pulled fully out.
        half = (spec.HALF_X, spec.HALF_Y + spec.travel / 2, spec.HEIGHT / 2)
        return Entry(name, rgba, half, locate, spec.HEIGHT, part.half[2], part, fixed=True)
    hs = [float(v) for v in getattr(spec, "half_size", (0.05, 0.05, 0.05))]
    return Entry(name, rgba, (hs[0], hs[1], hs[2]), locate, 2 * hs[2], hs[2])


def table_rgb(model: mujoco.MjModel) -> tuple[float, float, float]:
    """The table top's colour (the workcell's own surface: the white-balance reference)."""
    return _rgb(model.geom_rgba[model.geom(rm.TABLE_GEOM).id])
