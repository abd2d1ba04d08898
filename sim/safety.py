"""Brainstem safety: joint and speed limits on every arm command, the arm-table contact stop.

Every arm command goes through `limit_command`: it is clipped to the joint ranges and
rate-limited so the commanded joint targets move no faster than the speed limit
(shared.arm.kinematics.JOINT_SPEED_LIMIT, with a small margin for the servo lead the trajectories add). Only
SimBrainstem.hold_arm (the current position: it can only brake) bypasses the rate limit. The
trajectories are timed to the limit too; `speed_violation` is the last line: a joint measured
faster than SPEED_TRIP times its limit (a servo overshoot, a push) stops the motion. Workspace
limits on tool targets are checked by the skills when they plan (shared.arm.workspace.workspace_violation)
and refuse with a reason.

An arm link (any geom of the arm and gripper body except the fingers, whose contacts are intended)
pressing into the table is a safety stop: the brainstem fails the active skill with "arm touched
the table" and holds the arm. Contact that persists after the stop only stops a later motion if
it presses in deeper, so a motion can still lift the arm clear. The emergency stop lives in
SimBrainstem.estop.
"""

from __future__ import annotations

import numpy as np

from shared.arm.kinematics import JOINT_SPEED_LIMIT
from sim.robot_model import ARM_JOINTS
from sim.world import World

COMMAND_RATE_MARGIN = 1.1  # commanded targets may move 10 % faster than the speed limit (servo lead)
DEEPER = 0.002  # m: a persisting table contact that presses this much deeper stops the motion again
CLEAR_TICKS = 10  # control periods without contact before a stopped arm counts as clear of the table
SPEED_TRIP = 1.5  # measured joint speed above this many times the limit stops the motion (gross overspeed)


def limit_command(world: World, q: np.ndarray, prev: np.ndarray, dt: float) -> np.ndarray:
    """The joint command actually sent: within the joint ranges, and at most one control period at
    the speed limit away from the previous command."""
    q = np.clip(np.asarray(q, dtype=float), world.arm_range[:, 0], world.arm_range[:, 1])
    step = JOINT_SPEED_LIMIT * COMMAND_RATE_MARGIN * dt
    return np.clip(q, prev - step, prev + step)


def speed_violation(world: World) -> str | None:
    qd = np.abs(world.arm_qvel())
    over = qd > SPEED_TRIP * JOINT_SPEED_LIMIT
    if not over.any():
        return None
    j = int(np.argmax(qd / JOINT_SPEED_LIMIT))
    return (
        f"joint speed limit exceeded: {ARM_JOINTS[j]} at {qd[j]:.2f} rad/s "
        f"(limit {JOINT_SPEED_LIMIT[j]:.2f}); motion stopped"
    )


def arm_geom_mask(world: World) -> np.ndarray:
    """Boolean mask over geoms: the arm's links and the gripper body, fingers excluded."""
    m = world.model
    base = m.body("base").id
    fingers = {m.body(f"{side}_finger").id for side in ("left", "right")}
    bodies = {base}
    for b in range(base + 1, m.nbody):
        if m.body_parentid[b] in bodies and b not in fingers:
            bodies.add(b)
    mask = np.zeros(m.ngeom, dtype=bool)
    mask[[g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]] = True
    return mask


class TableGuard:
    """Watches the contacts for an arm link on the table top; says when a motion must stop."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.arm = arm_geom_mask(world)
        self.stopped_depth: float | None = None  # penetration when it last stopped a motion
        self._clear = 0  # control periods without contact since then

    def reset(self) -> None:
        self.stopped_depth = None
        self._clear = 0

    def contact(self) -> tuple[str, float] | None:
        """(link body name, penetration depth m) of the deepest arm-table contact, or None."""
        d = self.world.data
        n = d.ncon
        if n == 0:
            return None
        pairs = d.contact.geom[:n]
        table = self.world.table_geom
        hit = (self.arm[pairs[:, 0]] & (pairs[:, 1] == table)) | (self.arm[pairs[:, 1]] & (pairs[:, 0] == table))
        if not hit.any():
            return None
        idx = np.flatnonzero(hit)
        dist = d.contact.dist[:n][idx]
        k = int(idx[int(np.argmin(dist))])
        g = int(pairs[k, 0] if self.arm[pairs[k, 0]] else pairs[k, 1])
        body = self.world.model.body(int(self.world.model.geom_bodyid[g])).name
        return body, float(max(-d.contact.dist[k], 0.0))

    def violation(self) -> str | None:
        """A reason when an arm link newly touches the table (or presses deeper), else None."""
        c = self.contact()
        if c is None:
            # A grazing contact comes and goes while the arm leaves the table: forget the stop
            # only once it has been clear for a while.
            self._clear += 1
            if self._clear >= CLEAR_TICKS:
                self.stopped_depth = None
            return None
        self._clear = 0
        body, depth = c
        if self.stopped_depth is not None and depth < self.stopped_depth + DEEPER:
            return None
        self.stopped_depth = depth
        return f"arm touched the table ({body}, {depth * 1000:.1f} mm into it); motion stopped"
