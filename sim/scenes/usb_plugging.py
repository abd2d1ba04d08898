"""usb_plugging: insert a USB plug into a port with a few mm of clearance."""

from __future__ import annotations

import math

import numpy as np

from sim.fixtures import Port
from sim.robot_model import TABLE_Z, ObjectSpec
from sim.scenes.base import REST_SPEED, GroundTruth, Pose, Scene, SuccessCheck, yaw_quat
from sim.scenes.registry import register_scene

# The plug stands on its connector: a 16 mm long 8 x 14 mm connector box under an 18 x 30 x 40 mm
# grip. Seated, the connector stands on the floor of the 14 mm deep socket and the grip stays 2 mm
# clear of the housing: four contacts, not the sixteen of a grip resting on the hole's four walls.
CONNECTOR_HALF = (0.004, 0.007, 0.008)
GRIP_HALF = (0.009, 0.015, 0.02)
_HZ = CONNECTOR_HALF[2] + GRIP_HALF[2]  # half height of the whole plug
PLUG = ObjectSpec(
    "usb_plug",
    "white",
    (0.92, 0.92, 0.94, 1.0),
    half_size=(GRIP_HALF[0], GRIP_HALF[1], _HZ),
    mass=0.02,
    shape="composite",
    kind="usb_plug",
    parts=(
        ("box", GRIP_HALF, (0.0, 0.0, _HZ - GRIP_HALF[2])),
        ("box", CONNECTOR_HALF, (0.0, 0.0, -_HZ + CONNECTOR_HALF[2])),
    ),
)
# 1.5 mm of clearance on every side of the connector; the socket is 14 mm deep.
PORT = Port(socket_half=(CONNECTOR_HALF[0] + 0.0015, CONNECTOR_HALF[1] + 0.0015), depth=0.014)

# Seated: the connector tip at least 8 mm below the socket's mouth and its axis within 2 mm of the
# socket's, released and at rest (the thresholds). The form is ManiSkill's PegInsertionSide
# success (the peg head inside the hole past a depth, within the hole's radius laterally, which
# there has 3 mm of clearance); taking the offset at both the tip and the mouth also bounds the tilt,
# as robosuite's TwoArmPegInHole does with its angle check; RoboCasa-style, the gripper must have let go.
MIN_DEPTH = 0.008
MAX_LATERAL = 0.002
PLUG_X, PLUG_Y = (0.0, 0.30), (0.30, 0.42)
PORT_X, PORT_Y = (0.0, 0.30), (0.54, 0.64)


@register_scene("usb_plugging")
class UsbPlugging(Scene):
    objects = (PLUG, PORT)
    default_target = "usb_plug"

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Pose]:
        # Separate bands keep them apart: the port at the back, the plug in front.
        port = np.array([rng.uniform(*PORT_X), rng.uniform(*PORT_Y), TABLE_Z]), yaw_quat(rng.uniform(0, np.pi / 2))
        plug = (
            np.array([rng.uniform(*PLUG_X), rng.uniform(*PLUG_Y), TABLE_Z + _HZ]),
            yaw_quat(rng.uniform(0, np.pi)),
        )
        return {PORT.name: port, PLUG.name: plug}

    def goal_of(self, obj: str) -> str | None:
        return PORT.name if obj == PLUG.name else None

    def check(self, gt: GroundTruth) -> SuccessCheck:
        return plugged(gt, PLUG, PORT)


def insertion(gt: GroundTruth, plug: ObjectSpec, port: Port) -> tuple[float, float]:
    """How deep the connector tip is below the socket's mouth, and the largest lateral offset of the
    connector's axis from the socket's (at the tip and where it passes the mouth), in metres."""
    Rs = gt.object_xmat(port.name)
    mouth = gt.object_pos(port.name) + Rs[:, 2] * port.height
    R = gt.object_xmat(plug.name)
    axis = R[:, 2]
    tip = gt.object_pos(plug.name) - axis * plug.half_size[2]
    depth = float((mouth - tip) @ Rs[:, 2])
    conn_len = 2 * CONNECTOR_HALF[2]
    lateral = 0.0
    for p in (tip, tip + axis * min(max(depth, 0.0), conn_len)):
        local = Rs.T @ (p - mouth)
        lateral = max(lateral, math.hypot(local[0], local[1]))
    return depth, lateral


def plugged(gt: GroundTruth, plug: ObjectSpec, port: Port) -> SuccessCheck:
    depth, lateral = insertion(gt, plug, port)
    held = gt.is_held(plug.name) or gt.touching(plug.name)
    details = {"depth": depth, "lateral": lateral, "gripper_touching": bool(held)}
    if depth < MIN_DEPTH or lateral > MAX_LATERAL:
        return SuccessCheck(
            False,
            f"{plug.name} is not seated in {port.name}: connector {depth * 1000:.1f} mm deep (needs "
            f"{MIN_DEPTH * 1000:.0f}), {lateral * 1000:.1f} mm off the socket axis (max {MAX_LATERAL * 1000:.0f})",
            details,
        )
    if held:
        return SuccessCheck(False, f"{plug.name} is seated but the gripper still touches it", details)
    if gt.object_speed(plug.name) > REST_SPEED:
        return SuccessCheck(False, f"{plug.name} is seated but still moving", details)
    return SuccessCheck(
        True, f"{plug.name} seated {depth * 1000:.1f} mm deep, {lateral * 1000:.1f} mm off axis", details
    )
