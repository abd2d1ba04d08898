"""The program language the cortex writes: Python syntax, parsed with `ast` into a typed tree, never executed.

This first version accepts `def main():` holding a sequence of skill calls with literal arguments.
Everything else is a ProgramParseError naming the line and column.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.errors import ProgramParseError

if TYPE_CHECKING:
    from shared.messages import SkillSpec

MAX_PROGRAM_CHARS = 32_768
MAX_STATEMENTS = 200
MAX_STRING_LITERAL = 256

ArgValue = str | int | float | bool


class SkillCall(BaseModel):
    """An atomic-operation node of the HET: the paper's (description, parameters, next) 3-tuple."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    kind: Literal["skill"] = "skill"
    skill: str
    args: dict[str, ArgValue] = Field(default_factory=dict)
    description: str = ""
    line: int = 0


class Program(BaseModel):
    """A parsed, validated program: the main sequence of the hierarchical execution tree."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    main: list[SkillCall]
    lines_of_code: int = 0


_FENCE = re.compile(r"```(?:python|py)?\s*\n(.*?)```", re.DOTALL)


def extract_program_text(answer: str) -> str:
    """The program inside a VLM answer: the first fenced code block, else the whole answer."""
    match = _FENCE.search(answer)
    return (match.group(1) if match else answer).strip() + "\n"


def count_lines_of_code(text: str) -> int:
    return sum(1 for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#"))


def _err(node: ast.AST, message: str) -> ProgramParseError:
    return ProgramParseError(message, getattr(node, "lineno", 0), getattr(node, "col_offset", 0) + 1)


def _literal(node: ast.expr) -> ArgValue:
    """A literal argument: string, number (optionally negated) or boolean."""
    # A loop, not recursion: "-" * 1000 + "1" parses fine but would overflow the stack here.
    negations, operand = 0, node
    while isinstance(operand, ast.UnaryOp) and isinstance(operand.op, ast.USub):
        negations, operand = negations + 1, operand.operand
    if negations:
        value = _literal(operand)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _err(node, "only numbers can be negated")
        return -value if negations % 2 else value
    if isinstance(node, ast.Constant) and isinstance(node.value, (str, int, float, bool)):
        if isinstance(node.value, str) and len(node.value) > MAX_STRING_LITERAL:
            raise _err(node, f"string literal longer than {MAX_STRING_LITERAL} characters")
        if isinstance(node.value, int) and not isinstance(node.value, bool) and abs(node.value) > 10**9:
            raise _err(node, "integer literal out of range")
        if isinstance(node.value, float) and not math.isfinite(node.value):
            raise _err(node, "number must be finite")
        return node.value
    raise _err(node, f"arguments must be literals (strings, numbers, True/False), not {type(node).__name__}")


def _coerce(value: ArgValue, ptype: str, pname: str, objects: Sequence[str] | None, node: ast.AST) -> ArgValue:
    if ptype in ("object", "str"):
        if not isinstance(value, str):
            raise _err(node, f"parameter {pname!r} must be a string")
        if ptype == "object" and objects is not None and value not in objects:
            known = ", ".join(objects) or "none"
            raise _err(node, f"unknown object {value!r} (objects in the scene: {known})")
        return value
    if ptype == "bool":
        if not isinstance(value, bool):
            raise _err(node, f"parameter {pname!r} must be True or False")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(node, f"parameter {pname!r} must be a number")
    if ptype == "int":
        if not isinstance(value, int):
            raise _err(node, f"parameter {pname!r} must be an integer")
        return value
    return float(value)


def _skill_call(stmt: ast.stmt, specs: dict[str, SkillSpec], objects: Sequence[str] | None) -> SkillCall:
    if not isinstance(stmt, ast.Expr) or not isinstance(stmt.value, ast.Call):
        raise _err(stmt, f"only skill calls are allowed in main(), not {type(stmt).__name__}")
    call = stmt.value
    if not isinstance(call.func, ast.Name):
        raise _err(call, "call a skill by its name (no attribute access)")
    name = call.func.id
    spec = specs.get(name)
    if spec is None:
        raise _err(call, f"unknown skill {name!r} (skills: {', '.join(sorted(specs))})")
    params = spec.params
    if len(call.args) > len(params):
        raise _err(call, f"{name}() takes {len(params)} arguments, {len(call.args)} given")
    args: dict[str, ArgValue] = {}
    for param, arg in zip(params, call.args, strict=False):
        if isinstance(arg, ast.Starred):
            raise _err(arg, "*args are not allowed")
        args[param.name] = _coerce(_literal(arg), param.type, param.name, objects, arg)
    by_name = {p.name: p for p in params}
    for kw in call.keywords:
        if kw.arg is None:
            raise _err(kw.value, "**kwargs are not allowed")
        named = by_name.get(kw.arg)
        if named is None:
            raise _err(kw.value, f"{name}() has no parameter {kw.arg!r}")
        if kw.arg in args:
            raise _err(kw.value, f"{name}() got parameter {kw.arg!r} twice")
        args[kw.arg] = _coerce(_literal(kw.value), named.type, named.name, objects, kw.value)
    missing = [p.name for p in params if p.required and p.name not in args]
    if missing:
        raise _err(call, f"{name}() is missing {', '.join(missing)}")
    shown = ", ".join(repr(v) for v in args.values())
    return SkillCall(skill=name, args=args, description=f"{name}({shown})", line=stmt.lineno)


def parse_program(text: str, skills: Sequence[SkillSpec], objects: Sequence[str] | None = None) -> Program:
    """Parse and validate program text against the skill registry and the scene's objects.

    Raises:
        ProgramParseError: with the line and column of the first problem.
    """
    if len(text) > MAX_PROGRAM_CHARS:
        raise ProgramParseError(f"program is longer than {MAX_PROGRAM_CHARS} characters")
    if text.count("\n") > MAX_STATEMENTS * 4:
        raise ProgramParseError(f"program has more than {MAX_STATEMENTS * 4} lines")
    try:
        tree = ast.parse(text, mode="exec")
    except SyntaxError as exc:
        raise ProgramParseError(f"syntax error: {exc.msg}", exc.lineno or 0, exc.offset or 0) from None
    except (ValueError, RecursionError, MemoryError) as exc:
        # MemoryError from the parser's own stack limit has no message; name it then.
        raise ProgramParseError(f"program cannot be parsed: {exc or type(exc).__name__}") from None
    specs = {s.name: s for s in skills}
    main: ast.FunctionDef | None = None
    for stmt in tree.body:
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str):
            continue  # a docstring
        if not isinstance(stmt, ast.FunctionDef) or stmt.name != "main":
            raise _err(stmt, "a program is one function, def main(): (monitors and handlers come later)")
        if main is not None:
            raise _err(stmt, "main() is defined twice")
        a = stmt.args
        if stmt.decorator_list or a.posonlyargs or a.args or a.vararg or a.kwarg or a.kwonlyargs:
            raise _err(stmt, "main() takes no arguments and no decorators")
        main = stmt
    if main is None:
        raise ProgramParseError("the program has no def main():", 1, 1)
    body = [
        s
        for s in main.body
        if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant) and isinstance(s.value.value, str))
    ]
    if not body:
        raise _err(main, "main() has no skill calls")
    if len(body) > MAX_STATEMENTS:
        raise _err(main, f"main() has more than {MAX_STATEMENTS} statements")
    calls = [_skill_call(s, specs, objects) for s in body]
    return Program(main=calls, lines_of_code=count_lines_of_code(text))


def program_summary(program: Program) -> list[dict[str, Any]]:
    """The tree as plain dicts, for events and prompts."""
    return [c.model_dump() for c in program.main]
