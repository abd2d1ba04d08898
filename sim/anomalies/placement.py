"""Geometry for anomaly injection: footprints, free spots on the table, goal sites, the focus object."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from shared.arm.workspace import MAX_RADIUS, WORKSPACE
from sim import robot_model as rm
from sim.fixtures import Button, Container, Drawer

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem
    from sim.world import World

MARGIN = 0.01  # m between footprints of things put on the table


def footprint(spec: object) -> float:
    """Radius (m) of a circle around the entity's x-y centre that covers it at any yaw."""
    if isinstance(spec, rm.ObjectSpec):
        return math.hypot(spec.half_size[0], spec.half_size[1])
    if isinstance(spec, Container):
        return math.hypot(*spec.outer_half)
    if isinstance(spec, Drawer):
        return math.hypot(spec.HALF_X, spec.HALF_Y + spec.travel)
    if isinstance(spec, Button):
        return 0.035 * math.sqrt(2)
    return 0.05


def centre(w: World, name: str) -> np.ndarray:
    """x-y-z of the entity's footprint centre: a free body's origin, a fixture's root body."""
    if name in w.obj_qadr:
        return w.object_pos(name)
    return w.data.xpos[w.root_body[name]].copy()


# The table top's x-y extent (robot_model's table_top geom).
TABLE_X, TABLE_Y = (-0.55, 0.65), (-0.15, 0.90)


def on_table(xy: np.ndarray, r: float) -> bool:
    """The footprint lies on the table and its centre where the tool can reach (workspace box)."""
    (x0, x1), (y0, y1) = WORKSPACE["x"], WORKSPACE["y"]
    if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1 and math.hypot(*xy) <= MAX_RADIUS):
        return False
    return TABLE_X[0] + r <= xy[0] <= TABLE_X[1] - r and TABLE_Y[0] + r <= xy[1] <= TABLE_Y[1] - r


def is_clear(w: World, xy: np.ndarray, r: float, ignore: tuple[str, ...] = ()) -> bool:
    """Whether a footprint of radius r at xy is on the table and clear of every present entity."""
    if not on_table(xy, r):
        return False
    for n, spec in w.objects.items():
        if n in ignore or n == w.welded:
            continue
        if np.linalg.norm(centre(w, n)[:2] - xy) < r + footprint(spec) + MARGIN:
            return False
    return True


def find_spot(
    w: World, rng: np.random.Generator, origin: np.ndarray, dist: float, r: float, ignore: tuple[str, ...] = ()
) -> np.ndarray | None:
    """A clear x-y point dist from origin (seeded direction), or None when there is none."""
    a0 = float(rng.uniform(0, 2 * math.pi))
    for k in range(36):
        a = a0 + k * (2 * math.pi / 36)
        xy = origin[:2] + dist * np.array([math.cos(a), math.sin(a)])
        if is_clear(w, xy, r, ignore):
            return xy
    return None


def focus_object(bs: SimBrainstem, free_only: bool = False, not_held: bool = False) -> str | None:
    """The task's target, else the scene's first object (of those that fit). The simulator does not know the brain's
    skills, so not which object a skill works on: an injection that should concern another names it."""
    w = bs.world

    def fits(n: str | None) -> bool:
        if n is None or n not in w.objects:
            return False
        if free_only and n not in w.free:
            return False
        return not (not_held and w.is_held(n))

    for n in (bs.scene.target, *w.scene_objects):
        if fits(n):
            return n
    return None


def goal_site(bs: SimBrainstem, item: str | None = None) -> str | None:
    """Where the task puts things: the scene's goal for the focus object, else for any of its objects."""
    w, sc = bs.world, bs.scene
    item = item or focus_object(bs, free_only=True)
    for n in (item, *w.scene_objects):
        if n is not None and sc.goal_of(n) is not None:
            return sc.goal_of(n)
    return None


def support_top(w: World, name: str) -> float:
    """Height (m) an object put on/in the entity rests at: a container's floor, else its top."""
    spec = w.objects[name]
    if isinstance(spec, Container):
        return float(centre(w, name)[2] + spec.floor)
    if isinstance(spec, rm.ObjectSpec):
        return float(w.object_pos(name)[2] + spec.half_size[2])
    return float(max(w.data.geom_xpos[g][2] + w.model.geom_rbound[g] for g in w.obj_geoms[name]))


def put_on(w: World, obj: str, support: str, quat: np.ndarray | None = None) -> np.ndarray:
    """Teleport a free object onto the support's top (or into a container, clear of what is there)."""
    spec = w.objects.get(obj) or w.props[obj]
    base = centre(w, support)
    xy = base[:2].copy()
    if isinstance(w.objects[support], Container):
        hx, hy = w.objects[support].inner_half
        rx, ry = max(hx - spec.half_size[0] - 0.005, 0.0), max(hy - spec.half_size[1] - 0.005, 0.0)
        cands = [base[:2] + np.array([dx * rx, dy * ry]) for dx, dy in ((0, 0), (1, 1), (-1, -1), (1, -1), (-1, 1))]
        inside = [n for n in w.free if n != obj and np.all(np.abs(centre(w, n)[:2] - base[:2]) < (hx, hy))]

        def room(p: np.ndarray) -> float:
            return min((float(np.linalg.norm(centre(w, n)[:2] - p)) for n in inside), default=1.0)

        xy = max(cands, key=room)
    pos = np.array([xy[0], xy[1], support_top(w, support) + spec.half_size[2] + 0.001])
    if obj in w.props:
        w.add_prop(obj, pos, quat)
    else:
        w.set_free_pose(obj, pos, quat)
    return pos
