"""The prompt the cortex sends: skills, scene metadata, memory, the camera image and the instruction."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from shared.messages import MemoryContext, Observation, SkillSpec

SYSTEM = """You are the planning cortex of a robot arm with a parallel gripper above a table.
Write a program in FrankenBot's program language, which uses Python syntax but is never executed as Python:
exactly one function `def main():` whose body is a sequence of skill calls with literal arguments
(strings, numbers, True/False). No imports, no variables, no other statements.
Use only the skills listed below and only the object names of the scene.
Answer with the program alone in one ```python code block."""


def describe_skill(spec: SkillSpec) -> str:
    params = ", ".join(f"{p.name}: {p.type}" + ("" if p.required else f" = {p.default!r}") for p in spec.params)
    return f"- {spec.name}({params}): {spec.description}"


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
) -> list[dict[str, Any]]:
    """OpenAI chat-completions messages; the camera image goes as an image content part.

    Args:
        repair: (previous answer, parse error) when asking the VLM to fix its program.
        replan: set when the local anomaly tiers gave up and the program must be rewritten for the scene now.
    """
    lines = ["Skills:", *(describe_skill(s) for s in skills)]
    if observation is not None:
        objects = [{"name": o.name, "position_m": [round(x, 3) for x in o.position]} for o in observation.objects]
        lines += ["", f"Scene metadata (from the camera, scene {observation.scene!r}):", json.dumps(objects)]
    if memory is not None and memory.entries:
        lines += ["", "Memory: similar tasks done before (instruction, outcome, program):"]
        for e in memory.entries:
            lines += [f"* {e.instruction!r} -> {e.status}" + (f" ({e.reason})" if e.reason else ""), e.program.strip()]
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
    lines += ["", f"Instruction: {instruction}"]
    content: list[dict[str, Any]] = [{"type": "text", "text": "\n".join(lines)}]
    if observation is not None and observation.image_jpeg_b64:
        content.append(
            {"type": "image_url", "image_url": {"url": f"data:image/jpeg;base64,{observation.image_jpeg_b64}"}}
        )
    messages: list[dict[str, Any]] = [{"role": "system", "content": SYSTEM}, {"role": "user", "content": content}]
    if repair is not None:
        previous, error = repair
        messages += [
            {"role": "assistant", "content": previous},
            {"role": "user", "content": f"That program was rejected: {error}\nAnswer with the corrected program."},
        ]
    return messages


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
