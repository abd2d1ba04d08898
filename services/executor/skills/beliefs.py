"""What the robot knows from perception, not ground truth: an object as `locate` saw it, and a grasp as `grasp` made it.

The skills' Arm keeps a Belief per located object (`beliefs`) and the Grasp of the held object (`grasped`); the
skills plan from these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

ELONGATED = 1.3  # top-face length / width ratio above which an object has a long axis


@dataclass
class Belief:
    """An object as locate perceived it (perception's PerceivedObject gives the fields' meaning)."""

    position: list[float]  # its reference point (world, m): a free object's centre, a container's rim centre, ...
    yaw: float  # of its top face (rad, mod 90°)
    top: float  # height of its top face (m)
    extent: list[float]  # top face length along yaw and across it (m)
    bbox: list[float]  # top face x-y bounds (x0, y0, x1, y1)
    floor: float | None = None  # a container's floor: its lowest visible point inside (m)
    time: float = 0.0  # sim time of the locate
    around: dict[str, list[float]] = field(default_factory=dict)  # bbox of every other object seen then

    @classmethod
    def perceived(cls, seen: dict[str, dict[str, Any]], name: str, time: float) -> Belief:
        """The belief about `name` from one perceive() (by object name), and the footprints around it."""
        o = seen[name]
        return cls(
            position=o["position"],
            yaw=o["yaw"],
            top=o["top"],
            extent=o["extent"],
            bbox=o["bbox"],
            floor=o.get("floor"),
            time=time,
            around={n: v["bbox"] for n, v in seen.items() if n != name},
        )

    def floor_z(self, depth: float = 0.05) -> float:
        """A container's floor height: as seen, else `depth` below its rim."""
        return self.top - depth if self.floor is None else self.floor

    def long_axis(self, ratio: float = ELONGATED) -> float | None:
        """Yaw of its long axis, or None when its top face is about square (sides within `ratio`)."""
        a, c = self.extent
        if a > ratio * c:
            return self.yaw
        if c > ratio * a:
            return self.yaw + math.pi / 2
        return None

    def to_dict(self) -> dict[str, Any]:
        """As the robot's state reports it (the perceive() fields, then time and what stood around)."""
        d: dict[str, Any] = {
            "position": self.position,
            "yaw": self.yaw,
            "top": self.top,
            "extent": self.extent,
            "bbox": self.bbox,
        }
        if self.floor is not None:
            d["floor"] = self.floor
        return d | {"time": self.time, "around": {n: {"bbox": bb} for n, bb in self.around.items()}}


@dataclass(frozen=True)
class Grasp:
    """What grasp learnt about the object it holds (from its belief, not ground truth), for placing it later."""

    object: str
    tcp_above_centre: float  # tcp height over the object's centre (m)
    rel_yaw: float  # the object's yaw relative to the tool's (rad)
    long_axis_rel: float | None  # its long axis relative to the tool's yaw (rad); None: about square
    opening: float  # finger opening once closed on it (m)
