"""The basic skills of the arm and the gripper: locate, move, grasp, lift, let go, go home, wait, rotate."""

from __future__ import annotations

import math

import numpy as np

from services.executor.skills.arm import LOOK, Arm
from services.executor.skills.beliefs import Belief, Grasp
from services.executor.skills.motions import (
    FINGER_CLOSED,
    FINGER_OPEN,
    grip,
    hands_free,
    hold,
    known,
    move_j,
    plan,
    stop,
)
from services.executor.skills.registry import OBJECT, SkillGen, fail, in_range, ok, skill
from shared.arm import model as rm
from shared.arm.poses import closest_grasp_yaw
from shared.errors import SkillRefused
from shared.params import number

PREGRASP_HEIGHT = 0.10
# Grasp a little above the cube's centre: fingertips stay 1 cm over the table, pads cover the face.
GRASP_OFFSET = 0.005
FINGER_HALF_WIDTH = 0.012  # across the finger line (m)
FINGER_MARGIN = 0.008  # clearance (m) from a neighbour's located footprint below which the grasp turns


@skill("locate", OBJECT)
def locate(arm: Arm, object: str) -> SkillGen:
    """Find the object in the camera's colour and depth images; store its position."""

    def run() -> SkillGen:
        seen = {o["name"]: o for o in (yield LOOK)}
        if object not in seen:
            return fail(f"object not visible: no pixel of {object} in the camera image")
        # With what stood around it then: the grasp keeps clear of it, even once the arm above hides it.
        arm.beliefs[object] = Belief.perceived(seen, object, arm.time)
        return ok({"object": object} | {k: v for k, v in seen[object].items() if k != "name"})

    return run()


def _track_to(arm: Arm, q: np.ndarray, data: dict | None = None) -> SkillGen:
    """Move to the joint goal; succeed with `data` and where the tcp ended."""
    why = yield from move_j(arm, q)
    return fail(why) if why else ok((data or {}) | {"tcp": arm.tcp_pos().tolist()})


@skill("move_above", OBJECT, number("height", 0.10, "tcp height above the object centre (m)"))
def move_above(arm: Arm, object: str, height: float) -> SkillGen:
    """Move the tool above the located object, gripper down and aligned."""
    in_range("height", height, 0.05, 0.5)
    b = arm.belief(object)
    yaw = closest_grasp_yaw(b.yaw, arm.current_yaw())
    goal = np.array(b.position) + np.array([0.0, 0.0, height])
    return _track_to(arm, plan(arm, goal, yaw), {"object": object})


@skill("move_to", number("x"), number("y"), number("z"))
def move_to(arm: Arm, x: float, y: float, z: float) -> SkillGen:
    """Move the tool to a point (world frame, m), gripper pointing down."""
    goal = np.array([x, y, z])
    return _track_to(arm, plan(arm, goal, arm.current_yaw()))


def check_graspable(arm: Arm, object: str) -> None:
    """SkillRefused when the hand is full or the object is fixed in place."""
    hands_free(arm, f"grasping {object}")
    k = known(object)
    if k is not None and k.kind != "object":
        raise SkillRefused(f"{object} is not graspable (a {k.kind}, fixed in place)")


@skill("grasp", OBJECT)
def grasp(arm: Arm, object: str) -> SkillGen:
    """Open, descend onto the located object, close and check it is held."""
    check_graspable(arm, object)
    b = arm.belief(object)
    long_axis = b.long_axis()
    if long_axis is not None and b.extent[0] and min(b.extent) > 2 * rm.FINGER_OPEN - 0.01:
        raise SkillRefused(f"{object} is too wide to grasp ({min(b.extent) * 100:.1f} cm)")
    centre = np.array(b.position)
    above = centre + np.array([0.0, 0.0, PREGRASP_HEIGHT])
    at = centre + np.array([0.0, 0.0, GRASP_OFFSET])
    at[2] = max(at[2], rm.TABLE_Z + 0.015)

    def run() -> SkillGen:
        avoided: str | None = None
        if long_axis is None:
            yaw = closest_grasp_yaw(b.yaw, arm.current_yaw())
            # Of the two finger lines across a square object, the one further from any neighbour, when the nearer
            # one comes too close to something.
            seen = yield LOOK
            gap, blocker = finger_clearance(arm, object, b, yaw, seen)
            if gap < FINGER_MARGIN:
                other = yaw + (math.pi / 2 if yaw <= arm.current_yaw() else -math.pi / 2)
                if finger_clearance(arm, object, b, other, seen)[0] > gap:
                    yaw, avoided = other, blocker
        else:
            # Fingers close across the short side: the slide axis is perpendicular to the long axis.
            cur = arm.current_yaw()
            yaw = cur + ((long_axis + math.pi / 2 - cur + math.pi / 2) % math.pi - math.pi / 2)
        q_above = plan(arm, above, yaw)
        q_at = plan(arm, at, yaw, q_start=q_above)
        yield from grip(arm, FINGER_OPEN)
        for q in (q_above, q_at):
            why = yield from move_j(arm, q)
            if why:
                return fail(f"grasp approach failed: {why}")
        yield from grip(arm, FINGER_CLOSED)
        opening, _, status = arm.gripper_signals()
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
        arm.grasped = Grasp(
            object=object,
            tcp_above_centre=float(at[2] - centre[2]),
            rel_yaw=float(b.yaw - yaw),
            long_axis_rel=None if long_axis is None else float(long_axis - yaw),
            opening=opening,
        )
        return ok(data)

    return run()


def finger_clearance(arm: Arm, object: str, b: Belief, yaw: float, seen: list[dict]) -> tuple[float, str | None]:
    """How far (m) the open fingers coming down at this yaw stay from the nearest perceived neighbour's
    footprint (negative: they land on it), and that neighbour; (inf, None) when nothing is near.

    From perception: what stood around the object at its locate, other locates, and what the camera `seen` as
    the grasp began (the arm above it hides its surroundings), never ground truth.
    """
    boxes: dict[str, list[list[float]]] = {}  # every footprint known of each neighbour: a partial view is smaller
    located = {n: other.bbox for n, other in arm.beliefs.items()}
    for source in (b.around, located, {o["name"]: o["bbox"] for o in seen}):
        for n, bbox in source.items():
            if n != object and getattr(known(n), "locate", "centre") == "centre":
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
def release(arm: Arm) -> SkillGen:
    """Let go of the held object and open the gripper."""

    def run() -> SkillGen:
        held = arm.grasped.object if arm.grasped is not None else None  # what this robot's grasp took
        arm.grasped = None
        yield from grip(arm, FINGER_OPEN)
        return ok({"released": held})

    return run()


@skill("lift", number("height", 0.15, "rise (m)"))
def lift(arm: Arm, height: float) -> SkillGen:
    """Raise the tool straight up."""
    in_range("height", height, 0.0, 0.5)
    goal = arm.tcp_pos() + np.array([0.0, 0.0, height])
    q = plan(arm, goal, arm.current_yaw())

    def run() -> SkillGen:
        why = yield from move_j(arm, q)
        return fail(why) if why else ok({"tcp": arm.tcp_pos().tolist(), "gripper": arm.gripper_signals()[2]})

    return run()


@skill("open_gripper")
def open_gripper(arm: Arm) -> SkillGen:
    """Open the gripper fully (drops anything held)."""

    def run() -> SkillGen:
        arm.grasped = None  # an open hand holds nothing
        yield from grip(arm, FINGER_OPEN)
        return ok({"opening": arm.gripper_signals()[0]})

    return run()


@skill("close_gripper")
def close_gripper(arm: Arm) -> SkillGen:
    """Close the gripper."""

    def run() -> SkillGen:
        yield from grip(arm, FINGER_CLOSED)
        opening, _, status = arm.gripper_signals()
        return ok({"opening": opening, "gripper": status})

    return run()


@skill("home")
def home(arm: Arm) -> SkillGen:
    """Return the arm to its home pose."""
    return _track_to(arm, np.array(rm.HOME_Q))


@skill("wait", number("seconds", 0.5, "how long (s, at most 10)"))
def wait(arm: Arm, seconds: float) -> SkillGen:
    """Hold still for a while, e.g. until the view clears."""
    in_range("seconds", seconds, 0.0, 10.0, "s")

    def run() -> SkillGen:
        t0 = arm.time
        yield from stop(arm)
        yield from hold(arm, seconds)
        return ok({"waited": arm.time - t0})

    return run()


@skill("rotate", number("angle", description="rad"))
def rotate(arm: Arm, angle: float) -> SkillGen:
    """Turn the wrist about the vertical by angle (rad, + counter-clockwise seen from above)."""
    in_range("angle", angle, -math.pi, math.pi, "rad")
    goal = arm.tcp_pos()
    q = plan(arm, goal, arm.current_yaw() + angle)

    def run() -> SkillGen:
        why = yield from move_j(arm, q)
        return fail(why) if why else ok({"yaw": arm.current_yaw()})

    return run()
