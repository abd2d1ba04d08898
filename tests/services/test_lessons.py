"""Lessons (lifelong memory): proposed from failures and tier-3 replans, merged by signature, decided by a person,
and only approved ones in prompts. Every time is the injected clock's."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from services.memory.core import TaskMemory
from services.memory.lessons import LessonBook, normalized
from services.planner.prompt import build_messages, memory_lines, tokens
from shared.errors import LessonNotFound, Refused, TransitionRefused
from shared.messages import Lesson, LessonAdd, MemoryContext, TaskResult

ROBOT = "ur5e-1"
SLIP = {"detector": "postcondition", "name": "lift", "objects": ["red_block"], "tier": 2, "resolved": False}


class Clock:
    """A clock the test moves by hand."""

    def __init__(self, now: float = 1000.0) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def failed(task_id: str, reason: str = "red_block slipped 0.043 m from the gripper", **extra: Any) -> TaskResult:
    fields: dict[str, Any] = {
        "robot": ROBOT,
        "instruction": "pick up the red block",
        "detections": [{**SLIP, "reason": reason}],
        **extra,
    }
    return TaskResult(task_id=task_id, outcome="failed", reason=f"{reason} (no local recovery)", **fields)


def replanned(task_id: str, resolved: bool = True, outcome: str = "completed", robot: str = ROBOT) -> TaskResult:
    anomaly = {
        "detector": "monitor",
        "name": "red_block_moved",
        "objects": ["red_block"],
        "reason": "monitor red_block_moved still fires after its handler ran 3 times",
        "tier": 3,
        "resolved": resolved,
    }
    return TaskResult(
        task_id=task_id,
        robot=robot,
        instruction="pick up the red block",
        outcome=outcome,  # type: ignore[arg-type]
        reason="the program ran to its end" if outcome == "completed" else "the gripper closed on nothing",
        detections=[anomaly],
    )


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def book(clock: Clock) -> Iterator[LessonBook]:
    b = LessonBook(":memory:", clock=clock)
    yield b
    b.close()


# ---------------------------------------------------------------- proposals
def test_a_failure_is_proposed_with_what_went_wrong_and_its_task(book: LessonBook, clock: Clock) -> None:
    [lesson] = book.propose_from(failed("t1"))
    assert lesson.status == "proposed" and lesson.kind == "failure" and lesson.proposed_by == "memory"
    slipped = "red_block slipped 0.043 m from the gripper (no local recovery)"
    assert lesson.trigger == f"postcondition lift on red_block: {slipped}"
    assert lesson.text == f"The task failed: {lesson.trigger}."
    assert lesson.fix == "" and lesson.evidence == ["t1"] and lesson.robot == ROBOT
    assert lesson.created_at == clock.now and lesson.decided_by is None and lesson.decided_at is None
    assert book.find() == [lesson]


def test_the_same_trouble_again_adds_evidence_instead_of_a_duplicate(book: LessonBook, clock: Clock) -> None:
    [first] = book.propose_from(failed("t1"))
    clock.now += 60
    # Another task, another distance, the objects named in another order: the same lesson.
    again = failed("t2", reason="red_block slipped 0.051 m from the gripper", instruction="lift the red cube")
    [merged] = book.propose_from(again)
    assert merged.id == first.id and merged.evidence == ["t1", "t2"]
    assert merged.created_at == first.created_at and merged.text == first.text  # the first proposal's words stay
    assert book.count() == 1


def test_a_result_published_twice_counts_once(book: LessonBook) -> None:
    book.propose_from(failed("t1"))
    [lesson] = book.propose_from(failed("t1"))
    assert lesson.evidence == ["t1"] and book.count() == 1


@pytest.mark.parametrize(
    "other",
    [
        failed("t2", detections=[{**SLIP, "objects": ["blue_block"], "reason": "blue_block slipped"}]),
        failed("t2", detections=[{**SLIP, "name": "grasp", "reason": "red_block slipped 0.043 m from the gripper"}]),
        failed("t2", reason="the gripper closed on nothing"),
    ],
    ids=["another object", "another skill", "another reason"],
)
def test_different_trouble_is_another_lesson(book: LessonBook, other: TaskResult) -> None:
    [a] = book.propose_from(failed("t1"))
    [b] = book.propose_from(other)
    assert a.id != b.id and b.evidence == ["t2"] and book.count() == 2


def test_a_failure_without_detections_is_proposed_from_its_reason(book: LessonBook) -> None:
    result = TaskResult(
        task_id="t1", robot=ROBOT, instruction="x", outcome="failed", reason="the task took longer than 300 s"
    )
    [lesson] = book.propose_from(result)
    assert lesson.trigger == "the task took longer than 300 s"
    again = result.model_copy(update={"task_id": "t2", "reason": "the task took longer than 120 s"})
    assert book.propose_from(again)[0].evidence == ["t1", "t2"]  # numbers do not tell lessons apart


def test_a_replan_that_completed_the_task_is_proposed_with_its_fix(book: LessonBook) -> None:
    [lesson] = book.propose_from(replanned("t1"))
    assert lesson.kind == "replan" and lesson.status == "proposed" and lesson.evidence == ["t1"]
    assert lesson.trigger.startswith("monitor red_block_moved on red_block: monitor red_block_moved still fires")
    assert "ran to its end" in lesson.fix and "completed the task" in lesson.text


def test_a_replan_that_did_not_get_past_it_has_no_fix_and_is_another_lesson(book: LessonBook) -> None:
    [fixed] = book.propose_from(replanned("t1"))
    # The replan's anomaly is what ended the run: one lesson, the failure's.
    lessons = book.propose_from(replanned("t2", resolved=False, outcome="failed"))
    assert [lesson.kind for lesson in lessons] == ["failure"]
    [replan_failed] = book.propose_from(replanned("t3", resolved=False, outcome="completed"))
    assert replan_failed.kind == "replan" and replan_failed.fix == "" and "did not get past it" in replan_failed.text
    assert len({fixed.id, lessons[0].id, replan_failed.id}) == 3


def test_a_replan_that_got_past_it_before_a_later_failure_teaches_both(book: LessonBook) -> None:
    result = replanned("t1", resolved=True, outcome="failed")
    result = result.model_copy(update={"detections": [*result.detections, {**SLIP, "reason": "it slipped"}]})
    replan, failure = book.propose_from(result)
    assert (replan.kind, failure.kind) == ("replan", "failure")
    assert "failed later" in replan.fix and failure.trigger.startswith("postcondition lift on red_block")


def test_completed_runs_without_replans_and_cancelled_runs_teach_nothing(book: LessonBook) -> None:
    ok = TaskResult(task_id="t1", robot=ROBOT, instruction="x", outcome="completed", detections=[{**SLIP, "tier": 1}])
    cancelled = TaskResult(task_id="t2", robot=ROBOT, instruction="x", outcome="cancelled", reason="stopped")
    assert book.propose_from(ok) == [] and book.propose_from(cancelled) == [] and book.count() == 0


# ---------------------------------------------------------------- a person's decisions
ALLOWED = [
    ("proposed", "approve", "approved"),
    ("proposed", "reject", "rejected"),
    ("rejected", "approve", "approved"),
    ("approved", "retire", "retired"),
]
REFUSED = [
    ("proposed", "retire"),
    ("approved", "approve"),
    ("approved", "reject"),
    ("rejected", "reject"),
    ("rejected", "retire"),
    ("retired", "approve"),
    ("retired", "reject"),
    ("retired", "retire"),
]
TO_REACH = {"proposed": [], "approved": ["approve"], "rejected": ["reject"], "retired": ["approve", "retire"]}


def lesson_in(book: LessonBook, status: str) -> Lesson:
    [lesson] = book.propose_from(failed(f"t-{status}", reason=f"trouble while {status}"))
    for action in TO_REACH[status]:
        lesson = book.decide(lesson.id, action, "ana")  # type: ignore[arg-type]
    assert lesson.status == status
    return lesson


@pytest.mark.parametrize(("start", "action", "end"), ALLOWED)
def test_allowed_decisions(book: LessonBook, clock: Clock, start: str, action: str, end: str) -> None:
    lesson = lesson_in(book, start)
    clock.now += 3600
    decided = book.decide(lesson.id, action, "  Ana Ruiz ", note="seen it myself")  # type: ignore[arg-type]
    assert decided.status == end and decided.decided_by == "Ana Ruiz" and decided.note == "seen it myself"
    assert decided.decided_at == clock.now and book.get(lesson.id) == decided


@pytest.mark.parametrize(("start", "action"), REFUSED)
def test_refused_decisions_say_why_and_change_nothing(book: LessonBook, start: str, action: str) -> None:
    lesson = lesson_in(book, start)
    with pytest.raises(TransitionRefused, match=f"lesson {lesson.id} is {start}"):
        book.decide(lesson.id, action, "bo")  # type: ignore[arg-type]
    assert book.get(lesson.id) == lesson


def test_a_decision_needs_an_approver_and_a_known_lesson(book: LessonBook) -> None:
    [lesson] = book.propose_from(failed("t1"))
    with pytest.raises(Refused, match="name of the person"):
        book.decide(lesson.id, "approve", "  ")
    with pytest.raises(LessonNotFound, match="no lesson 99"):
        book.decide(99, "approve", "ana")
    with pytest.raises(LessonNotFound):
        book.get(99)
    assert book.get(lesson.id).status == "proposed"


def test_a_rejected_lesson_keeps_its_evidence_growing_and_is_not_proposed_again(book: LessonBook) -> None:
    [lesson] = book.propose_from(failed("t1"))
    book.decide(lesson.id, "reject", "ana", "a one-off")
    [again] = book.propose_from(failed("t2"))
    assert again.id == lesson.id and again.status == "rejected" and again.evidence == ["t1", "t2"]
    assert book.decide(lesson.id, "approve", "bo", "it keeps happening").status == "approved"


def test_an_approved_lesson_gains_evidence_and_stays_approved(book: LessonBook) -> None:
    [lesson] = book.propose_from(failed("t1"))
    book.decide(lesson.id, "approve", "ana")
    [again] = book.propose_from(failed("t2"))
    assert (again.id, again.status, again.decided_by, again.evidence) == (lesson.id, "approved", "ana", ["t1", "t2"])


def test_after_retirement_the_same_trouble_is_proposed_afresh(book: LessonBook) -> None:
    [lesson] = book.propose_from(failed("t1"))
    book.decide(lesson.id, "approve", "ana")
    book.decide(lesson.id, "retire", "ana", "the gripper pads were replaced")
    [fresh] = book.propose_from(failed("t2"))
    assert fresh.id != lesson.id and fresh.status == "proposed" and fresh.evidence == ["t2"]
    assert book.propose_from(failed("t1"))[0].id == lesson.id  # an old task's result again changes nothing


def test_a_person_adds_a_lesson_proposed_or_approved_at_once(book: LessonBook, clock: Clock) -> None:
    proposed = book.add(LessonAdd(text="Grasp mugs by the handle.", author="ana"))
    assert (proposed.status, proposed.kind, proposed.proposed_by, proposed.decided_by) == (
        "proposed",
        "person",
        "ana",
        None,
    )
    assert proposed.robot is None and proposed.created_at == clock.now
    approved = book.add(
        LessonAdd(text=" Lift slowly with a full cup. ", author="ana", approver="bo", evidence=["t7", "t7"], note="ok")
    )
    assert approved.status == "approved" and approved.decided_by == "bo" and approved.decided_at == clock.now
    assert approved.text == "Lift slowly with a full cup." and approved.evidence == ["t7"] and approved.note == "ok"
    assert book.decide(proposed.id, "approve", "bo").status == "approved"


# ---------------------------------------------------------------- what prompts get
def test_only_approved_lessons_reach_prompts_newest_decision_first(book: LessonBook, clock: Clock) -> None:
    a = lesson_in(book, "approved")
    lesson_in(book, "proposed")
    lesson_in(book, "rejected")
    lesson_in(book, "retired")
    clock.now += 10
    everyone = book.add(LessonAdd(text="Never lift above 0.3 m.", author="ana", approver="bo"))
    [other_robot] = book.propose_from(failed("t9", robot="ur5e-2", reason="another robot's trouble"))
    book.decide(other_robot.id, "approve", "bo")
    assert [lesson.id for lesson in book.approved(ROBOT)] == [everyone.id, a.id]
    assert [lesson.id for lesson in book.approved("ur5e-2")] == [other_robot.id, everyone.id]
    assert [lesson.id for lesson in book.approved(ROBOT, limit=1)] == [everyone.id]
    assert {lesson.id for lesson in book.approved()} == {a.id, everyone.id, other_robot.id}
    assert all(lesson.decided_by and lesson.decided_at for lesson in book.approved())


def test_a_lesson_is_the_fleets_the_same_trouble_on_another_robot_is_its_evidence(book: LessonBook) -> None:
    [first] = book.propose_from(failed("t1"))
    book.decide(first.id, "approve", "bo")
    [again] = book.propose_from(failed("t2", robot="ur5e-2"))  # the same trouble on another robot of the fleet
    assert again.id == first.id and again.status == "approved" and again.evidence == ["t1", "t2"]
    assert again.robot == ROBOT  # where it was first seen
    assert book.count() == 1


def test_listing_by_status_and_robot(book: LessonBook) -> None:
    a = lesson_in(book, "approved")
    p = lesson_in(book, "proposed")
    mine = book.add(LessonAdd(text="x", author="ana", robot="ur5e-2"))
    assert book.find() == [mine, p, a]  # newest first
    assert book.find(status="proposed") == [mine, p]
    assert book.find(robot="ur5e-2") == [mine]
    assert book.find(robot=ROBOT, limit=1) == [p]


def test_the_prompt_shows_approved_lessons_with_approver_and_date(book: LessonBook) -> None:
    [lesson] = book.propose_from(failed("t1"))
    book.decide(lesson.id, "approve", "ana")
    book.propose_from(failed("t2", reason="another trouble"))  # proposed: never in a prompt
    lessons = [*book.approved(ROBOT), *book.find(status="proposed")]
    ctx = MemoryContext(entries=[], total_tasks=2, lessons=lessons)
    text = build_messages("pick up the red block", [], None, ctx)[1]["content"][0]["text"]
    block = text.split("Lessons (approved by a person):\n", 1)[1].split("\n\n", 1)[0]
    assert block == f"- {lesson.text} (approved by ana, 1970-01-01)"
    assert "another trouble" not in text
    no_lessons = build_messages("x", [], None, MemoryContext(entries=[], total_tasks=0))[1]["content"][0]["text"]
    assert "Lessons" not in no_lessons


def test_lessons_head_the_memory_part_and_are_cut_line_by_line_under_its_cap(book: LessonBook) -> None:
    for text in ("Lift cups slowly.", "Grasp mugs by the handle.", "Never stack on a wet block."):
        book.add(LessonAdd(text=text, author="ana", approver="bo"))
    recent = ["t1 'pick up the red block' completed"]
    ctx = MemoryContext(entries=[], total_tasks=0, recent=recent, lessons=book.approved())
    whole = memory_lines(ctx, 1500)
    assert whole[:5] == [
        "",
        "Lessons (approved by a person):",
        "- Never stack on a wet block. (approved by bo, 1970-01-01)",
        "- Grasp mugs by the handle. (approved by bo, 1970-01-01)",
        "- Lift cups slowly. (approved by bo, 1970-01-01)",
    ]
    assert whole[5:] == ["", "Recent on this robot (newest first):", "- t1 'pick up the red block' completed"]
    two = tokens("\n".join(whole[:3])) + 1 + tokens(whole[3]) + 1  # room for the heading and two lessons
    assert memory_lines(ctx, two) == whole[:4]
    assert memory_lines(ctx, 3) == []  # not even the heading with one lesson


def test_a_memory_context_of_before_lessons_still_validates() -> None:
    ctx = MemoryContext.model_validate_json('{"entries": [], "total_tasks": 3}')
    assert ctx.lessons == []


def test_normalized_text() -> None:
    assert normalized("Red_Block slipped 0.043 m (3 times)!") == "red_block slipped # m # times"


# ---------------------------------------------------------------- a real file
def test_a_file_in_wal_mode_beside_the_task_memory_survives_a_reopen(tmp_path: Path, clock: Clock) -> None:
    path = tmp_path / "data" / "memory.sqlite3"
    tasks = TaskMemory(path)
    book = LessonBook(path, clock=clock)
    try:
        tasks.record(failed("t1"))
        [lesson] = book.propose_from(failed("t1"))
        book.decide(lesson.id, "approve", "ana")
        assert tasks.count() == 1
    finally:
        book.close()
        tasks.close()
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    book = LessonBook(path, clock=clock)
    tasks = TaskMemory(path)
    try:
        [again] = book.approved(ROBOT)
        assert again.id == lesson.id and again.decided_by == "ana" and again.evidence == ["t1"]
        assert book.propose_from(failed("t2"))[0].evidence == ["t1", "t2"]
        assert tasks.count() == 1
    finally:
        book.close()
        tasks.close()
