"""The baselines' programs from the offline planner's: a flat sequence of skill calls (the w/o-tree ablation), and
one call at a time (step-wise, as ReAct-style controllers ask a model for the next step).

Both are read from the program the rules write for the scene as it is, in their own layout (services.planner.offline).
"""

from __future__ import annotations

import ast
from collections.abc import Sequence
from typing import Any

from services.planner.offline import Vec3, program_for, program_text
from shared.messages import Workspace


def flat_program(text: str) -> str:
    """The program as a flat sequence of skill calls (what the ablation without the tree runs): its monitors and
    handlers gone, its checks (`if ...:` and their bodies, `escalate`) dropped, except the guards of a block not
    held yet (`if not holding(...)`), whose steps are kept: a first program starts with nothing in the gripper."""
    return program_text(flat_calls(text))


def flat_calls(text: str) -> list[str]:
    """main's skill calls of a program in the offline planner's own layout, flattened as flat_program says."""
    lines = text.splitlines()
    start = lines.index("def main():")
    body: list[str] = []
    for line in lines[start + 1 :]:
        if not line.startswith("    "):
            break
        body.append(line[4:])
    out: list[str] = []
    skip_deeper_than: int | None = None
    for line in body:
        indent, code = len(line) - len(line.lstrip()), line.strip()
        if not code or code.startswith("#"):
            continue
        if skip_deeper_than is not None and indent > skip_deeper_than:
            continue
        skip_deeper_than = None
        if code.startswith("if not holding(") and code.endswith(":"):
            continue  # the guard's steps run (dedented below)
        if code.startswith(("if ", "elif ", "else", "for ", "while ")):
            skip_deeper_than = indent
            continue
        if code.startswith(("escalate(", "label(", "jump(", "exit(")):
            continue
        out.append(code)
    return out


CALL_TOLERANCE = 0.005  # m (or rad): a number of a call made is the planned one within this
STEP_FAILED = "  # failed: "  # how a stepwise history marks a call that failed, and why


def next_step(
    instruction: str,
    objects: list[str],
    done: Sequence[str],
    seen: dict[str, Vec3] | None = None,
    workspace: Workspace | None = None,
    extents: dict[str, Vec3] | None = None,
) -> str:
    """The next skill call of a stepwise run (a program of that one call), or 'done()' when the task's steps are
    all done. The steps are those of the flat program for the scene now (what it shows done, such as a shoe in its
    box, is in it no more), written for the latest failure; the calls made since that failure that match a run of
    them are the steps taken, and the next one is the answer."""
    taken: list[str] = []
    failure = ""
    for entry in reversed(done):
        if STEP_FAILED in entry:
            failure = entry.split(STEP_FAILED, 1)[1]
            break
        taken.insert(0, entry)
    calls = flat_calls(program_for(instruction, objects, seen, failure, workspace, extents))
    k = _steps_taken(taken, calls)
    if k >= len(calls):
        return "```python\ndone()\n```\n"
    return program_text([calls[k]])


def _steps_taken(taken: Sequence[str], calls: Sequence[str]) -> int:
    """How far into `calls` the last of `taken` have come: the end of the longest run of calls from their beginning
    that the last calls taken are. The program for the scene now may begin by locating what was located already
    since (a task locates everything first): those locates count as taken when what follows them was."""
    located = {key[1][0] for key in map(_call_key, taken) if key is not None and key[0] == "locate" and key[1]}
    best = 0
    lead = 0  # the leading locates of what was located since
    for start in range(len(calls) + 1):
        if start > 0:
            key = _call_key(calls[start - 1])
            if key is None or key[0] != "locate" or not key[1] or key[1][0] not in located:
                break  # past the leading locates of what was located since
            lead = start
        for k in range(min(len(taken), len(calls) - start), 0, -1):
            run = zip(taken[len(taken) - k :], calls[start : start + k], strict=True)
            if all(_same_call(t, c) for t, c in run):
                best = max(best, start + k)
                break
    # Nothing of it made yet (a step the scene shows done, such as a shoe packed, came last): on after its locates.
    return best or lead


def _call_key(call: str) -> tuple[str, tuple[Any, ...]] | None:
    """A skill call's name and its positional arguments, from its text: 'move_to(0.3, 0.2, 0.06)' (None: not a
    call of literals, or one with keywords, which the planner's layout never writes)."""
    try:
        node = ast.parse(call.strip(), mode="eval").body
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Name) or node.keywords:
            return None
        return node.func.id, tuple(ast.literal_eval(a) for a in node.args)
    except (SyntaxError, ValueError):
        return None


def _same_call(made: str, planned: str) -> bool:
    """Whether a call made (as the executor records it, defaults filled in) is the planned one: the same skill,
    its arguments the planned ones, numbers within half a centimetre (the plan is written from what perception
    measured, anew each step)."""
    m, p = _call_key(made), _call_key(planned)
    if m is None or p is None or m[0] != p[0] or len(m[1]) < len(p[1]):
        return False
    for a, b in zip(m[1], p[1], strict=False):
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b))
        if not (abs(a - b) <= CALL_TOLERANCE if numbers else a == b):
            return False
    return True
