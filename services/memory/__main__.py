"""Memory service: stores every task result from the bus, proposes lessons from it, and answers context queries
and the lesson requests a person makes through the gateway."""

from __future__ import annotations

import asyncio
import logging

from services.memory.core import TaskMemory
from services.memory.lessons import LessonBook
from shared.bus import Bus, Envelope, Role, keys
from shared.bus.service import run
from shared.messages import (
    ContextRequest,
    Lesson,
    LessonAdd,
    LessonDecision,
    LessonList,
    LessonQuery,
    MemoryContext,
    ReuseAnswer,
    ReuseRequest,
    SkillList,
    SkillsRequest,
    TaskResult,
)
from shared.settings import Settings

log = logging.getLogger("fb.memory")


class MemoryService:
    ROLE = Role.BRAIN

    def __init__(self, bus: Bus, settings: Settings) -> None:
        self.bus = bus
        self.memory = TaskMemory(
            settings.data_dir / "memory.sqlite3",
            skill_pool=settings.skill_pool == "on",
            promote_uses=settings.skill_promote_uses,
            promote_rate=settings.skill_promote_rate,
        )
        self.summarize_s = settings.memory_summarize_s
        self._upkeep: asyncio.Task[None] | None = None
        self.lessons = LessonBook(settings.data_dir / "memory.sqlite3")
        self.lessons_in_prompt = settings.memory_lessons

    async def start(self) -> None:
        self.bus.subscribe(keys.task_result(keys.ANY_TASK), self.on_result)
        self.bus.serve(keys.memory_context(), ContextRequest, self.on_context)
        self.bus.serve(keys.memory_reuse(), ReuseRequest, self.on_reuse)
        self.bus.serve(keys.memory_skills(), SkillsRequest, self.on_skills)
        self._upkeep = asyncio.create_task(self._summarize_every())
        self.bus.serve(keys.memory_lessons_list(), LessonQuery, self.on_lessons)
        self.bus.serve(keys.memory_lessons_add(), LessonAdd, self.on_add)
        self.bus.serve(keys.memory_lessons_decide(), LessonDecision, self.on_decide)
        log.info(
            "memory holds %d tasks, %d templates and %d lessons (full-text index: %s)",
            self.memory.count(),
            len(self.memory.templates.all()),
            self.lessons.count(),
            "FTS5" if self.memory.fts else "none, scanning",
        )

    def on_result(self, env: Envelope) -> None:
        result = env.decode(TaskResult)
        self.memory.record(result)
        log.info("remembered task %s (%s)", result.task_id, result.outcome)
        for lesson in self.lessons.propose_from(result):
            log.info("lesson %d (%s) has %d tasks as evidence", lesson.id, lesson.status, len(lesson.evidence))

    async def on_context(self, req: ContextRequest) -> MemoryContext:
        ctx = self.memory.context(req.instruction, req.limit, req.robot)
        # The fleet's approved lessons, whichever robot they were learned on (lessons.py).
        return ctx.model_copy(update={"lessons": self.lessons.approved(None, self.lessons_in_prompt)})

    async def on_lessons(self, req: LessonQuery) -> LessonList:
        return LessonList(lessons=self.lessons.find(req.status, req.robot, req.limit))

    async def on_add(self, req: LessonAdd) -> Lesson:
        lesson = self.lessons.add(req)
        log.info("lesson %d added by %s (%s)", lesson.id, lesson.proposed_by, lesson.status)
        return lesson

    async def on_decide(self, req: LessonDecision) -> Lesson:
        lesson = self.lessons.decide(req.lesson_id, req.action, req.approver, req.note)
        log.info("lesson %d %s by %s", lesson.id, lesson.status, lesson.decided_by)
        return lesson

    async def on_reuse(self, req: ReuseRequest) -> ReuseAnswer:
        answer = self.memory.reuse(req.instruction, req.objects)
        log.info("reuse for %s: %s", req.task_id or req.instruction, answer.source or answer.why)
        return answer

    async def on_skills(self, req: SkillsRequest) -> SkillList:
        return self.memory.skills(req.include_templates)

    async def _summarize_every(self) -> None:
        while True:
            await asyncio.sleep(self.summarize_s)
            merged = self.memory.summarize()
            if merged:
                log.info("merged near-identical templates (kept, merged): %s", merged)

    async def stop(self) -> None:
        if self._upkeep is not None:
            self._upkeep.cancel()
        self.lessons.close()
        self.memory.close()


if __name__ == "__main__":
    run("memory", MemoryService)
