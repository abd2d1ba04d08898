"""Anomalies that bring a prop obstacle in: expected collision (beside the work) and mid-task
obstruction (on the goal). The props are robot_model.PROPS, parked off the table until injected;
from then on they are scene objects the skills can locate, push or grasp (obstacle_1, obstacle_2)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from shared.params import entity, number
from sim import robot_model as rm
from sim.anomalies.placement import centre, focus_object, footprint, goal_site, is_clear, put_on
from sim.anomalies.registry import Injected, register_anomaly, rounded

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

COLLISION_PROP = rm.PROPS[0].name  # obstacle_1, 4 x 4 x 6 cm
OBSTRUCTION_PROP = rm.PROPS[1].name  # obstacle_2, 5 x 5 x 8 cm: sticks out of a 7 cm deep box


def _reach(spec: object, direction: np.ndarray, quat: np.ndarray) -> float:
    """How far the entity extends from its centre along a horizontal unit direction."""
    if isinstance(spec, rm.ObjectSpec):
        yaw = 2 * math.atan2(quat[3], quat[0])
        c, s = math.cos(yaw), math.sin(yaw)
        hx, hy = spec.half_size[:2]
        return float(abs(direction @ (c, s)) * hx + abs(direction @ (-s, c)) * hy)
    return footprint(spec)


@register_anomaly(
    "expected_collision",
    cls="predictable",
    params=(
        entity("object", "what the obstacle appears beside (default: the focus object)", required=False),
        number("gap", 0.003, "space between the object and the obstacle (m)", 0.0, 0.05),
    ),
)
def expected_collision(bs: SimBrainstem, rng: np.random.Generator, object: str | None, gap: float) -> Injected:
    """An obstacle (obstacle_1) appears on the table right beside the object, in the path of the
    arm: on the line the open fingers come down on (the gripper's current finger axis), the other
    side or across it if that spot is taken; a grasp or push there will touch it."""
    w = bs.world
    name = object or focus_object(bs, not_held=True)
    if name is None:
        return Injected(None, {"reason": "no object to obstruct"}, applied=False)
    prop = w.props[COLLISION_PROP]
    c = centre(w, name)
    finger_axis = w.tcp_mat()[:2, 0]
    finger_axis = finger_axis / (np.linalg.norm(finger_axis) or 1.0)
    perp = np.array([-finger_axis[1], finger_axis[0]])
    quat = w.object_quat(name) if name in w.obj_qadr else np.array([1.0, 0, 0, 0])
    pq = np.array([1.0, 0, 0, 0])
    spots = []
    for side, u in (("finger axis", finger_axis), ("finger axis", -finger_axis), ("across", perp), ("across", -perp)):
        d = _reach(w.objects[name], u, quat) + _reach(prop, u, pq) + gap
        spots.append((side, c[:2] + d * u))
    free = [(s, p) for s, p in spots if is_clear(w, p, footprint(prop), ignore=(name, COLLISION_PROP))]
    if not free:
        return Injected(name, {"reason": f"no room beside {name}"}, applied=False)
    side, xy = free[0]
    pos = np.array([xy[0], xy[1], rm.TABLE_Z + prop.half_size[2] + 0.001])
    w.add_prop(COLLISION_PROP, pos)
    return Injected(
        COLLISION_PROP,
        {"beside": name, "side": side, "position": rounded(pos), "gap": gap, "object_centre": rounded(c)},
        concerns=(COLLISION_PROP, name),
    )


def _has_goal(bs: SimBrainstem) -> str | None:
    if any(bs.scene.goal_of(n) for n in bs.world.scene_objects):
        return None
    return "the task has no place goal to obstruct"


@register_anomaly(
    "mid_task_obstruction",
    cls="recoverable",
    params=(entity("goal", "the place target (default: where the current work goes)", required=False),),
    applicable=_has_goal,
)
def mid_task_obstruction(bs: SimBrainstem, rng: np.random.Generator, goal: str | None) -> Injected:
    """An obstacle (obstacle_2) is put on the target location: on top of the stacking base, inside
    the container the current item goes into (clear of what is already there)."""
    w = bs.world
    g = goal or goal_site(bs)
    if g is None:
        return Injected(None, {"reason": "no goal site"}, applied=False)
    pos = put_on(w, OBSTRUCTION_PROP, g)
    details = {"goal": g, "position": rounded(pos), "goal_centre": rounded(centre(w, g))}
    return Injected(OBSTRUCTION_PROP, details, concerns=(OBSTRUCTION_PROP, g))
