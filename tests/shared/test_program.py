"""The program parser: valid programs become SkillCall lists; anything else is a ProgramParseError with line/column."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from shared.errors import FrankenBotError, ProgramParseError
from shared.messages import SkillParam, SkillSpec
from shared.program import (
    MAX_PROGRAM_CHARS,
    MAX_STATEMENTS,
    Program,
    SkillCall,
    extract_program_text,
    parse_program,
    program_summary,
)

SKILLS = [
    SkillSpec(name="locate", description="find an object", params=[SkillParam(name="object", type="object")]),
    SkillSpec(
        name="move_above",
        description="hover over an object",
        params=[
            SkillParam(name="object", type="object"),
            SkillParam(name="height", type="float", required=False, default=0.1),
        ],
    ),
    SkillSpec(name="grasp", description="close the gripper", params=[SkillParam(name="object", type="object")]),
    SkillSpec(
        name="lift",
        description="lift what is held",
        params=[SkillParam(name="height", type="float", required=False, default=0.15)],
    ),
    SkillSpec(name="release", description="open the gripper"),
]
OBJECTS = ["red_block", "blue_block"]


def parse(text: str, objects: list[str] | None = OBJECTS) -> Program:
    return parse_program(textwrap.dedent(text), SKILLS, objects)


def body(*lines: str) -> str:
    """A main() holding `lines`, each at line 2, 3, ... and column 5."""
    return "def main():\n" + "".join(f"    {ln}\n" for ln in lines)


# ------------------------------------------------------------------ valid programs
def test_a_pick_and_lift_program() -> None:
    program = parse(
        """
        def main():
            \"\"\"Pick up the red block.\"\"\"
            locate("red_block")
            move_above("red_block", 0.05)
            grasp(object="red_block")
            lift(height=0.2)
            release()
        """
    )
    assert program.main == [
        SkillCall(skill="locate", args={"object": "red_block"}, description="locate('red_block')", line=4),
        SkillCall(
            skill="move_above",
            args={"object": "red_block", "height": 0.05},
            description="move_above('red_block', 0.05)",
            line=5,
        ),
        SkillCall(skill="grasp", args={"object": "red_block"}, description="grasp('red_block')", line=6),
        SkillCall(skill="lift", args={"height": 0.2}, description="lift(0.2)", line=7),
        SkillCall(skill="release", args={}, description="release()", line=8),
    ]
    assert program.lines_of_code == 7
    assert [d["skill"] for d in program_summary(program)] == ["locate", "move_above", "grasp", "lift", "release"]


def test_optional_parameters_may_be_left_out() -> None:
    program = parse(body('move_above("blue_block")', "lift()"))
    assert program.main[0].args == {"object": "blue_block"}
    assert program.main[1].args == {}


def test_positional_and_keyword_arguments_mix() -> None:
    program = parse(body('move_above("red_block", height=0.3)'))
    assert program.main[0].args == {"object": "red_block", "height": 0.3}


@pytest.mark.parametrize(("literal", "value"), [("-0.05", -0.05), ("-1", -1.0), ("--2", 2.0), ("3", 3.0), ("0", 0.0)])
def test_numbers_become_floats_including_negative_ones(literal: str, value: float) -> None:
    arg = parse(body(f"lift({literal})")).main[0].args["height"]
    assert arg == value
    assert type(arg) is float


def test_comments_and_docstrings_are_ignored() -> None:
    program = parse(
        """
        \"\"\"A module docstring.\"\"\"
        # a comment
        def main():
            # another
            release()  # trailing
        """
    )
    assert [c.skill for c in program.main] == ["release"]
    assert program.lines_of_code == 3  # the docstring, the def and the call


def test_without_a_scene_any_object_name_is_accepted() -> None:
    assert parse(body('locate("green_cup")'), objects=None).main[0].args == {"object": "green_cup"}


def test_a_program_round_trips_as_json() -> None:
    program = parse(body('move_above("red_block", -0.0)', "release()"))
    assert Program.model_validate_json(program.model_dump_json()) == program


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
    assert parse_program(text, SKILLS).main[0].skill == "release"


def test_extract_program_text_takes_the_first_fence() -> None:
    answer = "```python\ndef main():\n    lift()\n```\nor\n```python\ndef main():\n    release()\n```"
    assert "lift()" in extract_program_text(answer)
    assert "release" not in extract_program_text(answer)


# ------------------------------------------------------------------ rejected programs
# (program text, where the error is (line, column) or None when only "some line" is required, words in the message)
REJECTED: dict[str, tuple[str, tuple[int, int] | None, str]] = {
    "unknown skill": (body('locate("red_block")', 'fly("red_block")'), (3, 5), "unknown skill 'fly'"),
    "unknown object": (body('grasp("green_cup")'), (2, 11), "unknown object 'green_cup'"),
    "too many arguments": (body('grasp("red_block", "blue_block")'), (2, 5), "takes 1 arguments, 2 given"),
    "missing argument": (body("grasp()"), (2, 5), "missing object"),
    "unknown keyword": (body('grasp(obj="red_block")'), (2, 15), "no parameter 'obj'"),
    "argument twice": (body('grasp("red_block", object="red_block")'), (2, 31), "twice"),
    "string for a number": (body('lift("high")'), (2, 10), "must be a number"),
    "number for an object": (body("grasp(3)"), (2, 11), "must be a string"),
    "bool for a number": (body("lift(True)"), (2, 10), "must be a number"),
    "negated string": (body('lift(-"a")'), (2, 10), "only numbers can be negated"),
    "no main": ("def plan():\n    release()\n", (1, 1), "def main"),
    "empty text": ("", (1, 1), "def main"),
    "main twice": (body("release()") + body("release()"), (3, 1), "twice"),
    "main with arguments": ("def main(x):\n    release()\n", (1, 1), "no arguments"),
    "main with positional-only arguments": ("def main(x, /):\n    release()\n", (1, 1), "no arguments"),
    "main with a decorator": ("@trace\ndef main():\n    release()\n", (2, 1), "no decorators"),
    "empty main": ('def main():\n    """nothing"""\n', (1, 1), "no skill calls"),
    "assignment": (body("x = 1", "release()"), (2, 5), "only skill calls"),
    "if statement": (body("if True:", "    release()"), (2, 5), "only skill calls"),
    "for loop": (body("for i in range(3):", "    release()"), (2, 5), "only skill calls"),
    "while loop": (body("while True:", "    release()"), (2, 5), "only skill calls"),
    "return": (body("return 1"), (2, 5), "only skill calls"),
    "nested def": (body("def f():", "    pass"), (2, 5), "only skill calls"),
    "import in main": (body("import os"), (2, 5), "only skill calls"),
    "top-level import": ("import os\n" + body("release()"), (1, 1), "one function"),
    "from import": ("from os import system\n" + body("release()"), (1, 1), "one function"),
    "top-level call": ('os.system("rm -rf /")\n' + body("release()"), (1, 1), "one function"),
    "async main": ("async def main():\n    release()\n", (1, 1), "one function"),
    "class": ("class Main:\n    pass\n", (1, 1), "one function"),
    "attribute call": (body('os.system("ls")'), (2, 5), "no attribute access"),
    "method call on a skill result": (body('locate("red_block").pop()'), (2, 5), "no attribute access"),
    "exec": (body('exec("import os")'), (2, 5), "unknown skill 'exec'"),
    "eval": (body('eval("1+1")'), (2, 5), "unknown skill 'eval'"),
    "open": (body('open("/etc/passwd")'), (2, 5), "unknown skill 'open'"),
    "__import__": (body('__import__("os")'), (2, 5), "unknown skill '__import__'"),
    "dunder attribute": (body("release.__globals__"), (2, 5), "only skill calls"),
    "dunder in an argument": (body("lift(release.__class__)"), (2, 10), "not Attribute"),
    "call in an argument": (body('grasp(locate("red_block"))'), (2, 11), "not Call"),
    "name in an argument": (body("grasp(red_block)"), (2, 11), "not Name"),
    "lambda": (body("lift(lambda: 1)"), (2, 10), "not Lambda"),
    "list comprehension": (body("lift([x for x in range(9)])"), (2, 10), "not ListComp"),
    "generator": (body("lift(x for x in range(9))"), (2, 9), "not GeneratorExp"),  # the node starts at "("
    "f-string": (body('grasp(f"{red_block}")'), (2, 11), "not JoinedStr"),
    "arithmetic": (body("lift(0.1 + 0.2)"), (2, 10), "not BinOp"),
    "list literal": (body("lift([0.1])"), (2, 10), "not List"),
    "None": (body("lift(None)"), (2, 10), "literals"),
    "star args": (body("lift(*[0.1])"), (2, 10), "*args"),
    "star kwargs": (body('lift(**{"height": 0.1})'), (2, 12), "**kwargs"),
    "walrus": (body("lift((h := 0.1))"), (2, 11), "not NamedExpr"),
    "await": (body("await release()"), (2, 5), "only skill calls"),
    "infinite float": (body("lift(1e999)"), (2, 10), "finite"),
    "huge integer": (body("lift(" + "9" * 100 + ")"), (2, 10), "out of range"),
    "long string": (body('locate("' + "x" * 1000 + '")'), (2, 12), "longer than"),
    "syntax error": ("def main(:\n    release()\n", (1, 10), "syntax error"),
    "unclosed call": (body("release("), None, "syntax error"),
    "bad indentation": ("def main():\nrelease()\n", None, "syntax error"),
    "deep parentheses": (body("lift(" + "(" * 10_000 + "1" + ")" * 10_000 + ")"), None, "nested parentheses"),
    "deep brackets": (body("lift(" + "[" * 150 + "]" * 150 + ")"), (2, 10), "not List"),
}


@pytest.mark.parametrize("case", sorted(REJECTED))
def test_rejected_with_line_and_column(case: str) -> None:
    text, where, words = REJECTED[case]
    with pytest.raises(ProgramParseError) as info:
        parse_program(text, SKILLS, OBJECTS)
    err = info.value
    assert isinstance(err, FrankenBotError)
    assert words in err.message, err.message
    assert err.line >= 1 and err.col >= 1, f"no position in {err}"
    if where is not None:
        assert (err.line, err.col) == where, str(err)
    assert f"line {err.line}, column {err.col}: " in str(err)


# Inputs sized to hurt the parser: each is refused quickly (pytest-timeout guards the "quickly"), never crashes.
HOSTILE = {
    "million statements": body(*['locate("red_block")'] * 1_000_000),
    "just over the size limit": body("release()" + " " * MAX_PROGRAM_CHARS),
    "too many lines": "def main():\n" + "\n" * (MAX_STATEMENTS * 4) + "    release()\n",
    "too many statements": body(*["release()"] * (MAX_STATEMENTS + 1)),
    "null byte": body("release()\x00"),
    "deeper unary minus": body("lift(" + "-" * 16_000 + "1)"),
    "deep not": body("lift(" + "not " * 5_000 + "1)"),
    "long addition": body("lift(" + "1+" * 10_000 + "1)"),
    "many digits": body("lift(" + "1" * 5_000 + ")"),
    "huge string": body('locate("' + "x" * (MAX_PROGRAM_CHARS - 100) + '")'),
    "opening parentheses only": "(" * 10_000,
    "deep nested calls": body("release(" * 150 + ")" * 150),
}


@pytest.mark.timeout(5)
@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_input_is_refused(case: str) -> None:
    with pytest.raises(ProgramParseError):
        parse_program(HOSTILE[case], SKILLS, OBJECTS)


def test_a_long_chain_of_minus_signs_is_a_number_not_a_crash() -> None:
    # 1000 nested UnaryOp nodes: ast.parse copes, and so must the parser (it once recursed into a RecursionError).
    assert parse(body("lift(" + "-" * 1_000 + "1)")).main[0].args == {"height": 1.0}
    assert parse(body("lift(" + "-" * 999 + "1)")).main[0].args == {"height": -1.0}


def test_two_hundred_statements_are_fine() -> None:
    assert len(parse(body(*["release()"] * MAX_STATEMENTS)).main) == MAX_STATEMENTS


def test_the_program_is_never_executed(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    text = f'import os\nos.system("touch {marker}")\n' + body("release()")
    with pytest.raises(ProgramParseError):
        parse_program(text, SKILLS)
    text = body(f'locate("red_block")\n    open("{marker}", "w")')
    with pytest.raises(ProgramParseError):
        parse_program(text, SKILLS)
    assert not marker.exists()
