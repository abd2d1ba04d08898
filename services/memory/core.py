"""The task memory in SQLite: every finished task stored, the most relevant ones recalled for a prompt."""

from __future__ import annotations

import json
import re
import sqlite3
from pathlib import Path

from shared.messages import MemoryContext, MemoryEntry, TaskResult

_SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    task_id     TEXT PRIMARY KEY,
    robot       TEXT NOT NULL,
    instruction TEXT NOT NULL,
    program     TEXT NOT NULL,
    status      TEXT NOT NULL,
    reason      TEXT NOT NULL,
    vlm_calls   INTEGER NOT NULL,
    anomalies   TEXT NOT NULL,
    timings     TEXT NOT NULL,
    finished_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS tasks_finished ON tasks(finished_at);
"""

_WORD = re.compile(r"[a-z0-9]+")
_STOP = frozenset({"the", "a", "an", "up", "to", "of", "on", "in", "and", "please"})


def words(text: str) -> set[str]:
    return {w for w in _WORD.findall(text.lower()) if w not in _STOP}


def similarity(a: str, b: str) -> float:
    """Jaccard overlap of the instructions' content words."""
    wa, wb = words(a), words(b)
    return len(wa & wb) / len(wa | wb) if wa and wb else 0.0


class TaskMemory:
    """Finished tasks in one SQLite file (`:memory:` for tests)."""

    def __init__(self, path: Path | str) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path))
        self._db.executescript(_SCHEMA)
        self._db.commit()

    def record(self, result: TaskResult) -> None:
        self._db.execute(
            "INSERT OR REPLACE INTO tasks VALUES (?,?,?,?,?,?,?,?,?,?)",
            (
                result.task_id,
                result.robot,
                result.instruction,
                result.program,
                result.outcome,  # the brain's own account: completed or failed (never the referee's verdict)
                result.reason,
                result.vlm_calls,
                json.dumps(result.detections),
                json.dumps(result.timings),
                result.finished_at,
            ),
        )
        self._db.commit()

    def count(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM tasks").fetchone()[0])

    def context(self, instruction: str, limit: int = 5, robot: str | None = None) -> MemoryContext:
        """The `limit` past tasks most similar to `instruction`; completed runs before failed ones, newest first."""
        sql = "SELECT task_id, instruction, program, status, reason, anomalies, finished_at FROM tasks"
        args: tuple[str, ...] = ()
        if robot:
            sql += " WHERE robot = ?"
            args = (robot,)
        rows = self._db.execute(sql + " ORDER BY finished_at DESC LIMIT 1000", args).fetchall()
        scored = [(similarity(instruction, r[1]), r) for r in rows]
        scored = [s for s in scored if s[0] > 0]
        scored.sort(key=lambda s: (s[0], s[1][3] == "completed", s[1][6]), reverse=True)
        entries = [
            MemoryEntry(
                task_id=r[0],
                instruction=r[1],
                program=r[2],
                status=r[3],
                reason=r[4],
                anomalies=json.loads(r[5]),
                finished_at=r[6],
            )
            for _, r in scored[:limit]
        ]
        return MemoryContext(entries=entries, total_tasks=self.count())

    def close(self) -> None:
        self._db.close()
