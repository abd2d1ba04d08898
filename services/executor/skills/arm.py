"""What a skill knows of the robot: its last reported state, the arm's own kinematic model, and what the brain
learnt (the located objects, the grasp), plus the two requests a skill makes of the world.

A skill is a generator that yields requests and is sent their replies: a primitive of shared.messages.arm (the
controller runs it and answers with an ArmResult, the robot's state as it ended), or LOOK (perception answers
with what it sees now: one dict per object, PerceivedObject's fields). Whoever drives it (runner.py: the
executor over the bus, or a simulator in the same process) updates the Arm's state before each reply.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

from services.executor.skills.beliefs import Belief, Grasp
from shared.arm.kinematics import IKSolver
from shared.arm.poses import down_rotation, rotvec, yaw_of
from shared.errors import SkillRefused
from shared.messages import RobotState


@dataclass(frozen=True)
class Look:
    """A request for what perception sees now."""


LOOK = Look()


@dataclass
class Arm:
    """The robot as the skills see it. `state` is the latest the robot reported (None: none yet)."""

    ik: IKSolver = field(default_factory=IKSolver)
    state: RobotState | None = None
    beliefs: dict[str, Belief] = field(default_factory=dict)  # what locate learnt of each object
    grasped: Grasp | None = None  # what grasp learnt about the held object, for placing
    nameable: Collection[str] = ()  # what perception can name: the objects a skill may be given

    def reset(self) -> None:
        """A new episode: nothing located, nothing grasped."""
        self.beliefs = {}
        self.grasped = None

    def _state(self) -> RobotState:
        if self.state is None:
            raise SkillRefused("the robot has reported no state yet")
        return self.state

    @property
    def time(self) -> float:
        return self._state().sim_time

    def arm_q(self) -> np.ndarray:
        return np.array(self._state().joints, dtype=float)

    def tcp_pos(self) -> np.ndarray:
        return np.array(self._state().tcp, dtype=float)

    def tcp_mat(self) -> np.ndarray:
        r = self._state().tcp_rotvec
        if r is None:
            raise SkillRefused("the robot reports no tool orientation")
        return rotvec(np.array(r, dtype=float))

    def current_yaw(self) -> float:
        return yaw_of(self.tcp_mat())

    @property
    def force(self) -> float:
        return self._state().force

    def gripper_signals(self) -> tuple[float, float, str]:
        """The finger opening (m), the commanded opening (m), and the 2F-85's object detection (gOBJ)."""
        s = self._state()
        return s.gripper, s.gripper if s.gripper_target is None else s.gripper_target, s.gripper_status

    @staticmethod
    def down(yaw: float) -> np.ndarray:
        return down_rotation(yaw)

    def belief(self, obj: str) -> Belief:
        if obj not in self.beliefs:
            raise SkillRefused(f"{obj} has not been located yet; call locate({obj!r}) first")
        return self.beliefs[obj]
