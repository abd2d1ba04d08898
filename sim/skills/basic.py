"""The basic skills of the arm and the gripper: locate, move, grasp, lift, let go, go home, wait, rotate."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from shared.arm.poses import closest_grasp_yaw
from sim import robot_model as rm
from sim.beliefs import Belief, Grasp
from sim.errors import SkillRefused
from sim.params import number
from sim.skills.primitives import current_yaw, gripper, hands_free, known, plan, track
from sim.skills.registry import OBJECT, SkillGen, fail, in_range, ok, skill

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

PREGRASP_HEIGHT = 0.10
# Grasp a little above the cube's centre: fingertips stay 1 cm over the table, pads cover the face.
GRASP_OFFSET = 0.005
FINGER_HALF_WIDTH = 0.012  # across the finger line (m)
FINGER_MARGIN = 0.008  # clearance (m) from a neighbour's located footprint below which the grasp turns


@skill("locate", OBJECT)
def locate(bs: SimBrainstem, object: str) -> SkillGen:
    """Find the object in the camera's colour and depth images; store its position."""

    def run() -> SkillGen:
        seen = {o["name"]: o for o in bs.perceive()}
        if object not in seen:
            return fail(f"object not visible: no pixel of {object} in the camera image")
        # With what stood around it then: the grasp keeps clear of it, even once the arm above hides it.
        bs.beliefs[object] = Belief.perceived(seen, object, bs.world.time)
        return ok({"object": object} | {k: v for k, v in seen[object].items() if k != "name"})
        yield  # unreachable: makes run() a generator; perception finishes within its first tick

    return run()


def _track_to(bs: SimBrainstem, q: np.ndarray, goal: np.ndarray, data: dict | None = None) -> SkillGen:
    """Track the joint goal; succeed with `data` and where the tcp ended."""
    why = yield from track(bs, q, goal)
    return fail(why) if why else ok((data or {}) | {"tcp": bs.world.tcp_pos().tolist()})


@skill("move_above", OBJECT, number("height", 0.10, "tcp height above the object centre (m)"))
def move_above(bs: SimBrainstem, object: str, height: float) -> SkillGen:
    """Move the tool above the located object, gripper down and aligned."""
    in_range("height", height, 0.05, 0.5)
    b = bs.belief(object)
    yaw = closest_grasp_yaw(b.yaw, current_yaw(bs))
    goal = np.array(b.position) + np.array([0.0, 0.0, height])
    return _track_to(bs, plan(bs, goal, yaw), goal, {"object": object})


@skill("move_to", number("x"), number("y"), number("z"))
def move_to(bs: SimBrainstem, x: float, y: float, z: float) -> SkillGen:
    """Move the tool to a point (world frame, m), gripper pointing down."""
    goal = np.array([x, y, z])
    return _track_to(bs, plan(bs, goal, current_yaw(bs)), goal)


def check_graspable(bs: SimBrainstem, object: str) -> None:
    """SkillRefused when the hand is full or the object is fixed in place."""
    hands_free(bs, f"grasping {object}")
    k = known(object)
    if k is not None and k.kind != "object":
        raise SkillRefused(f"{object} is not graspable (a {k.kind}, fixed in place)")


@skill("grasp", OBJECT)
def grasp(bs: SimBrainstem, object: str) -> SkillGen:
    """Open, descend onto the located object, close and check it is held."""
    check_graspable(bs, object)
    b = bs.belief(object)
    long_axis = b.long_axis()
    avoided: str | None = None
    if long_axis is None:
        yaw = closest_grasp_yaw(b.yaw, current_yaw(bs))
        # Of the two finger lines across a square object, the one further from any neighbour, when the nearer
        # one comes too close to something.
        gap, blocker = finger_clearance(bs, object, b, yaw)
        if gap < FINGER_MARGIN:
            other = yaw + (math.pi / 2 if yaw <= current_yaw(bs) else -math.pi / 2)
            if finger_clearance(bs, object, b, other)[0] > gap:
                yaw, avoided = other, blocker
    else:
        if b.extent[0] and min(b.extent) > 2 * rm.FINGER_OPEN - 0.01:
            raise SkillRefused(f"{object} is too wide to grasp ({min(b.extent) * 100:.1f} cm)")
        # Fingers close across the short side: the slide axis is perpendicular to the long axis.
        cur = current_yaw(bs)
        yaw = cur + ((long_axis + math.pi / 2 - cur + math.pi / 2) % math.pi - math.pi / 2)
    centre = np.array(b.position)
    above = centre + np.array([0.0, 0.0, PREGRASP_HEIGHT])
    at = centre + np.array([0.0, 0.0, GRASP_OFFSET])
    at[2] = max(at[2], rm.TABLE_Z + 0.015)
    q_above = plan(bs, above, yaw)
    q_at = plan(bs, at, yaw, q_start=q_above)

    def run() -> SkillGen:
        yield from gripper(bs, rm.FINGER_OPEN)
        for q, goal in ((q_above, above), (q_at, at)):
            why = yield from track(bs, q, goal)
            if why:
                return fail(f"grasp approach failed: {why}")
        yield from gripper(bs, rm.FINGER_CLOSED)
        opening, _, status = bs.gripper_signals()
        data = {"object": object, "opening": opening, "gripper": status}
        if avoided is not None:
            data["avoided"] = avoided  # the fingers came down across the other side, clear of it
        if status != "object_detected":
            return fail(
                f"nothing grasped: the fingers closed to {opening * 100:.1f} cm with no {object} between them "
                f"(gripper {status})",
                data,
            )
        # The fingers stopped on something: the robot takes it for the object it came down on. Whether it holds
        # it shows in what follows (the object rises with the tool in the camera's frames, the fingers stay
        # apart), as on a real arm.
        # What the robot knows of the grasp (from its belief, not ground truth), for placing later.
        bs.grasped = Grasp(
            object=object,
            tcp_above_centre=float(at[2] - centre[2]),
            rel_yaw=float(b.yaw - yaw),
            long_axis_rel=None if long_axis is None else float(long_axis - yaw),
            opening=opening,
        )
        return ok(data)

    return run()


def finger_clearance(bs: SimBrainstem, object: str, b: Belief, yaw: float) -> tuple[float, str | None]:
    """How far (m) the open fingers coming down at this yaw stay from the nearest perceived neighbour's
    footprint (negative: they land on it), and that neighbour; (inf, None) when nothing is near.

    From perception: what stood around the object at its locate, other locates, and what the camera sees now
    (the arm above it hides its surroundings), never ground truth.
    """
    boxes: dict[str, list[list[float]]] = {}  # every footprint known of each neighbour: a partial view is smaller
    located = {n: other.bbox for n, other in bs.beliefs.items()}
    for source in (b.around, located, {o["name"]: o["bbox"] for o in bs.perceive()}):
        for n, bbox in source.items():
            if n != object and getattr(bs.world.objects.get(n), "locate", "centre") == "centre":
                boxes.setdefault(n, []).append(bbox)  # fixtures (containers, drawers) are met on purpose
    c = np.array(b.position[:2])
    u = np.array([math.cos(yaw), math.sin(yaw)])
    v = np.array([-u[1], u[0]])
    half = 0.5 * max(b.extent or [0.0])
    pts = np.array(
        [
            c + side * s * u + w * v
            for s in np.linspace(half, rm.FINGER_OPEN + 0.01, 6)
            for side in (-1.0, 1.0)
            for w in (-FINGER_HALF_WIDTH, 0.0, FINGER_HALF_WIDTH)
        ]
    )
    best, who = math.inf, None
    for name, bbs in boxes.items():
        lo = np.array([min(bb[0] for bb in bbs), min(bb[1] for bb in bbs)])
        hi = np.array([max(bb[2] for bb in bbs), max(bb[3] for bb in bbs)])
        out = np.maximum(np.maximum(lo - pts, pts - hi), 0.0)
        dist = np.hypot(out[:, 0], out[:, 1])
        inside = np.all((pts >= lo) & (pts <= hi), axis=1)
        depth = np.min(np.minimum(pts - lo, hi - pts), axis=1)
        d = float(np.min(np.where(inside, -depth, dist)))
        if d < best:
            best, who = d, name
    return best, who


@skill("release")
def release(bs: SimBrainstem) -> SkillGen:
    """Let go of the held object and open the gripper."""

    def run() -> SkillGen:
        held = bs.grasped.object if bs.grasped is not None else None  # what this robot's grasp took
        bs.grasped = None
        yield from gripper(bs, rm.FINGER_OPEN)
        return ok({"released": held})

    return run()


@skill("lift", number("height", 0.15, "rise (m)"))
def lift(bs: SimBrainstem, height: float) -> SkillGen:
    """Raise the tool straight up."""
    in_range("height", height, 0.0, 0.5)
    goal = bs.world.tcp_pos() + np.array([0.0, 0.0, height])
    q = plan(bs, goal, current_yaw(bs))

    def run() -> SkillGen:
        why = yield from track(bs, q, goal)
        return fail(why) if why else ok({"tcp": bs.world.tcp_pos().tolist(), "gripper": bs.gripper_signals()[2]})

    return run()


@skill("open_gripper")
def open_gripper(bs: SimBrainstem) -> SkillGen:
    """Open the gripper fully (drops anything held)."""

    def run() -> SkillGen:
        bs.grasped = None  # an open hand holds nothing
        yield from gripper(bs, rm.FINGER_OPEN)
        return ok({"opening": bs.world.gripper_opening()})

    return run()


@skill("close_gripper")
def close_gripper(bs: SimBrainstem) -> SkillGen:
    """Close the gripper."""

    def run() -> SkillGen:
        yield from gripper(bs, rm.FINGER_CLOSED)
        opening, _, status = bs.gripper_signals()
        return ok({"opening": opening, "gripper": status})

    return run()


@skill("home")
def home(bs: SimBrainstem) -> SkillGen:
    """Return the arm to its home pose."""
    q = np.array(rm.HOME_Q)
    goal, _ = bs.ik.fk(q)
    return _track_to(bs, q, goal)


@skill("wait", number("seconds", 0.5, "how long (s, at most 10)"))
def wait(bs: SimBrainstem, seconds: float) -> SkillGen:
    """Hold still for a while, e.g. until the view clears."""
    in_range("seconds", seconds, 0.0, 10.0, "s")

    def run() -> SkillGen:
        bs.hold_arm()
        t0 = bs.world.time
        while bs.world.time - t0 < seconds - 1e-9:
            yield
        return ok({"waited": bs.world.time - t0})

    return run()


@skill("rotate", number("angle", description="rad"))
def rotate(bs: SimBrainstem, angle: float) -> SkillGen:
    """Turn the wrist about the vertical by angle (rad, + counter-clockwise seen from above)."""
    in_range("angle", angle, -math.pi, math.pi, "rad")
    goal = bs.world.tcp_pos()
    q = plan(bs, goal, current_yaw(bs) + angle)

    def run() -> SkillGen:
        why = yield from track(bs, q, goal)
        return fail(why) if why else ok({"yaw": current_yaw(bs)})

    return run()
