"""The cerebellum's task loop: begin the task on the robot, ask the cortex for a program, run it, report it.

The brain's run ends when its program ends (`completed`), or fails with a reason; whether the task succeeded in
the world is not the executor's to say (in simulation a referee judges it, apart from the brain).

This module is the executor's bus side (the robot's streams, task requests, programs, skill goals, events) and
the loop that routes each anomaly to a tier; what it consults lives beside it: world.py (the world view),
postconditions.py, tiers.py (tiers 2 and 3) and report.py (the detections and the TaskResult).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from typing import Any

from services.executor.actions import ArmSkills, Skills
from services.executor.cortex import Cortex
from services.executor.het_runner import HetRunner
from services.executor.lockstep import Lockstep
from services.executor.postconditions import GRIPPER_SETTLE_S, POSTCHECK_S
from services.executor.run import ExecutorConfig, Run, TaskFailed, calls_in, required, shaped
from services.executor.senses import Senses
from services.executor.tiers import Tiers
from services.executor.world import Beliefs, world_view
from shared import known_objects
from shared.bus import Bus, Envelope, Role, keys
from shared.errors import BusError
from shared.messages import (
    ArmResult,
    BeginTask,
    LockstepStall,
    Observation,
    ObserveRequest,
    RobotInfo,
    RobotState,
    SceneMetadata,
    SkillResult,
    TaskBegun,
    TaskCancel,
    TaskEvent,
    TaskQuery,
    TaskRequest,
    TaskResult,
    TaskStanding,
    TaskStatus,
)
from shared.program import HetProgram, SceneView

log = logging.getLogger("fb.executor")

MAX_KNOWN_TASKS = 4096  # task ids remembered, so a request sent again (a gateway's restart) runs once
MAX_RESULTS_KEPT = 256  # the latest results, for a gateway that was down when they were published
CLEAN_VIEW_S = 5.0  # before a replan: how long (simulated s) the camera's noise is waited out
ROLLBACKS = 3  # rollback handling: the failed stage again (from its locate), at most this many times per task
MAX_STEPS = 60  # stepwise programs: skill calls per task, at most


class Executor:
    ROLE = Role.BRAIN

    def __init__(self, bus: Bus, config: ExecutorConfig, skills: Skills | None = None) -> None:
        self.bus = bus
        self.config = config
        self.senses = Senses(bus, config.robot, config.known_objects)
        # The skill library on the robot's primitives (a test may run scripted skills instead).
        self.lockstep = Lockstep(bus, config.robot)  # a robot in lock-step waits for it at each frame and result
        self._points: set[asyncio.Task[None]] = set()
        self.senses.on_point = self.lockstep.saw
        self.lockstep.idle_until = lambda: self.senses.idle_until
        self.cortex = Cortex(bus, self.senses, self.lockstep, config.plan_timeout_s, config.model_latency)
        self.skills: Skills = skills or ArmSkills(
            bus,
            config.robot,
            self.senses.current_state,
            self.senses.nameable,
            config.query_timeout_s,
            on_point=self._result_point,
        )
        self._queue: asyncio.Queue[TaskRequest] = asyncio.Queue()
        self.current: Run | None = None
        self._worker: asyncio.Task[None] | None = None
        self._running: asyncio.Task[TaskResult] | None = None
        self._known: dict[str, str] = {}  # task id -> "" (queued or run) or why it was cancelled, oldest first
        self._results: dict[str, TaskResult] = {}  # the latest results, oldest first

    def _result_point(self, result: ArmResult) -> None:
        """A primitive's result carried a lock-step point: the waits on the robot's state are decided there too, on
        the state it ended with."""
        if result.sync is not None:
            task = asyncio.get_running_loop().create_task(self.senses.point(result.sync, result.state))
            self._points.add(task)  # held until done (the loop keeps only a weak reference)
            task.add_done_callback(self._points.discard)

    @property
    def state(self) -> RobotState | None:
        return self.senses.state

    @property
    def scene(self) -> SceneMetadata | None:
        return self.senses.scene

    async def start(self) -> None:
        self.skills.start()
        self.senses.start()
        self.bus.subscribe(keys.task_request(keys.ANY_TASK), self._on_request)
        self.cortex.start()
        self.bus.subscribe(keys.task_cancel(keys.ANY_TASK), self._on_cancel)
        self.bus.subscribe(keys.lockstep_stall(self.config.robot), self._on_stall)
        self.bus.serve(keys.executor_tasks(self.config.robot), TaskQuery, self.on_task_query)
        self._worker = asyncio.create_task(self._work())

    async def stop(self) -> None:
        if self._worker is not None:
            self._worker.cancel()

    # -- bus inputs
    def _on_request(self, env: Envelope) -> None:
        req = env.decode(TaskRequest)
        if req.robot != self.config.robot:  # another robot's executor takes the others
            return
        if req.task_id in self._known:
            log.info("task %s is already queued, running or done here: not queued again", req.task_id)
            return
        self._remember(req.task_id, "")
        self._queue.put_nowait(req)

    def _remember(self, task_id: str, cancelled: str) -> None:
        self._known[task_id] = cancelled
        while len(self._known) > MAX_KNOWN_TASKS:
            self._known.pop(next(iter(self._known)))

    def _on_cancel(self, env: Envelope) -> None:
        """Cancel a task: the one running is stopped now (its skill goal cancelled), a queued one never runs."""
        cancel = env.decode(TaskCancel)
        reason = cancel.reason or "cancelled"
        run, running = self.current, self._running
        if run is not None and run.req.task_id == cancel.task_id and running is not None and not running.done():
            if not run.cancelled:
                run.cancelled = reason
                log.info("cancelling task %s: %s", cancel.task_id, reason)
                running.cancel(reason)
        elif self._known.get(cancel.task_id, "") == "":
            self._remember(cancel.task_id, reason)  # queued (or not come yet): skipped when its turn comes

    def _on_stall(self, env: Envelope) -> None:
        """A lock-step member did not acknowledge in time: the robot went on without it. Without perception the
        monitors see nothing: the task running fails, naming it."""
        stall = env.decode(LockstepStall)
        log.warning("lock-step: the robot went on without %s (%s %d)", stall.member, stall.kind, stall.sync)
        run, running = self.current, self._running
        if stall.member == "executor" or run is None or running is None or running.done() or run.failed:
            return
        run.failed = (
            f"{stall.member} did not acknowledge {stall.kind} {stall.sync} (t={stall.sim_time:.2f} s) within "
            f"{stall.waited_s:.1f} s: the robot went on without it (is {stall.member} running?)"
        )
        running.cancel(run.failed)

    async def on_task_query(self, query: TaskQuery) -> TaskStanding:
        """How a task stands here; a gateway that restarted asks, since a result published while it was down is lost
        to it (samples are not kept on the bus)."""
        task_id = query.task_id
        if task_id in self._results:
            return TaskStanding(task_id=task_id, standing="ended", result=self._results[task_id])
        if self.current is not None and self.current.req.task_id == task_id:
            return TaskStanding(task_id=task_id, standing="running")
        if self._known.get(task_id) == "":
            return TaskStanding(task_id=task_id, standing="queued")
        return TaskStanding(task_id=task_id, standing="unknown")

    # -- task loop
    async def _work(self) -> None:
        while True:
            req = await self._queue.get()
            if self._known.get(req.task_id):
                log.info("task %s was cancelled before it began: skipped", req.task_id)
                continue
            # Its own asyncio task, so that cancelling it (fb/task/<id>/cancel) leaves this loop running.
            self._running = asyncio.create_task(self.run_task(req))
            try:
                await asyncio.shield(self._running)
            except asyncio.CancelledError:
                if not self._running.done():  # the executor stops: the task with it
                    self._running.cancel()
                raise
            finally:
                self.current = None

    async def event(
        self, task_id: str, kind: str, message: str = "", status: TaskStatus | None = None, **data: Any
    ) -> None:
        await self.bus.publish(
            keys.task_event(task_id),
            TaskEvent(
                task_id=task_id,
                kind=kind,  # type: ignore[arg-type]
                status=status,
                message=message,
                data=data,
                sim_time=self.senses.sim_time() if self.current is not None else None,
            ),
        )

    async def run_task(self, req: TaskRequest) -> TaskResult:
        run = Run(req)
        self.current = run
        outcome: str = "failed"
        reason = ""
        try:
            async with asyncio.timeout(self.config.task_timeout_s):
                await self._run(run)
                run.check()  # a cancel that came as the last motion ended: the skill took it as a preemption
            outcome, reason = "completed", "the program ran to its end"
        except TaskFailed as exc:
            reason = str(exc)
        except TimeoutError:
            reason = (
                f"the task took longer than {self.config.task_timeout_s:g} s, planning and replans included "
                f"({run.attempt} plan(s) asked for; raise FB_TASK_TIMEOUT_S)"
            )
        except asyncio.CancelledError:
            outcome, reason = "cancelled", run.cancelled or "the executor stopped"
            if run.failed:
                outcome, reason = "failed", run.failed
            elif not run.cancelled:
                raise
            asyncio.current_task().uncancel()  # type: ignore[union-attr]  # cancelled on request: it ends here
        except Exception as exc:  # a bug must fail the task with a reason, not leave it running forever
            log.exception("task %s failed", req.task_id)
            reason = f"executor error: {type(exc).__name__}: {exc}"
        finally:
            self.cortex.forget(req.task_id)
            run.report.timings["total_s"] = time.time() - run.started
            run.report.timings["sim_s"] = run.sim_s
            if run.sim_start is not None:  # the robot's clock from the task's beginning to its end, thinking included
                run.report.timings["robot_s"] = self.senses.sim_time() - run.sim_start
            result = run.report.result(
                req,
                outcome,
                reason,
                run.program_text,
                run.vlm_calls,
                first_program=run.first_program,
                attempts=run.attempt,
                plan_source=run.plan_source,
            )
            self._results[req.task_id] = result
            while len(self._results) > MAX_RESULTS_KEPT:
                self._results.pop(next(iter(self._results)))
            await self.bus.publish(keys.task_result(req.task_id), result)
            await self.event(req.task_id, "info", f"the brain's run {outcome}: {reason}", outcome=outcome)
            log.info("task %s %s %s", req.task_id, outcome, reason)
        return result

    async def _run(self, run: Run) -> None:
        req = run.req
        objects = await self._begin(req)
        run.sim_start = self.senses.sim_time()
        run.report.objects = objects
        info = await self._robot()
        await self.event(req.task_id, "status", "asking the cortex for a program", status="planning")
        t_plan = time.time()
        if req.brain.programs == "stepwise":
            await self._run_stepwise(run, info, objects)
            return
        program = shaped(required(await self.cortex.plan(run, info, objects, self.event)), req.brain.handling)
        run.report.timings["planning_s"] = time.time() - t_plan
        await self.event(req.task_id, "status", "running the program", status="running")
        t_exec = time.time()
        runner = self._runner(run, program)
        handling = req.brain.handling
        # Full replan gets MAH's budget of attempts beyond the tree's own handlers: its tier-2 ones as replans too.
        replans = self.config.max_replans + (self.config.max_tier2 if handling == "replan" else 0)
        tiers = Tiers(
            self.bus,
            self.config.max_tier2,
            replans,
            self.config.expert_timeout_s,
            think=self.cortex.think,
            clock=self.senses.sim_time,
        )
        rollbacks_left = ROLLBACKS
        while True:
            end = await runner.run()
            run.report.note_tier1(runner)
            run.report.settle_open_anomalies(resolved=end.status != "anomaly")
            if end.status != "anomaly":
                break
            anomaly = end.anomaly
            assert anomaly is not None
            record = run.report.anomaly(anomaly, self.senses.sim_time(), runner.program)
            if handling == "open_loop":  # what single-shot code generation does: the first failure ends the task
                record["tier"] = 0
                raise TaskFailed(f"{anomaly.reason} (open loop: no monitors, no recovery)")
            if handling == "rollback":  # back to the failed stage's start (its locate), with no diagnosis
                record["tier"] = 0
                at = runner.stage_start(anomaly.node or runner.current)
                if rollbacks_left <= 0 or at is None:
                    raise TaskFailed(f"{anomaly.reason} (rolled back {ROLLBACKS} times: no rollbacks left)")
                rollbacks_left -= 1
                record["open"] = True
                await self.event(req.task_id, "info", f"rollback: from {at}, the stage's start", tier=0, node=at)
                runner.resume(runner.program, at)
                continue
            # Tier 2: the local anomaly expert, when the failure is in the main traversal and it has a recovery;
            # with `expert` handling, for every anomaly and from its language model alone.
            if handling == "expert" and anomaly.node is None and runner.current is not None:
                anomaly = dataclasses.replace(anomaly, node=runner.current)
            if handling in ("mah", "expert") and tiers.local(anomaly, runner):
                recovery = await tiers.recover(
                    req.task_id,
                    anomaly,
                    runner.program,
                    # what the gripper should hold: what it carries (a skill that lost it on the way failed), or
                    # what a post-condition found missing
                    run.grip.held or run.grip.last_held,
                    record,
                    objects,
                    backend="llm" if handling == "expert" else "auto",
                )
                if recovery is not None:
                    await self.event(req.task_id, "info", f"tier 2: {recovery.reason}", tier=2, steps=recovery.skills)
                    record["open"] = True
                    runner.resume(recovery.program, recovery.first)
                    continue
            if handling == "expert":
                raise TaskFailed(f"{anomaly.reason} (the expert's model had no recovery: {record.get('diagnosis')})")
            # Tier 3: the cortex writes a new program for the scene as it is now.
            record["tier"] = 3
            if not tiers.replan():
                raise TaskFailed(f"{anomaly.reason} (no local recovery, and no replans left)")
            record["open"] = True
            t_replan = time.time()
            # Out of the camera's way first, so the cortex plans from a view of the whole scene, and through a camera
            # that works: a noisy sensor (what often called for the replan) is waited out a while.
            await self._skill(run, "home", {}, "before replanning: home")
            if not await self.senses.clean_view(CLEAN_VIEW_S):
                await self.event(req.task_id, "info", f"the camera is still noisy after {CLEAN_VIEW_S:g} s: replanning")
            replanned = await self.cortex.plan(
                run, info, objects, self.event, anomaly=anomaly.reason, previous=run.program_text
            )
            program = shaped(required(replanned), handling)
            run.report.timings["replanning_s"] = run.report.timings.get("replanning_s", 0.0) + time.time() - t_replan
            # The new program is written for the scene as it is now: what the old one's locates expected is not its
            # expectation (a monitor of where an object was would fire at once, and again after every replan, on
            # the very change that was replanned for). Its own locates set its expected poses.
            run.beliefs = Beliefs()
            runner = self._runner(run, program)
        run.report.timings["execution_s"] = time.time() - t_exec

    async def _run_stepwise(self, run: Run, info: RobotInfo, objects: list[str]) -> None:
        """What ReAct-style controllers do: the cortex picks one skill call at a time, from the scene now and what
        was done; each step, and each failure, is one call. No tree, no monitors, no local tiers."""
        req = run.req
        done: list[str] = []  # the calls made, in order, each with its outcome
        failure = ""
        failures = 0
        run.report.timings["planning_s"] = 0.0
        t_exec = time.time()
        await self.event(req.task_id, "status", "running step by step", status="running")
        for _ in range(MAX_STEPS):
            t_step = time.time()
            program = await self.cortex.plan(run, info, objects, self.event, anomaly=failure, history=done)
            run.report.timings["planning_s"] += time.time() - t_step
            if program is None:  # the cortex says it is done
                run.report.timings["execution_s"] = time.time() - t_exec
                return
            runner = self._runner(run, shaped(program, "open_loop"))
            end = await runner.run()
            run.report.settle_open_anomalies(resolved=end.status != "anomaly")  # the step after a failure
            step = calls_in(program)
            if end.status != "anomaly":
                done.append(step)
                failure = ""
                continue
            assert end.anomaly is not None
            record = run.report.anomaly(end.anomaly, self.senses.sim_time(), runner.program)
            record["tier"] = 3  # the cortex decides what comes next
            failures += 1
            if failures > self.config.max_replans + ROLLBACKS:
                raise TaskFailed(f"{end.anomaly.reason} (step by step: {failures} failed steps)")
            record["open"] = True
            done.append(f"{step}  # failed: {end.anomaly.reason}")
            failure = end.anomaly.reason
        raise TaskFailed(f"step by step: no end after {MAX_STEPS} steps (the cortex never said the task is done)")

    def _runner(self, run: Run, program: HetProgram) -> HetRunner:
        async def run_skill(skill: str, args: dict[str, Any], label: str) -> SkillResult:
            # Only monitors look at the scene while a skill moves: a program without any (open loop, a step-wise
            # step, a flat sequence) reads it between skills, and the robot need not perceive at its full rate.
            return await self._skill(run, skill, args, label, watch=bool(runner.program.monitors))

        async def emit(kind: str, message: str, **data: Any) -> None:
            await self.event(run.req.task_id, kind, message, **data)

        runner = HetRunner(
            program,
            run_skill,
            lambda: self.world_view(run),
            emit,
            clock=self.senses.sim_time,
            next_world=self.senses.next_scene,
        )
        return runner

    def world_view(self, run: Run) -> SceneView:
        """What predicates see: trusted positions, the gripper's state, the poses recorded at each locate."""
        state = self.senses.state
        return world_view(self.senses.latest_scene(), state, run.beliefs, run.grip.holding(state))

    async def _robot(self) -> RobotInfo:
        info = await self.senses.robot_info(self.config.query_timeout_s)
        if info is None:
            raise TaskFailed(f"robot {self.config.robot} is not publishing its info (is robot-sim running?)")
        return info

    async def _begin(self, req: TaskRequest) -> list[str]:
        """Tell the robot the task begins (a simulator loads the scene set up for it); the objects it can name."""
        await self._robot()
        try:
            begun = await self.bus.query(
                keys.robot_begin(req.robot), BeginTask(task_id=req.task_id), TaskBegun, self.config.query_timeout_s
            )
        except BusError as exc:
            raise TaskFailed(f"robot {req.robot} could not begin the task: {exc}") from None
        # What the robot said before the task is not about it (a simulator's clock starts again at a reset).
        self.senses.forget(begun.state, begun.sync, begun.frame)
        self.skills.reset()
        self.lockstep.begin(begun.sync)  # the robot steps once the executor is done beginning
        # What the brain can name in this task: the known objects its instruction names, and what perception sees
        # on the table now (one observation: a query's answer is of now, where a streamed scene may be the last
        # task's). Nothing comes from the robot's side of a scene.
        named = known_objects.load(self.config.known_objects).named_in(req.instruction)
        try:
            seen = await self.bus.query(
                keys.perception_observe(req.robot),
                ObserveRequest(image=False),
                Observation,
                self.config.query_timeout_s,
            )
            visible = [o.name for o in seen.objects if o.name not in named]
        except BusError as exc:
            log.warning(
                "task %s: no observation at its beginning (%s): it names what its instruction names", req.task_id, exc
            )
            visible = []
        objects = [*named, *visible]
        await self.event(req.task_id, "info", f"task begun on {begun.robot}", objects=objects)
        return objects

    async def _check_held(self, run: Run, skill: str, args: dict[str, Any], result: SkillResult) -> SkillResult:
        """The post-condition of a skill that carries an object: the gripper still holds it, a moment later.

        A slip or drop the program's monitors did not catch becomes a failure here, for tier 2.
        """
        if run.grip.to_check(skill, args) is None or self.senses.state is None:
            return result  # (a robot that publishes no state cannot be checked)
        state = await self.senses.settled_state(result.sim_time + POSTCHECK_S, GRIPPER_SETTLE_S)
        if state is None:
            return result
        return run.grip.confirm(skill, result, run.grip.holding(state))

    async def _skill(self, run: Run, skill: str, args: dict[str, Any], label: str, watch: bool = True) -> SkillResult:
        task_id = run.req.task_id
        run.check()
        run.history.append(label)
        await self.event(task_id, "node", f"{label} started", node=label, skill=skill, args=args, state="started")
        result = await self.skills.run(skill, args, task_id, self.config.skill_timeout_s, watch)
        # A cancel (or a stall) that came as the skill's last motion ended is taken by the skill as a preemption that
        # came too late to stop it, and the skill succeeds: the task stops here all the same, nothing more moves.
        run.check()
        if not watch and self.senses.scene is not None:
            await self.senses.scene_after(result.sim_time)
        run.sim_s += result.sim_duration
        run.beliefs.learn(skill, args, result, result.sim_time, self.senses.latest_scene())
        if result.status == "succeeded":
            result = await self._check_held(run, skill, args, result)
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
