"""Memory service: stores every task result from the bus and answers context queries."""

from __future__ import annotations

import logging

from services.memory.core import TaskMemory
from shared.bus import Bus, Envelope, keys
from shared.bus.service import run
from shared.messages import ContextRequest, MemoryContext, ReuseAnswer, ReuseRequest, TaskResult
from shared.settings import Settings

log = logging.getLogger("fb.memory")


class MemoryService:
    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.bus = bus
        self.memory = TaskMemory(settings.data_dir / "memory.sqlite3")

    async def start(self) -> None:
        self.bus.subscribe(keys.task_result(keys.ANY_TASK), self.on_result)
        self.bus.serve(keys.memory_context(), ContextRequest, self.on_context)
        self.bus.serve(keys.memory_reuse(), ReuseRequest, self.on_reuse)
        log.info(
            "memory holds %d tasks and %d templates (full-text index: %s)",
            self.memory.count(),
            len(self.memory.templates.all()),
            "FTS5" if self.memory.fts else "none, scanning",
        )

    def on_result(self, env: Envelope) -> None:
        result = env.decode(TaskResult)
        self.memory.record(result)
        log.info("remembered task %s (%s)", result.task_id, result.outcome)

    async def on_context(self, req: ContextRequest) -> MemoryContext:
        return self.memory.context(req.instruction, req.limit, req.robot)

    async def on_reuse(self, req: ReuseRequest) -> ReuseAnswer:
        answer = self.memory.reuse(req.instruction, req.objects)
        log.info("reuse for %s: %s", req.task_id or req.instruction, answer.source or answer.why)
        return answer

    async def stop(self) -> None:
        self.memory.close()


if __name__ == "__main__":
    run("memory", MemoryService)
