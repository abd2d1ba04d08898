"""The task memory in SQLite: every finished task stored, the most relevant ones recalled for a prompt, this robot's
latest events (short-term memory), and successful programs kept as templates for reuse with no VLM call.

Candidates are found with SQLite's full-text index (FTS5) where the sqlite3 build has it, else by scanning the
latest tasks; they are ranked by relevance (content-word overlap), then success, then recency. A file database runs
in WAL mode, so readers never wait for the writer.
"""

from __future__ import annotations

import functools
import json
import re
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path

from services.memory.pool import SkillPool, composite, wilson_lower
from services.memory.sequences import Sequences
from services.memory.templates import Template, Templates, filled
from shared import intent
from shared.errors import IntentError
from shared.messages import MemoryContext, MemoryEntry, MemoryFunction, ReuseAnswer, SkillList, TaskResult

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
CREATE INDEX IF NOT EXISTS tasks_by_instruction ON tasks(instruction, finished_at);
CREATE TABLE IF NOT EXISTS instructions (
    id      INTEGER PRIMARY KEY,
    text    TEXT NOT NULL UNIQUE,
    last_at REAL NOT NULL DEFAULT 0
);
DROP TABLE IF EXISTS tasks_fts;
CREATE TABLE IF NOT EXISTS recent (
    id    INTEGER PRIMARY KEY,
    robot TEXT NOT NULL,
    at    REAL NOT NULL,
    text  TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS recent_robot ON recent(robot, id);
"""
# The full-text index is over the distinct instructions (a robot repeats its tasks: far fewer than the tasks).
_FTS = "CREATE VIRTUAL TABLE IF NOT EXISTS instructions_fts USING fts5(text)"
FTS_CANDIDATES = 200  # instructions the full-text index proposes before ranking (newest first)
MAX_PARTS = 100  # SELECTs in one compound statement (SQLite allows 500)
SHORT_TERM = 10  # entries per robot
_LEARNED_DEF = re.compile(r"^def (learned_[a-z_]+_v[0-9]+)\(", re.MULTILINE)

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


@functools.lru_cache(maxsize=4096)
def _words_of(text: str) -> frozenset[str]:
    return frozenset(words(text))


def _overlap(mine: set[str], text: str) -> float:
    """`similarity` with the instruction's words taken once and the stored ones' cached."""
    theirs = _words_of(text)
    return len(mine & theirs) / len(mine | theirs) if mine and theirs else 0.0


def similarity(a: str, b: str) -> float:
    """Jaccard overlap of the instructions' content words."""
    return _overlap(words(a), b)


class TaskMemory:
    """Finished tasks in one SQLite file (`:memory:` for tests)."""

    def __init__(
        self,
        path: Path | str,
        clock: Callable[[], float] = time.time,
        fts: bool | None = None,
        short_term_size: int = SHORT_TERM,
        skill_pool: bool = True,
        promote_uses: int = 6,
        promote_rate: float = 0.9,
    ) -> None:
        """Args:
        clock: the time memory writes (tests pass their own).
        fts: use the full-text index (None: where the sqlite3 build has FTS5).
        skill_pool: offer kept templates and learned skills to the cortex (off: the ablation).
        promote_uses, promote_rate: a template is promoted to a skill after this many runs passing this share.
        """
        if str(path) != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(str(path))
        if str(path) != ":memory:":
            self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA)
        self.fts = has_fts5() if fts is None else fts
        if "last_at" not in {r[1] for r in self._db.execute("PRAGMA table_info(instructions)")}:
            self._db.execute("ALTER TABLE instructions ADD COLUMN last_at REAL NOT NULL DEFAULT 0")
        self._db.execute(
            "INSERT OR IGNORE INTO instructions (text, last_at) SELECT instruction, MAX(finished_at) FROM tasks "
            "GROUP BY instruction"
        )
        if self.fts:
            self._db.execute(_FTS)
            indexed = self._db.execute("SELECT COUNT(*) FROM instructions_fts").fetchone()[0]
            if indexed != self._db.execute("SELECT COUNT(*) FROM instructions").fetchone()[0]:
                self._db.execute("DELETE FROM instructions_fts")
                self._db.execute("INSERT INTO instructions_fts (rowid, text) SELECT id, text FROM instructions")
        self._db.commit()
        self.clock = clock
        self.short_term_size = short_term_size
        self.templates = Templates(self._db)
        self.pool = SkillPool(self._db, promote_uses, promote_rate)
        self.sequences = Sequences(self._db)
        self.skill_pool = skill_pool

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
        cur = self._db.execute(
            "INSERT OR IGNORE INTO instructions (text, last_at) VALUES (?, ?)", (result.instruction, result.finished_at)
        )
        if self.fts and cur.rowcount == 1:
            self._db.execute(
                "INSERT INTO instructions_fts (rowid, text) VALUES (?, ?)", (cur.lastrowid, result.instruction)
            )
        self._db.execute(
            "UPDATE instructions SET last_at = MAX(last_at, ?) WHERE text = ?", (result.finished_at, result.instruction)
        )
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
        """A reused program's use counts for its template; a first program that completed becomes one; a learned
        skill a program called counts the run for the skill (and the program is no new template: it is the skill's
        use); a template that meets the rule is promoted."""
        ok = result.outcome == "completed"
        called = sorted(set(_LEARNED_DEF.findall(result.first_program)))
        for name in called:
            self.pool.used(name, ok)
        source = result.plan_source
        sig = intent.signature(result.instruction, result.objects) if ok and result.first_program else None
        template: Template | None = None
        if source.get("kind") == "memory" and isinstance(source.get("template"), int):
            template = self.templates.used(source["template"], ok, now, result.task_id)
            if template is not None:
                self.pool.template_used(template.id, ok)
        elif sig is not None and result.attempts == 1 and not called:  # a skill's call is the skill's use
            template = self.templates.learn(sig, result.first_program, result.task_id, now, result.objects)
        if ok and result.first_program and not called:
            self.sequences.learn(result.first_program, result.objects, sig.intent if sig else result.instruction, now)
        if template is not None:
            self.pool.consider(template, template.params, self.templates.tasks(template.id), now)

    def summarize(self) -> list[tuple[int, int]]:
        """The periodic upkeep: near-identical templates merged (no VLM call)."""
        return self.templates.summarize()

    def functions(self) -> list[MemoryFunction]:
        """What the cortex may call: learned skills, then kept templates no skill was promoted from."""
        if not self.skill_pool:
            return []
        every = self.pool.all()
        promoted = {s.template_id for s in every}
        out = [s.function() for s in every if s.status == "active"]
        for t in self.templates.kept():
            if t.id in promoted:
                continue
            name = f"memo_{t.shape.split('(')[0]}_t{t.id}"
            out.append(
                MemoryFunction(
                    name=name,
                    kind="template",
                    params=t.params,
                    definition=composite(name, t.params, t.text),
                    description=f"the program kept for {t.shape}",
                    uses=t.uses,
                    successes=t.successes,
                    lower_bound=round(wilson_lower(t.successes, t.uses), 3),
                    source_tasks=self.templates.tasks(t.id),
                )
            )
        for seq in self.sequences.kept():
            out.append(
                MemoryFunction(
                    name=seq.name,
                    kind="template",
                    params=seq.params,
                    definition=seq.definition(),
                    description=f"{seq.steps} steps that recur in {', '.join(seq.intents)} programs",
                    uses=seq.uses,
                    successes=seq.uses,
                )
            )
        return out

    def skills(self, include_templates: bool = True) -> SkillList:
        """Every skill version with its statistics, and the templates with theirs."""
        templates = []
        if include_templates:
            for t in self.templates.all():
                templates.append(
                    {
                        **t.summary(),
                        "shape": t.shape,
                        "lower_bound": round(wilson_lower(t.successes, t.uses), 3),
                        "recent": t.recent,
                        "tasks": self.templates.tasks(t.id),
                    }
                )
        return SkillList(skills=[s.function() for s in self.pool.all()], templates=templates)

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
        """The `limit` past tasks most similar to `instruction`: the most similar instructions first (of equal
        similarity, the most recently run), and of each instruction's tasks completed runs before failed ones,
        newest first."""
        mine = words(instruction)
        ranked = sorted(
            ((s, at, text) for text, at in self._similar_instructions(instruction) if (s := _overlap(mine, text)) > 0),
            reverse=True,
        )
        scored: list[tuple[float, float, tuple]] = []  # type: ignore[type-arg]
        i = 0
        while i < len(ranked) and len(scored) < limit:  # an instruction may have no task of this robot's
            batch = ranked[i : i + limit]
            rows = self._latest([text for _, _, text in batch], robot, limit)
            at = {text: (s, last) for s, last, text in batch}
            scored += [(*at[r[1]], r) for r in rows]
            i += limit
        scored.sort(key=lambda x: (x[0], x[1], x[2][3] == "completed", x[2][6]), reverse=True)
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
            for _, _, r in scored[:limit]
        ]
        return MemoryContext(
            entries=entries, total_tasks=self.count(), recent=self.recent(robot), functions=self.functions()
        )

    def _latest(self, instructions: list[str], robot: str | None, per: int) -> list[tuple]:  # type: ignore[type-arg]
        """Of each instruction's tasks (this robot's), the `per` first: completed before failed, newest first. One
        statement, each part on the (instruction, finished_at) index."""
        robot_sql, robot_args = (" AND robot = ?", [robot]) if robot else ("", [])
        part = (
            "SELECT * FROM (SELECT task_id, instruction, program, status, reason, anomalies, finished_at FROM tasks "
            f"WHERE instruction = ?{robot_sql} ORDER BY status = 'completed' DESC, finished_at DESC LIMIT ?)"
        )
        rows: list[tuple] = []  # type: ignore[type-arg]
        for k in range(0, len(instructions), MAX_PARTS):
            chunk = instructions[k : k + MAX_PARTS]
            args = [a for text in chunk for a in (text, *robot_args, per)]
            rows += self._db.execute(" UNION ALL ".join([part] * len(chunk)), args).fetchall()
        return rows

    def _similar_instructions(self, instruction: str) -> list[tuple[str, float]]:
        """Distinct instructions (with the time they last ran) having every content word of `instruction`, then
        any, newest first (all of them without FTS5). Newest first lets the index stop early, where ranking every
        match would not."""
        if not self.fts:
            return [(r[0], r[1]) for r in self._db.execute("SELECT text, last_at FROM instructions")]
        terms = [f'"{w}"' for w in sorted(words(instruction))]
        if not terms:
            return []
        sql = (
            "SELECT i.text, i.last_at FROM instructions_fts f JOIN instructions i ON i.id = f.rowid "
            "WHERE instructions_fts MATCH ? ORDER BY f.rowid DESC LIMIT ?"
        )
        found = [(r[0], r[1]) for r in self._db.execute(sql, [" AND ".join(terms), FTS_CANDIDATES])]
        if len(found) < FTS_CANDIDATES and len(terms) > 1:
            have = {t for t, _ in found}
            more = self._db.execute(sql, [" OR ".join(terms), FTS_CANDIDATES + len(found)])
            found += [(r[0], r[1]) for r in more if r[0] not in have][: FTS_CANDIDATES - len(found)]
        return found

    def close(self) -> None:
        self._db.close()
