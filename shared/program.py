"""The program text a VLM answers with: the code block out of its answer, and its size.

The language itself (parsed with `ast` into a typed tree, never executed) is shared/het_parser.py.
"""

from __future__ import annotations

import re

_FENCE = re.compile(r"```(?:python|py)?\s*\n(.*?)```", re.DOTALL)


def extract_program_text(answer: str) -> str:
    """The program inside a VLM answer: the first fenced code block, else the whole answer."""
    match = _FENCE.search(answer)
    return (match.group(1) if match else answer).strip() + "\n"


def count_lines_of_code(text: str) -> int:
    return sum(1 for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#"))
