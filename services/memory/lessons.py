"""Lifelong memory: lessons proposed from failures and tier-3 replans, which reach a prompt only once a person
approves them.

A lesson's life: memory proposes it from a run (or a person adds it); a person approves or rejects it; an
approved lesson that no longer holds is retired. A person may still approve a rejected lesson (its evidence
keeps growing while it is rejected, so the question can be reopened), but a retired lesson stays retired:
the same trouble seen again after that is proposed afresh.

One hippocampus serves a fleet: a lesson is the fleet's (its `robot` says where it was first seen), the same trouble
on any robot is evidence for it, and once approved it reaches every robot's prompts.
"""

from __future__ import annotations

import json
import re
import sqlite3
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from shared.errors import LessonNotFound, Refused, TransitionRefused
from shared.messages import Lesson, LessonAction, LessonAdd, LessonStatus, TaskResult

_SCHEMA = """
CREATE TABLE IF NOT EXISTS lessons (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    signature   TEXT,
    robot       TEXT,
    kind        TEXT NOT NULL,
    text        TEXT NOT NULL,
    cause       TEXT NOT NULL,
    fix         TEXT NOT NULL,
    status      TEXT NOT NULL,
    proposed_by TEXT NOT NULL,
    created_at  REAL NOT NULL,
    decided_by  TEXT,
    decided_at  REAL,
    note        TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS lessons_signature ON lessons(signature);
CREATE TABLE IF NOT EXISTS lesson_evidence (
    lesson_id INTEGER NOT NULL REFERENCES lessons(id),
    task_id   TEXT NOT NULL,
    added_at  REAL NOT NULL,
    PRIMARY KEY (lesson_id, task_id)
);
"""

_COLUMNS = "id, robot, kind, text, cause, fix, status, proposed_by, created_at, decided_by, decided_at, note"

# Each decision: the status it leads to, and the statuses it may be taken from.
TRANSITIONS: dict[str, tuple[LessonStatus, frozenset[str]]] = {
    "approve": ("approved", frozenset({"proposed", "rejected"})),
    "reject": ("rejected", frozenset({"proposed"})),
    "retire": ("retired", frozenset({"approved"})),
}

# A lesson proposed again is merged into one of these; a retired lesson is not reopened by new evidence.
_MERGES_INTO = ("proposed", "approved", "rejected")

PROPOSER = "memory"  # proposed_by of a lesson proposed from a run

_NUMBER = re.compile(r"\d+(?:\.\d+)?")
_NOT_WORD = re.compile(r"[^a-z0-9_#]+")


def normalized(text: str) -> str:
    """The text as the similarity of lessons sees it: lower case, numbers as '#', punctuation as spaces."""
    return _NOT_WORD.sub(" ", _NUMBER.sub("#", text.lower())).strip()


def signature(kind: str, detection: dict[str, Any] | None, reason: str, fixed: bool) -> str:
    """What makes two proposals the same lesson: the kind, the detector, its name and objects (in any order), the
    reason with its numbers left out, and whether something fixed it. The task's instruction is left out: the
    same slip in two tasks is one lesson."""
    d = detection or {}
    objects = sorted(str(o) for o in d.get("objects") or [])
    parts = [kind, str(d.get("detector") or ""), str(d.get("name") or ""), objects, normalized(reason), fixed]
    return json.dumps(parts, separators=(",", ":"))


def where(detection: dict[str, Any]) -> str:
    """Which detector saw an anomaly, about what: 'postcondition grasp on red_block'."""
    text = str(detection.get("detector") or "anomaly")
    if detection.get("name"):
        text += f" {detection['name']}"
    objects = [str(o) for o in detection.get("objects") or []]
    return text + (f" on {', '.join(objects)}" if objects else "")


class LessonBook:
    """The lessons in their own tables of the memory's SQLite file (`:memory:` for tests).

    It opens its own connection, so the task memory's is left as it is, and puts the file in WAL mode (which
    every connection to the file then uses): a reader never waits for a writer.
    """

    def __init__(self, path: Path | str, clock: Callable[[], float] = time.time) -> None:
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path))
        self._clock = clock
        if str(path) != ":memory:":
            self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA)
        self._db.commit()

    # ------------------------------------------------------------------ proposals from runs
    def propose_from(self, result: TaskResult) -> list[Lesson]:
        """The lessons a run teaches, proposed or merged into a similar one that is not retired.

        A failed run teaches what ended it (its last tier-2 or tier-3 anomaly left unresolved, with the run's
        reason); each tier-3 replan teaches the anomaly it answered and whether the new program got past it. A
        cancelled run, or one completed without a replan, teaches nothing. A task already counted as a lesson's
        evidence is not counted again, so a result published twice changes nothing.
        """
        if result.outcome == "cancelled":
            return []
        detections = [d for d in result.detections if isinstance(d, dict)]
        culprit: dict[str, Any] | None = None
        if result.outcome == "failed":
            ended = (d for d in reversed(detections) if d.get("tier") in (2, 3) and not d.get("resolved"))
            culprit = next(ended, None)
        lessons: list[Lesson] = []
        for d in detections:
            if d.get("tier") != 3 or d is culprit:
                continue
            fixed = bool(d.get("resolved"))
            cause = where(d) + (f": {d['reason']}" if d.get("reason") else "")
            if not fixed:
                fix, text = "", f"{cause}: a replan did not get past it."
            elif result.outcome == "completed":
                fix = "a tier-3 replan from the scene as it was then; the new program ran to its end"
                text = f"{cause}: a replan from the scene as it was then completed the task."
            else:
                fix = "a tier-3 replan from the scene as it was then got past it (the task failed later)"
                text = f"{cause}: a replan from the scene as it was then got past it."
            sig = signature("replan", d, str(d.get("reason") or ""), fixed)
            lessons.append(self._propose(sig, result, "replan", text, cause, fix))
        if result.outcome == "failed":
            reason = result.reason or "no reason given"
            cause = f"{where(culprit)}: {reason}" if culprit is not None else reason
            sig = signature("failure", culprit, reason, fixed=False)
            lessons.append(self._propose(sig, result, "failure", f"The task failed: {cause}.", cause, ""))
        return lessons

    def _propose(self, sig: str, result: TaskResult, kind: str, text: str, cause: str, fix: str) -> Lesson:
        now = self._clock()
        # The fleet's lessons: the same trouble on another robot of it is more evidence for the same lesson.
        rows = self._db.execute(
            "SELECT id, status FROM lessons WHERE signature = ? ORDER BY id DESC", (sig,)
        ).fetchall()
        for lesson_id, _ in rows:  # this task is already evidence of one of them (the result came twice)
            if self._has_evidence(lesson_id, result.task_id):
                return self.get(lesson_id)
        open_ = next((lesson_id for lesson_id, status in rows if status in _MERGES_INTO), None)
        if open_ is None:
            cur = self._db.execute(
                f"INSERT INTO lessons (signature, {_COLUMNS.removeprefix('id, ')}) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                (sig, result.robot, kind, text, cause, fix, "proposed", PROPOSER, now, None, None, ""),
            )
            assert cur.lastrowid is not None
            open_ = cur.lastrowid
        self._add_evidence(open_, [result.task_id], now)
        self._db.commit()
        return self.get(open_)

    # ------------------------------------------------------------------ what a person does
    def add(self, req: LessonAdd) -> Lesson:
        """A lesson a person adds: approved at once when it names an approver, else proposed."""
        if not req.text.strip() or not req.author.strip():
            raise Refused("a lesson needs its text and the name of the person who adds it")
        now = self._clock()
        approver = req.approver.strip() if req.approver and req.approver.strip() else None
        status = "approved" if approver else "proposed"
        cur = self._db.execute(
            f"INSERT INTO lessons (signature, {_COLUMNS.removeprefix('id, ')}) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
            (
                None,  # a person's lesson is never merged with a proposal
                req.robot,
                "person",
                req.text.strip(),
                req.trigger.strip(),
                req.fix.strip(),
                status,
                req.author.strip(),
                now,
                approver,
                now if approver else None,
                req.note.strip() if approver else "",
            ),
        )
        assert cur.lastrowid is not None
        self._add_evidence(cur.lastrowid, req.evidence, now)
        self._db.commit()
        return self.get(cur.lastrowid)

    def decide(self, lesson_id: int, action: LessonAction, approver: str, note: str = "") -> Lesson:
        """Approve, reject or retire a lesson, in the name of `approver`.

        Raises:
            LessonNotFound: no lesson has that id.
            TransitionRefused: the lesson's status does not allow that decision.
            Refused: no approver named, or an unknown action.
        """
        if not approver.strip():
            raise Refused("a decision on a lesson needs the name of the person who takes it")
        if action not in TRANSITIONS:
            raise Refused(f"unknown action {action!r} (actions: {', '.join(TRANSITIONS)})")
        target, sources = TRANSITIONS[action]
        lesson = self.get(lesson_id)
        if lesson.status not in sources:
            takes = f"{action} takes a lesson that is {' or '.join(sorted(sources))}"
            raise TransitionRefused(f"lesson {lesson_id} is {lesson.status}: it cannot be {target} ({takes})")
        self._db.execute(
            "UPDATE lessons SET status = ?, decided_by = ?, decided_at = ?, note = ? WHERE id = ?",
            (target, approver.strip(), self._clock(), note.strip(), lesson_id),
        )
        self._db.commit()
        return self.get(lesson_id)

    # ------------------------------------------------------------------ reading
    def get(self, lesson_id: int) -> Lesson:
        row = self._db.execute(f"SELECT {_COLUMNS} FROM lessons WHERE id = ?", (lesson_id,)).fetchone()
        if row is None:
            raise LessonNotFound(f"no lesson {lesson_id}")
        return self._lessons([row])[0]

    def find(self, status: LessonStatus | None = None, robot: str | None = None, limit: int = 200) -> list[Lesson]:
        """Lessons newest first, of one status or one robot (with those for every robot) when asked."""
        sql = f"SELECT {_COLUMNS} FROM lessons WHERE 1"
        args: list[str] = []
        if status is not None:
            sql += " AND status = ?"
            args.append(status)
        if robot is not None:
            sql += " AND (robot = ? OR robot IS NULL)"
            args.append(robot)
        rows = self._db.execute(sql + " ORDER BY id DESC LIMIT ?", (*args, limit)).fetchall()
        return self._lessons(rows)

    def approved(self, robot: str | None = None, limit: int = 5) -> list[Lesson]:
        """The approved lessons a prompt gets, the most recently approved first; each carries approver and time."""
        sql = f"SELECT {_COLUMNS} FROM lessons WHERE status = 'approved'"
        args: list[str] = []
        if robot is not None:
            sql += " AND (robot = ? OR robot IS NULL)"
            args.append(robot)
        rows = self._db.execute(sql + " ORDER BY decided_at DESC, id DESC LIMIT ?", (*args, limit)).fetchall()
        return self._lessons(rows)

    def count(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM lessons").fetchone()[0])

    def close(self) -> None:
        self._db.close()

    # ------------------------------------------------------------------ rows
    def _has_evidence(self, lesson_id: int, task_id: str) -> bool:
        sql = "SELECT 1 FROM lesson_evidence WHERE lesson_id = ? AND task_id = ?"
        return self._db.execute(sql, (lesson_id, task_id)).fetchone() is not None

    def _add_evidence(self, lesson_id: int, task_ids: Iterable[str], now: float) -> None:
        self._db.executemany(
            "INSERT OR IGNORE INTO lesson_evidence VALUES (?,?,?)", [(lesson_id, t, now) for t in task_ids]
        )

    def _lessons(self, rows: list[tuple[Any, ...]]) -> list[Lesson]:
        evidence: dict[int, list[str]] = {r[0]: [] for r in rows}
        if evidence:
            marks = ",".join("?" * len(evidence))
            for lesson_id, task_id in self._db.execute(
                f"SELECT lesson_id, task_id FROM lesson_evidence WHERE lesson_id IN ({marks}) ORDER BY rowid",
                list(evidence),
            ):
                evidence[lesson_id].append(task_id)
        return [
            Lesson(
                id=r[0],
                robot=r[1],
                kind=r[2],
                text=r[3],
                trigger=r[4],
                fix=r[5],
                status=r[6],
                proposed_by=r[7],
                created_at=r[8],
                decided_by=r[9],
                decided_at=r[10],
                note=r[11],
                evidence=evidence[r[0]],
            )
            for r in rows
        ]
