"""The executor's task loop over an in-memory bus, against a fake robot, a fake planner and the real expert rules."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any

import pytest

from services.anomaly_expert.core import diagnose
from services.executor.core import Executor, ExecutorConfig
from services.executor.cortex import MAX_PENDING_PROGRAMS
from services.executor.skills import skill_specs
from services.planner.core import program_reply
from shared.bus import Envelope, MemoryBus, MemoryHub, keys
from shared.messages import (  # the executor core's own messages (its import list alike): the fakes speak them
    BeginTask,
    DiagnoseRequest,
    Diagnosis,
    Observation,
    ObserveRequest,
    PerceivedObject,
    PlanRequest,
    ProgramMessage,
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
)
from shared.program import parse_het
from tests.services.util import OBJECTS, ROBOT, SKILLS, Probe, eventually

PICK = 'def main():\n    locate("red_block")\n    move_above("red_block")\n    grasp("red_block")\n    lift()\n'
PICK_SKILLS = ["locate", "move_above", "grasp", "lift"]


@dataclass
class Goal:
    """A skill the executor ran on the fake robot."""

    goal_id: str
    skill: str
    params: dict[str, Any]
    task_id: str | None
    watch: bool


class FakeRobot:
    """The robot as the executor sees it: info and the beginning of each task on the bus, and (as `skills`, the
    executor's skill runner) skills answering a script instead of the skill library on the controller's primitives.
    """

    def __init__(self, hub: MemoryHub, robot: str = ROBOT) -> None:
        self.robot = robot
        self.bus = MemoryBus(hub, "robot-sim")
        self.goals: list[Goal] = []
        self.begun: list[str] = []  # the task ids begun, in order
        # skill -> outcomes (status, reason) used in turn; a skill with none left succeeds
        self.script: dict[str, list[tuple[str, str]]] = {}
        # When set, a RobotState follows each result: the gripper detects an object while `holding` is set.
        self.publish_state = False
        self.holding: str | None = None
        self.drops_after: dict[str, int] = {}  # skill -> how many of its completions lose the held object
        self.clock = 0.0
        self.holds: set[str] = set()  # skills that run until they are cancelled
        self.hold_once: set[str] = set()  # skills whose next goal runs until it is cancelled (then they answer)
        self.found: dict[str, tuple[float, float, float]] = {}  # where locate finds an object (its result's data)
        self.cancelled: list[str] = []  # the goal ids cancelled while they ran
        self.finished_first: set[str] = set()  # skills whose held goal had finished when its cancel came
        self._held: dict[str, tuple[Goal, asyncio.Future[SkillResult]]] = {}
        self.skills = ScriptedSkills(self)
        self.state_seen: Callable[[float], bool] | None = None  # whether the executor has the state of this time

    async def start(self) -> None:
        self.bus.serve(keys.robot_begin(self.robot), BeginTask, self.on_begin)
        self.bus.serve(keys.perception_observe(self.robot), ObserveRequest, self.on_observe)
        info = RobotInfo(robot=self.robot, primitives=["moveJ", "moveL", "gripper"])
        await self.bus.publish(keys.robot_info(self.robot), info)
        await self.bus.publish(
            keys.robot_state(self.robot),
            RobotState(robot=self.robot, sim_time=self.clock, joints=[0.0] * 6, gripper=0.0, tcp=(0, 0, 0)),
        )

    async def on_begin(self, req: BeginTask) -> TaskBegun:
        self.begun.append(req.task_id)
        return TaskBegun(robot=self.robot, task_id=req.task_id, sim_time=self.clock)

    async def on_observe(self, req: ObserveRequest) -> Observation:
        """What its camera sees: the three blocks in a row."""
        seen = [PerceivedObject(name=n, position=(0.1 * i, 0.5, 0.02), pixels=200) for i, n in enumerate(OBJECTS)]
        return Observation(robot=self.robot, sim_time=self.clock, objects=seen)

    async def run(self, goal: Goal) -> SkillResult:
        self.goals.append(goal)
        if goal.skill in self.holds or goal.skill in self.hold_once:
            self.hold_once.discard(goal.skill)
            fut: asyncio.Future[SkillResult] = asyncio.get_running_loop().create_future()
            self._held[goal.goal_id] = (goal, fut)
            try:
                done = await fut
                await self.bus.publish(keys.skill_result(self.robot), done)  # as the executor records each skill
                return done
            except asyncio.CancelledError:  # the arm stops: the goal ends cancelled (or it had just succeeded)
                self._held.pop(goal.goal_id, None)
                self.cancelled.append(goal.goal_id)
                task = asyncio.current_task()
                if goal.skill in self.finished_first and task is not None:
                    task.uncancel()
                    return SkillResult(goal_id=goal.goal_id, skill=goal.skill, status="succeeded")
                raise
        outcomes = self.script.get(goal.skill) or []
        status, reason = outcomes.pop(0) if outcomes else ("succeeded", "")
        result = SkillResult(
            goal_id=goal.goal_id,
            skill=goal.skill,
            status=status,  # type: ignore[arg-type]
            reason=reason,
            data=self._found(goal) if status == "succeeded" else {},
            sim_duration=0.25,
        )
        self.clock += 0.25
        result = result.model_copy(update={"sim_time": self.clock})
        if self.publish_state:
            if status == "succeeded" and goal.skill in ("grasp", "pick"):
                self.holding = str(goal.params["object"])
            elif goal.skill in ("release", "open_gripper", "place_on", "place_in"):
                self.holding = None
            if self.drops_after.get(goal.skill, 0) > 0 and self.holding:
                self.drops_after[goal.skill] -= 1
                self.holding = None  # the block slipped out, right after the skill ended
            self.clock += 0.25
            # What a gripper reports: stopped on something while closing, or at its commanded position.
            status = "object_detected" if self.holding else "at_position"
            state = RobotState(
                robot=self.robot,
                sim_time=self.clock,
                joints=[0.0] * 6,
                gripper=0.04 if self.holding else 0.0,
                gripper_status=status,
                tcp=(0, 0, 0),
            )
            await self.bus.publish(keys.robot_state(self.robot), state)
            if self.state_seen is not None:  # a real robot's result carries its state: the executor has it then
                clock = self.clock
                await eventually(lambda: self.state_seen(clock), 2.0, "the executor seeing the robot's state")
        await self.bus.publish(keys.skill_result(self.robot), result)  # as the executor records each skill
        return result

    async def finish(self, skill: str) -> None:
        """The held goal of `skill` ends as succeeded (a locate with what `found` says of its object)."""
        [(goal, fut)] = [held for held in self._held.values() if held[0].skill == skill]
        del self._held[goal.goal_id]
        self.clock += 0.25
        data = self._found(goal)
        fut.set_result(
            SkillResult(goal_id=goal.goal_id, skill=skill, status="succeeded", data=data, sim_time=self.clock)
        )

    def _found(self, goal: Goal) -> dict[str, Any]:
        """A successful locate's data: where `found` says its object is (nothing for other skills)."""
        at = self.found.get(str(goal.params.get("object"))) if goal.skill == "locate" else None
        return {"position": list(at), "pixels": 100} if at is not None else {}

    def skills_run(self) -> list[str]:
        return [g.skill for g in self.goals]


class ScriptedSkills:
    """The executor's skill runner (actions.Skills) for the fake robot: each skill answers its script."""

    def __init__(self, robot: FakeRobot) -> None:
        self.robot = robot
        self._n = 0

    def start(self) -> None:
        pass

    def reset(self) -> None:
        pass

    async def run(
        self, skill: str, params: dict[str, Any], task_id: str | None, timeout_s: float, watch: bool = True
    ) -> SkillResult:
        self._n += 1
        return await self.robot.run(Goal(f"g{self._n}", skill, dict(params), task_id, watch))


def program_message(req: PlanRequest, text: str = PICK, vlm_calls: int = 1) -> ProgramMessage:
    return program_reply(req, vlm_calls, 0.01, text=text, program=parse_het(text, SKILLS, req.objects))


class FakePlanner:
    """Answers each plan request with whatever `answer` makes of it."""

    def __init__(self, hub: MemoryHub, answer: Callable[[PlanRequest], list[ProgramMessage]]) -> None:
        self.bus = MemoryBus(hub, "planner")
        self.answer = answer
        self.requests: list[PlanRequest] = []
        self.bus.subscribe(keys.task_plan_request(keys.ANY_TASK), self.on_request)

    async def on_request(self, env: Envelope) -> None:
        req = env.decode(PlanRequest)
        self.requests.append(req)
        for msg in self.answer(req):
            await self.bus.publish(keys.task_program(msg.task_id), msg)


@dataclass
class Rig:
    hub: MemoryHub
    executor: Executor
    robot: FakeRobot
    gateway: MemoryBus
    probe: Probe
    closers: list[Any]

    def planner(self, answer: Callable[[PlanRequest], list[ProgramMessage]]) -> FakePlanner:
        p = FakePlanner(self.hub, answer)
        self.closers.append(p.bus)
        return p

    def expert(self, rules: Callable[[DiagnoseRequest], Diagnosis] = diagnose) -> list[DiagnoseRequest]:
        bus = MemoryBus(self.hub, "anomaly-expert")
        seen: list[DiagnoseRequest] = []

        async def on_diagnose(req: DiagnoseRequest) -> Diagnosis:
            seen.append(req)
            return rules(req)

        bus.serve(keys.expert_diagnose(), DiagnoseRequest, on_diagnose)
        self.closers.append(bus)
        return seen

    async def submit(self, task_id: str = "t1", robot: str = ROBOT, instruction: str = "pick red") -> None:
        req = TaskRequest(task_id=task_id, instruction=instruction, robot=robot)
        await self.gateway.publish(keys.task_request(task_id), req)

    async def run(self, task_id: str = "t1", **request: Any) -> TaskResult:
        """Submit a task and wait for its result."""
        await self.submit(task_id, **request)
        return await self.result(task_id)

    async def result(self, task_id: str = "t1", timeout: float = 3.0) -> TaskResult:
        key = keys.task_result(task_id)
        await eventually(lambda: self.probe.of(TaskResult, key), timeout, f"the result of {task_id}")
        await asyncio.sleep(0.01)  # the final event follows the result
        [result] = self.probe.of(TaskResult, key)
        return result

    def events(self, task_id: str = "t1") -> list[TaskEvent]:
        return self.probe.of(TaskEvent, keys.task_event(task_id))

    def statuses(self, task_id: str = "t1") -> list[str | None]:
        return [e.status for e in self.events(task_id) if e.kind == "status"]


@pytest.fixture
async def rig(hub: MemoryHub, probe: Probe) -> AsyncIterator[Rig]:
    config = ExecutorConfig(robot=ROBOT, query_timeout_s=0.5, plan_timeout_s=0.3, skill_timeout_s=0.5, task_timeout_s=5)
    robot = FakeRobot(hub)
    executor = Executor(MemoryBus(hub, "executor"), config, skills=robot.skills)
    robot.state_seen = lambda t: executor.state is not None and executor.state.sim_time >= t
    await executor.start()
    await robot.start()  # after the executor subscribed: the in-memory bus keeps no last value
    gateway = MemoryBus(hub, "gateway")
    r = Rig(hub, executor, robot, gateway, probe, [])
    yield r
    await executor.stop()
    for bus in (executor.bus, robot.bus, gateway, *r.closers):
        await bus.close()


async def test_a_task_runs_to_its_end(rig: Rig) -> None:
    planner = rig.planner(lambda req: [program_message(req)])
    result = await rig.run()
    assert result.outcome == "completed", result.reason
    assert result.reason == "the program ran to its end" and result.vlm_calls == 1 and result.program == PICK
    assert result.robot == ROBOT and result.instruction == "pick red"
    assert {"planning_s", "execution_s", "total_s"} <= set(result.timings)
    assert result.timings["total_s"] >= result.timings["execution_s"] >= 0
    assert result.timings["sim_s"] == pytest.approx(0.25 * 4)
    assert result.detections == []

    assert rig.statuses() == ["planning", "running"]  # succeeded or not is the referee's (or the outcome's) word
    assert rig.events()[-1].data == {"outcome": "completed"}
    kinds = [e.kind for e in rig.events()]
    assert kinds.index("info") < kinds.index("program") < kinds.index("node")
    [program_event] = [e for e in rig.events() if e.kind == "program"]
    assert program_event.data["text"] == PICK and program_event.data["vlm_calls"] == 1

    assert rig.robot.begun == ["t1"]
    assert rig.robot.skills_run() == PICK_SKILLS
    assert [g.params for g in rig.robot.goals[:3]] == [{"object": "red_block"}] * 3
    assert {g.task_id for g in rig.robot.goals} == {"t1"}

    [plan] = planner.requests
    assert plan.task_id == "t1" and plan.robot == ROBOT and plan.instruction == "pick red"
    assert plan.objects == OBJECTS  # what the camera saw: the instruction names none
    assert plan.skills == skill_specs()  # the executor's own skill library: the robot offers primitives


async def test_every_task_begins_on_the_robot_before_it_is_planned(rig: Rig) -> None:
    planner = rig.planner(lambda req: [program_message(req)])
    assert (await rig.run("t7")).outcome == "completed"
    assert rig.robot.begun == ["t7"] and [r.task_id for r in planner.requests] == ["t7"]


async def test_tasks_run_one_after_another(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    await rig.submit("t1")
    await rig.submit("t2")
    assert (await rig.result("t1")).outcome == "completed"
    assert (await rig.result("t2")).outcome == "completed"
    tasks = [g.task_id for g in rig.robot.goals]
    assert tasks == ["t1"] * 4 + ["t2"] * 4
    assert rig.robot.begun == ["t1", "t2"]


async def cancel(rig: Rig, task_id: str, reason: str = "cancelled by an operator") -> None:
    await rig.gateway.publish(keys.task_cancel(task_id), TaskCancel(task_id=task_id, reason=reason))


async def test_a_running_task_cancelled_stops_its_skill_and_the_next_task_runs(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    rig.robot.holds = {"grasp"}
    await rig.submit("t1")
    await rig.submit("t2")
    await eventually(lambda: "grasp" in rig.robot.skills_run(), what="the grasp running")
    rig.robot.holds = set()
    await cancel(rig, "t1")
    result = await rig.result("t1")
    assert result.outcome == "cancelled" and result.reason == "cancelled by an operator"
    [grasp] = [g for g in rig.robot.goals if g.skill == "grasp" and g.task_id == "t1"]
    assert rig.robot.cancelled == [grasp.goal_id]  # the skill goal was cancelled: the arm stopped
    assert (await rig.result("t2")).outcome == "completed"  # the executor went on with the next one
    assert rig.robot.begun == ["t1", "t2"]


async def test_a_cancel_that_comes_as_a_skill_ends_still_ends_the_task(rig: Rig) -> None:
    # The grasp had finished when its cancel reached the arm: the skill succeeds, the cancel is not lost with it.
    rig.planner(lambda req: [program_message(req)])
    rig.robot.holds = {"grasp"}
    rig.robot.finished_first = {"grasp"}
    await rig.submit("t1")
    await eventually(lambda: "grasp" in rig.robot.skills_run(), what="the grasp running")
    rig.robot.holds = set()
    await cancel(rig, "t1")
    result = await rig.result("t1")
    assert result.outcome == "cancelled" and result.reason == "cancelled by an operator"
    assert [g.skill for g in rig.robot.goals][-1] == "grasp"  # nothing moved after it


async def test_a_queued_task_cancelled_never_runs(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    rig.robot.holds = {"lift"}
    await rig.submit("t1")
    await eventually(lambda: "lift" in rig.robot.skills_run(), what="t1 lifting")
    await rig.submit("t2")
    await cancel(rig, "t2")
    await rig.submit("t3")
    rig.robot.holds = set()
    await cancel(rig, "t1")
    assert (await rig.result("t1")).outcome == "cancelled"
    assert (await rig.result("t3")).outcome == "completed"
    assert rig.robot.begun == ["t1", "t3"] and not rig.probe.of(TaskResult, keys.task_result("t2"))


async def test_a_task_sent_again_runs_once(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    await rig.submit("t1")
    result = await rig.result("t1")
    assert result.outcome == "completed"
    # A gateway that restarted asks how the tasks it holds stand: this one ended, with its result.
    ask = lambda t: rig.gateway.query(keys.executor_tasks(ROBOT), TaskQuery(task_id=t), TaskStanding, 5.0)  # noqa: E731
    assert await ask("t1") == TaskStanding(task_id="t1", standing="ended", result=result)
    assert (await ask("t0")).standing == "unknown"
    await rig.submit("t1")  # a gateway that restarted sends the tasks it still holds as queued again
    await rig.submit("t2")
    assert (await rig.result("t2")).outcome == "completed"
    assert rig.robot.begun == ["t1", "t2"]


async def test_the_brain_judges_nothing_it_cannot_see(rig: Rig) -> None:
    """No success predicate is asked of the robot: the run's end is the program's end."""
    rig.planner(lambda req: [program_message(req)])
    result = await rig.run()
    assert result.outcome == "completed"
    assert "evaluate" not in rig.robot.skills_run() and "success" not in result.model_dump()
    assert rig.events()[-1].message == "the brain's run completed: the program ran to its end"


async def test_planner_refusal_fails_the_task(rig: Rig) -> None:
    error = "the offline planner does not understand 'dance'"
    rig.planner(lambda req: [ProgramMessage(task_id=req.task_id, ok=False, error=error, vlm_calls=2)])
    result = await rig.run()
    assert (result.outcome, result.reason, result.vlm_calls) == ("failed", error, 2)
    assert rig.statuses() == ["planning"]
    assert rig.robot.goals == []


async def test_no_planner_fails_the_task_in_time(rig: Rig) -> None:
    result = await rig.run()
    assert result.outcome == "failed"
    assert "no program within" in result.reason and "planner" in result.reason
    assert rig.robot.goals == []


async def test_the_robot_not_answering_the_beginning_fails_the_task(rig: Rig) -> None:
    await rig.robot.bus.close()  # its begin queryable is gone
    result = await rig.run()
    assert result.outcome == "failed"
    assert f"robot {ROBOT} could not begin the task" in result.reason


async def test_a_failed_grasp_is_recovered_by_the_expert(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    diagnosed = rig.expert()
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")]
    result = await rig.run()
    assert result.outcome == "completed", result.reason
    assert result.vlm_calls == 1  # tier 2 is local: no second VLM call

    [req] = diagnosed
    assert (req.task_id, req.skill, req.params) == ("t1", "grasp", {"object": "red_block"})
    assert req.reason == "nothing between the fingers"

    recovery = ["open_gripper", "home", "locate", "move_above", "grasp"]
    assert rig.robot.skills_run() == ["locate", "move_above", "grasp", *recovery, "lift"]
    [anomaly] = result.detections
    assert anomaly["tier"] == 2 and anomaly["resolved"] is True
    assert anomaly["reason"] == "nothing between the fingers"
    assert anomaly["name"] == "grasp" and "re-locate" in anomaly["diagnosis"]
    assert (anomaly["detector"], anomaly["objects"]) == ("skill_failure", ["red_block"])
    labels = [str(e.data.get("node")) for e in rig.events() if e.kind == "node"]
    assert any("recovery: grasp" in label for label in labels), " | ".join(labels)


async def test_an_anomaly_the_expert_escalates_is_replanned_by_the_cortex(rig: Rig) -> None:
    planner = rig.planner(lambda req: [program_message(req)])
    rig.expert()
    rig.robot.script["lift"] = [("refused", "tcp would leave the workspace (z 0.9 > 0.8)")]
    result = await rig.run()
    assert result.outcome == "completed", result.reason
    assert result.vlm_calls == 2  # the plan, and the tier-3 replan
    [anomaly] = result.detections
    assert anomaly["tier"] == 3 and anomaly["resolved"] is True
    assert "outside the local rules" in anomaly["diagnosis"]
    first, replan = planner.requests
    assert (first.attempt, replan.attempt, replan.calls_before) == (1, 2, 1)
    assert "tcp would leave the workspace" in replan.anomaly and replan.previous_program == PICK
    assert any("lift" in h for h in replan.history)
    assert rig.robot.skills_run() == [*PICK_SKILLS, "home", *PICK_SKILLS]  # home: a clear view to replan


async def _keeps_failing(rig: Rig, skill: str, outcome: tuple[str, str], times: int) -> TaskResult:
    """The pick program, with the expert, while `skill` answers `outcome` `times` times: the task fails."""
    rig.planner(lambda req: [program_message(req)])
    rig.expert()
    rig.robot.script[skill] = [outcome] * times
    result = await rig.run()
    assert result.outcome == "failed"
    return result


async def test_when_replans_run_out_the_task_fails_with_the_reason(rig: Rig) -> None:
    result = await _keeps_failing(rig, "lift", ("refused", "tcp would leave the workspace"), 10)
    assert "tcp would leave the workspace" in result.reason and "no replans left" in result.reason
    assert result.vlm_calls == 1 + rig.executor.config.max_replans
    assert [a["tier"] for a in result.detections] == [3, 3, 3]
    assert not any(a["resolved"] for a in result.detections)
    assert rig.robot.skills_run()[-1] == "lift"  # nothing runs after the step that failed for good


async def test_tier2_recoveries_are_bounded_then_the_cortex_replans(rig: Rig) -> None:
    result = await _keeps_failing(rig, "grasp", ("failed", "nothing between the fingers"), 50)
    tiers = [a["tier"] for a in result.detections]
    config = rig.executor.config
    assert tiers.count(2) == config.max_tier2 and tiers.count(3) == config.max_replans + 1
    assert result.vlm_calls == 1 + config.max_replans


async def test_no_expert_goes_to_the_cortex(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")]
    result = await rig.run()
    assert result.outcome == "completed" and result.vlm_calls == 2
    [anomaly] = result.detections
    assert anomaly["tier"] == 3 and "did not answer" in anomaly["diagnosis"]


async def test_a_program_arriving_before_its_request_is_used(rig: Rig) -> None:
    early = ProgramMessage(
        task_id="t1", ok=True, text=PICK, program=parse_het(PICK, SKILLS, OBJECTS), vlm_calls=0, generation_s=0.0
    )
    await rig.gateway.publish(keys.task_program("t1"), early)  # replay order: no planner runs
    await asyncio.sleep(0.01)
    result = await rig.run()
    assert result.outcome == "completed", result.reason
    assert result.vlm_calls == 0 and result.program == PICK
    assert rig.robot.skills_run() == [*PICK_SKILLS]


async def test_a_second_program_for_the_same_task_is_ignored(rig: Rig) -> None:
    other = 'def main():\n    locate("blue_block")\n'
    rig.planner(lambda req: [program_message(req), program_message(req, other, vlm_calls=5)])
    result = await rig.run()
    assert result.outcome == "completed" and result.program == PICK and result.vlm_calls == 1


async def test_a_request_for_another_robot_is_ignored(rig: Rig) -> None:
    planner = rig.planner(lambda req: [program_message(req)])
    await rig.submit("elsewhere", robot="ur10-2")
    await asyncio.sleep(0.1)
    assert planner.requests == [] and rig.events("elsewhere") == [] and rig.robot.goals == []
    assert not rig.probe.of(TaskResult)
    await rig.submit("here")  # the executor is still serving its own robot
    assert (await rig.result("here")).outcome == "completed"
    assert rig.events("elsewhere") == []


async def test_stray_programs_do_not_evict_the_running_task(rig: Rig) -> None:
    def answer(req: PlanRequest) -> list[ProgramMessage]:
        # e.g. a fleet: the programs of another robot's tasks reach every executor
        stray = [ProgramMessage(task_id=f"other-{i}", ok=False, error="x") for i in range(MAX_PENDING_PROGRAMS)]
        return [*stray, program_message(req)]

    rig.planner(answer)
    result = await rig.run()
    assert result.outcome == "completed", result.reason


async def test_a_block_lost_after_lift_is_picked_up_again_by_tier_2(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    diagnosed = rig.expert()
    rig.robot.publish_state = True
    rig.robot.drops_after = {"lift": 1}
    result = await rig.run()
    assert result.outcome == "completed", result.reason
    assert result.vlm_calls == 1
    [req] = diagnosed
    assert (req.skill, req.held) == ("lift", "red_block") and "no longer held" in req.reason
    redo = ["open_gripper", "home", "locate", "move_above", "grasp", "lift"]
    assert rig.robot.skills_run() == [*PICK_SKILLS, *redo]
    [anomaly] = result.detections
    assert (anomaly["tier"], anomaly["resolved"], anomaly["name"]) == (2, True, "lift")
    assert (anomaly["detector"], anomaly["objects"]) == ("postcondition", ["red_block"])


async def test_a_block_lost_by_the_composite_pick_goes_to_tier_2_too(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req, 'def main():\n    pick("red_block")\n')])
    diagnosed = rig.expert()
    rig.robot.publish_state = True
    rig.robot.drops_after = {"pick": 1}
    result = await rig.run()
    assert result.outcome == "completed", result.reason
    [req] = diagnosed
    assert (req.skill, req.held) == ("pick", "red_block") and "no longer held" in req.reason
    [anomaly] = result.detections
    assert (anomaly["tier"], anomaly["resolved"], anomaly["name"]) == (2, True, "pick")
    assert anomaly["detector"] == "postcondition"


async def test_a_block_still_held_passes_the_post_condition(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    rig.robot.publish_state = True
    result = await rig.run()
    assert result.outcome == "completed" and result.detections == []
    assert rig.robot.skills_run() == [*PICK_SKILLS]


async def test_the_first_scene_of_a_new_episode_wakes_the_monitors() -> None:
    """After a reset the robot's clock starts again: a monitor waiting for `since + every` of the last episode's
    clock would sleep through the new one (a noise window of 2 s passed unseen this way)."""
    hub = MemoryHub()
    ex = Executor(MemoryBus(hub, "executor"), ExecutorConfig(robot=ROBOT))
    await ex.start()
    robot = MemoryBus(hub, "robot-sim")
    try:
        await robot.publish(keys.perception_scene(ROBOT), SceneMetadata(robot=ROBOT, sim_time=9.4, objects=[]))
        await eventually(lambda: ex.scene is not None)
        waiting = asyncio.create_task(ex.senses.next_scene(0.05))
        await asyncio.sleep(0)
        assert not waiting.done()
        await robot.publish(keys.perception_scene(ROBOT), SceneMetadata(robot=ROBOT, sim_time=0.05, objects=[]))
        await asyncio.wait_for(waiting, 1.0)
    finally:
        await ex.stop()
        await robot.close()


async def test_the_robots_clock_is_the_latest_it_reported_on_either_stream() -> None:
    """A monitor that fires on a frame stamps its detection with the robot's clock: no earlier than that frame,
    though the state of the same instant may come after it (an injection at 0.10 s seen on the frame of 0.10 s
    counted as detected before it, at the state's 0.08 s, and so as undetected)."""
    hub = MemoryHub()
    ex = Executor(MemoryBus(hub, "executor"), ExecutorConfig(robot=ROBOT))
    await ex.start()
    robot = MemoryBus(hub, "robot-sim")
    try:
        assert ex.senses.sim_time() == 0.0
        state = RobotState(
            robot=ROBOT, sim_time=0.08, joints=[0.0] * 6, gripper=0.0, gripper_status="at_position", tcp=(0, 0, 0)
        )
        await robot.publish(keys.robot_state(ROBOT), state)
        await eventually(lambda: ex.state is not None)
        assert ex.senses.sim_time() == 0.08
        await robot.publish(keys.perception_scene(ROBOT), SceneMetadata(robot=ROBOT, sim_time=0.1, objects=[]))
        await eventually(lambda: ex.scene is not None)
        assert ex.senses.sim_time() == 0.1
        await robot.publish(keys.robot_state(ROBOT), state.model_copy(update={"sim_time": 0.12}))
        await eventually(lambda: ex.state is not None and ex.state.sim_time == 0.12)
        assert ex.senses.sim_time() == 0.12
    finally:
        await ex.stop()
        await robot.close()


async def test_a_skill_may_name_an_unknown_object_perception_reported_though_it_is_hidden_now() -> None:
    """An unknown object seen once keeps its name for the task (the arm above it hides it): a grasp of it is not
    refused for a name perception gave; a new task forgets it."""
    hub = MemoryHub()
    ex = Executor(MemoryBus(hub, "executor"), ExecutorConfig(robot=ROBOT))
    await ex.start()
    camera = MemoryBus(hub, "robot-sim")
    try:
        for names in (["red_block", "unknown_1"], ["red_block"]):
            objects = [PerceivedObject(name=n, position=(0.1, 0.5, 0.02), pixels=100) for n in names]
            await camera.publish(
                keys.perception_scene(ROBOT), SceneMetadata(robot=ROBOT, sim_time=0.1, objects=objects)
            )
            await eventually(lambda n=names: ex.scene is not None and [o.name for o in ex.scene.objects] == n)
        assert "unknown_1" in ex.senses.nameable() and "blue_block" in ex.senses.nameable()  # a known object
        ex.senses.forget()
        assert "unknown_1" not in ex.senses.nameable()
    finally:
        await ex.stop()
        await camera.close()
        await ex.bus.close()
