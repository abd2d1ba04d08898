"""Helpers for the service-core tests: a bus probe, a polling wait and the skill registry of a pick robot."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import TypeVar

from shared.bus import Envelope, MemoryBus, MemoryHub
from shared.messages import Message, ParamSpec, SkillSpec

M = TypeVar("M", bound=Message)

ROBOT = "ur5e-1"
OBJECTS = ["red_block", "green_block", "blue_block"]


def _obj(description: str, name: str) -> SkillSpec:
    return SkillSpec(name=name, description=description, params=[ParamSpec(name="object", type="object")])


SKILLS = [
    _obj("find an object in the camera image", "locate"),
    _obj("move the open gripper above an object", "move_above"),
    _obj("lower, close the gripper on an object", "grasp"),
    SkillSpec(
        name="lift",
        description="lift what the gripper holds",
        params=[ParamSpec(name="height", type="float", required=False, default=0.15)],
    ),
    SkillSpec(name="open_gripper", description="open the gripper"),
    SkillSpec(
        name="wait",
        description="hold still",
        params=[ParamSpec(name="seconds", type="float", required=False, default=0.5)],
    ),
    SkillSpec(name="evaluate", description="check the task's success predicate (executor only)"),
    _obj("locate, move above, grasp and lift an object", "pick"),
]


async def eventually(cond: Callable[[], object], timeout: float = 2.0, what: str = "condition") -> None:
    """Poll `cond` until it is truthy, or fail after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not reached within {timeout} s")
        await asyncio.sleep(0.005)


class Probe:
    """A MemoryBus on the hub that keeps every sample matching its key expression."""

    def __init__(self, hub: MemoryHub, key_expr: str = "fb/**") -> None:
        self.bus = MemoryBus(hub, "probe")
        self.samples: list[Envelope] = []
        self.bus.subscribe(key_expr, self.samples.append)

    def of(self, model: type[M], key: str | None = None) -> list[M]:
        """Decoded samples of one message type (by the schema in their attachment), optionally on one key."""
        return [
            env.decode(model)
            for env in self.samples
            if env.meta is not None and env.meta.schema == model.schema_id() and (key is None or env.key == key)
        ]

    def keys(self) -> list[str]:
        return [env.key for env in self.samples]
