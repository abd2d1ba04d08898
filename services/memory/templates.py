"""Programs kept for reuse: a task's successful first program with its objects turned into slots, and its record.

A program is stored as a template: its canonical text (printed from the parsed tree, so formatting and argument
order are gone) with each object of the instruction's signature replaced by its role's slot (`<top>`, `<base>`).
A later instruction with the same signature shape (`stack(top, base)`) gets the template back with its own objects
in the slots, to run with no VLM call; the planner still parses and checks it against the scene.

Conservative on purpose: a program that names a fixed position (`move_to`, `point`) was written for one scene and is
not kept; a template that fails twice in a row, or passes under 70 % of its last 10 uses, is demoted and no longer
served (a wrong reuse costs more than a VLM call).
"""

from __future__ import annotations

import json
import re
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass

from shared.intent import Signature

_SLOT = re.compile(r"<([a-z][a-z0-9_]*)>")
_SCENE_BOUND = re.compile(r"\b(?:move_to|place_at|point)\s*\(")

SOURCE_TASKS = 20  # task ids kept per template
KEEP_USES = 3  # a template used this many times ...
KEEP_WITHIN_S = 3600.0  # ... within this long is kept: offered to the cortex as a composite function
DEMOTE_STREAK = 2  # failures in a row
DEMOTE_WINDOW = 10  # last uses considered
DEMOTE_BELOW = 0.7  # pass rate over that window

SCHEMA = """
CREATE TABLE IF NOT EXISTS templates (
    id          INTEGER PRIMARY KEY,
    intent      TEXT NOT NULL,
    shape       TEXT NOT NULL,
    text        TEXT NOT NULL,
    source_task TEXT NOT NULL,
    uses        INTEGER NOT NULL DEFAULT 0,
    successes   INTEGER NOT NULL DEFAULT 0,
    recent      TEXT NOT NULL DEFAULT '',
    status      TEXT NOT NULL DEFAULT 'active',
    created_at  REAL NOT NULL,
    last_used   REAL NOT NULL,
    use_times   TEXT NOT NULL DEFAULT '[]',
    kept_at     REAL,
    tasks       TEXT NOT NULL DEFAULT '[]',
    UNIQUE (shape, text)
);
CREATE INDEX IF NOT EXISTS templates_shape ON templates(shape, status);
"""


def slotted(program: str, sig: Signature, scene: Sequence[str] = ()) -> str | None:
    """The program with each of the signature's objects replaced by its role's slot: in string literals, and in
    the names of its monitors and handlers (`red_block_moved` becomes `<top>_moved`); None when it cannot be a
    template: it names a fixed position, another object of the `scene` than its roles' (a template with the
    green block fixed in it would misread a later task about the green block), or holds slot-like text."""
    if _SCENE_BOUND.search(program) or _SLOT.search(program):
        return None
    others = [n for n in scene if n not in dict((name, r) for r, name in sig.roles)]
    if others and re.search(rf"(?<![A-Za-z0-9])({'|'.join(map(re.escape, others))})(?![A-Za-z0-9])", program):
        return None
    names = {name: role for role, name in sig.roles}
    if not names:
        return program
    # A name, also as a part of an identifier between underscores, never inside a longer name (can_1 in can_10).
    alternatives = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
    word = re.compile(rf"(?<![A-Za-z0-9])({alternatives})(?![A-Za-z0-9])")
    return word.sub(lambda w: f"<{names[w.group(1)]}>", program)


def filled(template: str, sig: Signature) -> str:
    """The template with the signature's objects in its slots (a slot the signature lacks raises KeyError)."""
    names = dict(sig.roles)
    return _SLOT.sub(lambda m: names[m.group(1)], template)


@dataclass(frozen=True)
class Template:
    id: int
    shape: str
    text: str
    source_task: str
    uses: int
    successes: int
    recent: str  # the last uses, oldest first: 1 passed, 0 failed
    status: str
    kept_at: float | None = None

    @property
    def params(self) -> list[str]:
        """Its slots, in the order of the signature shape (`stack(top, base)`)."""
        inner = self.shape[self.shape.index("(") + 1 : -1]
        return [p.strip() for p in inner.split(",") if p.strip()]

    def summary(self) -> dict[str, object]:
        return {
            "template": self.id,
            "source_task": self.source_task,
            "uses": self.uses,
            "successes": self.successes,
            "status": self.status,
            "kept": self.kept_at is not None,
        }


def demoted(recent: str) -> bool:
    """The demotion rule: two failures in a row, or under 70 % over the last 10 uses (with 10 of them)."""
    if recent.endswith("0" * DEMOTE_STREAK):
        return True
    window = recent[-DEMOTE_WINDOW:]
    return len(window) == DEMOTE_WINDOW and window.count("1") / DEMOTE_WINDOW < DEMOTE_BELOW


_COLS = "id, shape, text, source_task, uses, successes, recent, status, kept_at"


def near_identical(text: str) -> str:
    """What two templates that differ only superficially share: numbers to 2 decimals, runs of blanks as one."""
    text = re.sub(r"\d+\.\d+", lambda m: f"{float(m.group(0)):.2f}", text)
    return re.sub(r"[ \t]+", " ", text).strip()


class Templates:
    """The templates table on the memory's SQLite connection."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db
        self._db.executescript(SCHEMA)
        have = {r[1] for r in self._db.execute("PRAGMA table_info(templates)")}
        for column, decl in (
            ("use_times", "TEXT NOT NULL DEFAULT '[]'"),
            ("kept_at", "REAL"),
            ("tasks", "TEXT NOT NULL DEFAULT '[]'"),
        ):
            if column not in have:  # a file from before these columns
                self._db.execute(f"ALTER TABLE templates ADD COLUMN {column} {decl}")
        self._db.commit()

    def learn(
        self, sig: Signature, program: str, task_id: str, now: float, scene: Sequence[str] = ()
    ) -> Template | None:
        """A task with this signature completed with `program` as its first program: store it as a template, or
        count one more success for the one it matches. None when the program cannot be a template."""
        text = slotted(program, sig, scene)
        if text is None:
            return None
        self._db.execute(
            "INSERT INTO templates (intent, shape, text, source_task, created_at, last_used) VALUES (?,?,?,?,?,?) "
            "ON CONFLICT (shape, text) DO NOTHING",
            (sig.intent, sig.shape, text, task_id, now, now),
        )
        row = self._db.execute("SELECT id FROM templates WHERE shape = ? AND text = ?", (sig.shape, text)).fetchone()
        self._db.commit()
        return self.used(int(row[0]), True, now, task_id)

    def used(self, template_id: int, ok: bool, now: float, task_id: str = "") -> Template | None:
        """A use of the template ended: passed (its run completed) or not; demote it by the rule."""
        t = self.get(template_id)
        if t is None:
            return None
        if task_id:
            tasks = [*self.tasks(template_id), task_id][-SOURCE_TASKS:]
            self._db.execute("UPDATE templates SET tasks = ? WHERE id = ?", (json.dumps(tasks), template_id))
        recent = (t.recent + ("1" if ok else "0"))[-DEMOTE_WINDOW:]
        status = "demoted" if t.status == "demoted" or demoted(recent) else "active"
        times = [*self._use_times(template_id)[-(KEEP_USES - 1) :], now]
        kept = t.kept_at
        if kept is None and len(times) >= KEEP_USES and times[-1] - times[0] <= KEEP_WITHIN_S:
            kept = now
        self._db.execute(
            "UPDATE templates SET uses = uses + 1, successes = successes + ?, recent = ?, status = ?, last_used = ?, "
            "use_times = ?, kept_at = ? WHERE id = ?",
            (int(ok), recent, status, now, json.dumps(times), kept, template_id),
        )
        self._db.commit()
        return self.get(template_id)

    def tasks(self, template_id: int) -> list[str]:
        """The latest tasks that ran it (its evidence), oldest first."""
        row = self._db.execute("SELECT tasks FROM templates WHERE id = ?", (template_id,)).fetchone()
        return [str(x) for x in json.loads(row[0])] if row else []

    def _use_times(self, template_id: int) -> list[float]:
        row = self._db.execute("SELECT use_times FROM templates WHERE id = ?", (template_id,)).fetchone()
        return [float(x) for x in json.loads(row[0])] if row else []

    def kept(self) -> list[Template]:
        """The active templates kept for the prompt (used 3 times within an hour), most used first."""
        rows = self._db.execute(
            f"SELECT {_COLS} FROM templates WHERE kept_at IS NOT NULL AND status = 'active' ORDER BY successes DESC"
        ).fetchall()
        return [Template(*r) for r in rows]

    def summarize(self) -> list[tuple[int, int]]:
        """Merge near-identical templates of a shape into the oldest (their statistics added up); the merged ones
        are gone. Local and deterministic: no VLM call. Returns (kept id, merged id) pairs."""
        merged: list[tuple[int, int]] = []
        groups: dict[tuple[str, str], Template] = {}
        for t in self.all():
            key = (t.shape, near_identical(t.text))
            first = groups.setdefault(key, t)
            if first.id == t.id:
                continue
            recent = (first.recent + t.recent)[-DEMOTE_WINDOW:]
            times = sorted(self._use_times(first.id) + self._use_times(t.id))[-KEEP_USES:]
            self._db.execute(
                "UPDATE templates SET uses = uses + ?, successes = successes + ?, recent = ?, use_times = ?, "
                "kept_at = COALESCE(kept_at, ?), last_used = MAX(last_used, (SELECT last_used FROM templates "
                "WHERE id = ?)) WHERE id = ?",
                (t.uses, t.successes, recent, json.dumps(times), t.kept_at, t.id, first.id),
            )
            self._db.execute("DELETE FROM templates WHERE id = ?", (t.id,))
            merged.append((first.id, t.id))
            refreshed = self.get(first.id)
            if refreshed is not None:
                groups[key] = refreshed
        self._db.commit()
        return merged

    def get(self, template_id: int) -> Template | None:
        row = self._db.execute(
            f"SELECT {_COLS} FROM templates WHERE id = ?",
            (template_id,),
        ).fetchone()
        return Template(*row) if row else None

    def best(self, sig: Signature) -> Template | None:
        """The active template for the signature's shape with the best record (then the most recently used)."""
        row = self._db.execute(
            f"SELECT {_COLS} FROM templates "
            "WHERE shape = ? AND status = 'active' ORDER BY successes * 1.0 / MAX(uses, 1) DESC, successes DESC, "
            "last_used DESC LIMIT 1",
            (sig.shape,),
        ).fetchone()
        return Template(*row) if row else None

    def all(self) -> list[Template]:
        rows = self._db.execute(f"SELECT {_COLS} FROM templates ORDER BY id").fetchall()
        return [Template(*r) for r in rows]
