"""The incremental skill pool: templates that proved themselves, promoted to named, versioned skills.

A template used in more than 5 runs that passed at least 90 % of them (the paper's rule; both in settings, and the
Wilson lower bound reported beside the rate) becomes a skill `learned_<intent>_v<N>`: a composite function over the
template's main body, its object slots as parameters. A version never changes; a newer template of the same shape
is promoted as the next version and supersedes the one before. Two failures in a row, or under 70 % over its last
10 uses, demote a version and bring the previous one back; a failure also puts every other skill that shares steps
with it under revalidation (not offered until its template passes again).

Templates and skills reach the prompt as composite functions the VLM may call; the planner appends the definitions
of those a program calls before the parser reads it (services.planner.core), so a call is checked like any other.
"""

from __future__ import annotations

import json
import math
import re
import sqlite3
from dataclasses import dataclass

from services.memory.templates import Template, demoted
from shared.messages import MemoryFunction

PROMOTE_MIN_USES = 6  # "more than 5 runs"
PROMOTE_MIN_RATE = 0.9
SHARED_STEPS = 3  # skills sharing this many consecutive steps are revalidated together

SCHEMA = """
CREATE TABLE IF NOT EXISTS skills (
    id           INTEGER PRIMARY KEY,
    name         TEXT NOT NULL UNIQUE,
    intent       TEXT NOT NULL,
    version      INTEGER NOT NULL,
    shape        TEXT NOT NULL,
    template_id  INTEGER NOT NULL,
    params       TEXT NOT NULL,
    definition   TEXT NOT NULL,
    source_tasks TEXT NOT NULL,
    status       TEXT NOT NULL DEFAULT 'active',
    uses         INTEGER NOT NULL DEFAULT 0,
    successes    INTEGER NOT NULL DEFAULT 0,
    recent       TEXT NOT NULL DEFAULT '',
    created_at   REAL NOT NULL,
    UNIQUE (intent, version)
);
"""

_PARAM_SLOT = re.compile(r"""(["'])<([a-z][a-z0-9_]*)>\1""")
_INNER_SLOT = re.compile(r"<([a-z][a-z0-9_]*)>")
_STEP = re.compile(r"^\s*([a-z_]+)\(", re.MULTILINE)


def wilson_lower(k: int, n: int, z: float = 1.96) -> float:
    """The lower end of the 95 % Wilson score interval of k passes in n runs."""
    if n == 0:
        return 0.0
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, (centre - half) / (1 + z * z / n))


def main_body(template: str) -> list[str]:
    """The lines of the template's `def main():` body (monitors and handlers left out: they are the program's)."""
    lines = template.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.startswith("def main("))
    except StopIteration:
        return []
    body = []
    for line in lines[start + 1 :]:
        if line and not line.startswith((" ", "\t")):
            break
        body.append(line)
    while body and not body[-1].strip():
        body.pop()
    return body


def composite(name: str, params: list[str], template: str) -> str:
    """The template's main body as a composite function: each quoted slot becomes its parameter, a slot inside a
    longer text its role's name."""
    body = main_body(template)
    text = "\n".join(body)
    text = _PARAM_SLOT.sub(lambda m: m.group(2), text)
    text = _INNER_SLOT.sub(lambda m: m.group(1), text)
    return f"def {name}({', '.join(params)}):\n{text}\n"


def steps(definition: str) -> list[str]:
    """The skill calls of a definition, in order (for which skills share steps)."""
    return [m.group(1) for m in _STEP.finditer(definition) if m.group(1) != "def"]


def share_steps(a: list[str], b: list[str], n: int = SHARED_STEPS) -> bool:
    grams = {tuple(a[i : i + n]) for i in range(len(a) - n + 1)}
    return any(tuple(b[i : i + n]) in grams for i in range(len(b) - n + 1))


@dataclass(frozen=True)
class Skill:
    id: int
    name: str
    intent: str
    version: int
    shape: str
    template_id: int
    params: list[str]
    definition: str
    source_tasks: list[str]
    status: str
    uses: int
    successes: int
    recent: str

    def function(self) -> MemoryFunction:
        return MemoryFunction(
            name=self.name,
            kind="skill",
            params=self.params,
            definition=self.definition,
            description=f"learned {self.shape}, version {self.version}",
            uses=self.uses,
            successes=self.successes,
            lower_bound=round(wilson_lower(self.successes, self.uses), 3),
            status=self.status,
            version=self.version,
            source_tasks=self.source_tasks,
        )


_COLS = (
    "id, name, intent, version, shape, template_id, params, definition, source_tasks, status, uses, successes, recent"
)


def _skill(row: tuple) -> Skill:  # type: ignore[type-arg]
    r = list(row)
    r[6], r[8] = json.loads(r[6]), json.loads(r[8])
    return Skill(*r)


class SkillPool:
    """The skills table on the memory's SQLite connection."""

    def __init__(self, db: sqlite3.Connection, min_uses: int = PROMOTE_MIN_USES, min_rate: float = PROMOTE_MIN_RATE):
        self._db = db
        self.min_uses, self.min_rate = min_uses, min_rate
        self._db.executescript(SCHEMA)
        self._db.commit()

    def consider(self, t: Template, params: list[str], source_tasks: list[str], now: float) -> Skill | None:
        """Promote the template when it meets the rule and no version comes from it yet; the new version
        supersedes the intent's active one. Returns the new skill, if any."""
        if t.status != "active" or t.uses < self.min_uses or t.successes / t.uses < self.min_rate:
            return None
        if self._db.execute("SELECT 1 FROM skills WHERE template_id = ?", (t.id,)).fetchone():
            return None
        intent = t.shape.split("(")[0]
        version = 1 + int(
            self._db.execute("SELECT COALESCE(MAX(version), 0) FROM skills WHERE intent = ?", (intent,)).fetchone()[0]
        )
        name = f"learned_{intent}_v{version}"
        definition = composite(name, params, t.text)
        self._db.execute("UPDATE skills SET status = 'superseded' WHERE intent = ? AND status = 'active'", (intent,))
        self._db.execute(
            "INSERT INTO skills (name, intent, version, shape, template_id, params, definition, source_tasks, "
            "created_at) VALUES (?,?,?,?,?,?,?,?,?)",
            (name, intent, version, t.shape, t.id, json.dumps(params), definition, json.dumps(source_tasks), now),
        )
        self._db.commit()
        return self.get(name)

    def used(self, name: str, ok: bool) -> list[str]:
        """A run that called the skill ended. Returns what changed (demotions, restorations, revalidations)."""
        s = self.get(name)
        if s is None:
            return []
        changes: list[str] = []
        recent = (s.recent + ("1" if ok else "0"))[-10:]
        status = s.status
        if status in ("active", "revalidating") and demoted(recent):
            status = "demoted"
            changes.append(f"{name} demoted")
            prev = self._db.execute(
                "SELECT name FROM skills WHERE intent = ? AND version < ? AND status = 'superseded' "
                "ORDER BY version DESC LIMIT 1",
                (s.intent, s.version),
            ).fetchone()
            if prev:
                self._db.execute("UPDATE skills SET status = 'active' WHERE name = ?", (prev[0],))
                changes.append(f"{prev[0]} back")
        elif status == "revalidating" and ok:
            status = "active"
            changes.append(f"{name} revalidated")
        self._db.execute(
            "UPDATE skills SET uses = uses + 1, successes = successes + ?, recent = ?, status = ? WHERE name = ?",
            (int(ok), recent, status, name),
        )
        if not ok:
            mine = steps(s.definition)
            for other in self.all():
                if other.name != name and other.status == "active" and share_steps(mine, steps(other.definition)):
                    self._db.execute("UPDATE skills SET status = 'revalidating' WHERE name = ?", (other.name,))
                    changes.append(f"{other.name} revalidating")
        self._db.commit()
        return changes

    def template_used(self, template_id: int, ok: bool) -> None:
        """A use of a skill's template counts for the skill's revalidation."""
        for s in self.all():
            if s.template_id == template_id and s.status == "revalidating":
                self._db.execute("UPDATE skills SET status = ? WHERE name = ?", ("active" if ok else "demoted", s.name))
        self._db.commit()

    def get(self, name: str) -> Skill | None:
        row = self._db.execute(f"SELECT {_COLS} FROM skills WHERE name = ?", (name,)).fetchone()
        return _skill(row) if row else None

    def all(self) -> list[Skill]:
        return [_skill(r) for r in self._db.execute(f"SELECT {_COLS} FROM skills ORDER BY intent, version")]

    def active(self) -> list[Skill]:
        return [s for s in self.all() if s.status == "active"]
