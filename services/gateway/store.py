"""The task book's SQLite file: each task's record and what the book keeps beside it, and the task's events.

A file database runs in WAL mode, so a reader never waits for the writer; each change is committed at once, so a
gateway killed at any moment loses nothing it had answered (synchronous=NORMAL: a power cut may lose the last
commits, a crashed process none).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

_SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    id           TEXT PRIMARY KEY,
    submitted_at REAL NOT NULL,
    status       TEXT NOT NULL,
    record       TEXT NOT NULL,
    book         TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS tasks_submitted ON tasks(submitted_at);
CREATE TABLE IF NOT EXISTS events (
    task_id TEXT NOT NULL,
    n       INTEGER NOT NULL,
    event   TEXT NOT NULL,
    PRIMARY KEY (task_id, n)
) WITHOUT ROWID;
"""


class TaskStore:
    """Task records in one SQLite file (`:memory:` for tests)."""

    def __init__(self, path: Path | str) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path))
        if str(path) != ":memory:":
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)
        self._db.commit()

    def save(
        self, task_id: str, submitted_at: float, status: str, record: str, book: str, first: int, events: list[str]
    ) -> None:
        """Write a task's record and book entry (JSON text), and its events numbered from `first` on."""
        self._db.execute(
            "INSERT INTO tasks (id, submitted_at, status, record, book) VALUES (?, ?, ?, ?, ?) "
            "ON CONFLICT(id) DO UPDATE SET status = excluded.status, record = excluded.record, book = excluded.book",
            (task_id, submitted_at, status, record, book),
        )
        self._db.executemany(
            "INSERT OR IGNORE INTO events (task_id, n, event) VALUES (?, ?, ?)",
            [(task_id, first + i, ev) for i, ev in enumerate(events)],
        )
        self._db.commit()

    def load(self) -> list[tuple[str, str, list[str]]]:
        """Every task, oldest first: its record, its book entry and its events (JSON text each)."""
        events: dict[str, list[str]] = {}
        for task_id, event in self._db.execute("SELECT task_id, event FROM events ORDER BY task_id, n"):
            events.setdefault(task_id, []).append(event)
        rows = self._db.execute("SELECT id, record, book FROM tasks ORDER BY submitted_at, rowid").fetchall()
        return [(record, book, events.get(task_id, [])) for task_id, record, book in rows]

    def delete(self, task_id: str) -> None:
        self._db.execute("DELETE FROM events WHERE task_id = ?", (task_id,))
        self._db.execute("DELETE FROM tasks WHERE id = ?", (task_id,))
        self._db.commit()

    def close(self) -> None:
        self._db.close()
