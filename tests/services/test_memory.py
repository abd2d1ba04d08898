"""The task memory in SQLite: recording results and recalling the most relevant ones."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from services.memory.core import TaskMemory, similarity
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
