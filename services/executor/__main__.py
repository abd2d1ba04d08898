"""Executor service: takes task requests for its robot and runs them one at a time."""

from __future__ import annotations

import logging

from services.executor.core import Executor, ExecutorConfig
from shared.bus import Bus
from shared.bus.service import run
from shared.settings import Settings
from shared.timeouts import PLAN_SETTINGS, expert_budget_s, plan_budget_s

log = logging.getLogger("fb.executor")


def config(settings: Settings) -> ExecutorConfig:
    """The executor's waits, each derived from the settings of the service it waits on (shared.timeouts)."""
    return ExecutorConfig(
        robot=settings.robot_id,
        query_timeout_s=settings.query_timeout_s,
        plan_timeout_s=plan_budget_s(settings),
        expert_timeout_s=expert_budget_s(settings),
        skill_timeout_s=settings.skill_timeout_s,
        task_timeout_s=settings.task_timeout_s,
        known_objects=settings.known_objects,
        model_latency=settings.model_latency,
    )


def make(bus: Bus, settings: Settings) -> Executor:
    cfg = config(settings)
    if cfg.task_timeout_s < cfg.plan_timeout_s:
        log.warning(
            "FB_TASK_TIMEOUT_S (%g s) is shorter than one plan may take (%g s, from %s): a slow model's task will "
            "hit the task's limit; raise FB_TASK_TIMEOUT_S",
            cfg.task_timeout_s,
            cfg.plan_timeout_s,
            PLAN_SETTINGS,
        )
    return Executor(bus, cfg)


if __name__ == "__main__":
    run("executor", make, Executor.ROLE)
