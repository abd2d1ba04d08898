"""Anomalies that take the held object out of the hand: gripper slip and partial drop.

The lever is the grasp weld (field notes: switching it off releases cleanly). Friction alone would
keep the object between the closed pads, so the fingers' geoms stop colliding for a moment; they
collide again once the object is clear of them (checked with mj_geomDistance), never inside it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from shared.params import number
from sim.anomalies.registry import Effect, Injected, register_anomaly, rounded

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem
    from sim.world import World

RECHECK = 0.05  # s between checks that the object is clear of the fingers


def finger_geoms(w: World) -> list[int]:
    m = w.model
    bodies = {m.body(f"{side}_finger").id for side in ("left", "right")}
    return [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]


def fingers_pass_through(w: World, on: bool) -> None:
    g = finger_geoms(w)
    m = w.model
    if on:
        m.geom_contype[g] = 0
        m.geom_conaffinity[g] = 0
    else:
        m.geom_contype[g] = w.model_defaults["geom_contype"][g]
        m.geom_conaffinity[g] = w.model_defaults["geom_conaffinity"][g]


def clear_of_fingers(w: World, name: str, gap: float = 0.003) -> bool:
    fromto = np.zeros(6)
    for a in finger_geoms(w):
        for b in w.obj_geoms[name]:
            if mujoco.mj_geomDistance(w.model, w.data, a, b, gap, fromto) < gap:
                return False
    return True


def _restore_when_clear(bs: SimBrainstem, name: str, limit: float) -> Effect:
    w = bs.world

    def end() -> float | None:
        if clear_of_fingers(w, name) or w.time > limit:
            fingers_pass_through(w, False)
            return None
        return w.time + RECHECK

    return Effect(w.time, end)


def _has_free(bs: SimBrainstem) -> str | None:
    return None if bs.world.free else "no graspable object in the scene"


def _let_go(bs: SimBrainstem, name: str, push: float) -> None:
    w = bs.world
    w.unweld()  # what the robot's grasp learnt stays: the gripper's signals tell it the rest
    fingers_pass_through(w, True)
    v = w.obj_vadr[name]
    w.data.qvel[v + 2] -= push


@register_anomaly(
    "gripper_slip",
    cls="recoverable",
    params=(
        number("push", 0.3, "downward speed the object leaves the hand with (m/s)", 0.0, 2.0),
        number("window", 0.25, "minimum time the fingers let it through (s)", 0.05, 2.0),
    ),
    applicable=_has_free,
)
def gripper_slip(bs: SimBrainstem, rng: np.random.Generator, push: float, window: float) -> Injected:
    """The held object slips out of the gripper and falls from where it is; the fingers close on
    nothing. Not applied when nothing is held."""
    w = bs.world
    name = w.holding()
    if name is None:
        return Injected(None, {"reason": "nothing is held"}, applied=False)
    pos = w.object_pos(name)
    _let_go(bs, name, push)
    eff = _restore_when_clear(bs, name, w.time + 3.0)
    eff.until = w.time + window
    # The effect goes with the label: it gives the fingers their collisions back once the object is clear.
    return Injected(name, {"released_at": rounded(pos), "tcp": rounded(w.tcp_pos()), "push": push}, effect=eff)


# Registered like gripper_slip above (both need a held object); what differs is its own parameters and ranges.
@register_anomaly(
    "partial_drop",
    cls="recoverable",
    params=(
        number("slide", 0.015, "how far it first slides down in the grasp (m)", 0.0, 0.03),
        number("tilt_deg", 20.0, "how far it first tips about the finger axis (degrees)", 0.0, 45.0),
        number("delay", 0.3, "time it hangs askew before it drops (s)", 0.0, 3.0),
    ),
    applicable=_has_free,
)
def partial_drop(bs: SimBrainstem, rng: np.random.Generator, slide: float, tilt_deg: float, delay: float) -> Injected:
    """The grasp gives way in two steps: the held object slides down and tips in the fingers, hangs
    askew for `delay`, then drops onto whatever is below, near where it was. Not applied when
    nothing is held."""
    w = bs.world
    name = w.holding()
    if name is None:
        return Injected(None, {"reason": "nothing is held"}, applied=False)
    pos0 = w.object_pos(name)
    w.unweld()
    fingers_pass_through(w, True)
    axis = w.tcp_mat()[:, 0]
    dq, q = np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(dq, axis, math.radians(tilt_deg) * (1 if rng.uniform() < 0.5 else -1))
    mujoco.mju_mulQuat(q, dq, w.object_quat(name))
    w.set_free_pose(name, pos0 - np.array([0.0, 0.0, slide]), q)
    w.weld(name)  # hangs there, askew (what grasp learnt, bs.grasped, is now stale)

    def drop() -> float | None:
        if w.welded == name:
            _let_go(bs, name, 0.0)
        eff.end = _restore_when_clear(bs, name, w.time + 3.0).end
        return w.time

    eff = Effect(w.time + delay, drop)
    return Injected(
        name,
        {
            "held_at": rounded(pos0),
            "slid_to": rounded(w.object_pos(name)),
            "tilt_deg": tilt_deg,
            "drops_at": w.time + delay,
        },
        eff,
    )
