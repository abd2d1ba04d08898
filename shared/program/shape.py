"""Shapes a program may be restricted to: the ablation without the tree, and the step-by-step controller."""

from __future__ import annotations

from shared.program.tree import HetProgram, SkillNode


def flat_violation(program: HetProgram, max_calls: int | None = None) -> str | None:
    """Why the program is not a flat sequence of skill calls (at most `max_calls` of them); None if it is."""
    if program.monitors or program.handlers:
        return "it has monitors or handlers: write skill calls only"
    extra = sorted(set(program.functions) - {"main"})
    if extra:
        return f"it defines functions ({', '.join(extra)}): write skill calls only, in main"
    for node in program.nodes.values():
        if not isinstance(node, SkillNode):
            return f"line {node.line}: {node.kind} is not a skill call (no if, loops, labels, jumps, exit or escalate)"
    if max_calls is not None and len(program.nodes) > max_calls:
        return f"it has {len(program.nodes)} skill calls: write {max_calls} only"
    if not program.nodes:
        return "it has no skill call"
    return None
