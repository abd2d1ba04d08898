"""The prompt the cortex sends: skills, scene metadata, memory, the camera image and the instruction."""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from typing import Any

from shared.latency import tokens
from shared.messages import Lesson, MemoryContext, MemoryFunction, Observation, SkillSpec, Workspace
from shared.program import predicate_signatures

SYSTEM = """You are the planning cortex of a robot arm with a parallel gripper above a table, seen by an overhead
RGB-D camera. Write, in one answer, the whole program for the instruction: the execution tree and the monitors
that guard it against the anomalies you can foresee. The program language uses Python syntax but is never
executed as Python; it is parsed, checked against the skills and the scene's object names, and run by the robot.

A program is top-level functions only:
- `def main():` (required) - skill calls with literal arguments (strings, numbers, True/False); `if`/`elif`/`else`
  over conditions; `for _ in range(N):` and `while cond:` (bounded); `break`, `continue`; `label("name")` and
  `jump("name")`; `exit()`; `escalate("reason")` (hand the problem back to you).
- Composite operations: `def pick_up(obj):` called like a skill; parameters are bound at the call.
- Monitors, checked concurrently while the tree runs, each with one `return <condition>`:
      @monitor(every=0.05)
      def red_moved():
          return not holding("red_block") and moved("red_block", 0.03)
  and a handler that preempts the running skill when its monitor fires, ending in `retry()` (re-run the
  interrupted step), a jump, exit() or escalate():
      @handler(red_moved, max_runs=3)
      def relocate_red():
          locate("red_block")
          retry()
Conditions use only these predicates, not/and/or, comparisons, + - * / and literals:
{predicates}
No imports, assignments, attributes, lambdas, comprehensions or other statements.
Use only the skills listed below and only the object names of the scene.
Answer with the program in one ```python code block; when the answer must be a JSON object, put the program
text in its "program" field."""


FLAT = """Write main() as a flat sequence of skill calls only: no if/elif/else, loops, labels, jumps, exit,
escalate, composite functions, monitors or handlers."""
STEPWISE = """Choose only the next step: answer with a main() of exactly one skill call, for the scene as it is now and
what was done so far; answer `done()` alone when the instruction is complete."""


def describe_skill(spec: SkillSpec) -> str:
    params = ", ".join(f"{p.name}: {p.type}" + ("" if p.required else f" = {p.default!r}") for p in spec.params)
    return f"- {spec.name}({params}): {spec.description}"


def lesson_block(lessons: list[Lesson]) -> list[str]:
    """The prompt's lessons: a heading, then one line each with who approved it and when (UTC date). Only
    approved lessons are shown, whatever memory sent; none: no block. memory_lines cuts it line by line."""
    approved = [lesson for lesson in lessons if lesson.status == "approved"]
    if not approved:
        return []
    lines = ["Lessons (approved by a person):"]
    for lesson in approved:
        when = time.strftime("%Y-%m-%d", time.gmtime(lesson.decided_at)) if lesson.decided_at is not None else "?"
        lines.append(f"- {lesson.text} (approved by {lesson.decided_by or '?'}, {when})")
    return lines


@dataclass(frozen=True)
class Replan:
    """What a tier-3 replan tells the VLM: the program that ran, what went wrong, what was done."""

    previous_program: str
    anomaly: str
    history: list[str]


def build_messages(
    instruction: str,
    skills: list[SkillSpec],
    observation: Observation | None,
    memory: MemoryContext | None,
    repair: tuple[str, str] | None = None,
    replan: Replan | None = None,
    workspace: Workspace | None = None,
    memory_tokens: int = 1500,
    programs: str = "tree",
    done: list[str] | None = None,
) -> list[dict[str, Any]]:
    """OpenAI chat-completions messages; the camera image goes as an image content part.

    Args:
        repair: (previous answer, parse error) when asking the VLM to fix its program.
        replan: set when the local anomaly tiers gave up and the program must be rewritten for the scene now.
        workspace: where the robot's tool may go; a target outside it is refused.
        memory_tokens: the hard cap on the memory part (estimated tokens).
        programs: tree (the whole tree with its monitors), flat (skill calls only) or stepwise (the next call).
        done: stepwise, the calls made so far (a failed one says why).
    """
    lines = ["Skills:", *(describe_skill(s) for s in skills)]
    learned = [f for f in memory.functions if f.kind == "skill"] if memory is not None else []
    lines += [
        f"- {f.name}({', '.join(f'{p}: object' for p in f.params)}): {f.description} ({_record(f)})" for f in learned
    ]
    if workspace is not None:
        lines += [
            "",
            f"Workspace (m, world frame; the robot refuses targets outside): x {list(workspace.x)}, "
            f"y {list(workspace.y)}, z {list(workspace.z)}, at most {workspace.max_radius} m from the base axis.",
        ]
    if observation is not None:
        objects = [{"name": o.name, "position_m": [round(x, 3) for x in o.position]} for o in observation.objects]
        lines += ["", "Scene metadata (from the camera):", json.dumps(objects)]
    if memory is not None:
        lines += memory_lines(memory, memory_tokens)
    if replan is not None:
        lines += [
            "",
            "Replanning: this program was running when an anomaly came up that the robot could not handle locally.",
            "```python",
            replan.previous_program.strip(),
            "```",
            f"Anomaly: {replan.anomaly}",
            "Done so far: " + ("; ".join(replan.history[-30:]) or "nothing"),
            "Write a new program that completes the instruction from the scene as it is now.",
        ]
    if programs == "flat":
        lines += ["", FLAT]
    elif programs == "stepwise":
        lines += ["", "Done so far: " + ("; ".join((done or [])[-30:]) or "nothing"), STEPWISE]
    lines += ["", f"Instruction: {instruction}"]
    content: list[dict[str, Any]] = [{"type": "text", "text": "\n".join(lines)}]
    if observation is not None and observation.image_jpeg_b64:
        content.append(
            {"type": "image_url", "image_url": {"url": f"data:image/jpeg;base64,{observation.image_jpeg_b64}"}}
        )
    system = SYSTEM.format(predicates="\n".join(f"  {line}" for line in predicate_signatures()))
    messages: list[dict[str, Any]] = [{"role": "system", "content": system}, {"role": "user", "content": content}]
    if repair is not None:
        previous, error = repair
        messages += [
            {"role": "assistant", "content": previous},
            {"role": "user", "content": f"That program was rejected: {error}\nAnswer with the corrected program."},
        ]
    return messages


_STEP = re.compile(r"^\s+([a-z_]+)\(", re.MULTILINE)  # a line that is a call: a step (conditions are not)


def _record(f: MemoryFunction) -> str:
    return f"{f.successes}/{f.uses} runs passed, lower bound {f.lower_bound:.2f}"


def memory_lines(memory: MemoryContext, cap_tokens: int) -> list[str]:
    """The memory part of the prompt, within `cap_tokens`: the approved lessons first (a person vouched for them,
    and they are few and short), then short-term memory (newest first), then similar tasks with their programs,
    most relevant first; what does not fit whole is left out."""
    out: list[str] = []
    used = 0

    def add(block: list[str]) -> bool:
        nonlocal used
        cost = tokens("\n".join(block)) + 1
        if used + cost > cap_tokens:
            return False
        out.extend(block)
        used += cost
        return True

    lessons = lesson_block(memory.lessons)
    if lessons and add(["", *lessons[:2]]):
        for line in lessons[2:]:
            if not add([line]):
                break
    if memory.recent:
        head = ["", "Recent on this robot (newest first):"]
        if add([*head, f"- {memory.recent[0]}"]):
            for line in memory.recent[1:]:
                if not add([f"- {line}"]):
                    break
    templates = [f for f in memory.functions if f.kind == "template"]  # learned skills are in the skill list
    if templates and add(["", "Functions from memory (call them like skills; their definitions are added):"]):
        for f in templates:
            steps = ", ".join(dict.fromkeys(_STEP.findall(f.definition.split("\n", 1)[-1])))
            if not add([f"- {f.name}({', '.join(f.params)}): {f.description} ({_record(f)}); steps: {steps}"]):
                break
    if memory.entries and add(["", "Memory: similar tasks done before (instruction, outcome, program):"]):
        for e in memory.entries:
            entry = [f"* {e.instruction!r} -> {e.status}" + (f" ({e.reason})" if e.reason else ""), e.program.strip()]
            if not add(entry):
                break
    if out and out[-1].startswith("Memory:"):  # a heading with nothing under it
        out = out[:-2]
    return out


def without_image(messages: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The messages as published on the bus: the image replaced by its size (the camera keys carry frames)."""
    out: list[dict[str, Any]] = []
    for m in messages:
        content = m["content"]
        if isinstance(content, list):
            content = [
                {"type": "image_url", "image_url": {"url": f"<jpeg, {len(p['image_url']['url'])} characters>"}}
                if p.get("type") == "image_url"
                else p
                for p in content
            ]
        out.append({**m, "content": content})
    return out
