"""The cerebellum's task loop: reset the scene, ask the cortex for a program, run it, judge it from the simulator."""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field
from typing import Any

from services.executor.actions import SkillClient
from shared import keys
from shared.bus import Bus, Envelope
from shared.errors import BusError
from shared.messages import (
    DiagnoseRequest,
    Diagnosis,
    PlanRequest,
    ProgramMessage,
    ResetReply,
    ResetRequest,
    RobotInfo,
    SkillResult,
    TaskEvent,
    TaskRequest,
    TaskResult,
    TaskStatus,
)
from shared.program import SkillCall

log = logging.getLogger("fb.executor")

MAX_PENDING_PROGRAMS = 256


@dataclass(frozen=True)
class ExecutorConfig:
    robot: str
    query_timeout_s: float = 10.0
    plan_timeout_s: float = 150.0
    skill_timeout_s: float = 60.0
    task_timeout_s: float = 300.0


class TaskFailed(Exception):
    """Ends a task early with a reason a person can act on."""


@dataclass
class Run:
    """What the executor knows about the task it is running."""

    req: TaskRequest
    started: float = field(default_factory=time.time)
    vlm_calls: int = 0
    program_text: str = ""
    anomalies: list[dict[str, Any]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    sim_s: float = 0.0


class Executor:
    def __init__(self, bus: Bus, config: ExecutorConfig) -> None:
        self.bus = bus
        self.config = config
        self.skills = SkillClient(bus, config.robot)
        self.robot_info: RobotInfo | None = None
        self._robot_info_seen = asyncio.Event()
        self._queue: asyncio.Queue[TaskRequest] = asyncio.Queue()
        self._programs: dict[str, asyncio.Future[ProgramMessage]] = {}
        self._worker: asyncio.Task[None] | None = None

    async def start(self) -> None:
        self.skills.start()
        self.bus.subscribe(keys.robot_info(self.config.robot), self._on_robot_info)
        self.bus.subscribe(keys.task_request(keys.ANY_TASK), self._on_request)
        self.bus.subscribe(keys.task_program(keys.ANY_TASK), self._on_program)
        self._worker = asyncio.create_task(self._work())

    async def stop(self) -> None:
        if self._worker is not None:
            self._worker.cancel()

    # -- bus inputs
    def _on_robot_info(self, env: Envelope) -> None:
        self.robot_info = env.decode(RobotInfo)
        self._robot_info_seen.set()

    def _on_request(self, env: Envelope) -> None:
        req = env.decode(TaskRequest)
        if req.robot == self.config.robot:  # another robot's executor takes the others
            self._queue.put_nowait(req)

    def _program_future(self, task_id: str) -> asyncio.Future[ProgramMessage]:
        fut = self._programs.get(task_id)
        if fut is None:
            if len(self._programs) >= MAX_PENDING_PROGRAMS:
                # Forget the oldest program nobody waits for (another robot's, or one whose request never came);
                # a future still pending is the running task's.
                stray = next((k for k, f in self._programs.items() if f.done()), None)
                if stray is not None:
                    self._programs.pop(stray)
            fut = asyncio.get_running_loop().create_future()
            self._programs[task_id] = fut
        return fut

    def _on_program(self, env: Envelope) -> None:
        msg = env.decode(ProgramMessage)
        fut = self._program_future(msg.task_id)  # a program may arrive before its request (replay)
        if not fut.done():
            fut.set_result(msg)

    # -- task loop
    async def _work(self) -> None:
        while True:
            req = await self._queue.get()
            await self.run_task(req)

    async def event(
        self, task_id: str, kind: str, message: str = "", status: TaskStatus | None = None, **data: Any
    ) -> None:
        await self.bus.publish(
            keys.task_event(task_id),
            TaskEvent(task_id=task_id, kind=kind, status=status, message=message, data=data),  # type: ignore[arg-type]
        )

    async def run_task(self, req: TaskRequest) -> TaskResult:
        run = Run(req)
        status: str = "failed"
        reason = ""
        success: dict[str, Any] = {}
        try:
            async with asyncio.timeout(self.config.task_timeout_s):
                success = await self._run(run)
            status = "succeeded" if success.get("success") else "failed"
            reason = str(success.get("reason", ""))
        except TaskFailed as exc:
            reason = str(exc)
        except TimeoutError:
            reason = f"the task took longer than {self.config.task_timeout_s:g} s"
        except asyncio.CancelledError:
            status, reason = "cancelled", "the executor stopped"
            raise
        except Exception as exc:  # a bug must fail the task with a reason, not leave it running forever
            log.exception("task %s failed", req.task_id)
            reason = f"executor error: {type(exc).__name__}: {exc}"
        finally:
            self._programs.pop(req.task_id, None)
            run.timings["total_s"] = time.time() - run.started
            run.timings["sim_s"] = run.sim_s
            result = TaskResult(
                task_id=req.task_id,
                robot=req.robot,
                instruction=req.instruction,
                status=status,  # type: ignore[arg-type]
                reason=reason,
                program=run.program_text,
                vlm_calls=run.vlm_calls,
                success=success,
                timings=run.timings,
                anomalies=run.anomalies,
            )
            await self.bus.publish(keys.task_result(req.task_id), result)
            await self.event(req.task_id, "status", reason or status, status=status)  # type: ignore[arg-type]
            log.info("task %s %s %s", req.task_id, status, reason)
        return result

    async def _run(self, run: Run) -> dict[str, Any]:
        req = run.req
        objects = await self._prepare_scene(req)
        info = await self._robot()
        await self.event(req.task_id, "status", "asking the cortex for a program", status="planning")
        t_plan = time.time()
        await self.bus.publish(
            keys.task_plan_request(req.task_id),
            PlanRequest(
                task_id=req.task_id,
                robot=req.robot,
                instruction=req.instruction,
                scene=info.scene,
                skills=info.skills,
                objects=objects,
            ),
        )
        try:
            program = await asyncio.wait_for(
                asyncio.shield(self._program_future(req.task_id)), self.config.plan_timeout_s
            )
        except TimeoutError:
            raise TaskFailed(f"no program within {self.config.plan_timeout_s:g} s (is the planner running?)") from None
        run.timings["planning_s"] = time.time() - t_plan
        run.timings["generation_s"] = program.generation_s
        run.vlm_calls = program.vlm_calls
        run.program_text = program.text
        if not program.ok or program.program is None:
            raise TaskFailed(program.error or "the cortex sent no program")
        await self.event(
            req.task_id,
            "program",
            f"{len(program.program.main)} steps, {program.program.lines_of_code} lines",
            text=program.text,
            lines_of_code=program.program.lines_of_code,
            vlm_calls=program.vlm_calls,
        )
        await self.event(req.task_id, "status", "running the program", status="running")
        t_exec = time.time()
        for index, node in enumerate(program.program.main):
            await self._run_node(run, index, node)
        verdict = await self._skill(run, "evaluate", {}, "evaluate")
        run.timings["execution_s"] = time.time() - t_exec
        if verdict.status != "succeeded":
            return {"success": False, "reason": verdict.reason or "the success predicate does not hold", **verdict.data}
        return {"success": True, **verdict.data}

    async def _prepare_scene(self, req: TaskRequest) -> list[str]:
        if req.scene is None:
            info = await self._robot()
            return info.objects
        try:
            reply = await self.bus.query(
                keys.robot_reset(req.robot), ResetRequest(scene=req.scene), ResetReply, self.config.query_timeout_s
            )
        except BusError as exc:
            raise TaskFailed(f"could not load scene {req.scene.name!r}: {exc}") from None
        await self.event(req.task_id, "info", f"scene {reply.scene} seed {reply.seed} loaded", objects=reply.objects)
        return reply.objects

    async def _robot(self) -> RobotInfo:
        if self.robot_info is None:
            try:
                await asyncio.wait_for(self._robot_info_seen.wait(), self.config.query_timeout_s)
            except TimeoutError:
                raise TaskFailed(
                    f"robot {self.config.robot} is not publishing its info (is robot-sim running?)"
                ) from None
        assert self.robot_info is not None
        return self.robot_info

    async def _skill(self, run: Run, skill: str, args: dict[str, Any], label: str) -> SkillResult:
        task_id = run.req.task_id
        await self.event(task_id, "node", f"{label} started", node=label, skill=skill, args=args, state="started")
        result = await self.skills.run(skill, args, task_id, self.config.skill_timeout_s)
        run.sim_s += result.sim_duration
        await self.event(
            task_id,
            "node",
            f"{label} {result.status}" + (f": {result.reason}" if result.reason else ""),
            node=label,
            skill=skill,
            state=result.status,
            reason=result.reason,
            sim_s=result.sim_duration,
            wall_s=result.wall_duration,
        )
        return result

    async def _run_node(self, run: Run, index: int, node: SkillCall) -> None:
        label = f"{index}:{node.description}"
        result = await self._skill(run, node.skill, dict(node.args), label)
        if result.status == "succeeded":
            return
        # Tier 2: ask the local anomaly expert whether a reorganized call sequence recovers.
        anomaly: dict[str, Any] = {"node": label, "reason": result.reason, "tier": 2, "resolved": False}
        run.anomalies.append(anomaly)
        diagnosis = await self._diagnose(run, node, result)
        anomaly["diagnosis"] = diagnosis.reason
        if diagnosis.action == "escalate":
            raise TaskFailed(
                f"{node.description} {result.status}: {result.reason} (anomaly expert: {diagnosis.reason})"
            )
        for step_index, step in enumerate(diagnosis.steps):
            retry = await self._skill(run, step["skill"], step.get("args", {}), f"{label}/recovery{step_index}")
            if retry.status != "succeeded":
                raise TaskFailed(f"recovery of {node.description} failed: {retry.reason}")
        anomaly["resolved"] = True

    async def _diagnose(self, run: Run, node: SkillCall, result: SkillResult) -> Diagnosis:
        try:
            return await self.bus.query(
                keys.expert_diagnose(),
                DiagnoseRequest(
                    task_id=run.req.task_id, skill=node.skill, params=dict(node.args), reason=result.reason
                ),
                Diagnosis,
                self.config.query_timeout_s,
            )
        except BusError as exc:
            return Diagnosis(action="escalate", reason=f"the anomaly expert did not answer: {exc}")
