"""Getting the program out of a VLM's answer (the language itself is tested in test_het.py)."""

from __future__ import annotations

import pytest

from shared.het import SkillNode
from shared.het_parser import parse_het
from shared.messages import SkillSpec
from shared.program import count_lines_of_code, extract_program_text

SKILLS = [SkillSpec(name="release", description="open and let go"), SkillSpec(name="lift", description="up")]


@pytest.mark.parametrize(
    "answer",
    [
        "Here is the plan:\n```python\ndef main():\n    release()\n```\nDone.",
        "```py\ndef main():\n    release()\n```",
        "```\ndef main():\n    release()\n```",
        "def main():\n    release()",
        "\n\n  def main():\n    release()\n  ".strip(),
    ],
)
def test_extract_program_text_from_a_vlm_answer(answer: str) -> None:
    text = extract_program_text(answer)
    assert text == "def main():\n    release()\n"
    program = parse_het(text, SKILLS)
    [node] = [n for n in program.block(program.entry) if isinstance(n, SkillNode)]
    assert node.skill == "release"


def test_extract_program_text_takes_the_first_fence() -> None:
    answer = "```python\ndef main():\n    lift()\n```\nor\n```python\ndef main():\n    release()\n```"
    assert "lift()" in extract_program_text(answer)
    assert "release" not in extract_program_text(answer)


def test_lines_of_code_leave_out_blank_lines_and_comments() -> None:
    assert count_lines_of_code("def main():\n\n    # go\n    lift()\n") == 2
