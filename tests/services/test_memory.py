"""The task memory in SQLite: recording results and recalling the most relevant ones."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from services.memory.core import TaskMemory, similarity
from services.memory.templates import demoted, filled, slotted
from shared.messages import TaskResult


def result(
    task_id: str, instruction: str, outcome: str = "completed", at: float = 1.0, robot: str = "ur5e-1"
) -> TaskResult:
    """The brain's own account of a run, as memory keeps it (never the referee's verdict)."""
    return TaskResult(
        task_id=task_id,
        robot=robot,
        instruction=instruction,
        outcome=outcome,  # type: ignore[arg-type]
        reason="" if outcome == "completed" else "it slipped",
        program=f'def main():\n    locate("{task_id}")\n',
        vlm_calls=1,
        detections=[{"node": "2:grasp", "tier": 2, "resolved": True}] if outcome == "failed" else [],
        timings={"total_s": 2.5},
        finished_at=at,
    )


@pytest.fixture
def memory() -> Iterator[TaskMemory]:
    m = TaskMemory(":memory:")
    yield m
    m.close()


def test_empty_memory(memory: TaskMemory) -> None:
    ctx = memory.context("pick up the red block")
    assert ctx.entries == [] and ctx.total_tasks == 0 and memory.count() == 0


def test_similar_instructions_first_and_unrelated_left_out(memory: TaskMemory) -> None:
    memory.record(result("drawer", "close the drawer", at=5.0))
    memory.record(result("blue", "pick up the blue block", at=4.0))
    memory.record(result("red", "pick up the red block", at=1.0))
    memory.record(result("red2", "Please pick the RED block up.", at=2.0))
    ctx = memory.context("pick up the red block")
    assert [e.task_id for e in ctx.entries] == ["red2", "red", "blue"]  # equal similarity: newest first
    assert ctx.total_tasks == 4
    entry = ctx.entries[1]
    assert entry.instruction == "pick up the red block" and entry.program == 'def main():\n    locate("red")\n'
    assert entry.status == "completed" and entry.finished_at == 1.0


def test_successes_before_failures(memory: TaskMemory) -> None:
    memory.record(result("old-ok", "pick up the red block", "completed", at=1.0))
    memory.record(result("new-fail", "pick up the red block", "failed", at=9.0))
    [first, second] = memory.context("pick up the red block").entries
    assert (first.task_id, second.task_id) == ("old-ok", "new-fail")
    assert second.reason == "it slipped" and second.anomalies == [{"node": "2:grasp", "tier": 2, "resolved": True}]


def test_more_similar_beats_success(memory: TaskMemory) -> None:
    memory.record(result("fail-same", "pick up the red block", "failed"))
    memory.record(result("ok-other", "pick up the blue block", "completed"))
    assert [e.task_id for e in memory.context("pick up the red block").entries] == ["fail-same", "ok-other"]


def test_limit(memory: TaskMemory) -> None:
    for i in range(8):
        memory.record(result(f"t{i}", "pick up the red block", at=float(i)))
    assert [e.task_id for e in memory.context("pick up the red block", limit=3).entries] == ["t7", "t6", "t5"]
    assert memory.context("pick up the red block", limit=0).entries == []
    assert memory.context("pick up the red block", limit=3).total_tasks == 8


def test_robot_filter(memory: TaskMemory) -> None:
    memory.record(result("a", "pick up the red block", robot="ur5e-1"))
    memory.record(result("b", "pick up the red block", robot="ur5e-2"))
    assert [e.task_id for e in memory.context("pick up the red block", robot="ur5e-2").entries] == ["b"]
    assert {e.task_id for e in memory.context("pick up the red block").entries} == {"a", "b"}
    assert memory.context("pick up the red block", robot="nobody").entries == []


def test_recording_a_task_twice_replaces_it(memory: TaskMemory) -> None:
    memory.record(result("t1", "pick up the red block", "failed"))
    memory.record(result("t1", "pick up the red block", "completed"))
    assert memory.count() == 1
    assert memory.context("pick up the red block").entries[0].status == "completed"


def test_persists_across_reopen(tmp_path: Path) -> None:
    path = tmp_path / "nested" / "dir" / "memory.sqlite3"
    m = TaskMemory(path)
    m.record(result("t1", "pick up the red block"))
    m.record(result("t2", "close the drawer", "failed"))
    m.close()
    assert path.is_file()
    m = TaskMemory(path)
    try:
        assert m.count() == 2
        ctx = m.context("close the drawer")
        assert [e.task_id for e in ctx.entries] == ["t2"] and ctx.total_tasks == 2
        m.record(result("t3", "close the drawer"))
    finally:
        m.close()
    m = TaskMemory(path)
    assert [e.task_id for e in m.context("close the drawer").entries] == ["t3", "t2"]
    m.close()


def test_similarity_ignores_case_punctuation_and_stop_words() -> None:
    assert similarity("Pick up the red block.", "pick the red block") == 1.0
    assert similarity("pick up the red block", "pick up the blue block") == pytest.approx(2 / 4)
    assert similarity("the", "a") == 0.0


# ------------------------------------------------------------------ short-term memory, full-text, templates, reuse
STACK_OBJECTS = ["red_block", "blue_block", "green_block"]
STACK_PROGRAM = 'def main():\n    locate("red_block")\n    locate("blue_block")\n    pick("red_block")\n' + (
    '    place_on("red_block", "blue_block")\n    if not on_top("red_block", "blue_block"):\n'
    '        escalate("red_block is not resting on blue_block")\n'
)


def done(task_id: str, instruction: str, program: str = STACK_PROGRAM, **kw: object) -> TaskResult:
    """A task whose first program completed, as the executor reports it."""
    fields: dict[str, object] = {
        "first_program": program,
        "attempts": 1,
        "objects": STACK_OBJECTS,
        "plan_source": {"kind": "vlm"},
        **kw,
    }
    return result(task_id, instruction).model_copy(update=fields)


def test_short_term_memory_keeps_the_robots_last_ten_entries_newest_first(memory: TaskMemory) -> None:
    slip = {"detector": "postcondition", "name": "lift", "objects": ["red_block"], "tier": 2, "resolved": True}
    memory.record(result("t0", "pick up the red block", "failed").model_copy(update={"detections": [slip]}))
    assert memory.recent("ur5e-1") == [
        "t0 'pick up the red block' failed: it slipped",
        "t0 anomaly: postcondition lift about red_block (tier 2, resolved)",
    ]
    for i in range(1, 12):
        memory.record(result(f"t{i}", "close the drawer"))
    recent = memory.recent("ur5e-1")
    assert len(recent) == 10 and recent[0].startswith("t11 ") and recent[-1].startswith("t2 ")
    assert memory.recent("ur5e-2") == []
    assert memory.context("close the drawer", robot="ur5e-1").recent == recent


@pytest.mark.parametrize("fts", [True, False], ids=["fts5", "scan"])
def test_candidates_are_the_same_with_the_full_text_index_or_a_scan(fts: bool) -> None:
    m = TaskMemory(":memory:", fts=fts)
    m.record(result("drawer", "close the drawer", at=5.0))
    m.record(result("blue", "pick up the blue block", at=4.0))
    m.record(result("red", "pick up the red block", at=1.0))
    assert [e.task_id for e in m.context("pick up the red block").entries] == ["red", "blue"]
    assert m.context("shut it").entries == []
    m.close()


def test_a_completed_first_program_is_kept_with_its_objects_as_slots(memory: TaskMemory) -> None:
    memory.record(done("t1", "stack the red block on the blue block"))
    [t] = memory.templates.all()
    assert t.shape == "stack(top, base)" and t.source_task == "t1" and (t.uses, t.successes) == (1, 1)
    assert 'locate("<top>")' in t.text and 'escalate("<top> is not resting on <base>")' in t.text
    assert "red_block" not in t.text and "blue_block" not in t.text
    # The same program again counts for the same template.
    memory.record(done("t2", "put the red cube on the blue block"))
    [t] = memory.templates.all()
    assert (t.uses, t.successes) == (2, 2)


@pytest.mark.parametrize(
    "why, update",
    [
        ("failed", {"outcome": "failed"}),
        ("replanned", {"attempts": 2}),
        ("not understood", {"instruction": "do the usual thing"}),
        ("a fixed position", {"first_program": "def main():\n    move_to(0.1, 0.5, 0.2)\n"}),
        ("no first program", {"first_program": ""}),
    ],
)
def test_what_is_not_kept(memory: TaskMemory, why: str, update: dict[str, object]) -> None:
    memory.record(done("t1", "stack the red block on the blue block").model_copy(update=update))
    assert memory.templates.all() == [], why


def test_reuse_fills_the_slots_for_the_scene_now(memory: TaskMemory) -> None:
    memory.record(done("t1", "stack the red block on the blue block"))
    same = memory.reuse("place the red cube onto the blue one", STACK_OBJECTS)
    assert same.program == STACK_PROGRAM and same.signature == "stack(top=red_block, base=blue_block)"
    assert same.source["source_task"] == "t1" and same.source["uses"] == 1
    # Other colours: the same template with the other blocks in its slots.
    other = memory.reuse("stack the green block on the red block", STACK_OBJECTS)
    assert other.program == STACK_PROGRAM.replace("red_block", "X").replace("blue_block", "red_block").replace(
        "X", "green_block"
    )


@pytest.mark.parametrize(
    "instruction, objects, why",
    [
        ("unstack the red block from the blue block", STACK_OBJECTS, "not reused"),
        ("take the red block off the blue block", STACK_OBJECTS, "not reused"),
        ("pick up the red block", STACK_OBJECTS, "no stored program for pick(object)"),
        ("stack the red block on the yellow block", STACK_OBJECTS, "not reused"),
        ("stack the red block on the blue block", ["red_block", "green_block"], "not reused"),
    ],
)
def test_no_reuse_where_anything_is_uncertain(
    memory: TaskMemory, instruction: str, objects: list[str], why: str
) -> None:
    memory.record(done("t1", "stack the red block on the blue block"))
    answer = memory.reuse(instruction, objects)
    assert answer.program == "" and why in answer.why


def test_a_failing_template_is_demoted_after_two_failures_in_a_row(memory: TaskMemory) -> None:
    memory.record(done("t1", "stack the red block on the blue block"))
    tid = memory.reuse("stack the red block on the blue block", STACK_OBJECTS).source["template"]
    reused = {"kind": "memory", "template": tid}
    memory.record(done("t2", "stack the red block on the blue block", plan_source=reused, outcome="failed"))
    assert memory.reuse("stack the red block on the blue block", STACK_OBJECTS).program  # one failure: still served
    memory.record(done("t3", "stack the red block on the blue block", plan_source=reused, outcome="failed"))
    answer = memory.reuse("stack the red block on the blue block", STACK_OBJECTS)
    assert answer.program == "" and "no stored program" in answer.why
    [t] = memory.templates.all()
    assert t.status == "demoted" and (t.uses, t.successes) == (3, 1) and t.recent == "100"


def test_the_demotion_rule() -> None:
    assert not demoted("1") and not demoted("10") and demoted("100") and demoted("1111100")
    assert not demoted("1101101101")  # 7 of the last 10: the bound itself passes
    assert demoted("1101101100") and demoted("0101010101")  # under 70 % (and the last: two in a row)


def test_templates_and_short_term_memory_survive_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "memory.sqlite3"
    m = TaskMemory(path)
    m.record(done("t1", "stack the red block on the blue block"))
    m.close()
    m = TaskMemory(path)
    try:
        assert m.reuse("stack the red block on the blue block", STACK_OBJECTS).program == STACK_PROGRAM
        assert m.recent("ur5e-1")[0].startswith("t1 ")
        assert m._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    finally:
        m.close()


def test_slots_only_replace_whole_names_in_string_literals() -> None:
    from shared.intent import Signature

    sig = Signature("sort_trash", (("can1", "can_1"), ("paper1", "paper_1")))
    text = 'def main():\n    locate("can_1")\n    locate("can_10")\n    wait(1)\n'
    assert slotted(text, sig) == 'def main():\n    locate("<can1>")\n    locate("can_10")\n    wait(1)\n'
    assert filled(slotted(text, sig) or "", sig) == text
    assert slotted('def main():\n    escalate("<x>")\n', sig) is None  # slot-like text of its own: not a template


def test_slots_replace_names_in_both_quote_styles_or_the_program_is_not_kept() -> None:
    from shared.intent import Signature

    sig = Signature("pick", (("object", "red_block"),))
    text = "def main():\n    locate(\"red_block\")\n    if not holding('red_block'):\n        escalate('lost it')\n"
    assert (
        slotted(text, sig)
        == "def main():\n    locate(\"<object>\")\n    if not holding('<object>'):\n        escalate('lost it')\n"
    )
    # The printed form of a parsed program (what the executor reports) slots completely.
    from shared.program import parse_het, to_text
    from tests.services.util import SKILLS

    printed = to_text(parse_het(text, SKILLS, ["red_block"]))
    kept = slotted(printed, sig)
    assert kept is not None and "red_block" not in kept
    assert filled(kept, Signature("pick", (("object", "green_block"),))).count("green_block") == printed.count(
        "red_block"
    )


def test_a_program_naming_another_object_of_the_scene_is_not_kept() -> None:
    from shared.intent import Signature

    sig = Signature("pick", (("object", "red_block"),))
    text = 'def main():\n    locate("green_block")\n    pick("red_block")\n'
    assert slotted(text, sig, ["red_block", "green_block"]) is None
    assert slotted(text, sig, ["red_block"]) == 'def main():\n    locate("green_block")\n    pick("<object>")\n'
