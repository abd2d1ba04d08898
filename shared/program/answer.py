"""The program text a VLM answers with: the program out of its answer, and its size.

An answer is either structured output, a JSON object whose "program" field holds the program (see
PROGRAM_SCHEMA), or free text with the program in a fenced code block. The language itself (parsed with
`ast` into a typed tree, never executed) is shared/program/parser.
"""

from __future__ import annotations

import json
import re
from typing import Any

from shared.errors import ProgramParseError

_FENCE = re.compile(r"```(?:python|py)?\s*\n(.*?)```", re.DOTALL)

# The JSON Schema of a structured answer (OpenAI's strict mode: every property required, no others).
PROGRAM_SCHEMA: dict[str, Any] = {
    "name": "frankenbot_program",
    "strict": True,
    "schema": {
        "type": "object",
        "properties": {
            "reasoning": {"type": "string", "description": "a few sentences on the plan and its anomaly monitors"},
            "program": {"type": "string", "description": "the program text, in FrankenBot's program language"},
        },
        "required": ["reasoning", "program"],
        "additionalProperties": False,
    },
}


def _structured(answer: str) -> str | None:
    """The "program" of a JSON answer; None when the answer is not a JSON object at all."""
    stripped = answer.strip()
    if not stripped.startswith("{"):
        return None
    try:
        data = json.loads(stripped)
    except ValueError as exc:
        if not stripped.endswith("}"):  # cut off, e.g. at max_tokens
            raise ProgramParseError(f"the answer is a JSON object cut short: {exc}", 1, 1) from None
        return None  # braces but not JSON: maybe a program fence follows; let the text path decide
    if not isinstance(data, dict):
        return None
    program = data.get("program")
    if not isinstance(program, str) or not program.strip():
        raise ProgramParseError('the answer is a JSON object without a non-empty "program" string', 1, 1)
    return program


def extract_program_text(answer: str) -> str:
    """The program inside a VLM answer: a JSON answer's "program", else the first fenced code block, else
    the whole answer. A JSON answer without a program is a ProgramParseError (the planner asks for a repair)."""
    program = _structured(answer)
    if program is not None:
        match = _FENCE.search(program)  # some models fence the program even inside JSON
        return (match.group(1) if match else program).strip() + "\n"
    match = _FENCE.search(answer)
    return (match.group(1) if match else answer).strip() + "\n"


def count_lines_of_code(text: str) -> int:
    return sum(1 for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#"))
