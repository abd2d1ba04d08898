"""Scene base class: objects, a seeded pose randomizer, a ground-truth success predicate, a time limit."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from sim.fixtures import Container
from sim.robot_model import ObjectSpec  # noqa: F401 - re-exported for scene modules


class GroundTruth(Protocol):
    """What a success predicate may read: simulator truth, never perception."""

    @property
    def time(self) -> float: ...

    def object_pos(self, name: str) -> np.ndarray: ...

    def object_quat(self, name: str) -> np.ndarray: ...

    def object_bottom_z(self, name: str) -> float: ...

    def object_half(self, name: str) -> np.ndarray: ...

    def is_held(self, name: str) -> bool: ...

    def object_xmat(self, name: str) -> np.ndarray: ...

    def object_speed(self, name: str) -> float: ...

    def joint_pos(self, joint: str) -> float: ...

    def touching(self, a: str, b: str | None = None) -> bool: ...

    def tcp_pos(self) -> np.ndarray: ...

    def particle_positions(self, name: str) -> np.ndarray: ...

    def particle_speeds(self, name: str) -> np.ndarray: ...


@dataclass
class SuccessCheck:
    """One evaluation of a scene's instantaneous predicate."""

    ok: bool
    reason: str
    details: dict = field(default_factory=dict)


Pose = tuple[np.ndarray, np.ndarray]  # (pos xyz, quat wxyz)


class Scene:
    """A task. Subclasses set the class attributes (time_limit and hold_duration only where a task differs from
    the defaults here) and implement sample_poses and check."""

    name: ClassVar[str] = ""
    objects: ClassVar[tuple] = ()  # ObjectSpecs (free, graspable) and fixtures (sim.fixtures)
    time_limit: ClassVar[float] = 30.0  # sim seconds an episode is given
    hold_duration: ClassVar[float] = 0.5  # predicate must hold this long, continuously
    default_target: ClassVar[str | None] = None

    def __init__(self, target: str | None = None) -> None:
        names = [o.name for o in self.objects]
        self.target = target if target is not None else self.default_target
        if self.target is not None and self.target not in names:
            raise ValueError(f"unknown target {self.target!r}; objects: {', '.join(names)}")

    @classmethod
    def named_in(cls, instruction: str) -> list[str]:
        """The graspable objects an instruction names, in its order ("put the green cube on ..." -> green_block).

        Names are matched as words ("green_block" as "green block"), with the usual synonyms of block, and "the
        green one" (or bare "green") where green begins the name of one object alone.
        """
        text = " " + re.sub(r"[^a-z0-9]+", " ", instruction.lower()) + " "
        text = re.sub(r" (?:cube|brick)s? ", " block ", text)
        graspable = [o.name for o in cls.objects if getattr(o, "graspable", False)]
        firsts = [n.split("_")[0] for n in graspable]
        found = []
        for name, first in zip(graspable, firsts, strict=True):
            at = text.find(" " + name.replace("_", " ") + " ")
            if at < 0 and "_" in name and firsts.count(first) == 1:  # "... on the blue one": blue_block
                spots = (text.find(f" {first} {word} ") for word in ("one", "ones", "block", "piece"))
                at = min((i for i in spots if i >= 0), default=text.find(f" {first} "))  # "stack blue on red"
            if at >= 0:
                found.append((at, name))
        return [name for _, name in sorted(found)]

    @classmethod
    def for_task(cls, target: str | None = None, instruction: str | None = None) -> Scene:
        """The scene judged about `target`, else about the first object the instruction names, else its default."""
        named = cls.named_in(instruction) if instruction else []
        return cls(target or (named[0] if named else None))

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        raise NotImplementedError

    def initial_joints(self, rng: np.random.Generator) -> dict[str, float]:
        """Start positions of fixture joints (a drawer's opening), drawn after the poses."""
        return {}

    def check(self, gt: GroundTruth) -> SuccessCheck:
        raise NotImplementedError

    def goal_of(self, obj: str) -> str | None:
        """The entity obj is meant to end up on or in (anomaly injection reads it), else None."""
        return None

    def spec(self, name: str):
        return next(o for o in self.objects if o.name == name)

    def info(self, seed: int) -> dict:
        return {
            "name": self.name,
            "seed": seed,
            "target": self.target,
            # Loose particles (sim.fixtures.Particles) are in the world but no object anyone names.
            "objects": [o.to_dict() for o in self.objects if getattr(o, "entity", True)],
            "time_limit": self.time_limit,
            "hold_duration": self.hold_duration,
        }


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def sample_separated_xy(
    rng: np.random.Generator,
    n: int,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    min_dist: float,
    max_tries: int = 1000,
) -> list[np.ndarray]:
    """Rejection-sample n points in a rectangle, pairwise at least min_dist apart."""
    for _ in range(max_tries):
        pts = [np.array([rng.uniform(*x_range), rng.uniform(*y_range)]) for _ in range(n)]
        if all(np.linalg.norm(a - b) >= min_dist for i, a in enumerate(pts) for b in pts[i + 1 :]):
            return pts
    raise RuntimeError("could not place objects without overlap")


# At rest: centre slower than this (m/s).
REST_SPEED = 0.01


def in_container(gt: GroundTruth, obj: str, container: Container) -> tuple[bool, str]:
    """Whether a free object's centre lies inside the container's inner volume, below its rim.

    Same idea as RoboCasa's pick-and-place success (object within the receptacle's bounds, cf.
    robocasa's object_utils.check_obj_in_receptacle), on the container's known inner box.
    """
    c = gt.object_pos(container.name)
    local = gt.object_xmat(container.name).T @ (gt.object_pos(obj) - c)
    hx, hy = container.inner_half
    if abs(local[0]) > hx or abs(local[1]) > hy:
        return (
            False,
            f"{obj} is not over the inside of {container.name} (offset {local[0] * 100:.1f}, {local[1] * 100:.1f} cm)",
        )
    bottom = gt.object_bottom_z(obj) - c[2]
    if bottom > container.height - 0.005:
        return False, f"{obj} is above the rim of {container.name} (bottom {bottom * 100:.1f} cm up)"
    if local[2] < 0:
        return False, f"{obj} is below the floor of {container.name}"
    return True, f"{obj} is in {container.name}"


class HoldTracker:
    """Turns an instantaneous predicate into 'held continuously for hold_duration'."""

    def __init__(self, hold_duration: float) -> None:
        self.hold_duration = hold_duration
        self.since: float | None = None
        self.last = SuccessCheck(False, "not evaluated yet")

    def update(self, check: SuccessCheck, t: float) -> None:
        if check.ok:
            self.since = t if self.since is None else self.since
        else:
            self.since = None
        self.last = check

    def held_for(self, t: float) -> float:
        return 0.0 if self.since is None else t - self.since

    def result(self, t: float) -> dict:
        held = self.held_for(t)
        ok = self.last.ok and held >= self.hold_duration - 1e-9
        if ok:
            reason = self.last.reason
        elif self.last.ok:
            reason = f"condition met but held only {held:.2f} s of {self.hold_duration:.2f} s"
        else:
            reason = self.last.reason
        return {
            "success": bool(ok),
            "reason": reason,
            "condition_now": bool(self.last.ok),
            "held_for": float(held),
            "hold_duration": float(self.hold_duration),
            **self.last.details,
        }
