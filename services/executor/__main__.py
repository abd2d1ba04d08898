"""Executor service: takes task requests for its robot and runs them one at a time."""

from __future__ import annotations

from services.executor.core import Executor, ExecutorConfig
from shared.bus import Bus
from shared.bus.service import run
from shared.settings import Settings


def make(bus: Bus, settings: Settings) -> Executor:
    return Executor(
        bus,
        ExecutorConfig(
            robot=settings.robot_id,
            query_timeout_s=settings.query_timeout_s,
            plan_timeout_s=2 * settings.vlm_timeout_s + 30,
            task_timeout_s=settings.task_timeout_s,
        ),
    )


if __name__ == "__main__":
    run("executor", make)
