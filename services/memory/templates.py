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

import re
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass

from shared.intent import Signature

_SLOT = re.compile(r"<([a-z][a-z0-9_]*)>")
_SCENE_BOUND = re.compile(r"\b(?:move_to|point)\s*\(")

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

    def summary(self) -> dict[str, object]:
        return {
            "template": self.id,
            "source_task": self.source_task,
            "uses": self.uses,
            "successes": self.successes,
            "status": self.status,
        }


def demoted(recent: str) -> bool:
    """The demotion rule: two failures in a row, or under 70 % over the last 10 uses (with 10 of them)."""
    if recent.endswith("0" * DEMOTE_STREAK):
        return True
    window = recent[-DEMOTE_WINDOW:]
    return len(window) == DEMOTE_WINDOW and window.count("1") / DEMOTE_WINDOW < DEMOTE_BELOW


class Templates:
    """The templates table on the memory's SQLite connection."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db
        self._db.executescript(SCHEMA)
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
        return self.used(int(row[0]), True, now)

    def used(self, template_id: int, ok: bool, now: float) -> Template | None:
        """A use of the template ended: passed (its run completed) or not; demote it by the rule."""
        t = self.get(template_id)
        if t is None:
            return None
        recent = (t.recent + ("1" if ok else "0"))[-DEMOTE_WINDOW:]
        status = "demoted" if t.status == "demoted" or demoted(recent) else "active"
        self._db.execute(
            "UPDATE templates SET uses = uses + 1, successes = successes + ?, recent = ?, status = ?, last_used = ? "
            "WHERE id = ?",
            (int(ok), recent, status, now, template_id),
        )
        self._db.commit()
        return self.get(template_id)

    def get(self, template_id: int) -> Template | None:
        row = self._db.execute(
            "SELECT id, shape, text, source_task, uses, successes, recent, status FROM templates WHERE id = ?",
            (template_id,),
        ).fetchone()
        return Template(*row) if row else None

    def best(self, sig: Signature) -> Template | None:
        """The active template for the signature's shape with the best record (then the most recently used)."""
        row = self._db.execute(
            "SELECT id, shape, text, source_task, uses, successes, recent, status FROM templates "
            "WHERE shape = ? AND status = 'active' ORDER BY successes * 1.0 / MAX(uses, 1) DESC, successes DESC, "
            "last_used DESC LIMIT 1",
            (sig.shape,),
        ).fetchone()
        return Template(*row) if row else None

    def all(self) -> list[Template]:
        rows = self._db.execute(
            "SELECT id, shape, text, source_task, uses, successes, recent, status FROM templates ORDER BY id"
        ).fetchall()
        return [Template(*r) for r in rows]
