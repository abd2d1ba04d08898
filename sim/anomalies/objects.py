"""Anomalies that move scene objects: displacement, pose deviation, topology change, cross-task conflict."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from shared.params import entity, number
from sim import robot_model as rm
from sim.anomalies.placement import centre, find_spot, focus_object, footprint, goal_site, is_clear, put_on
from sim.anomalies.registry import Injected, register_anomaly, rounded
from sim.fixtures import Container
from sim.scenes.base import yaw_quat

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem
    from sim.world import World

_OBJECT = entity("object", "what to move (default: the current skill's object, else the target)", required=False)


def _yawed(q: np.ndarray, dyaw: float) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, yaw_quat(dyaw), np.asarray(q, dtype=float))
    return out


def move_entity(bs: SimBrainstem, name: str, xy: np.ndarray, dyaw: float = 0.0) -> None:
    """Put an entity's footprint centre at xy (a free object rests on the table), turned by dyaw."""
    w = bs.world
    if name in w.obj_qadr:
        if w.welded == name:  # knocked out of the hand
            w.unweld()
        spec = w.objects[name]
        z = w.object_pos(name)[2] if w.object_bottom_z(name) < rm.TABLE_Z + 0.005 else rm.TABLE_Z + spec.half_size[2]
        c0, contents = w.object_pos(name).copy(), _contents(w, name)
        w.set_free_pose(name, np.array([xy[0], xy[1], z]), _yawed(w.object_quat(name), dyaw))
        # What it holds (the tea in a teapot) goes with it, as when a full vessel is slid across the table.
        c, s = math.cos(dyaw), math.sin(dyaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        for qadr, vadr, p in contents:
            w.data.qpos[qadr : qadr + 3] = w.object_pos(name) + Rz @ (p - c0)
            w.data.qvel[vadr : vadr + 3] = 0.0
        if contents:
            w.forward()
    else:  # a fixture: its fixed root body moves in the model (reset puts it back)
        root = w.root_body[name]
        w.model.body_pos[root][:2] = xy
        w.model.body_quat[root] = _yawed(w.model.body_quat[root], dyaw)
        mujoco.mj_forward(w.model, w.data)


def _contents(w: World, name: str) -> list[tuple[int, int, np.ndarray]]:
    """Loose beads (sim.fixtures.Particles) inside a free object's bounding box: (qpos adr, dof adr, position)."""
    c, R, half = w.object_pos(name), w.object_xmat(name), np.array(w.objects[name].half_size)
    out = []
    for bead, qadr in w.loose_qadr.items():
        body = w.model.body(bead)
        p = w.data.xpos[body.id].copy()
        if np.all(np.abs(R.T @ (p - c)) <= half + 0.005):
            out.append((int(qadr), int(body.dofadr[0]), p))
    return out


def _no(reason: str, obj: str | None = None) -> Injected:
    return Injected(obj, {"reason": reason}, applied=False)


@register_anomaly(
    "object_displacement",
    cls="predictable",
    params=(_OBJECT, number("distance", 0.05, "how far it moves (m)", 0.03, 0.30)),
)
def object_displacement(bs: SimBrainstem, rng: np.random.Generator, object: str | None, distance: float) -> Injected:
    """An object is moved to a clear spot `distance` away on the table, in a seeded direction.

    Default: the object the current (or just finished) skill works on, else the task's target, not
    one held; a named held object is knocked out of the hand. Fixtures (containers, the drawer's
    cabinet, the button) move as a whole.
    """
    w = bs.world
    name = object or focus_object(bs, not_held=True)
    if name is None:
        return _no("no object to displace")
    before = centre(w, name)
    r = footprint(w.objects[name])
    for d in (distance, 1.25 * distance, 1.5 * distance, 2 * distance):
        xy = find_spot(w, rng, before, d, r, ignore=(name,))
        if xy is not None:
            break
    else:
        return _no(f"no clear spot {distance * 100:.0f}-{distance * 200:.0f} cm from {name}", name)
    move_entity(bs, name, xy)
    after = centre(w, name)
    moved = float(np.linalg.norm(after[:2] - before[:2]))
    return Injected(name, {"before": rounded(before), "after": rounded(after), "distance": round(moved, 4)})


# A registration like every type's (cf. sensor_noise): what differs is its own parameters and ranges.
@register_anomaly(
    "pose_deviation",
    cls="predictable",
    params=(
        _OBJECT,
        number("angle_deg", 8.0, "yaw change (degrees, sign seeded)", 0.0, 30.0),
        number("shift", 0.01, "shift on the table (m, direction seeded)", 0.0, 0.03),
    ),
)
def pose_deviation(
    bs: SimBrainstem, rng: np.random.Generator, object: str | None, angle_deg: float, shift: float
) -> Injected:
    """An object turns a few degrees about the vertical and shifts about a centimetre.

    Default object as for object_displacement; a held object is left alone (not applied).
    """
    w = bs.world
    name = object or focus_object(bs, not_held=True)
    if name is None:
        return _no("no object to disturb")
    if w.welded == name:
        return _no(f"{name} is held", name)
    before, q0 = centre(w, name), w.object_quat(name)
    dyaw = math.radians(angle_deg) * (1 if rng.uniform() < 0.5 else -1)
    xy = before[:2]
    if shift > 0:
        a0 = float(rng.uniform(0, 2 * math.pi))
        r = footprint(w.objects[name])
        for k in range(12):
            a = a0 + k * math.pi / 6
            cand = before[:2] + shift * np.array([math.cos(a), math.sin(a)])
            if is_clear(w, cand, r, ignore=(name,)):
                xy = cand
                break
    move_entity(bs, name, xy, dyaw)
    after = centre(w, name)
    return Injected(
        name,
        {
            "before": rounded(before),
            "after": rounded(after),
            "shift": round(float(np.linalg.norm(after[:2] - before[:2])), 4),
            "yaw_change_deg": round(math.degrees(dyaw), 3),
            "quat_before": rounded(q0),
            "quat_after": rounded(w.object_quat(name)),
        },
    )


def _containers(w: World) -> list[str]:
    return [n for n, s in w.scene_objects.items() if isinstance(s, Container)]


def _topology_applicable(bs: SimBrainstem) -> str | None:
    sc, w = bs.scene, bs.world
    if getattr(sc, "base", None) or len(_containers(w)) >= 2:
        return None
    if sc.target in w.free and any(n != sc.target for n in w.free):
        return None
    return "it needs a stack (a base), two containers, or a target block with another block"


@register_anomaly("topology_change", cls="complex", applicable=_topology_applicable)
def topology_change(bs: SimBrainstem, rng: np.random.Generator) -> Injected:
    """The scene's structure changes so the plan no longer fits.

    block_stacking: the base is put on top of the target block (or, while the target is held, the
    base and the third block swap places); two containers (trash_sorting): the containers swap
    places, contents left where they were; block_picking: another block is put on top of the target.
    """
    w, sc = bs.world, bs.scene
    base, target = getattr(sc, "base", None), sc.target or ""
    before = {n: rounded(centre(w, n)) for n in w.objects}
    if base:
        if not w.is_held(target):
            put_on(w, base, target)
            mode, obj = f"{base} put on top of {target}", base
        else:
            third = next(n for n in w.free if n not in (base, target) and n in w.scene_objects)
            pb, pt = centre(w, base), centre(w, third)
            move_entity(bs, base, pt[:2])
            move_entity(bs, third, pb[:2])
            mode, obj = f"{base} and {third} swapped places ({target} is held)", base
    elif len(_containers(w)) >= 2:
        a, b = _containers(w)[:2]
        pa, pb = centre(w, a), centre(w, b)
        move_entity(bs, a, pb[:2])
        move_entity(bs, b, pa[:2])
        mode, obj = f"{a} and {b} swapped places", a
    else:
        if w.is_held(target):
            return _no(f"{target} is held", target)
        others = [n for n in w.free if n != target and n in w.scene_objects and not w.is_held(n)]
        tp = centre(w, target)
        near = min(others, key=lambda n: float(np.linalg.norm(centre(w, n)[:2] - tp[:2])))
        put_on(w, near, target)
        mode, obj = f"{near} put on top of {target}", near
    after = {n: rounded(centre(w, n)) for n in w.objects}
    moved = {n: {"before": before[n], "after": after[n]} for n in w.objects if before[n] != after[n]}
    return Injected(obj, {"change": mode, "moved": moved}, concerns=(obj, *moved, *([target] if target else [])))


def _conflict_pairs(bs: SimBrainstem) -> tuple[str | None, list[str]]:
    """The goal site, and the objects that belong to another task (not meant to go there)."""
    sc, w = bs.scene, bs.world
    goal = goal_site(bs)
    if goal is None:
        return None, []
    cands = [n for n in w.free if n in w.scene_objects and n != goal and sc.goal_of(n) != goal]
    return goal, cands


def _conflict_applicable(bs: SimBrainstem) -> str | None:
    goal, cands = _conflict_pairs(bs)
    if goal is None:
        return "the task has no place goal"
    if not cands:
        return f"no object of another task could occupy {goal}"
    return None


@register_anomaly(
    "cross_task_conflict",
    cls="complex",
    params=(entity("object", "the intruding object (default: one of another task)", required=False),),
    applicable=_conflict_applicable,
    free_object=True,
)
def cross_task_conflict(bs: SimBrainstem, rng: np.random.Generator, object: str | None) -> Injected:
    """An object of another task occupies the goal: e.g. the spare block on the stacking base, a
    paper in the recycling bin; the goal is the current place skill's target, else the scene's."""
    w = bs.world
    goal, cands = _conflict_pairs(bs)
    cands = [n for n in cands if not w.is_held(n)]
    name = object or (cands[int(rng.integers(len(cands)))] if cands else None)
    if goal is None or name is None or name == goal:
        return _no("nothing to put on the goal")
    assert goal is not None
    if w.is_held(name):
        return _no(f"{name} is held", name)
    before = centre(w, name)
    after = put_on(w, name, goal)
    return Injected(name, {"goal": goal, "before": rounded(before), "after": rounded(after)}, concerns=(name, goal))
