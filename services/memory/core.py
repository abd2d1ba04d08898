"""The task memory in SQLite: every finished task stored, the most relevant ones recalled for a prompt, this robot's
latest events (short-term memory), and successful programs kept as templates for reuse with no VLM call.

Candidates are found with SQLite's full-text index (FTS5) where the sqlite3 build has it, else by scanning the
latest tasks; they are ranked by relevance (content-word overlap), then success, then recency. A file database runs
in WAL mode, so readers never wait for the writer.
"""

from __future__ import annotations

import json
import re
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path

from services.memory.templates import Template, Templates, filled
from shared import intent
from shared.errors import IntentError
from shared.messages import MemoryContext, MemoryEntry, ReuseAnswer, TaskResult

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
CREATE TABLE IF NOT EXISTS recent (
    id    INTEGER PRIMARY KEY,
    robot TEXT NOT NULL,
    at    REAL NOT NULL,
    text  TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS recent_robot ON recent(robot, id);
"""
_FTS = "CREATE VIRTUAL TABLE IF NOT EXISTS tasks_fts USING fts5(task_id UNINDEXED, instruction)"
FTS_CANDIDATES = 200  # tasks the full-text index proposes before ranking
SCAN_CANDIDATES = 1000  # without it: the latest tasks scanned
SHORT_TERM = 10  # entries per robot

_WORD = re.compile(r"[a-z0-9]+")
_STOP = frozenset({"the", "a", "an", "up", "to", "of", "on", "in", "and", "please"})


def words(text: str) -> set[str]:
    return {w for w in _WORD.findall(text.lower()) if w not in _STOP}


def has_fts5() -> bool:
    """Whether this sqlite3 build has the FTS5 extension (checked once at start)."""
    try:
        sqlite3.connect(":memory:").execute("CREATE VIRTUAL TABLE t USING fts5(x)")
    except sqlite3.OperationalError:
        return False
    return True


def short_term(result: TaskResult) -> list[str]:
    """What a finished task leaves in short-term memory: each anomaly and how it was handled (skill failures with
    their reasons), then its outcome."""
    lines = []
    for d in result.detections:
        what = d.get("detector", "anomaly") + (f" {d['name']}" if d.get("name") else "")
        about = f" about {', '.join(d['objects'])}" if d.get("objects") else ""
        how = f"tier {d.get('tier', '?')}, " + ("resolved" if d.get("resolved") else "not resolved")
        reason = f": {d['reason']}" if d.get("reason") else ""
        lines.append(f"{result.task_id} anomaly: {what}{about} ({how}){reason}")
    tail = f": {result.reason}" if result.outcome != "completed" and result.reason else ""
    lines.append(f"{result.task_id} {result.instruction!r} {result.outcome}{tail}")
    return lines


def similarity(a: str, b: str) -> float:
    """Jaccard overlap of the instructions' content words."""
    wa, wb = words(a), words(b)
    return len(wa & wb) / len(wa | wb) if wa and wb else 0.0


class TaskMemory:
    """Finished tasks in one SQLite file (`:memory:` for tests)."""

    def __init__(
        self,
        path: Path | str,
        clock: Callable[[], float] = time.time,
        fts: bool | None = None,
        short_term_size: int = SHORT_TERM,
    ) -> None:
        """Args:
        clock: the time memory writes (tests pass their own).
        fts: use the full-text index (None: where the sqlite3 build has FTS5).
        """
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path))
        if str(path) != ":memory:":
            self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA)
        self.fts = has_fts5() if fts is None else fts
        if self.fts:
            self._db.execute(_FTS)
        self._db.commit()
        self.clock = clock
        self.short_term_size = short_term_size
        self.templates = Templates(self._db)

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
        if self.fts:
            self._db.execute("DELETE FROM tasks_fts WHERE task_id = ?", (result.task_id,))
            self._db.execute("INSERT INTO tasks_fts VALUES (?, ?)", (result.task_id, result.instruction))
        now = self.clock()
        for line in short_term(result):
            self._db.execute("INSERT INTO recent (robot, at, text) VALUES (?,?,?)", (result.robot, now, line))
        self._db.execute(
            "DELETE FROM recent WHERE robot = ? AND id NOT IN (SELECT id FROM recent WHERE robot = ? "
            "ORDER BY id DESC LIMIT ?)",
            (result.robot, result.robot, self.short_term_size),
        )
        self._db.commit()
        self._learn(result, now)

    def _learn(self, result: TaskResult, now: float) -> None:
        """A reused program's use counts for its template; a first program that completed becomes one."""
        source = result.plan_source
        if source.get("kind") == "memory" and isinstance(source.get("template"), int):
            self.templates.used(source["template"], result.outcome == "completed", now)
            return
        if result.outcome != "completed" or result.attempts != 1 or not result.first_program:
            return
        sig = intent.signature(result.instruction, result.objects)
        if sig is not None:
            self.templates.learn(sig, result.first_program, result.task_id, now, result.objects)

    def reuse(self, instruction: str, objects: list[str]) -> ReuseAnswer:
        """The stored program for the instruction's signature, its slots filled with the scene's objects now."""
        try:
            sig = intent.read(instruction, objects)
        except IntentError as exc:
            return ReuseAnswer(why=f"not reused: {exc}")
        best: Template | None = self.templates.best(sig)
        if best is None:
            return ReuseAnswer(signature=sig.key, why=f"no stored program for {sig.shape}")
        try:
            program = filled(best.text, sig)
        except KeyError as exc:
            return ReuseAnswer(signature=sig.key, why=f"template {best.id} has a slot {exc} that {sig.key} lacks")
        return ReuseAnswer(program=program, signature=sig.key, source=best.summary())

    def recent(self, robot: str | None, limit: int | None = None) -> list[str]:
        """Short-term memory, newest first."""
        n = self.short_term_size if limit is None else limit
        if robot:
            rows = self._db.execute(
                "SELECT text FROM recent WHERE robot = ? ORDER BY id DESC LIMIT ?", (robot, n)
            ).fetchall()
        else:
            rows = self._db.execute("SELECT text FROM recent ORDER BY id DESC LIMIT ?", (n,)).fetchall()
        return [r[0] for r in rows]

    def count(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM tasks").fetchone()[0])

    def context(self, instruction: str, limit: int = 5, robot: str | None = None) -> MemoryContext:
        """The `limit` past tasks most similar to `instruction`; completed runs before failed ones, newest first."""
        rows = self._candidates(instruction, robot)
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
        return MemoryContext(entries=entries, total_tasks=self.count(), recent=self.recent(robot))

    def _candidates(self, instruction: str, robot: str | None) -> list[tuple]:
        cols = "t.task_id, t.instruction, t.program, t.status, t.reason, t.anomalies, t.finished_at"
        where, args = ("WHERE t.robot = ?", [robot]) if robot else ("", [])
        if not self.fts:
            sql = f"SELECT {cols} FROM tasks t {where} ORDER BY t.finished_at DESC LIMIT {SCAN_CANDIDATES}"
            return self._db.execute(sql, args).fetchall()
        query = " OR ".join(f'"{w}"' for w in sorted(words(instruction)))
        if not query:
            return []
        sql = (
            f"SELECT {cols} FROM tasks_fts f JOIN tasks t ON t.task_id = f.task_id "
            f"WHERE tasks_fts MATCH ? {where.replace('WHERE', 'AND')} ORDER BY f.rank LIMIT {FTS_CANDIDATES}"
        )
        return self._db.execute(sql, [query, *args]).fetchall()

    def close(self) -> None:
        self._db.close()
