"""The brain options a task may carry (POST /tasks `brain`): the baselines and ablations the benchmarks compare
FrankenBot with, run by the executor over the in-memory bus, and written by the offline planner."""

# ruff: noqa: F811  (the executor tests' `rig` fixture, imported, is each test's argument)

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from services.anomaly_expert.__main__ import AnomalyExpertService
from services.planner import baselines, offline
from services.planner.backends import OfflinePlanner, PlanContext
from services.planner.core import Planner
from shared.bus import Envelope, MemoryBus, MemoryHub, keys
from shared.messages import (
    BrainOptions,
    DiagnoseRequest,
    Diagnosis,
    PlanRequest,
    ProgramMessage,
    SceneMetadata,
    SkillResult,
    TaskRequest,
    TaskResult,
)
from shared.program import flat_violation, parse_het
from shared.settings import Settings
from sim import skill_specs
from tests.services.test_executor import PICK, PICK_SKILLS, Rig, program_message, rig  # noqa: F401
from tests.services.util import OBJECTS, ROBOT, SKILLS, eventually

GUARDED = """@monitor(every=0.05)
def red_moved():
    return moved("red_block", 0.03)

@handler(red_moved, max_runs=3)
def relocate():
    locate("red_block")
    retry()

def main():
    locate("red_block")
    move_above("red_block")
    grasp("red_block")
    lift()
"""


async def run_with(rig: Rig, brain: dict[str, Any], task_id: str = "t1") -> TaskResult:
    req = TaskRequest(task_id=task_id, instruction="pick red", robot=ROBOT, brain=BrainOptions(**brain))
    await rig.gateway.publish(keys.task_request(task_id), req)
    return await rig.result(task_id)


# ---------------------------------------------------------------- handling
async def test_open_loop_runs_without_monitors_and_its_first_failure_ends_the_task(rig: Rig) -> None:
    planner = rig.planner(lambda req: [program_message(req, GUARDED)])
    diagnosed = rig.expert()
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")]
    result = await run_with(rig, {"handling": "open_loop"})
    assert result.outcome == "failed" and "open loop" in result.reason and "nothing between" in result.reason
    assert diagnosed == [] and len(planner.requests) == 1  # no tier 2, no tier 3
    assert rig.robot.skills_run() == ["locate", "move_above", "grasp"]
    [anomaly] = result.detections
    assert anomaly["tier"] == 0 and anomaly["resolved"] is False
    [program] = [e for e in rig.events() if e.kind == "program"]
    assert program.data["monitors"] == ["red_moved"]  # what the cortex wrote; the run dropped it


async def test_a_step_the_robot_finished_before_the_cancel_came_is_not_run_again(rig: Rig) -> None:
    """A monitor fires during the approach, but the robot had finished it when the cancel reached it (a loaded
    machine): it reports success, the handler runs, and the program goes on with the step after the approach."""
    rig.planner(lambda req: [program_message(req, GUARDED)])
    robot = rig.robot
    robot.found["red_block"] = (0.5, 0.0, 0.02)
    robot.hold_once.add("move_above")
    robot.finished_first.add("move_above")
    await rig.submit("t1")
    await eventually(lambda: robot.skills_run()[-1:] == ["move_above"], 3.0, "the approach")
    robot.found["red_block"] = (0.6, 0.0, 0.02)  # moved 10 cm: the monitor fires on the next frame
    red = {"name": "red_block", "position": (0.6, 0.0, 0.02), "pixels": 100}
    frame = SceneMetadata(robot=ROBOT, sim_time=robot.clock + 0.1, objects=[red])  # type: ignore[list-item]
    await robot.bus.publish(keys.perception_scene(ROBOT), frame)
    result = await rig.result("t1")
    assert result.outcome == "completed", result.reason
    assert robot.skills_run() == ["locate", "move_above", "locate", "grasp", "lift"]  # not a second approach
    assert len(robot.cancelled) == 1 and [d["tier"] for d in result.detections] == [1]


CHECKS_THE_SCENE = """def main():
    locate("red_block")
    if visible("green_block"):
        open_gripper()
    lift()
"""


async def test_after_a_skill_nobody_watched_the_program_checks_the_scene_it_left(rig: Rig) -> None:
    """The scene the skill left comes on its own key, and may be handled after the skill's result: the executor
    waits for it before the program's next check (here, the green block came into view during the locate)."""
    rig.planner(lambda req: [program_message(req, CHECKS_THE_SCENE)])
    robot = rig.robot
    robot.hold_once.add("locate")
    scenes = MemoryBus(rig.hub, "perception")
    rig.closers.append(scenes)

    async def scene(t: float, names: list[str]) -> None:
        objects = [{"name": n, "position": (0.5, 0.0, 0.02), "pixels": 100} for n in names]
        frame = SceneMetadata(robot=ROBOT, sim_time=t, objects=objects)  # type: ignore[arg-type]
        await scenes.publish(keys.perception_scene(ROBOT), frame)

    async def on_result(env: Envelope) -> None:  # the scene each skill left, handled after its result
        result = env.decode(SkillResult)
        await asyncio.sleep(0.05)
        await scene(result.sim_time, ["red_block", "green_block"])

    scenes.subscribe(keys.skill_result(ROBOT), on_result)
    req = TaskRequest(task_id="t1", instruction="pick red", robot=ROBOT, brain=BrainOptions(handling="open_loop"))
    await rig.gateway.publish(keys.task_request("t1"), req)
    await eventually(lambda: robot.skills_run() == ["locate"], 3.0, "the locate")
    await scene(robot.clock, ["red_block"])  # as it starts
    await eventually(lambda: rig.executor.scene is not None, 3.0, "the first scene")
    await robot.finish("locate")
    result = await rig.result("t1")
    assert result.outcome == "completed", result.reason
    assert robot.skills_run() == ["locate", "open_gripper", "lift"]


async def test_only_a_run_with_monitors_asks_the_robot_to_watch_its_skills(rig: Rig) -> None:
    """Monitors look at the scene while a skill moves; a run without them reads it between skills only, so its
    goals tell the robot it need not perceive at the full rate meanwhile (SkillGoal.watch)."""
    rig.planner(lambda req: [program_message(req, GUARDED)])
    for task_id, brain in (("full", {}), ("open", {"handling": "open_loop"})):
        first = len(rig.robot.goals)
        result = await run_with(rig, brain, task_id)
        assert result.outcome == "completed", result.reason
        goals = rig.robot.goals[first:]
        assert [g.skill for g in goals] == PICK_SKILLS
        assert {g.watch for g in goals} == {task_id == "full"}, goals


async def test_rollback_goes_back_to_the_stage_s_locate_without_a_diagnosis(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    diagnosed = rig.expert()
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")] * 2
    result = await run_with(rig, {"handling": "rollback"})
    assert result.outcome == "completed", result.reason
    stage = ["locate", "move_above", "grasp"]  # the paper's naive rollback: the failed stage again, located afresh
    assert rig.robot.skills_run() == [*stage, *stage, *stage, "lift"]
    assert diagnosed == [] and result.vlm_calls == 1
    # the first rollback did not resolve it (the step failed again), the second did
    assert [(a["tier"], a["resolved"]) for a in result.detections] == [(0, False), (0, True)]


async def test_rollback_goes_back_to_the_first_of_the_stages_locates(rig: Rig) -> None:
    """A stage that locates two objects, then acts: a failure goes back to the first locate, so both are located
    afresh (the displaced one may be either; going back to the last locate only left the other's pose stale)."""
    two = 'def main():\n    locate("red_block")\n    locate("blue_block")\n    grasp("red_block")\n    lift()\n'
    rig.planner(lambda req: [program_message(req, two)])
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")]
    result = await run_with(rig, {"handling": "rollback"})
    assert result.outcome == "completed", result.reason
    assert rig.robot.skills_run() == ["locate", "locate", "grasp", "locate", "locate", "grasp", "lift"]


async def test_rollback_gives_up_after_three(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")] * 10
    result = await run_with(rig, {"handling": "rollback"})
    assert result.outcome == "failed" and "rolled back 3 times" in result.reason
    assert rig.robot.skills_run().count("grasp") == 4


async def test_full_replan_sends_every_anomaly_to_the_cortex(rig: Rig) -> None:
    planner = rig.planner(lambda req: [program_message(req)])
    diagnosed = rig.expert()
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")]
    result = await run_with(rig, {"handling": "replan"})
    assert result.outcome == "completed", result.reason
    assert diagnosed == [] and [r.attempt for r in planner.requests] == [1, 2]
    assert [a["tier"] for a in result.detections] == [3]


async def test_full_replan_has_mahs_budget_of_attempts(rig: Rig) -> None:
    """MAH may try its local recoveries (tier 2) and then its replans; full replan gets as many, all replans."""
    rig.planner(lambda req: [program_message(req)])
    rig.expert()
    rig.robot.script["lift"] = [("refused", "tcp would leave the workspace")] * 20
    result = await run_with(rig, {"handling": "replan"})
    assert result.outcome == "failed" and "no replans left" in result.reason
    config = rig.executor.config
    assert result.vlm_calls == 1 + config.max_replans + config.max_tier2


async def test_a_replanned_program_expects_nothing_of_the_old_ones_locates(rig: Rig) -> None:
    """The red block is displaced during the approach: its monitor fires and the cortex replans. The new program's
    monitor compares with the new program's own locate, not the old one's (else it fires at once, on the change
    that was replanned for, until the replans run out)."""
    planner = rig.planner(lambda req: [program_message(req, GUARDED)])
    robot = rig.robot
    robot.found["red_block"] = (0.5, 0.0, 0.02)
    robot.hold_once.add("move_above")  # the approach runs until the monitor stops it

    async def scene(t: float, x: float) -> None:
        red = {"name": "red_block", "position": (x, 0.0, 0.02), "pixels": 100}
        frame = SceneMetadata(robot=ROBOT, sim_time=t, objects=[red])  # type: ignore[list-item]
        await robot.bus.publish(keys.perception_scene(ROBOT), frame)

    await scene(0.1, 0.5)
    req = TaskRequest(task_id="t1", instruction="pick red", robot=ROBOT, brain=BrainOptions(handling="replan"))
    await rig.gateway.publish(keys.task_request("t1"), req)
    await eventually(lambda: robot.skills_run()[-1:] == ["move_above"], 3.0, "the approach")
    robot.found["red_block"] = (0.6, 0.0, 0.02)
    robot.hold_once.add("locate")  # the new program's locate takes a while: frames come in meanwhile
    for i in range(1, 40):  # the block is 10 cm away from now on, in every frame
        await scene(robot.clock + 0.05 * i, 0.6)
        await asyncio.sleep(0.005)
        if robot.skills_run()[-1:] == ["locate"]:
            break
    await eventually(lambda: robot.skills_run()[-1:] == ["locate"], 3.0, "the new program's locate")
    for i in range(1, 6):  # while it locates, its monitor looks at five frames
        await scene(robot.clock + 0.05 * i, 0.6)
        await asyncio.sleep(0.01)
    assert len(robot.cancelled) == 1, "the new program's monitor fired on where the old program's locate saw it"
    await robot.finish("locate")
    result = await rig.result("t1")
    assert result.outcome == "completed", result.reason
    assert [r.attempt for r in planner.requests] == [1, 2]
    assert [(a["tier"], a["resolved"]) for a in result.detections] == [(1, False), (3, True)]  # fired, replanned
    assert robot.skills_run() == ["locate", "move_above", "home", *PICK_SKILLS]


async def test_expert_handling_asks_the_model_alone_and_fails_without_a_recovery(rig: Rig) -> None:
    rig.planner(lambda req: [program_message(req)])
    diagnosed = rig.expert(lambda req: Diagnosis(action="escalate", reason="the model had nothing", decided_by="x"))
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")]
    result = await run_with(rig, {"handling": "expert"})
    assert result.outcome == "failed" and "the expert's model had no recovery" in result.reason
    [req] = diagnosed
    assert req.backend == "llm"


async def test_the_expert_without_a_model_refuses_a_model_only_request(hub: MemoryHub) -> None:
    service = AnomalyExpertService(MemoryBus(hub, "anomaly-expert"), Settings())
    req = DiagnoseRequest(
        task_id="t", skill="grasp", params={"object": "red_block"}, reason="nothing between the fingers", backend="llm"
    )
    answer = await service.on_diagnose(req)
    assert answer.action == "escalate" and "FB_EXPERT_BASE_URL" in answer.reason
    rules = await service.on_diagnose(req.model_copy(update={"backend": "auto"}))
    assert rules.action != "escalate" and rules.decided_by == "rules"


# ---------------------------------------------------------------- step by step
def stepper(steps: list[str]) -> Any:
    """A cortex that answers each stepwise request with the next of `steps`, then done."""

    def answer(req: PlanRequest) -> list[ProgramMessage]:
        assert req.programs == "stepwise"
        k = sum(1 for h in req.history if "# failed" not in h)
        if k >= len(steps):
            return [ProgramMessage(task_id=req.task_id, ok=True, done=True, attempt=req.attempt, vlm_calls=1)]
        return [program_message(req, f"def main():\n    {steps[k]}\n")]

    return answer


async def test_stepwise_asks_for_one_call_at_a_time_until_the_cortex_says_done(rig: Rig) -> None:
    planner = rig.planner(stepper(['locate("red_block")', 'move_above("red_block")', 'grasp("red_block")', "lift()"]))
    result = await run_with(rig, {"programs": "stepwise"})
    assert result.outcome == "completed", result.reason
    assert rig.robot.skills_run() == PICK_SKILLS
    assert result.vlm_calls == 5  # four steps, and the one that says it is done
    assert [len(r.history) for r in planner.requests] == [0, 1, 2, 3, 4]
    assert planner.requests[-1].history[-1] == "lift()"


async def test_stepwise_tells_the_cortex_what_failed(rig: Rig) -> None:
    planner = rig.planner(stepper(['locate("red_block")', 'grasp("red_block")']))
    rig.robot.script["grasp"] = [("failed", "nothing between the fingers")]
    result = await run_with(rig, {"programs": "stepwise"})
    assert result.outcome == "completed", result.reason
    failed = planner.requests[2]
    assert failed.anomaly == "nothing between the fingers"
    assert failed.history == ['locate("red_block")', 'grasp("red_block")  # failed: nothing between the fingers']
    [anomaly] = result.detections
    assert anomaly["tier"] == 3 and anomaly["resolved"] is True


async def test_done_is_refused_where_a_whole_program_was_asked_for(rig: Rig) -> None:
    rig.planner(lambda req: [ProgramMessage(task_id=req.task_id, ok=True, done=True, vlm_calls=1)])
    result = await run_with(rig, {})
    assert result.outcome == "failed" and "only a stepwise run asks" in result.reason


# ---------------------------------------------------------------- the offline planner's shapes
def test_a_flat_program_keeps_the_steps_and_drops_the_checks_and_monitors() -> None:
    objects = ["red_block", "blue_block", "green_block"]
    tree = offline.program_for("stack the red block on the blue block", objects)
    flat = baselines.flat_program(tree)
    program = parse_het(flat.split("```python\n", 1)[1].split("```", 1)[0], skill_specs(), objects)
    assert flat_violation(program) is None
    assert baselines.flat_calls(flat) == [
        'locate("red_block")',
        'locate("blue_block")',
        'move_above("red_block")',
        'grasp("red_block")',
        "lift()",
        'place_on("red_block", "blue_block")',
        "home()",
    ]
    assert flat_violation(parse_het(tree.split("```python\n", 1)[1].split("```", 1)[0], skill_specs(), objects))


@pytest.mark.parametrize(
    ("text", "why"),
    [
        (GUARDED, "monitors"),
        ('def main():\n    if visible("red_block"):\n        lift()\n', "not a skill call"),
        ("def go():\n    lift()\n\ndef main():\n    go()\n", "defines functions"),
    ],
)
def test_what_is_not_flat_says_why(text: str, why: str) -> None:
    assert why in (flat_violation(parse_het(text, SKILLS, OBJECTS)) or "")


def test_the_next_step_follows_the_flat_program_and_starts_again_after_a_failure() -> None:
    step = lambda done: baselines.next_step("pick up the red block", OBJECTS, done)  # noqa: E731
    assert 'locate("red_block")' in step([])
    assert 'grasp("red_block")' in step(['locate("red_block")', 'move_above("red_block")'])
    assert "done()" in step(['locate("red_block")', 'move_above("red_block")', 'grasp("red_block")', "lift()"])
    assert 'locate("red_block")' in step(['locate("red_block")', 'move_above("red_block")  # failed: it moved'])


def test_the_next_step_is_for_the_scene_now_and_what_was_done() -> None:
    """With the first shoe seen in its box, the program for the scene now packs only the second: the calls made
    since are matched to it (its leading locates were made already), not counted into it."""
    shoes = ["left_shoe", "right_shoe", "shoebox"]
    box = {"shoebox": (0.45, 0.0, 0.05)}
    extents = {"shoebox": (0.1, 0.08, 0.05)}
    packed_left = {**box, "left_shoe": (0.45, 0.03, 0.06), "right_shoe": (0.3, 0.25, 0.02)}
    made = ['locate("shoebox")', 'locate("left_shoe")', 'locate("right_shoe")', 'grasp("left_shoe")', "lift()"]
    made += ['place_in("left_shoe", "shoebox", 0.0, 0.032)', 'grasp("right_shoe")']
    step = lambda done, seen: baselines.next_step("pack the shoes", shoes, done, seen, extents=extents)  # noqa: E731
    assert "lift()" in step(made, packed_left)
    assert 'grasp("right_shoe")' in step(made[:-1], packed_left)  # the first shoe packed: on to the second
    # A call made is the planned one within half a centimetre (the plan is written from what perception measures)
    assert baselines._same_call('place_in("a", "b", 0.0, 0.0349)', 'place_in("a", "b", 0.0, 0.0351)')
    assert not baselines._same_call('place_in("a", "b", 0.0, 0.02)', 'place_in("a", "b", 0.0, 0.03)')
    assert not baselines._same_call('grasp(object="a")', 'grasp("a")')  # keywords: not the planner's layout
    assert 'place_in("right_shoe", "shoebox"' in step([*made, "lift()"], packed_left)
    both = {**packed_left, "right_shoe": (0.45, -0.03, 0.06)}
    assert "done()" in step([*made, "lift()", 'place_in("right_shoe", "shoebox", 0.0, -0.032)'], both)
    # Nothing located since the last failure: the program for the scene now from its beginning.
    assert 'locate("shoebox")' in step(['grasp("right_shoe")  # failed: it moved'], packed_left)


async def test_the_planner_asks_again_when_a_tree_comes_where_a_flat_program_is_asked_for(hub: MemoryHub) -> None:
    class TreeFirst(OfflinePlanner):
        calls = 0
        prompts: list[list[dict[str, Any]]] = []

        async def complete(self, messages: list[dict[str, Any]], ctx: PlanContext) -> Any:
            TreeFirst.calls += 1
            TreeFirst.prompts.append(messages)
            answer = await super().complete(messages, ctx)
            if TreeFirst.calls == 1:  # a VLM that ignored the instruction: the whole tree
                ctx = PlanContext(**{**ctx.__dict__, "programs": "tree"})
                answer = await super().complete(messages, ctx)
            return answer

    planner = Planner(MemoryBus(hub, "planner"), TreeFirst(), query_timeout_s=0.2, memory=False)
    req = PlanRequest(
        task_id="t1", robot=ROBOT, instruction="pick up the red block", skills=SKILLS, objects=OBJECTS, programs="flat"
    )
    msg = await planner.plan(req)
    assert msg.ok and msg.vlm_calls == 2, msg.error
    assert msg.program is not None and flat_violation(msg.program) is None
    prompt = TreeFirst.prompts[0][-1]["content"][0]["text"]
    assert "flat sequence of skill calls only" in prompt


@pytest.mark.parametrize("bad", [{"skill_pool": 0}, {"memory": "yes"}, {"handling": "panic"}, {"extra": 1}])
def test_brain_options_refuse_what_the_document_does_not_allow(bad: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        BrainOptions(**bad)
