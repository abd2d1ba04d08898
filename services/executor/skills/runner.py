"""Driving a skill: hand its requests to whoever serves them and send it their replies.

`SkillRun` is the driver-independent part: it starts a skill, answers nothing itself, and knows the rule that
makes a skill's refusal a refusal: a SkillRefused raised before the skill's first motion (while it only checks,
plans and looks) refuses it, nothing having moved; raised later, it fails it with that reason.
`run_skill` drives one over the bus (the executor): each primitive is a goal to the robot's controller, LOOK a
query to perception.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from services.executor.skills.arm import Arm, Look
from services.executor.skills.registry import Done, Skill, fail
from shared.errors import SkillRefused
from shared.messages.arm import ArmResult


@dataclass
class Request:
    """What a running skill asks for next: a primitive (a motion or the gripper), or a look."""

    what: Any

    @property
    def is_look(self) -> bool:
        return isinstance(self.what, Look)


class SkillRun:
    """One skill's generator and where it stands: `step(reply)` gives the next Request, or the Done it ended with."""

    def __init__(self, arm: Arm, skill: Skill, args: dict[str, Any]) -> None:
        self.arm = arm
        self.skill = skill
        self.gen = skill.start(arm, **args)  # SkillRefused here: refused
        self.moved = False  # a motion or gripper request has been made
        self.done: Done | None = None

    def step(self, reply: ArmResult | list[dict] | None = None) -> Request | Done:
        """Send the last request's reply (None for the first step); the next request, or how the skill ended.
        A SkillRefused before the first motion propagates (the skill is refused); after it, it fails the skill."""
        if self.done is not None:
            return self.done
        if isinstance(reply, ArmResult) and reply.state is not None:
            self.arm.state = reply.state
        try:
            what = self.gen.send(reply)
        except StopIteration as stop:
            self.done = stop.value
            return self.done
        except SkillRefused as e:
            if not self.moved:
                self.done = ("refused", e.reason, {})
                raise
            self.done = fail(e.reason)
            return self.done
        except Exception as e:  # a bug in a skill must not wedge whoever drives it
            self.done = fail(f"internal error in skill: {type(e).__name__}: {e}")
            return self.done
        req = Request(what)
        if not req.is_look:
            self.moved = True
        return req

    def close(self) -> None:
        self.gen.close()
