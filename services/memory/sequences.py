"""Recurring sub-sequences of skill calls: steps that recur across different tasks' programs, kept as functions.

From each completed first program, the calls at the top level of `main` (a condition or a loop breaks a run) are
taken with their object arguments turned into parameters in order of first appearance: `locate(object=a)`,
`grasp(object=a)`, `lift()`, `place_on(object=a, target=b)`; other arguments stay literal. Every run of 3 to 6
consecutive calls is a candidate. One seen in runs at least 3 times within an hour, in programs of at least 2
different tasks (within one task it is that task's whole-program template), is kept and offered to the cortex as
a composite function; of kept sequences, only those no longer kept sequence contains are offered.
"""

from __future__ import annotations

import ast
import json
import re
import sqlite3
from collections.abc import Sequence
from dataclasses import dataclass

from services.memory.templates import KEEP_USES, KEEP_WITHIN_S

MIN_STEPS, MAX_STEPS = 3, 6
OFFERED = 5  # kept sequences offered at most
PARAMS = "abcdefgh"
SCENE_BOUND = frozenset({"move_to", "place_at"})

SCHEMA = """
CREATE TABLE IF NOT EXISTS sequences (
    id         INTEGER PRIMARY KEY,
    body       TEXT NOT NULL UNIQUE,
    params     TEXT NOT NULL,
    steps      INTEGER NOT NULL,
    uses       INTEGER NOT NULL DEFAULT 0,
    use_times  TEXT NOT NULL DEFAULT '[]',
    intents    TEXT NOT NULL DEFAULT '[]',
    kept_at    REAL,
    created_at REAL NOT NULL
);
"""

_MAIN = re.compile(r"^def main\(\):\n((?:(?:    .*)?\n)*)", re.MULTILINE)


def top_level_calls(program: str) -> list[list[str]]:
    """The runs of consecutive calls at the top level of main, each call's source text (canonical form)."""
    m = _MAIN.search(program if program.endswith("\n") else program + "\n")
    if m is None:
        return []
    runs: list[list[str]] = [[]]
    for line in m.group(1).splitlines():
        if not line.strip():
            continue
        if line.startswith("     ") or not _is_call(line.strip()):  # nested, or a statement that is not a call
            if runs[-1]:
                runs.append([])
            continue
        runs[-1].append(line.strip())
    return [r for r in runs if r]


def _is_call(text: str) -> bool:
    try:
        node = ast.parse(text, mode="eval").body
    except SyntaxError:
        return False
    return isinstance(node, ast.Call) and isinstance(node.func, ast.Name)


def abstract(calls: Sequence[str], objects: Sequence[str]) -> tuple[str, list[str]] | None:
    """The calls with each object argument (a name in `objects`) a parameter, named in order of first appearance;
    None when an argument is not a literal, or a call goes to a fixed position."""
    names: dict[str, str] = {}
    out = []
    for text in calls:
        node = ast.parse(text, mode="eval").body
        assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        if node.args or node.func.id in SCENE_BOUND:
            return None  # the canonical form is keywords only; a fixed position belongs to one scene
        parts = []
        for kw in node.keywords:
            if not isinstance(kw.value, ast.Constant) or kw.arg is None:
                return None
            v = kw.value.value
            if isinstance(v, str) and v in objects:
                if v not in names:
                    if len(names) == len(PARAMS):
                        return None
                    names[v] = PARAMS[len(names)]
                parts.append(f"{kw.arg}={names[v]}")
            else:
                parts.append(f"{kw.arg}={v!r}")
        out.append(f"{node.func.id}({', '.join(parts)})")
    return "\n".join(out), list(names.values())


def candidates(program: str, objects: Sequence[str]) -> dict[str, list[str]]:
    """Every run of 3 to 6 consecutive top-level calls, abstracted: body -> its parameters."""
    found: dict[str, list[str]] = {}
    for run in top_level_calls(program):
        for n in range(MIN_STEPS, MAX_STEPS + 1):
            for i in range(len(run) - n + 1):
                a = abstract(run[i : i + n], objects)
                if a is not None:
                    found.setdefault(a[0], a[1])
    return found


@dataclass(frozen=True)
class KeptSequence:
    id: int
    body: str
    params: list[str]
    steps: int
    uses: int
    intents: list[str]

    @property
    def name(self) -> str:
        return f"memo_steps_{self.id}"

    def definition(self) -> str:
        lines = "\n".join(f"    {line}" for line in self.body.splitlines())
        return f"def {self.name}({', '.join(self.params)}):\n{lines}\n"


class Sequences:
    """The sequences table on the memory's SQLite connection."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db
        self._db.executescript(SCHEMA)
        self._db.commit()

    def learn(self, program: str, objects: Sequence[str], intent: str, now: float) -> list[int]:
        """Count a completed run's sub-sequences; returns the ids kept by this run."""
        kept: list[int] = []
        for body, params in candidates(program, objects).items():
            self._db.execute(
                "INSERT INTO sequences (body, params, steps, created_at) VALUES (?,?,?,?) "
                "ON CONFLICT (body) DO NOTHING",
                (body, json.dumps(params), body.count("\n") + 1, now),
            )
            sid, times_s, intents_s, kept_at = self._db.execute(
                "SELECT id, use_times, intents, kept_at FROM sequences WHERE body = ?", (body,)
            ).fetchone()
            times = [*json.loads(times_s)[-(KEEP_USES - 1) :], now]
            intents = sorted(set(json.loads(intents_s)) | {intent})
            if (
                kept_at is None
                and len(times) >= KEEP_USES
                and times[-1] - times[0] <= KEEP_WITHIN_S
                and len(intents) > 1
            ):
                kept_at = now
                kept.append(int(sid))
            self._db.execute(
                "UPDATE sequences SET uses = uses + 1, use_times = ?, intents = ?, kept_at = ? WHERE id = ?",
                (json.dumps(times), json.dumps(intents), kept_at, sid),
            )
        self._db.commit()
        return kept

    def kept(self) -> list[KeptSequence]:
        """The kept sequences that no longer kept one contains, most used (then longest) first."""
        rows = self._db.execute(
            "SELECT id, body, params, steps, uses, intents FROM sequences WHERE kept_at IS NOT NULL "
            "ORDER BY uses DESC, steps DESC, id"
        ).fetchall()
        seqs = [KeptSequence(r[0], r[1], json.loads(r[2]), r[3], r[4], json.loads(r[5])) for r in rows]
        maximal = [s for s in seqs if not any(o.steps > s.steps and _contains(o, s) for o in seqs)]
        return maximal[:OFFERED]


def _contains(longer: KeptSequence, shorter: KeptSequence) -> bool:
    """The shorter's steps appear in the longer's, by skill (parameter names aside)."""
    skills = lambda s: [line.split("(")[0] for line in s.body.splitlines()]  # noqa: E731
    a, b = skills(longer), skills(shorter)
    return any(a[i : i + len(b)] == b for i in range(len(a) - len(b) + 1))
