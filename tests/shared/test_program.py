"""Getting the program out of a VLM's answer (the language itself is tested in test_het.py)."""

from __future__ import annotations

import json

import pytest

from shared.errors import ProgramParseError
from shared.messages import SkillSpec
from shared.program import SkillNode, count_lines_of_code, extract_program_text, parse_het

SKILLS = [SkillSpec(name="release", description="open and let go"), SkillSpec(name="lift", description="up")]


@pytest.mark.parametrize(
    "answer",
    [
        "Here is the plan:\n```python\ndef main():\n    release()\n```\nDone.",
        "```py\ndef main():\n    release()\n```",
        "```\ndef main():\n    release()\n```",
        "def main():\n    release()",
        "\n\n  def main():\n    release()\n  ".strip(),
        json.dumps({"reasoning": "let go", "program": "def main():\n    release()\n"}),
        json.dumps({"reasoning": "", "program": "```python\ndef main():\n    release()\n```"}),
        ' \n{"program": "def main():\\n    release()"}\n',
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


@pytest.mark.parametrize(
    ("answer", "words"),
    [
        ('{"reasoning": "no program here"}', 'without a non-empty "program"'),
        ('{"program": 42}', 'without a non-empty "program"'),
        ('{"program": "   "}', 'without a non-empty "program"'),
        ('{"reasoning": "cut", "program": "def main():\\n    rel', "cut short"),
    ],
)
def test_a_json_answer_without_a_program_is_a_parse_error(answer: str, words: str) -> None:
    with pytest.raises(ProgramParseError, match=words) as info:
        extract_program_text(answer)
    assert info.value.line == 1
