"""The step-wise baseline on every registered scene, clean: each answer is the next call for the scene as it is now
and what was done, and the episode ends with the task done, as the referee judges it. (It once indexed the calls
made into a program rewritten for the scene now: with the first shoe packed, that program had fewer steps than were
made, and it answered done() with the second shoe still out.)"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from sim import SimBrainstem
from tests.integration.harness import run_stepwise
from tests.integration.test_offline_programs import INSTRUCTIONS

pytestmark = [pytest.mark.sim, pytest.mark.timeout(240)]


@pytest.fixture(scope="module")
def bs() -> Iterator[SimBrainstem]:
    b = SimBrainstem()
    yield b
    b.close()


@pytest.mark.parametrize("scene", sorted(INSTRUCTIONS))
async def test_step_by_step_does_every_task_clean(bs: SimBrainstem, scene: str) -> None:
    ep = await run_stepwise(bs, scene, 1, INSTRUCTIONS[scene])
    assert ep.end.status == "done" and ep.success["success"] is True, (ep.success, ep.program)
