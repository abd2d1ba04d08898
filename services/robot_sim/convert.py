"""Between the simulation core's plain dicts and the bus messages."""

from __future__ import annotations

import base64
import time
from typing import Any

import numpy as np

from shared.messages import (
    CompressedImage,
    FoxgloveTime,
    PerceivedObject,
    RawImage,
    RobotState,
)


def robot_state(robot: str, s: dict[str, Any]) -> RobotState:
    """What the arm and the gripper report; the simulator's truth in `s` (objects, holding) stays out."""
    return RobotState(
        robot=robot,
        sim_time=s["time"],
        joints=s["joint_positions"],
        gripper=s["gripper_opening"],
        gripper_target=s["gripper_target"],
        gripper_status=s["gripper_status"],
        tcp=tuple(s["tcp_position"]),
        skill=s["active_skill"],
        velocities=s["joint_velocities"],
        estop=s["estop"],
    )


def perceived(objects: list[dict[str, Any]]) -> list[PerceivedObject]:
    return [
        PerceivedObject(
            name=o["name"],
            position=tuple(o["position"]),
            pixels=o["pixels"],
            yaw=o.get("yaw"),
            extent=tuple(o["half_extents"]) if o.get("half_extents") else None,
        )
        for o in objects
    ]


def rgb_message(jpeg: bytes, frame_id: str, wall: float | None = None) -> CompressedImage:
    return CompressedImage(
        timestamp=FoxgloveTime.from_seconds(wall if wall is not None else time.time()),
        frame_id=frame_id,
        data=base64.b64encode(jpeg).decode(),
    )


def depth_message(depth_m: np.ndarray, frame_id: str, wall: float | None = None) -> RawImage:
    """Depth as 16-bit millimetres (0 where nothing was hit closer than 65 m)."""
    mm = np.clip(np.nan_to_num(depth_m * 1000.0, nan=0.0, posinf=0.0), 0, 65535).astype("<u2")
    h, w = mm.shape
    return RawImage(
        timestamp=FoxgloveTime.from_seconds(wall if wall is not None else time.time()),
        frame_id=frame_id,
        width=w,
        height=h,
        step=2 * w,
        data=base64.b64encode(mm.tobytes()).decode(),
    )
