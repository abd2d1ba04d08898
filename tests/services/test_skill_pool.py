"""The incremental skill pool and the kept templates: promotion by the paper's rule, immutable versions, demotion
that brings the previous version back, revalidation of skills that share steps, the upkeep that merges
near-identical templates, and the composite functions the cortex gets and the parser checks."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from services.memory.core import TaskMemory
from services.memory.pool import composite, share_steps, steps, wilson_lower
from services.planner.core import with_functions
from services.planner.offline import program_for
from shared.errors import ProgramParseError
from shared.messages import TaskResult
from shared.program import extract_program_text, parse_het, to_text
from tests.services.test_offline_planner import SKILLS

BLOCKS = ["red_block", "blue_block", "green_block"]
STACK = "stack the red block on the blue block"


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def printed(instruction: str, objects: list[str]) -> str:
    """The offline planner's program as the executor reports it: parsed, then printed in canonical form."""
    return to_text(parse_het(extract_program_text(program_for(instruction, objects)), SKILLS, objects))


def run(task_id: str, instruction: str = STACK, ok: bool = True, **kw: object) -> TaskResult:
    fields = {
        "task_id": task_id,
        "robot": "ur5e-1",
        "instruction": instruction,
        "outcome": "completed" if ok else "failed",
        "first_program": printed(instruction, BLOCKS),
        "attempts": 1,
        "objects": BLOCKS,
        "plan_source": {"kind": "vlm"},
        **kw,
    }
    return TaskResult.model_validate(fields)


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def memory(clock: Clock) -> Iterator[TaskMemory]:
    m = TaskMemory(":memory:", clock=clock)
    yield m
    m.close()


def reuse(memory: TaskMemory, task_id: str, ok: bool = True, instruction: str = STACK) -> None:
    """One run of the stored program (served with no VLM call), ending ok or not."""
    answer = memory.reuse(instruction, BLOCKS)
    assert answer.program, answer.why
    memory.record(run(task_id, instruction, ok, plan_source={"kind": "memory", **answer.source}))


def test_a_template_used_in_more_than_five_runs_passing_90_percent_becomes_a_skill(memory: TaskMemory) -> None:
    memory.record(run("t0"))
    for i in range(1, 5):
        reuse(memory, f"t{i}")
    assert memory.pool.all() == []  # 5 runs: not yet
    reuse(memory, "t5")
    [skill] = memory.pool.all()
    assert skill.name == "learned_stack_v1" and skill.version == 1 and skill.params == ["top", "base"]
    assert (skill.uses, skill.successes, skill.status) == (0, 0, "active")
    assert skill.source_tasks == [f"t{i}" for i in range(6)]
    [f] = memory.context(STACK).functions
    assert f.kind == "skill" and f.version == 1 and f.lower_bound == 0.0  # its own record starts now
    listed = memory.skills()
    assert [s.name for s in listed.skills] == ["learned_stack_v1"]
    [t] = listed.templates
    assert (t["uses"], t["successes"]) == (6, 6) and t["lower_bound"] == pytest.approx(wilson_lower(6, 6), abs=1e-3)


def test_a_template_under_the_rate_is_not_promoted_until_it_meets_it(memory: TaskMemory) -> None:
    memory.record(run("t0"))
    for i, ok in enumerate([True, True, True, False, True, True, True, True], start=1):
        reuse(memory, f"t{i}", ok)
        assert memory.pool.all() == [], f"promoted after {i + 1} runs"  # 5/6 ... 8/9 are under 90 %
    reuse(memory, "t9")
    assert [s.name for s in memory.pool.all()] == ["learned_stack_v1"]  # 9/10 is 90 %


def test_the_skills_composite_parses_and_a_call_is_checked_like_any_other() -> None:
    memory = TaskMemory(":memory:")
    memory.record(run("t0"))
    for i in range(1, 6):
        reuse(memory, f"t{i}")
    [f] = memory.functions()
    main = 'def main():\n    learned_stack_v1("green_block", "red_block")\n'
    program = parse_het(with_functions(main, [f]), SKILLS, BLOCKS)
    assert "learned_stack_v1" in program.functions
    with pytest.raises(ProgramParseError):  # a name the scene lacks, through the composite's parameter
        parse_het(
            with_functions('def main():\n    learned_stack_v1("purple_block", "red_block")\n', [f]), SKILLS, BLOCKS
        )
    assert with_functions("def main():\n    home()\n", [f]) == "def main():\n    home()\n"  # not called: not added
    memory.close()


def test_the_offline_planner_calls_the_learned_skill_and_its_run_counts_for_the_skill(memory: TaskMemory) -> None:
    _promote(memory, "t0")
    learned = memory.functions()
    other = "stack the green block on the red block"
    text = extract_program_text(program_for(other, BLOCKS, learned=learned))
    main = text[text.index("def main():") :]
    assert main.splitlines()[:2] == ["def main():", '    learned_stack_v1("green_block", "red_block")']
    assert text.count("@monitor") == extract_program_text(program_for(other, BLOCKS)).count("@monitor")  # kept
    program = parse_het(with_functions(text, learned), SKILLS, BLOCKS)  # as the planner does
    assert "learned_stack_v1" in program.functions
    assert to_text(program).endswith("def main():\n    learned_stack_v1('green_block', 'red_block')\n")
    # A replan writes its steps out; another task's skill, or one with other roles, is not called.
    assert "learned_" not in program_for(other, BLOCKS, anomaly="the red block slipped", learned=learned)
    assert "learned_" not in program_for("pick up the red block", BLOCKS, learned=learned)
    # The run that called it counts for the skill alone: no new template is learned from it.
    templates = len(memory.templates.all())
    memory.record(run("t9", other, first_program=to_text(program)))
    [skill] = memory.pool.all()
    assert (skill.uses, skill.successes) == (1, 1) and len(memory.templates.all()) == templates


def _promote(memory: TaskMemory, first: str, instruction: str = STACK) -> None:
    memory.record(run(first, instruction))
    for i in range(1, 6):
        reuse(memory, f"{first}-{i}", instruction=instruction)


def test_two_failures_in_a_row_demote_a_version_and_bring_the_previous_back(memory: TaskMemory) -> None:
    _promote(memory, "a")
    v1 = memory.pool.get("learned_stack_v1")
    assert v1 is not None
    # A second template of the shape (another program) is promoted as version 2, which supersedes version 1.
    other = 'def main():\n    pick(object="red_block")\n    place_on(object="red_block", target="blue_block")\n'
    memory.record(run("b", first_program=other))
    tid = max(t.id for t in memory.templates.all())
    for i in range(1, 6):
        memory.record(run(f"b-{i}", first_program=other, plan_source={"kind": "memory", "template": tid}))
    assert [(s.name, s.status) for s in memory.pool.all()] == [
        ("learned_stack_v1", "superseded"),
        ("learned_stack_v2", "active"),
    ]
    v2 = memory.pool.get("learned_stack_v2")
    again = memory.pool.get("learned_stack_v1")
    assert v2 is not None and v2.definition != v1.definition and again is not None
    assert (again.definition, again.source_tasks) == (v1.definition, v1.source_tasks)  # a version never changes
    calls_v2 = 'def main():\n    learned_stack_v2(top="red_block", base="blue_block")\n\n' + v2.definition
    memory.record(run("c1", ok=False, first_program=calls_v2))
    assert memory.pool.get("learned_stack_v2").status == "active"  # type: ignore[union-attr]
    memory.record(run("c2", ok=False, first_program=calls_v2))
    assert [(s.name, s.status) for s in memory.pool.all()] == [
        ("learned_stack_v1", "active"),
        ("learned_stack_v2", "demoted"),
    ]
    assert [f.name for f in memory.functions() if f.kind == "skill"] == ["learned_stack_v1"]


def test_a_failure_puts_skills_that_share_its_steps_under_revalidation(memory: TaskMemory) -> None:
    _promote(memory, "s")
    _promote(memory, "p", "pick up the red block")
    stack, pick = memory.pool.get("learned_stack_v1"), memory.pool.get("learned_pick_v1")
    assert stack is not None and pick is not None
    assert share_steps(steps(stack.definition), steps(pick.definition))  # locate, move_above, grasp, lift ...
    calls = 'def main():\n    learned_pick_v1(object="red_block")\n\n' + pick.definition
    memory.record(run("x", "pick up the red block", ok=False, first_program=calls))
    assert memory.pool.get("learned_stack_v1").status == "revalidating"  # type: ignore[union-attr]
    assert "learned_stack_v1" not in {f.name for f in memory.functions()}
    reuse(memory, "y")  # the stack's template passes again
    assert memory.pool.get("learned_stack_v1").status == "active"  # type: ignore[union-attr]


def test_a_template_used_three_times_within_an_hour_is_kept_and_offered(clock: Clock, memory: TaskMemory) -> None:
    memory.record(run("t0"))
    clock.now += 1800
    reuse(memory, "t1")
    assert memory.templates.kept() == []
    clock.now += 1700
    reuse(memory, "t2")  # 3 uses within 3,500 s
    [t] = memory.templates.kept()
    [f] = memory.functions()
    assert f.kind == "template" and f.name == f"memo_stack_t{t.id}" and f.params == ["top", "base"]
    parse_het(with_functions("def main():\n    " + f.name + '("red_block", "blue_block")\n', [f]), SKILLS, BLOCKS)


def test_uses_spread_over_more_than_an_hour_do_not_keep_a_template(clock: Clock, memory: TaskMemory) -> None:
    memory.record(run("t0"))
    for i in (1, 2, 3):
        clock.now += 1900
        reuse(memory, f"t{i}")
    assert memory.templates.kept() == []


def test_with_the_skill_pool_off_nothing_is_offered(clock: Clock) -> None:
    m = TaskMemory(":memory:", clock=clock, skill_pool=False)
    _promote(m, "a")
    assert m.pool.all() != [] and m.functions() == [] and m.context(STACK).functions == []
    m.close()


def test_upkeep_merges_near_identical_templates(memory: TaskMemory) -> None:
    a = 'def main():\n    pick(object="red_block")\n    move_to(x=0.1, y=0.5, z=0.2)\n'
    # Programs with fixed positions are not templates: store two near-identical ones directly.
    from shared.intent import read

    sig = read(STACK, BLOCKS)
    t1 = memory.templates.learn(sig, 'def main():\n    wait(seconds=0.50)\n    pick(object="red_block")\n', "a", 1.0)
    t2 = memory.templates.learn(sig, 'def main():\n    wait(seconds=0.5)\n    pick(object="red_block")\n', "b", 2.0)
    t3 = memory.templates.learn(sig, 'def main():\n    wait(seconds=0.9)\n    pick(object="red_block")\n', "c", 3.0)
    assert t1 and t2 and t3 and len({t1.id, t2.id, t3.id}) == 3 and memory.templates.learn(sig, a, "d", 4.0) is None
    assert memory.summarize() == [(t1.id, t2.id)]
    kept = memory.templates.get(t1.id)
    assert kept is not None and (kept.uses, kept.successes) == (2, 2) and memory.templates.get(t2.id) is None
    assert memory.summarize() == []


def test_the_composite_turns_slots_into_parameters() -> None:
    template = (
        "@monitor(every=0.05)\ndef m():\n    return moved('<top>')\n\n"
        "def main():\n    locate(object='<top>')\n    escalate(reason='<top> is off <base>')\n"
    )
    assert composite("learned_x_v1", ["top", "base"], template) == (
        "def learned_x_v1(top, base):\n    locate(object=top)\n    escalate(reason='top is off base')\n"
    )


def test_the_prompt_lists_learned_skills_with_the_skills_and_kept_templates_in_memory(clock: Clock) -> None:
    from services.planner.prompt import build_messages, memory_lines

    memory = TaskMemory(":memory:", clock=clock)
    _promote(memory, "a")  # six runs within a minute: the template is kept, and promoted
    _done(memory, "toy1", "put the toy in the box", TOY)  # steps shared by two tasks, three times
    _done(memory, "shoes1", "pack the shoes", SHOES)
    _done(memory, "toy2", "put the toy in the box", TOY)
    ctx = memory.context(STACK)
    memory.close()
    text = build_messages(STACK, SKILLS, None, ctx)[1]["content"][0]["text"]
    skills_part = text.split("\n\n")[0]
    assert "- learned_stack_v1(top: object, base: object): learned stack(top, base), version 1" in skills_part
    assert "(0/0 runs passed, lower bound 0.00)" in skills_part
    lines = memory_lines(ctx, 1500)
    assert not any(x.startswith("- learned_") for x in lines)  # once, in the skill list
    assert "Functions from memory (call them like skills; their definitions are added):" in lines
    [steps] = [x for x in lines if x.startswith("- memo_steps_")]
    assert "steps: locate, grasp, lift" in steps


# ------------------------------------------------------------------ recurring sub-sequences of skill calls
def _printed_for(instruction: str, objects: list[str]) -> str:
    return to_text(parse_het(extract_program_text(program_for(instruction, objects)), SKILLS, objects))


TOY = ["toy", "storage_box"]
SHOES = ["left_shoe", "right_shoe", "shoebox"]


def _done(m: TaskMemory, task_id: str, instruction: str, objects: list[str]) -> None:
    program = _printed_for(instruction, objects)
    fields = {"task_id": task_id, "robot": "ur5e-1", "instruction": instruction, "outcome": "completed"}
    m.record(TaskResult.model_validate({**fields, "first_program": program, "attempts": 1, "objects": objects}))


def test_steps_that_recur_in_two_tasks_within_an_hour_are_kept_as_a_function(clock: Clock, memory: TaskMemory) -> None:
    _done(memory, "toy1", "put the toy in the box", TOY)
    clock.now += 60
    _done(memory, "shoes1", "pack the shoes", SHOES)
    assert [f for f in memory.functions() if f.name.startswith("memo_steps_")] == []  # 2 uses so far
    clock.now += 60
    _done(memory, "toy2", "put the toy in the box", TOY)
    [f] = [f for f in memory.functions() if f.name.startswith("memo_steps_")]
    assert f.params == ["a", "b"] and "store" in f.description and "pack" in f.description
    assert f.definition.splitlines()[1:] == [
        "    locate(object=a)",
        "    locate(object=b)",
        "    grasp(object=a)",
        "    lift()",
    ]
    # It parses as a composite a program may call, with the scene's objects for its parameters.
    main = f'def main():\n    {f.name}(a="toy", b="storage_box")\n'
    parse_het(with_functions(main, [f]), SKILLS, TOY)


def test_steps_of_one_task_only_or_spread_over_more_than_an_hour_are_not_kept(clock: Clock, memory: TaskMemory) -> None:
    for i in range(4):
        _done(memory, f"toy{i}", "put the toy in the box", TOY)  # one task: its whole program's template
    assert not [f for f in memory.functions() if f.name.startswith("memo_steps_")]
    other = TaskMemory(":memory:", clock=clock)
    for i, (instruction, objects) in enumerate([("put the toy in the box", TOY), ("pack the shoes", SHOES)] * 2):
        clock.now += 1900  # any 3 uses span 3,800 s
        _done(other, f"t{i}", instruction, objects)
    assert not [f for f in other.functions() if f.name.startswith("memo_steps_")]
    other.close()


def test_the_top_level_calls_are_runs_broken_by_conditions() -> None:
    from services.memory.sequences import abstract, top_level_calls

    text = "def main():\n    locate(object='a_block')\n    if holding():\n        home()\n    lift()\n    home()\n"
    assert top_level_calls(text) == [["locate(object='a_block')"], ["lift()", "home()"]]
    assert abstract(
        ["locate(object='red_block')", "place_on(object='red_block', target='blue_block')"], ["red_block", "blue_block"]
    ) == (
        "locate(object=a)\nplace_on(object=a, target=b)",
        ["a", "b"],
    )
    assert abstract(["move_to(x=0.1, y=0.2, z=0.3)"], []) is None  # a fixed position belongs to one scene
