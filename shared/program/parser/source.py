"""The program text before it is compiled: size, syntax and shape checks, trailing comments, error helpers."""

from __future__ import annotations

import ast
import io
import tokenize
from collections.abc import Iterator

from shared.errors import ProgramParseError
from shared.program.parser.limits import (
    MAX_DOCSTRING,
    MAX_LINES,
    MAX_PROGRAM_CHARS,
    MAX_STATEMENTS,
    MAX_SYNTAX_DEPTH,
)


def err(node: ast.AST, message: str) -> ProgramParseError:
    return ProgramParseError(message, getattr(node, "lineno", 1) or 1, (getattr(node, "col_offset", 0) or 0) + 1)


def is_docstring(stmt: ast.stmt) -> bool:
    return isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str)


def walk(root: ast.AST) -> Iterator[ast.AST]:
    """Every node under root, iteratively (ast.walk would do: it also runs an import statement on each call)."""
    stack = [root]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(ast.iter_child_nodes(node))


def callee(func: ast.expr) -> str:
    if isinstance(func, ast.Attribute):
        return "an attribute (no attribute access)"
    return f"a {type(func).__name__}"


def value_kind(ptype: str) -> str:
    return {"object": "text", "str": "text", "float": "number", "int": "number", "bool": "bool"}.get(ptype, "any")


def type_of_kind(kind: str) -> str:
    return {"text": "str", "number": "float", "bool": "bool", "object": "object", "pose": "object"}[kind]


# ---------------------------------------------------------------- pre-checks
def check_size(text: str) -> None:
    if len(text) > MAX_PROGRAM_CHARS:
        line = text.count("\n", 0, MAX_PROGRAM_CHARS) + 1
        col = MAX_PROGRAM_CHARS - text.rfind("\n", 0, MAX_PROGRAM_CHARS)
        raise ProgramParseError(f"program is longer than {MAX_PROGRAM_CHARS} characters", line, col)
    lines = text.count("\n") + 1
    if lines > MAX_LINES:
        raise ProgramParseError(f"program has more than {MAX_LINES} lines", MAX_LINES + 1, 1)


def parse_text(text: str) -> ast.Module:
    try:
        return ast.parse(text, mode="exec")
    except SyntaxError as exc:
        raise ProgramParseError(f"syntax error: {exc.msg}", exc.lineno or 1, exc.offset or 1) from None
    except (RecursionError, MemoryError):
        # the parser's own stack limits: deeply nested expressions (MemoryError carries no message)
        raise ProgramParseError("program is nested too deeply to parse", 1, 1) from None
    except ValueError as exc:
        raise ProgramParseError(f"program cannot be parsed: {exc}", 1, 1) from None


def check_shape(tree: ast.Module) -> None:
    """Depth, statement count and literal sizes, iteratively (nothing below may recurse deeper than this allows)."""
    stack: list[tuple[ast.AST, int]] = [(tree, 0)]
    statements: list[ast.stmt] = []
    while stack:
        node, depth = stack.pop()
        if depth > MAX_SYNTAX_DEPTH:
            raise err(node, f"nested more than {MAX_SYNTAX_DEPTH} levels deep")
        if isinstance(node, ast.stmt):
            statements.append(node)
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, str) and len(v) > MAX_DOCSTRING:
                raise err(node, f"string literal longer than {MAX_DOCSTRING} characters")
            if isinstance(v, (bytes, complex)) or v is Ellipsis:
                raise err(node, f"{type(v).__name__} literals are not allowed")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    if len(statements) > MAX_STATEMENTS:
        statements.sort(key=lambda st: (st.lineno, st.col_offset))
        raise err(statements[MAX_STATEMENTS], f"the program has more than {MAX_STATEMENTS} statements")


def comments(text: str) -> dict[int, str]:
    """Trailing comments by line: they become the description (T) of the node on that line."""
    out: dict[int, str] = {}
    try:
        for tok in tokenize.generate_tokens(io.StringIO(text).readline):
            if tok.type == tokenize.COMMENT:
                comment = tok.string.lstrip("#").strip()
                if comment and tok.line[: tok.start[1]].strip():
                    out[tok.start[0]] = comment[:200]
    except (tokenize.TokenError, SyntaxError):
        pass
    return out
