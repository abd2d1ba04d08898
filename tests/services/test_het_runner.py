"""HetRunner, HELLO's state machine, with a fake robot: skills are scripted coroutines, the world is a mutable fake.

Timing is kept deterministic: the world changes only from inside a fake skill (before it returns, or before it
hangs until a monitor preempts it), monitors poll every 0.01 s, and the runner's clock is the fake world's `t`,
which only a skill's effect moves.
"""

from __future__ import annotations

import asyncio
import textwrap
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest

from services.executor.het_runner import Anomaly, Detection, HetRunner, RunEnd
from shared.messages import ParamSpec, SkillResult, SkillSpec
from shared.program import (
    DEFAULT_JUMP_BOUND,
    DEFAULT_WHILE_BOUND,
    HetProgram,
    IfNode,
    SceneView,
    SkillNode,
    parse_het,
    replace_node,
)

pytestmark = pytest.mark.timeout(10)

HANG_S = 2.0  # a hanging skill nobody cancels gives up after this (and the test fails on its result)
RUN_S = 5.0  # no run in this file takes near this long

Vec3 = tuple[float, float, float]


def _skill(name: str, *params: ParamSpec) -> SkillSpec:
    return SkillSpec(name=name, description=name, params=list(params))


def _obj(name: str = "object") -> ParamSpec:
    return ParamSpec(name=name, type="object")


SKILLS = [
    _skill("locate", _obj()),
    _skill("move_above", _obj()),
    _skill("grasp", _obj()),
    _skill("place_on", _obj(), _obj("base")),
    _skill("lift", ParamSpec(name="height", type="float", required=False, default=0.15)),
    _skill("open_gripper"),
]
OBJECTS = ["red_block", "green_block", "blue_block"]

# The monitor most tier-1 tests run with: an intruder (the green block) comes into view.
INTRUDER_MONITOR = """
@monitor(every=0.01)
def intruder():
    return visible("green_block")
"""


def with_intruder(program: str) -> str:
    """The intruder monitor, then `program` (indented as a test writes it)."""
    return INTRUDER_MONITOR + textwrap.dedent(program)


# ---------------------------------------------------------------- the fake world and robot
@dataclass
class FakeWorld:
    """The world the fake skills change: the runner's world view and clock read it."""

    positions: dict[str, Vec3] = field(
        default_factory=lambda: {"red_block": (0.5, 0.0, 0.02), "blue_block": (0.5, 0.3, 0.02)}
    )
    holding: str | None = None
    gripper: float | None = 0.08
    t: float = 0.0  # the runner's clock
    views: int = 0

    def view(self) -> SceneView:
        self.views += 1
        return SceneView(positions=dict(self.positions), holding=self.holding, gripper=self.gripper)

    def clock(self) -> float:
        return self.t


Effect = Callable[[FakeWorld], None]


def appear(name: str, at: Vec3 = (0.2, -0.2, 0.02)) -> Effect:
    return lambda w: w.positions.__setitem__(name, at)


def vanish(name: str) -> Effect:
    return lambda w: w.positions.pop(name, None) and None


def grab(name: str | None) -> Effect:
    return lambda w: setattr(w, "holding", name)


def tick(dt: float) -> Effect:
    return lambda w: setattr(w, "t", w.t + dt)


def both(*effects: Effect) -> Effect:
    def run(w: FakeWorld) -> None:
        for e in effects:
            e(w)

    return run


@dataclass
class Step:
    """One scripted skill call: change the world, maybe hang until cancelled, then report `status`."""

    status: str = "succeeded"
    reason: str = ""
    effect: Effect | None = None  # at the start of the call
    hang: bool = False  # then sleep until cancelled (a monitor preempts it)
    delay: float = 0.0  # or take this long
    after: Effect | None = None  # at the end of the call (after the delay)
    cleanup: float = 0.0  # time the skill takes to stop once cancelled (the skill client cancelling the goal)


@dataclass
class Call:
    skill: str
    args: dict[str, Any]
    label: str
    cancelled: bool = False


class Robot:
    def __init__(self, world: FakeWorld) -> None:
        self.world = world
        self.calls: list[Call] = []
        self.scripts: dict[str, list[Step]] = {}
        self.defaults: dict[str, Step] = {}
        self.hanging = asyncio.Event()
        self.cleaning = asyncio.Event()

    def script(self, skill: str, *steps: Step, then: Step | None = None) -> None:
        """The next calls of `skill` do `steps` in turn, then `then` (default: succeed at once)."""
        self.scripts[skill] = list(steps)
        if then is not None:
            self.defaults[skill] = then

    @property
    def names(self) -> list[str]:
        return [c.skill for c in self.calls]

    @property
    def cancelled(self) -> list[str]:
        return [c.skill for c in self.calls if c.cancelled]

    async def run_skill(self, skill: str, args: dict[str, Any], label: str) -> SkillResult:
        call = Call(skill, dict(args), label)
        self.calls.append(call)
        queue = self.scripts.get(skill)
        step = queue.pop(0) if queue else self.defaults.get(skill, Step())
        if step.effect is not None:
            step.effect(self.world)
        try:
            if step.hang:
                self.hanging.set()
                await asyncio.sleep(HANG_S)
                return SkillResult(goal_id=label, skill=skill, status="failed", reason="hung: nobody preempted it")
            if step.delay:
                await asyncio.sleep(step.delay)
        except asyncio.CancelledError:
            call.cancelled = True
            if step.cleanup:
                self.cleaning.set()
                await asyncio.sleep(step.cleanup)
            raise
        if step.after is not None:
            step.after(self.world)
        return SkillResult(goal_id=label, skill=skill, status=step.status, reason=step.reason)  # type: ignore[arg-type]


def parse(text: str) -> HetProgram:
    return parse_het(textwrap.dedent(text), SKILLS, OBJECTS)


class Harness:
    def __init__(self, program: str | HetProgram, world: FakeWorld | None = None) -> None:
        self.program = parse(program) if isinstance(program, str) else program
        self.world = world or FakeWorld()
        self.robot = Robot(self.world)
        self.events: list[tuple[str, str, dict[str, Any]]] = []
        self.runner = HetRunner(self.program, self.robot.run_skill, self.world.view, self.emit, clock=self.world.clock)

    async def emit(self, kind: str, message: str, **data: Any) -> None:
        self.events.append((kind, message, data))

    async def run(self) -> RunEnd:
        end = await asyncio.wait_for(self.runner.run(), RUN_S)
        await asyncio.sleep(0)  # let cancelled tasks finish
        stray = [t for t in asyncio.all_tasks() if t is not asyncio.current_task() and not t.done()]
        assert not stray, f"tasks left running after the run: {stray}"
        return end

    async def anomaly(self, kind: str) -> Anomaly:
        end = await self.run()
        assert end.status == "anomaly", end
        assert end.anomaly is not None
        assert end.anomaly.kind == kind, end.anomaly
        return end.anomaly

    def skill_node(self, skill: str, nth: int = 0, program: HetProgram | None = None) -> str:
        """The id of the nth SkillNode of `skill` in source order."""
        nodes = (program or self.runner.program).nodes.values()
        found = sorted((n for n in nodes if isinstance(n, SkillNode) and n.skill == skill), key=lambda n: n.line)
        return found[nth].id

    def args(self) -> list[tuple[str, dict[str, Any]]]:
        return [(c.skill, c.args) for c in self.robot.calls]


RED = {"object": "red_block"}
GREEN = {"object": "green_block"}
BLUE = {"object": "blue_block"}


# ---------------------------------------------------------------- sequences
async def test_a_sequence_runs_its_skills_in_order_with_their_arguments() -> None:
    h = Harness(
        """
        def main():
            locate("red_block")
            move_above("red_block")  # approach from above
            grasp(object="red_block")
            lift(0.2)
            place_on("red_block", "blue_block")
            open_gripper()
        """
    )
    end = await h.run()
    assert end == RunEnd("done")
    assert h.args() == [
        ("locate", RED),
        ("move_above", RED),
        ("grasp", RED),
        ("lift", {"height": 0.2}),
        ("place_on", {"object": "red_block", "base": "blue_block"}),
        ("open_gripper", {}),
    ]
    labels = [c.label for c in h.robot.calls]
    assert labels[0] == f"{h.skill_node('locate')}:locate('red_block')"
    assert labels[1] == f"{h.skill_node('move_above')}:approach from above"  # the comment is the description
    assert h.runner.current is None
    assert h.runner.stack == []
    assert h.runner.detections == []


async def test_an_empty_skill_list_program_with_only_a_label_is_done() -> None:
    h = Harness(
        """
        def main():
            label("start")
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.calls == []


# ---------------------------------------------------------------- if / elif / else
BRANCHES = """
def main():
    if holding("red_block"):
        lift()
    elif visible("green_block") and not near("green_block", "blue_block", 0.05):
        grasp("green_block")
    elif distance("red_block", "blue_block") < 0.1:
        move_above("red_block")
    else:
        locate("blue_block")
    open_gripper()
"""


@pytest.mark.parametrize(
    ("setup", "first"),
    [
        pytest.param(grab("red_block"), ("lift", {}), id="holding"),
        pytest.param(appear("green_block", (0.0, 0.0, 0.02)), ("grasp", GREEN), id="visible-and-not-near"),
        pytest.param(  # green is near blue, so the elif fails; red is far from blue
            appear("green_block", (0.5, 0.32, 0.02)), ("locate", BLUE), id="visible-but-near"
        ),
        pytest.param(appear("red_block", (0.5, 0.25, 0.02)), ("move_above", RED), id="distance-below"),
        pytest.param(lambda w: None, ("locate", BLUE), id="else"),
        pytest.param(vanish("red_block"), ("locate", BLUE), id="distance-unknown-is-false"),
    ],
)
async def test_if_elif_else_takes_the_branch_the_world_selects(setup: Effect, first: tuple[str, Any]) -> None:
    world = FakeWorld()
    setup(world)
    h = Harness(BRANCHES, world)
    assert await h.run() == RunEnd("done")
    assert h.args() == [first, ("open_gripper", {})]


async def test_if_sees_the_world_a_previous_skill_changed() -> None:
    text = """
    def main():
        grasp("red_block")
        if holding("red_block") and z("red_block") > 0.1 and count() == 2:
            place_on("red_block", "blue_block")
        else:
            open_gripper()
        if not holding():
            locate("red_block")
    """
    h = Harness(text)
    h.robot.script("grasp", Step(effect=both(grab("red_block"), appear("red_block", (0.5, 0.0, 0.2)))))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp", "place_on"]  # place_on does not release in this fake: holding() stays true

    h = Harness(text)  # the grasp missed
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp", "open_gripper", "locate"]
    states = [d["state"] for kind, _, d in h.events if kind == "node" and "state" in d]
    assert states == ["else", "then"]


async def test_an_if_with_an_empty_branch_falls_through() -> None:
    h = Harness(
        """
        def main():
            if visible("red_block"):
                pass
            else:
                locate("red_block")
            open_gripper()
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["open_gripper"]


# ---------------------------------------------------------------- loops
# (Each test writes out its own program and expected calls: alike in shape from test to test, on purpose.)
async def test_a_for_loop_runs_exactly_n_times() -> None:
    h = Harness(
        """
        def main():
            for _ in range(3):
                locate("red_block")
                grasp("red_block")
            open_gripper()
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "grasp"] * 3 + ["open_gripper"]


async def test_a_for_loop_is_not_cut_short_by_a_condition() -> None:
    h = Harness(
        """
        def main():
            for _ in range(1):
                locate("red_block")
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate"]


async def test_a_while_loop_runs_until_its_condition_turns_false() -> None:
    h = Harness(
        """
        def main():
            while not holding("red_block"):
                grasp("red_block")
            lift()
        """
    )
    h.robot.script("grasp", Step(), Step(), Step(effect=grab("red_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp"] * 3 + ["lift"]


async def test_a_while_loop_whose_condition_is_false_at_once_runs_nothing() -> None:
    world = FakeWorld(holding="red_block")
    h = Harness(
        """
        def main():
            while not holding("red_block"):
                grasp("red_block")
            lift()
        """,
        world,
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["lift"]


@pytest.mark.parametrize(
    ("header", "bound"), [("not holding()", DEFAULT_WHILE_BOUND), ("bounded(not holding(), 4)", 4)]
)
async def test_a_while_whose_condition_stays_true_is_a_loop_bound_anomaly(header: str, bound: int) -> None:
    h = Harness(
        f"""
        def main():
            while {header}:
                grasp("red_block")
            lift()
        """
    )
    anomaly = await h.anomaly("loop_bound")
    assert h.robot.names == ["grasp"] * bound  # the body ran `bound` times, then the condition still held
    head = h.runner.program.nodes[anomaly.node or ""]
    assert isinstance(head, IfNode) and head.loop is not None and head.loop.source == "while"
    assert h.runner.current == anomaly.node
    assert str(bound) in anomaly.reason


async def test_break_leaves_the_loop() -> None:
    h = Harness(
        """
        def main():
            for _ in range(5):
                grasp("red_block")
                if holding("red_block"):
                    break
                open_gripper()
            lift()
        """
    )
    h.robot.script("grasp", Step(), Step(effect=grab("red_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp", "open_gripper", "grasp", "lift"]


async def test_break_out_of_a_while_is_not_a_bound_anomaly() -> None:
    h = Harness(
        """
        def main():
            while bounded(True, 3):
                grasp("red_block")
                if holding("red_block"):
                    break
            lift()
        """
    )
    h.robot.script("grasp", Step(), Step(), Step(effect=grab("red_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp"] * 3 + ["lift"]


async def test_continue_skips_the_rest_of_the_body_and_keeps_the_count() -> None:
    h = Harness(
        """
        def main():
            for _ in range(4):
                locate("red_block")
                if visible("green_block"):
                    continue
                grasp("red_block")
            lift()
        """
    )
    # green shows up at the 2nd locate and goes away at the 4th
    h.robot.script("locate", Step(), Step(effect=appear("green_block")), Step(), Step(effect=vanish("green_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "grasp", "locate", "locate", "locate", "grasp", "lift"]


async def test_continue_on_every_round_is_still_bounded() -> None:
    h = Harness(
        """
        def main():
            for _ in range(3):
                locate("red_block")
                continue
            lift()
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate"] * 3 + ["lift"]


async def test_nested_for_loops_reset_the_inner_counter_each_time() -> None:
    h = Harness(
        """
        def main():
            for _ in range(3):
                locate("red_block")
                for _ in range(2):
                    grasp("red_block")
            lift()
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "grasp", "grasp"] * 3 + ["lift"]


async def test_an_inner_loop_first_in_the_outer_body_is_entered_afresh_too() -> None:
    h = Harness(
        """
        def main():
            for _ in range(2):
                for _ in range(3):
                    grasp("red_block")
                open_gripper()
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp"] * 3 + ["open_gripper"] + ["grasp"] * 3 + ["open_gripper"]


async def test_nested_while_loops_keep_separate_counters() -> None:
    """The inner while is bounded at 3; it needs 2 rounds per outer round, 4 in all: only a reset makes that fit."""
    h = Harness(
        """
        def main():
            for _ in range(2):
                open_gripper()
                while bounded(not holding("red_block"), 3):
                    grasp("red_block")
            lift()
        """
    )
    h.robot.script("open_gripper", then=Step(effect=grab(None)))
    h.robot.script("grasp", Step(), Step(effect=grab("red_block")), Step(), Step(effect=grab("red_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["open_gripper", "grasp", "grasp", "open_gripper", "grasp", "grasp", "lift"]


async def test_an_inner_while_that_hits_its_bound_names_the_inner_loop() -> None:
    h = Harness(
        """
        def main():
            for _ in range(3):
                locate("red_block")
                while bounded(not holding("red_block"), 2):
                    grasp("red_block")
        """
    )
    anomaly = await h.anomaly("loop_bound")
    assert h.robot.names == ["locate", "grasp", "grasp"]
    inner = h.runner.program.nodes[anomaly.node or ""]
    assert isinstance(inner, IfNode) and inner.loop is not None and inner.loop.source == "while"


async def test_a_jump_to_a_label_inside_a_loop_body_counts_from_zero() -> None:
    """het.py: "A counter never set counts as 0 (a jump to a label inside a loop body)"."""
    h = Harness(
        """
        def main():
            if holding("red_block"):
                jump("inside", max_jumps=1)
            locate("red_block")
            for _ in range(2):
                open_gripper()
                label("inside")
                grasp("red_block")
            lift()
        """,
        FakeWorld(holding="red_block"),
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp", "open_gripper", "grasp", "open_gripper", "grasp", "lift"]


# ---------------------------------------------------------------- jumps
# (Each test writes out its own program and expected calls: alike in shape from test to test, on purpose.)
async def test_a_jump_to_a_label_repeats_until_the_condition_holds() -> None:
    h = Harness(
        """
        def main():
            open_gripper()
            label("again")
            locate("red_block")
            if not holding("red_block"):
                jump("again", max_jumps=2)
            lift()
        """
    )
    h.robot.script("locate", Step(), Step(effect=grab("red_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["open_gripper", "locate", "locate", "lift"]


async def test_a_jump_taken_more_than_max_jumps_times_is_a_jump_bound_anomaly() -> None:
    h = Harness(
        """
        def main():
            label("again")
            locate("red_block")
            if not holding("red_block"):
                jump("again", max_jumps=2)
            lift()
        """
    )
    anomaly = await h.anomaly("jump_bound")
    assert h.robot.names == ["locate"] * 3  # 2 jumps taken, the 3rd is the anomaly
    jump = h.runner.program.nodes[anomaly.node or ""]
    assert jump.kind == "jump"
    assert h.runner.current == anomaly.node


async def test_jump_main_restarts_main_with_the_default_bound() -> None:
    h = Harness(
        """
        def main():
            locate("red_block")
            if not holding("red_block"):
                jump("main")
        """
    )
    await h.anomaly("jump_bound")
    assert h.robot.names == ["locate"] * (DEFAULT_JUMP_BOUND + 1)


async def test_jump_main_resets_the_loop_counters_it_passes() -> None:
    h = Harness(
        """
        def main():
            for _ in range(2):
                locate("red_block")
            if not holding("red_block"):
                jump("main", max_jumps=1)
        """
    )
    await h.anomaly("jump_bound")
    assert h.robot.names == ["locate"] * 4


async def test_jump_counts_are_per_jump_node() -> None:
    h = Harness(
        """
        def main():
            label("a")
            locate("red_block")
            if not visible("green_block"):
                jump("a", max_jumps=1)
            label("b")
            grasp("red_block")
            if not holding("red_block"):
                jump("b", max_jumps=1)
            lift()
        """
    )
    h.robot.script("locate", Step(), Step(effect=appear("green_block")))
    h.robot.script("grasp", Step(), Step(effect=grab("red_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "locate", "grasp", "grasp", "lift"]


# ---------------------------------------------------------------- composites
# (Each test writes out its own program and expected calls: alike in shape from test to test, on purpose.)
COMPOSITES = """
def pick(obj):
    locate(obj)
    if visible(obj):
        grasp(obj)

def pick_and_lift(obj, height):
    pick(obj)
    lift(height)

def main():
    pick_and_lift("red_block", 0.2)
    pick("green_block")
    open_gripper()
"""


async def test_composites_bind_their_parameters_and_return_to_the_caller() -> None:
    h = Harness(COMPOSITES)
    assert await h.run() == RunEnd("done")
    assert h.args() == [
        ("locate", RED),
        ("grasp", RED),
        ("lift", {"height": 0.2}),
        ("locate", GREEN),  # green is not visible: no grasp
        ("open_gripper", {}),
    ]
    entered = [m for kind, m, d in h.events if d.get("state") == "entered"]
    assert entered == ["pick_and_lift('red_block', 0.2)", "pick(obj)", "pick('green_block')"]
    assert h.runner.stack == []


async def test_a_composite_condition_reads_the_bound_parameter() -> None:
    h = Harness(COMPOSITES, FakeWorld(positions={"green_block": (0.1, 0.1, 0.02)}))
    assert await h.run() == RunEnd("done")
    assert h.args() == [
        ("locate", RED),
        ("lift", {"height": 0.2}),
        ("locate", GREEN),
        ("grasp", GREEN),
        ("open_gripper", {}),
    ]


async def test_a_composite_called_in_a_loop_runs_its_own_loop_afresh() -> None:
    h = Harness(
        """
        def tries(obj):
            for _ in range(2):
                grasp(obj)

        def main():
            for _ in range(2):
                tries("red_block")
                open_gripper()
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp", "grasp", "open_gripper"] * 2


async def test_a_composite_can_jump_to_its_own_start() -> None:
    h = Harness(
        """
        def pick(obj):
            grasp(obj)
            if not holding(obj):
                jump("pick", max_jumps=3)

        def main():
            pick("red_block")
            lift()
        """
    )
    h.robot.script("grasp", Step(), Step(), Step(effect=grab("red_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["grasp"] * 3 + ["lift"]
    assert h.runner.stack == []


async def test_exit_in_a_composite_ends_the_whole_program() -> None:
    h = Harness(
        """
        def check(obj):
            locate(obj)
            if holding(obj):
                exit()

        def main():
            check("red_block")
            lift()
        """,
        FakeWorld(holding="red_block"),
    )
    assert await h.run() == RunEnd("exit")
    assert h.robot.names == ["locate"]


# ---------------------------------------------------------------- exit / escalate / failures
async def test_exit_ends_the_program_and_runs_nothing_after_it() -> None:
    text = """
    def main():
        locate("red_block")
        if visible("red_block"):
            exit()
        grasp("red_block")
    """
    h = Harness(text)
    assert await h.run() == RunEnd("exit")
    assert h.robot.names == ["locate"]
    assert any(d.get("state") == "exit" for _, _, d in h.events)

    h = Harness(text, FakeWorld(positions={}))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "grasp"]


async def test_escalate_is_an_anomaly_with_its_reason() -> None:
    h = Harness(
        """
        def main():
            locate("red_block")
            if not visible("green_block"):
                escalate("the green block is gone")
            grasp("green_block")
        """
    )
    anomaly = await h.anomaly("escalate")
    assert anomaly.reason == "the green block is gone"
    assert h.runner.program.nodes[anomaly.node or ""].kind == "escalate"
    assert h.robot.names == ["locate"]


async def test_escalate_without_a_reason_still_gives_one() -> None:
    h = Harness(
        """
        def main():
            escalate()
        """
    )
    anomaly = await h.anomaly("escalate")
    assert anomaly.reason


@pytest.mark.parametrize(
    ("status", "reason", "expected"),
    [
        ("failed", "the block slipped", "the block slipped"),
        ("failed", "", "grasp failed"),
        ("refused", "", "grasp refused"),
        ("cancelled", "timeout", "timeout"),
    ],
)
async def test_a_failing_skill_is_a_skill_failed_anomaly_at_its_node(status: str, reason: str, expected: str) -> None:
    h = Harness(
        """
        def main():
            locate("red_block")
            grasp("red_block")
            lift()
        """
    )
    h.robot.script("grasp", Step(status=status, reason=reason))
    anomaly = await h.anomaly("skill_failed")
    grasp = h.skill_node("grasp")
    assert anomaly == Anomaly("skill_failed", expected, grasp, "grasp", RED)
    assert h.runner.current == grasp  # the executor's tier 2 edits the tree at runner.current
    assert h.robot.names == ["locate", "grasp"]


async def test_a_failing_skill_in_a_composite_reports_the_bound_arguments() -> None:
    h = Harness(COMPOSITES)
    h.robot.script("lift", Step(status="failed", reason="too heavy"))
    anomaly = await h.anomaly("skill_failed")
    assert anomaly.node == h.skill_node("lift") == h.runner.current
    assert (anomaly.skill, anomaly.args, anomaly.reason) == ("lift", {"height": 0.2}, "too heavy")
    assert [f.function for f in h.runner.stack] == ["main", "pick_and_lift"]


# ---------------------------------------------------------------- tier-2 resume
async def test_resume_after_replace_node_runs_the_new_nodes_then_the_rest() -> None:
    h = Harness(
        """
        def main():
            locate("red_block")
            grasp("red_block")
            lift()
            open_gripper()
        """
    )
    h.robot.script("grasp", Step(status="failed", reason="missed"))
    anomaly = await h.anomaly("skill_failed")
    assert anomaly.node is not None
    edited = replace_node(
        h.runner.program,
        anomaly.node,
        [SkillNode(id="e1", skill="move_above", args=RED), SkillNode(id="e2", skill="grasp", args=RED)],
    )
    h.robot.calls.clear()
    h.runner.resume(edited, "e1")
    assert h.runner.program is edited
    assert await h.run() == RunEnd("done")
    assert h.args() == [("move_above", RED), ("grasp", RED), ("lift", {}), ("open_gripper", {})]
    assert [c.label.split(":")[0] for c in h.robot.calls[:2]] == ["e1", "e2"]


async def test_resume_inside_a_composite_in_a_loop_keeps_stack_and_counters() -> None:
    h = Harness(
        """
        def pick(obj):
            locate(obj)
            grasp(obj)

        def main():
            for _ in range(2):
                pick("red_block")
            lift()
        """
    )
    h.robot.script("grasp", Step(status="failed"))
    anomaly = await h.anomaly("skill_failed")
    assert anomaly.node is not None
    edited = replace_node(
        h.runner.program,
        anomaly.node,
        [SkillNode(id="e1", skill="open_gripper"), SkillNode(id="e2", skill="grasp", args=RED)],
    )
    h.robot.calls.clear()
    h.runner.resume(edited, "e1")
    assert await h.run() == RunEnd("done")
    # the rest of round 1, then round 2 with the edited composite, then lift: the loop still runs twice in all
    assert h.robot.names == ["open_gripper", "grasp", "locate", "open_gripper", "grasp", "lift"]


async def test_resume_after_an_exhausted_handler_runs_the_recovery() -> None:
    """handler_exhausted names runner.current, so the executor may replace that node and resume: it must run."""
    h = Harness(
        with_intruder(
            """
            @handler(intruder, max_runs=1)
            def wait_it_out():
                open_gripper()

            def main():
                move_above("red_block")
                lift()
            """
        )
    )
    h.robot.script("move_above", then=Step(effect=appear("green_block"), hang=True))
    anomaly = await h.anomaly("handler_exhausted")
    assert anomaly.node == h.runner.current == h.skill_node("move_above")
    edited = replace_node(
        h.runner.program,
        anomaly.node,
        [
            SkillNode(id="e1", skill="locate", args=GREEN),
            SkillNode(id="e2", skill="place_on", args=RED | {"base": "blue_block"}),
        ],
    )
    h.robot.script("locate", Step(effect=vanish("green_block")))
    h.robot.calls.clear()
    h.runner.resume(edited, "e1")
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "place_on", "lift"]


# ---------------------------------------------------------------- monitors and handlers (tier 1)
INTRUDER = (
    INTRUDER_MONITOR
    + """
@handler(intruder{runs})
def clear_intruder():
{handler}

def main():
    locate("red_block")
    move_above("red_block")
    label("above")
    lift()
"""
)


def intruder(handler: str, runs: str = "") -> str:
    return INTRUDER.format(handler=textwrap.indent(textwrap.dedent(handler).strip(), "    "), runs=runs)


async def test_a_monitor_preempts_a_long_skill_and_retry_reruns_it() -> None:
    h = Harness(intruder('locate("green_block")\nretry()'))
    # move_above brings the intruder in, then runs until cancelled; the handler's locate removes it, taking 1.5 s
    h.robot.script("move_above", Step(effect=both(tick(0.25), appear("green_block")), hang=True))
    h.robot.script("locate", Step(), Step(effect=both(vanish("green_block"), tick(1.5))))
    assert await h.run() == RunEnd("done")
    assert h.args() == [("locate", RED), ("move_above", RED), ("locate", GREEN), ("move_above", RED), ("lift", {})]
    assert [c.cancelled for c in h.robot.calls] == [False, True, False, False, False]
    move = h.skill_node("move_above")
    [d] = h.runner.detections
    assert (d.monitor, d.node, d.at, d.handled, d.handler_s) == ("intruder", move, 0.25, True, 1.5)
    assert any(d.get("state") == "handler" and d.get("monitor") == "intruder" for _, _, d in h.events)


async def test_a_handler_without_retry_retries_implicitly() -> None:
    h = Harness(intruder('locate("green_block")'))
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    h.robot.script("locate", Step(), Step(effect=vanish("green_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "move_above", "locate", "move_above", "lift"]
    assert h.robot.cancelled == ["move_above"]
    assert [d.handled for d in h.runner.detections] == [True]


async def test_a_handler_can_jump_to_a_label_of_main() -> None:
    h = Harness(intruder('open_gripper()\njump("above")'))
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    h.robot.script("open_gripper", Step(effect=vanish("green_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "move_above", "open_gripper", "lift"]  # move_above is not re-run
    assert h.runner.detections[0].handled


APPROACH_THEN_GRASP = """
def approach(obj):
    locate(obj)
    move_above(obj)

def main():
    approach("red_block")
    grasp("red_block")
"""


def intruder_in_approach(handler: str) -> Harness:
    """The intruder comes while approach() moves above the red block, and goes at the handler's open_gripper().

    `handler` is the intruder's handler, with the composites it calls.
    """
    h = Harness(with_intruder(handler) + APPROACH_THEN_GRASP)
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    h.robot.script("open_gripper", Step(effect=vanish("green_block")))
    return h


async def test_a_handler_jump_to_main_unwinds_the_interrupted_composite() -> None:
    h = intruder_in_approach(
        """
        @handler(intruder)
        def restart():
            open_gripper()
            jump("main")
        """
    )
    assert await h.run() == RunEnd("done")
    # a stale approach frame would return to grasp a second time at the end of main
    assert h.robot.names == ["locate", "move_above", "open_gripper", "locate", "move_above", "grasp"]


async def test_a_monitor_preempts_a_skill_inside_a_composite_and_the_composite_continues() -> None:
    h = intruder_in_approach(
        """
        def shoo(obj):
            locate(obj)
            open_gripper()

        @handler(intruder)
        def clear():
            shoo("green_block")
        """
    )
    assert await h.run() == RunEnd("done")
    assert h.args() == [
        ("locate", RED),
        ("move_above", RED),
        ("locate", GREEN),
        ("open_gripper", {}),
        ("move_above", RED),
        ("grasp", RED),
    ]
    assert h.runner.detections[0].node == h.skill_node("move_above")


async def test_a_handler_calling_exit_ends_the_program() -> None:
    h = Harness(intruder("open_gripper()\nexit()"))
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    assert await h.run() == RunEnd("exit")
    assert h.robot.names == ["locate", "move_above", "open_gripper"]
    assert h.robot.cancelled == ["move_above"]
    assert [d.monitor for d in h.runner.detections] == ["intruder"]


async def test_a_handler_escalating_is_an_anomaly_outside_the_main_traversal() -> None:
    h = Harness(intruder('escalate("cannot clear the table")'))
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    anomaly = await h.anomaly("escalate")
    assert anomaly.reason == "cannot clear the table"
    assert anomaly.node != h.runner.current  # the executor goes to tier 3, not a tier-2 edit of main
    # One anomaly, detected by the monitor and handed on by its handler: not also a tier-1 detection handled.
    assert anomaly.monitor == "intruder"
    [d] = h.runner.detections
    assert d.monitor == "intruder" and d.escalated and not d.handled


async def test_a_failing_skill_in_a_handler_does_not_name_the_current_node() -> None:
    h = Harness(intruder('locate("green_block")'))
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    h.robot.script("locate", Step(), Step(status="failed", reason="no camera"))
    anomaly = await h.anomaly("skill_failed")
    assert anomaly.node == h.skill_node("locate", 0)  # the handler's locate comes first in the source
    assert h.runner.current == h.skill_node("move_above")
    assert anomaly.node != h.runner.current


async def test_a_monitor_that_keeps_firing_exhausts_its_handler() -> None:
    h = Harness(intruder("open_gripper()", runs=", max_runs=2"))
    h.robot.script("move_above", then=Step(effect=appear("green_block"), hang=True))
    anomaly = await h.anomaly("handler_exhausted")
    assert anomaly.monitor == "intruder"
    assert anomaly.node == h.skill_node("move_above") == h.runner.current
    assert h.robot.names == ["locate", "move_above", "open_gripper", "move_above", "open_gripper", "move_above"]
    assert h.robot.cancelled == ["move_above"] * 3
    assert [d.handled for d in h.runner.detections] == [True, True, False]


async def test_a_monitor_without_a_handler_is_a_no_handler_anomaly() -> None:
    h = Harness(
        with_intruder(
            """
            def main():
                move_above("red_block")
                lift()
            """
        )
    )
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    anomaly = await h.anomaly("no_handler")
    assert anomaly.monitor == "intruder"
    assert h.robot.names == ["move_above"]
    assert h.robot.cancelled == ["move_above"]
    assert [d.handled for d in h.runner.detections] == [False]


async def test_monitors_are_paused_while_the_handler_runs() -> None:
    h = Harness(intruder('locate("green_block")'))
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    # the handler's locate takes 8 polling periods with the intruder still there, and removes it at its end
    h.robot.script("locate", Step(), Step(delay=0.08, after=vanish("green_block")))
    assert await h.run() == RunEnd("done")
    assert len(h.runner.detections) == 1
    assert h.robot.names == ["locate", "move_above", "locate", "move_above", "lift"]
    assert h.robot.cancelled == ["move_above"]  # the handler's own skill is not preempted


async def test_a_monitor_that_never_fires_leaves_skills_alone() -> None:
    h = Harness(intruder("open_gripper()"))
    h.robot.script("move_above", Step(delay=0.05))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["locate", "move_above", "lift"]
    assert h.robot.cancelled == []
    assert h.runner.detections == []
    assert h.world.views > 0  # it was polled


async def test_two_monitors_each_run_their_own_handler() -> None:
    h = Harness(
        with_intruder(
            """
            @monitor(every=0.01)
            def dropped():
                return not holding("red_block")

            @handler(intruder)
            def clear():
                locate("green_block")

            @handler(dropped)
            def regrasp():
                grasp("red_block")

            def main():
                move_above("blue_block")
                place_on("red_block", "blue_block")
            """
        ),
        FakeWorld(holding="red_block"),
    )
    h.robot.script("grasp", then=Step(effect=grab("red_block")))
    h.robot.script(
        "move_above",
        Step(effect=appear("green_block"), hang=True),
        Step(effect=grab(None), hang=True),
    )
    h.robot.script("locate", Step(effect=vanish("green_block")))
    assert await h.run() == RunEnd("done")
    assert h.robot.names == ["move_above", "locate", "move_above", "grasp", "move_above", "place_on"]
    assert [(d.monitor, d.handled) for d in h.runner.detections] == [("intruder", True), ("dropped", True)]


async def test_max_steps_is_a_backstop() -> None:
    program = parse(
        """
        def main():
            for _ in range(10):
                locate("red_block")
        """
    ).model_copy(update={"max_steps": 7})
    h = Harness(program)
    anomaly = await h.anomaly("step_bound")
    assert "7" in anomaly.reason
    assert h.robot.names == ["locate", "locate"]  # head, locate, jump, head, locate, jump, head: 7 steps


async def test_handler_steps_count_towards_max_steps() -> None:
    program = parse(intruder("open_gripper()\nopen_gripper()\nopen_gripper()")).model_copy(update={"max_steps": 4})
    h = Harness(program)
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True))
    await h.anomaly("step_bound")
    assert h.robot.names == ["locate", "move_above", "open_gripper", "open_gripper"]


# ---------------------------------------------------------------- cancellation of the run itself
async def test_cancelling_the_run_cancels_the_running_skill_when_monitors_are_on() -> None:
    h = Harness(intruder("open_gripper()"))
    h.robot.script("move_above", Step(hang=True))
    task = asyncio.create_task(h.runner.run())
    await asyncio.wait_for(h.robot.hanging.wait(), 1.0)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    await asyncio.sleep(0)
    assert h.robot.cancelled == ["move_above"]  # the robot stops: the goal is not left running
    assert [t for t in asyncio.all_tasks() if t is not asyncio.current_task() and not t.done()] == []


async def test_cancelling_the_run_while_a_preempted_skill_stops_is_not_swallowed() -> None:
    h = Harness(intruder("open_gripper()"))
    h.robot.script("move_above", Step(effect=appear("green_block"), hang=True, cleanup=0.05))
    task = asyncio.create_task(h.runner.run())
    await asyncio.wait_for(h.robot.cleaning.wait(), 1.0)  # the monitor fired; the skill is being cancelled
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    assert h.robot.names == ["locate", "move_above"]  # the handler did not run


async def test_detection_type_is_exported() -> None:
    d = Detection(monitor="m", at=1.0, node="n1")
    assert (d.handled, d.handler_s) == (False, 0.0)


async def test_the_stage_to_roll_back_to_is_its_first_locate_but_not_of_what_is_held() -> None:
    """Naive rollback's stage: the run of locates it began with (back to the first, so all are located afresh),
    leaving out a locate of what the gripper holds (guarded out of the program, and hidden in the fingers)."""
    h = Harness(
        """
        def main():
            locate("red_block")
            locate("blue_block")
            grasp("red_block")
            place_on("red_block", "blue_block")
        """
    )
    h.robot.script("place_on", Step(status="failed", reason="it slipped"))
    anomaly = await h.anomaly("skill_failed")
    red, blue = (n.id for n in h.runner.program.nodes.values() if getattr(n, "skill", "") == "locate")
    assert h.runner.stage_start(anomaly.node) == red
    h.world.holding = "red_block"
    assert h.runner.stage_start(anomaly.node) == blue
