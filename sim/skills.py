"""Skill registry and implementations: each skill validates synchronously, then runs as a generator over ticks."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from sim import robot_model as rm
from sim.errors import SkillRefused
from sim.motion import JointTrajectory, closest_grasp_yaw, workspace_violation, yaw_of

if TYPE_CHECKING:
    from sim.brainstem import SimBrainstem

# A skill generator yields once per control tick and returns (status, reason, data).
Done = tuple[str, str, dict]
SkillGen = Generator[None, None, Done]

POS_TOL = 0.005  # tcp within 5 mm of the goal ...
STILL_QVEL = 0.05  # ... and every arm joint slower than this (rad/s) ends a motion
SETTLE_TIMEOUT = 1.5  # s allowed after the trajectory ends before the motion fails
PREGRASP_HEIGHT = 0.10
# Grasp a little above the cube's centre: fingertips stay 1 cm over the table, pads cover the face.
GRASP_OFFSET = 0.005
ELONGATED = 1.3  # top-face length / width ratio above which an object has a long axis


@dataclass(frozen=True)
class Param:
    name: str
    type: str  # "object" (a scene object's name) or "float"
    default: Any = None
    required: bool = False
    description: str = ""


@dataclass(frozen=True)
class SkillSpec:
    name: str
    description: str
    params: tuple[Param, ...]
    start: Callable[..., SkillGen]  # (brainstem, **validated params) -> generator; may raise SkillRefused

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "parameters": [
                {
                    "name": p.name,
                    "type": p.type,
                    "required": p.required,
                    "default": p.default,
                    "description": p.description,
                }
                for p in self.params
            ],
        }


def ok(data: dict | None = None) -> Done:
    return ("succeeded", "", data or {})


def fail(reason: str, data: dict | None = None) -> Done:
    return ("failed", reason, data or {})


def validate_params(spec: SkillSpec, params: dict, objects: list[str]) -> dict:
    """Type-check params against the spec; returns the full argument dict with defaults filled in."""
    known = {p.name for p in spec.params}
    extra = sorted(set(params) - known)
    if extra:
        allowed = ", ".join(p.name for p in spec.params) or "none"
        raise SkillRefused(f"unknown parameter(s) {', '.join(extra)} for skill {spec.name!r} (parameters: {allowed})")
    args: dict = {}
    for p in spec.params:
        if p.name not in params:
            if p.required:
                raise SkillRefused(f"skill {spec.name!r} needs parameter {p.name!r} ({p.type})")
            args[p.name] = p.default
            continue
        v = params[p.name]
        if p.type == "object":
            if not isinstance(v, str):
                raise SkillRefused(f"parameter {p.name!r} must be an object name, got {v!r}")
            if v not in objects:
                raise SkillRefused(f"unknown object {v!r}; objects in this scene: {', '.join(objects)}")
        elif p.type == "float":
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise SkillRefused(f"parameter {p.name!r} must be a number, got {type(v).__name__} {v!r}")
            v = float(v)
            if not math.isfinite(v):
                raise SkillRefused(f"parameter {p.name!r} must be a finite number, got {v}")
        args[p.name] = v
    return args


def _in_range(name: str, v: float, lo: float, hi: float, unit: str = "m") -> None:
    if not lo <= v <= hi:
        raise SkillRefused(f"{name}={v:g} {unit} is out of range [{lo:g}, {hi:g}] {unit}")


# ----- building blocks --------------------------------------------------------------------------
def plan(bs: SimBrainstem, pos: np.ndarray, yaw: float, q_start: np.ndarray | None = None) -> np.ndarray:
    """Joint goal putting the tcp at pos, pointing down with the given yaw; SkillRefused if not."""
    why = workspace_violation(pos)
    if why:
        raise SkillRefused(why)
    res = bs.ik.solve(bs.world.arm_q() if q_start is None else q_start, pos, bs.down(yaw))
    if not res.ok:
        raise SkillRefused(
            f"target ({pos[0]:.3f}, {pos[1]:.3f}, {pos[2]:.3f}) is out of reach: inverse kinematics "
            f"left {res.pos_error * 1000:.1f} mm / {math.degrees(res.rot_error):.1f}° of error"
        )
    return res.q


def track(bs: SimBrainstem, q_goal: np.ndarray, tcp_goal: np.ndarray) -> Generator[None, None, str | None]:
    """Follow a speed-limited joint trajectory; returns None on arrival, else a failure reason."""
    w = bs.world
    traj = JointTrajectory(w.arm_q(), q_goal, w.time)
    while True:
        t = w.time
        err = float(np.linalg.norm(w.tcp_pos() - tcp_goal))
        if t >= traj.t_end and err < POS_TOL and float(np.max(np.abs(w.arm_qvel()))) < STILL_QVEL:
            return None
        if t > traj.t_end + SETTLE_TIMEOUT:
            return f"motion timed out {err * 1000:.1f} mm from its goal"
        # Aim where the trajectory will be when this control period ends (ctrl is held for it).
        bs.command_arm(traj.command(t + bs.control_dt))
        yield


def gripper(bs: SimBrainstem, target: float, max_time: float = 1.0) -> Generator[None, None, None]:
    """Drive the fingers toward target half-opening until they stop moving."""
    w = bs.world
    w.data.ctrl[w.grip_act] = target
    t0 = w.time
    while True:
        yield
        moving = abs(float(w.data.qvel[w.finger_vadr]))
        if (w.time - t0 > 0.15 and moving < 0.005) or w.time - t0 > max_time:
            return


def _current_yaw(bs: SimBrainstem) -> float:
    return yaw_of(bs.world.tcp_mat())


# ----- skills -----------------------------------------------------------------------------------
def locate(bs: SimBrainstem, object: str) -> SkillGen:
    def run() -> SkillGen:
        seen = {o["name"]: o for o in bs.perceive()}
        if object not in seen:
            return fail(f"object not visible: no pixel of {object} in the camera image")
        o = seen[object]
        bs.beliefs[object] = {k: v for k, v in o.items() if k not in ("name", "pixels")} | {"time": bs.world.time}
        # What stood around it then: the grasp keeps clear of it, even once the arm above hides it.
        bs.beliefs[object]["around"] = {n: {"bbox": v["bbox"]} for n, v in seen.items() if n != object}
        return ok({"object": object} | {k: v for k, v in o.items() if k != "name"})
        yield  # unreachable: makes run() a generator; perception finishes within its first tick

    return run()


def move_to(bs: SimBrainstem, x: float, y: float, z: float) -> SkillGen:
    goal = np.array([x, y, z])
    q = plan(bs, goal, _current_yaw(bs))

    def run() -> SkillGen:
        why = yield from track(bs, q, goal)
        return fail(why) if why else ok({"tcp": bs.world.tcp_pos().tolist()})

    return run()


def move_above(bs: SimBrainstem, object: str, height: float) -> SkillGen:
    _in_range("height", height, 0.05, 0.5)
    b = bs.belief(object)
    yaw = closest_grasp_yaw(b["yaw"], _current_yaw(bs))
    goal = np.array(b["position"]) + np.array([0.0, 0.0, height])
    q = plan(bs, goal, yaw)

    def run() -> SkillGen:
        why = yield from track(bs, q, goal)
        return fail(why) if why else ok({"object": object, "tcp": bs.world.tcp_pos().tolist()})

    return run()


def grasp(bs: SimBrainstem, object: str) -> SkillGen:
    w = bs.world
    if w.welded is not None:
        raise SkillRefused(f"already holding {w.welded}; release it first")
    if not getattr(w.objects[object], "graspable", True):
        raise SkillRefused(f"{object} is not graspable (it is fixed in place)")
    b = bs.belief(object)
    long_axis = _long_axis(b)
    avoided: str | None = None
    if long_axis is None:
        yaw = closest_grasp_yaw(b["yaw"], _current_yaw(bs))
        # Of the two finger lines across a square object, the one further from any neighbour, when the nearer
        # one comes too close to something.
        gap, blocker = _finger_clearance(bs, object, b, yaw)
        if gap < FINGER_MARGIN:
            other = yaw + (math.pi / 2 if yaw <= _current_yaw(bs) else -math.pi / 2)
            if _finger_clearance(bs, object, b, other)[0] > gap:
                yaw, avoided = other, blocker
    else:
        if b["extent"][0] and min(b["extent"]) > 2 * rm.FINGER_OPEN - 0.01:
            raise SkillRefused(f"{object} is too wide to grasp ({min(b['extent']) * 100:.1f} cm)")
        # Fingers close across the short side: the slide axis is perpendicular to the long axis.
        cur = _current_yaw(bs)
        yaw = cur + ((long_axis + math.pi / 2 - cur + math.pi / 2) % math.pi - math.pi / 2)
    centre = np.array(b["position"])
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
        left, right = w.pad_contacts(object)
        opening = w.gripper_opening()
        data = {"object": object, "opening": opening, "left_pad_contact": left, "right_pad_contact": right}
        if avoided is not None:
            data["avoided"] = avoided  # the fingers came down across the other side, clear of it
        if not (left and right):
            return fail(
                f"nothing grasped: {object} is not between both pads after closing "
                f"(left pad contact {left}, right pad contact {right}, opening {opening * 100:.1f} cm)",
                data,
            )
        w.weld(object)
        # What the robot knows of the grasp (from its belief, not ground truth), for placing later.
        bs.grasped = {
            "object": object,
            "tcp_above_centre": float(at[2] - centre[2]),
            "rel_yaw": float(b["yaw"] - yaw),
            "long_axis_rel": None if long_axis is None else float(long_axis - yaw),
            "opening": opening,
        }
        return ok(data)

    return run()


FINGER_HALF_WIDTH = 0.012  # across the finger line (m)
FINGER_MARGIN = 0.008  # clearance (m) from a neighbour's located footprint below which the grasp turns


def _finger_clearance(bs: SimBrainstem, object: str, b: dict, yaw: float) -> tuple[float, str | None]:
    """How far (m) the open fingers coming down at this yaw stay from the nearest perceived neighbour's
    footprint (negative: they land on it), and that neighbour; (inf, None) when nothing is near.

    From perception: what stood around the object at its locate, other locates, and what the camera sees now
    (the arm above it hides its surroundings), never ground truth.
    """
    boxes: dict[str, list[list[float]]] = {}  # every footprint known of each neighbour: a partial view is smaller
    sources = (b.get("around", {}), bs.beliefs, {o["name"]: o for o in bs.perceive()})
    for source in sources:
        for n, o in source.items():
            if n != object and "bbox" in o and getattr(bs.world.objects.get(n), "locate", "centre") == "centre":
                boxes.setdefault(n, []).append(o["bbox"])  # fixtures (containers, drawers) are met on purpose
    c = np.array(b["position"][:2])
    u = np.array([math.cos(yaw), math.sin(yaw)])
    v = np.array([-u[1], u[0]])
    half = 0.5 * max(b.get("extent", [0.0, 0.0]) or [0.0])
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


def _long_axis(b: dict, ratio: float = ELONGATED) -> float | None:
    """Yaw of a located object's long axis, or None when its top face is about square."""
    a, c = b.get("extent", (0.0, 0.0))
    if a > ratio * c:
        return b["yaw"]
    if c > ratio * a:
        return b["yaw"] + math.pi / 2
    return None


def lift(bs: SimBrainstem, height: float) -> SkillGen:
    _in_range("height", height, 0.0, 0.5)
    goal = bs.world.tcp_pos() + np.array([0.0, 0.0, height])
    q = plan(bs, goal, _current_yaw(bs))

    def run() -> SkillGen:
        why = yield from track(bs, q, goal)
        return fail(why) if why else ok({"tcp": bs.world.tcp_pos().tolist(), "holding": bs.world.holding()})

    return run()


def release(bs: SimBrainstem) -> SkillGen:
    def run() -> SkillGen:
        held = bs.world.holding()
        bs.world.unweld()
        bs.grasped = None
        yield from gripper(bs, rm.FINGER_OPEN)
        return ok({"released": held})

    return run()


def open_gripper(bs: SimBrainstem) -> SkillGen:
    def run() -> SkillGen:
        # An open hand cannot hold anything, so the grasp weld goes too.
        bs.world.unweld()
        bs.grasped = None
        yield from gripper(bs, rm.FINGER_OPEN)
        return ok({"opening": bs.world.gripper_opening()})

    return run()


def close_gripper(bs: SimBrainstem) -> SkillGen:
    def run() -> SkillGen:
        yield from gripper(bs, rm.FINGER_CLOSED)
        return ok({"opening": bs.world.gripper_opening(), "holding": bs.world.holding()})

    return run()


def home(bs: SimBrainstem) -> SkillGen:
    q = np.array(rm.HOME_Q)
    goal, _ = bs.ik.fk(q)

    def run() -> SkillGen:
        why = yield from track(bs, q, goal)
        return fail(why) if why else ok({"tcp": bs.world.tcp_pos().tolist()})

    return run()


def wait(bs: SimBrainstem, seconds: float) -> SkillGen:
    _in_range("seconds", seconds, 0.0, 10.0, "s")

    def run() -> SkillGen:
        bs.hold_arm()
        t0 = bs.world.time
        while bs.world.time - t0 < seconds - 1e-9:
            yield
        return ok({"waited": bs.world.time - t0})

    return run()


def evaluate(bs: SimBrainstem, timeout: float) -> SkillGen:
    _in_range("timeout", timeout, 0.0, 60.0, "s")

    def run() -> SkillGen:
        t0 = bs.world.time
        while True:
            r = bs.success()
            if r["success"]:
                return ok(r)
            if bs.world.time - t0 >= timeout:
                return fail(r["reason"], r)
            yield

    return run()


_OBJ = Param("object", "object", required=True, description="scene object name")
SKILLS: dict[str, SkillSpec] = {
    s.name: s
    for s in (
        SkillSpec(
            "locate", "Find the object in the camera's segmentation and depth; store its position.", (_OBJ,), locate
        ),
        SkillSpec(
            "move_above",
            "Move the tool above the located object, gripper down and aligned.",
            (_OBJ, Param("height", "float", 0.10, description="tcp height above the object centre (m)")),
            move_above,
        ),
        SkillSpec(
            "move_to",
            "Move the tool to a point (world frame, m), gripper pointing down.",
            (
                Param("x", "float", required=True),
                Param("y", "float", required=True),
                Param("z", "float", required=True),
            ),
            move_to,
        ),
        SkillSpec("grasp", "Open, descend onto the located object, close and check it is held.", (_OBJ,), grasp),
        SkillSpec("release", "Let go of the held object and open the gripper.", (), release),
        SkillSpec(
            "lift", "Raise the tool straight up.", (Param("height", "float", 0.15, description="rise (m)"),), lift
        ),
        SkillSpec("open_gripper", "Open the gripper fully (drops anything held).", (), open_gripper),
        SkillSpec("close_gripper", "Close the gripper.", (), close_gripper),
        SkillSpec("home", "Return the arm to its home pose.", (), home),
        SkillSpec(
            "wait",
            "Hold still for a while, e.g. until the view clears.",
            (Param("seconds", "float", 0.5, description="how long (s, at most 10)"),),
            wait,
        ),
        SkillSpec(
            "evaluate",
            "Wait until the task's success condition has held long enough, or time out.",
            (Param("timeout", "float", 3.0, description="sim seconds to wait"),),
            evaluate,
        ),
    )
}


# The manipulation skills live in their own module, which imports the building blocks above.
from sim.skills_manip import MANIP_SKILLS  # noqa: E402

SKILLS.update({s.name: s for s in MANIP_SKILLS})

from sim.skills_composite import COMPOSITE_SKILLS  # noqa: E402

SKILLS.update({s.name: s for s in COMPOSITE_SKILLS})


def skill_specs() -> list[dict]:
    return [s.to_dict() for s in SKILLS.values()]
