"""Program text -> HetProgram: the full FrankenBot program language, parsed with `ast`, never executed.

A program is top-level `def`s only:

    @monitor(every=0.05)                 # a tier-1 monitor: one `return <condition>`
    def red_moved():
        return moved("red_block", 0.02)

    @handler(red_moved, max_runs=3)      # its recovery; ends in retry() unless it ends otherwise
    def relocate_red():
        locate("red_block")
        retry()

    def pick_up(obj):                    # a composite operation, called like a skill; obj bound at call time
        locate(obj)
        grasp(obj)

    def main():                          # required; where execution starts
        label("start")
        for _ in range(3):               # bounded loop -> IF + JUMP
            pick_up("red_block")
            if holding("red_block"):
                break
        while bounded(not on_top("red_block", "blue_block"), 5):   # while: default bound 10
            place_on("red_block", "blue_block")
        if not holding("red_block") and count("block") < 2:
            jump("start")                # bounded: max_jumps=5 unless given
        exit()

Statements: skill calls, composite calls, `if`/`elif`/`else`, `for _ in range(N)`, `while cond`, `break`,
`continue`, `pass`, `label("name")`, `jump("name" [, max_jumps=N])`, `exit()`, `retry()` (handlers only),
`escalate("reason")`, docstrings. Conditions: predicates of shared/predicates.py with not/and/or, comparisons,
+ - * / and literals. Arguments of skill and composite calls: literals, or parameters of the enclosing composite.

Jump targets: a `label("name")` statement (names are unique in the program), or the name of the enclosing
function (`jump("main")` restarts main). A function jumps to its own labels only; a handler may also jump to
main's labels and to "main" (the executor then unwinds the interrupted call stack).

Anything else is a ProgramParseError naming the line and column (1-based). Nothing is executed or imported.
"""

from __future__ import annotations

import ast
import io
import math
import re
import tokenize
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

from shared.errors import ProgramParseError
from shared.het import (
    DEFAULT_HANDLER_RUNS,
    DEFAULT_JUMP_BOUND,
    DEFAULT_WHILE_BOUND,
    ArgLiteral,
    ArgValue,
    CallNode,
    EscalateNode,
    ExitNode,
    FunctionParam,
    FunctionSpec,
    HandlerSpec,
    HetProgram,
    IfNode,
    JumpNode,
    LabelNode,
    LoopBound,
    MonitorSpec,
    Node,
    ParamType,
    RetryNode,
    SkillNode,
    default_description,
    validate,
)
from shared.predicates import (
    PREDICATES,
    Arith,
    BoolOp,
    Compare,
    Const,
    Expr,
    Neg,
    Not,
    ParamRef,
    Pred,
    ValueKind,
)
from shared.program import count_lines_of_code

if TYPE_CHECKING:
    from shared.messages import SkillSpec

# ---------------------------------------------------------------- limits
MAX_PROGRAM_CHARS = 32_768
MAX_LINES = 1_000
MAX_STATEMENTS = 400  # every statement in every function
MAX_NODES = 1_000  # HET nodes after compilation
MAX_SYNTAX_DEPTH = 48  # nesting of the syntax tree, checked before anything recurses over it
MAX_BLOCK_DEPTH = 8  # if/for/while inside each other
MAX_EXPR_NODES = 64  # per condition
MAX_STRING_LITERAL = 256  # a string argument
MAX_DOCSTRING = 1_024
MAX_ABS_NUMBER = 1e9
MAX_NAME = 64
MAX_FUNCTIONS = 32  # composites, main not counted
MAX_PARAMS = 8
MAX_CALL_DEPTH = 8  # main -> composite -> composite ...
MAX_MONITORS = 16
MAX_LABELS = 64
MAX_LOOP_BOUND = 100
MAX_JUMP_BOUND = 50
MAX_HANDLER_RUNS = 20
DEFAULT_EVERY = 0.05
MIN_EVERY, MAX_EVERY = 0.01, 60.0
MAX_STEPS = 10_000

CONTROL = frozenset({"jump", "label", "exit", "retry", "escalate"})
RESERVED = CONTROL | {"main", "monitor", "handler", "bounded", "range"}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_UNIFY: dict[tuple[str, str], str] = {("object", "str"): "object", ("str", "object"): "object"}
_UNIFY |= {("float", "int"): "int", ("int", "float"): "int"}


def _err(node: ast.AST, message: str) -> ProgramParseError:
    return ProgramParseError(message, getattr(node, "lineno", 1) or 1, (getattr(node, "col_offset", 0) or 0) + 1)


def _is_docstring(stmt: ast.stmt) -> bool:
    return isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) and isinstance(stmt.value.value, str)


def _walk(root: ast.AST) -> Iterator[ast.AST]:
    """Every node under root, iteratively (ast.walk would do: it also runs an import statement on each call)."""
    stack = [root]
    while stack:
        node = stack.pop()
        yield node
        stack.extend(ast.iter_child_nodes(node))


def _callee(func: ast.expr) -> str:
    if isinstance(func, ast.Attribute):
        return "an attribute (no attribute access)"
    return f"a {type(func).__name__}"


def _value_kind(ptype: str) -> str:
    return {"object": "text", "str": "text", "float": "number", "int": "number", "bool": "bool"}.get(ptype, "any")


def _type_of_kind(kind: str) -> str:
    return {"text": "str", "number": "float", "bool": "bool", "object": "object", "pose": "object"}[kind]


# ---------------------------------------------------------------- pre-checks
def _check_size(text: str) -> None:
    if len(text) > MAX_PROGRAM_CHARS:
        line = text.count("\n", 0, MAX_PROGRAM_CHARS) + 1
        col = MAX_PROGRAM_CHARS - text.rfind("\n", 0, MAX_PROGRAM_CHARS)
        raise ProgramParseError(f"program is longer than {MAX_PROGRAM_CHARS} characters", line, col)
    lines = text.count("\n") + 1
    if lines > MAX_LINES:
        raise ProgramParseError(f"program has more than {MAX_LINES} lines", MAX_LINES + 1, 1)


def _parse(text: str) -> ast.Module:
    try:
        return ast.parse(text, mode="exec")
    except SyntaxError as exc:
        raise ProgramParseError(f"syntax error: {exc.msg}", exc.lineno or 1, exc.offset or 1) from None
    except (RecursionError, MemoryError):
        # the parser's own stack limits: deeply nested expressions (MemoryError carries no message)
        raise ProgramParseError("program is nested too deeply to parse", 1, 1) from None
    except ValueError as exc:
        raise ProgramParseError(f"program cannot be parsed: {exc}", 1, 1) from None


def _check_shape(tree: ast.Module) -> None:
    """Depth, statement count and literal sizes, iteratively (nothing below may recurse deeper than this allows)."""
    stack: list[tuple[ast.AST, int]] = [(tree, 0)]
    statements: list[ast.stmt] = []
    while stack:
        node, depth = stack.pop()
        if depth > MAX_SYNTAX_DEPTH:
            raise _err(node, f"nested more than {MAX_SYNTAX_DEPTH} levels deep")
        if isinstance(node, ast.stmt):
            statements.append(node)
        if isinstance(node, ast.Constant):
            v = node.value
            if isinstance(v, str) and len(v) > MAX_DOCSTRING:
                raise _err(node, f"string literal longer than {MAX_DOCSTRING} characters")
            if isinstance(v, (bytes, complex)) or v is Ellipsis:
                raise _err(node, f"{type(v).__name__} literals are not allowed")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    if len(statements) > MAX_STATEMENTS:
        statements.sort(key=lambda st: (st.lineno, st.col_offset))
        raise _err(statements[MAX_STATEMENTS], f"the program has more than {MAX_STATEMENTS} statements")


def _comments(text: str) -> dict[int, str]:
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


# ---------------------------------------------------------------- the compiler
@dataclass
class _Scope:
    name: str
    role: str  # "main", "composite", "handler"
    params: dict[str, str] = field(default_factory=dict)  # name -> ParamType, inferred from use
    loops: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class _PendingJump:
    node_id: str
    label: str
    scope: _Scope
    where: ast.AST


class _Compiler:
    def __init__(self, text: str, skills: Sequence[SkillSpec], objects: Sequence[str] | None) -> None:
        self.specs = {s.name: s for s in skills}
        self.objects = list(objects) if objects is not None else None
        self.comments = _comments(text)
        self.nodes: dict[str, dict[str, Any]] = {}
        self.functions: dict[str, FunctionSpec] = {}
        self.composite_defs: dict[str, ast.FunctionDef] = {}
        self.monitor_names: set[str] = set()
        self.top_names: set[str] = set()
        self.labels: dict[str, tuple[str, str]] = {}  # name -> (node id, scope name)
        self.jumps: list[_PendingJump] = []
        self.start_labels: dict[str, str] = {}  # function name -> implicit LabelNode id
        self.counter = 0

    # ------------------------------------------------------------ nodes
    def new(self, kind: str, where: ast.AST | None, **fields: Any) -> str:
        self.counter += 1
        if self.counter > MAX_NODES:
            raise _err(where or ast.Pass(), f"the program compiles to more than {MAX_NODES} nodes")
        node_id = f"n{self.counter}"
        line = getattr(where, "lineno", 0) if where is not None else 0
        col = getattr(where, "col_offset", -1) + 1 if where is not None else 0
        self.nodes[node_id] = {"kind": kind, "id": node_id, "line": line, "col": col, "next": None, **fields}
        return node_id

    def patch(self, tails: list[tuple[str, str]], target: str | None) -> None:
        for node_id, slot in tails:
            self.nodes[node_id][slot] = target

    # ------------------------------------------------------------ literals and types
    def literal(self, node: ast.expr, max_len: int = MAX_STRING_LITERAL) -> ArgLiteral:
        if isinstance(node, ast.Constant) and node.value is None:
            raise _err(node, "None is not a value here")
        value_node, negate = node, False
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            value_node, negate = node.operand, isinstance(node.op, ast.USub)
            if not (isinstance(value_node, ast.Constant) and type(value_node.value) in (int, float)):
                raise _err(node, "only a number can be negated")
        if not isinstance(value_node, ast.Constant) or type(value_node.value) not in (str, int, float, bool):
            raise _err(node, f"arguments must be literals (strings, numbers, True/False), not {type(node).__name__}")
        v = cast(ArgLiteral, value_node.value)
        if isinstance(v, str):
            if len(v) > max_len:
                raise _err(node, f"string literal longer than {max_len} characters")
            return v
        if isinstance(v, bool):
            return v
        if not math.isfinite(v) or abs(v) > MAX_ABS_NUMBER:
            raise _err(node, f"number out of range (finite, at most {MAX_ABS_NUMBER:g} in size)")
        return -v if negate else v

    def int_literal(self, node: ast.expr, what: str, lo: int, hi: int) -> int:
        v = self.literal(node)
        if isinstance(v, bool) or not isinstance(v, int):
            raise _err(node, f"{what} must be an integer literal")
        if not lo <= v <= hi:
            raise _err(node, f"{what} must be between {lo} and {hi}, not {v}")
        return v

    def coerce(self, value: ArgLiteral, ptype: str, pname: str, node: ast.AST) -> ArgLiteral:
        if ptype == "any":
            return value
        if ptype in ("object", "str"):
            if not isinstance(value, str):
                raise _err(node, f"parameter {pname!r} must be a string")
            if ptype == "object":
                self.check_object(value, node)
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

    def check_object(self, name: str, node: ast.AST) -> None:
        if self.objects is not None and name not in self.objects:
            known = ", ".join(self.objects) or "none"
            raise _err(node, f"unknown object {name!r} (objects in the scene: {known})")

    def constrain(self, scope: _Scope, name: str, ptype: str, node: ast.AST) -> None:
        current = scope.params[name]
        if current == "any" or current == ptype or ptype == "any":
            scope.params[name] = ptype if current == "any" else current
            return
        unified = _UNIFY.get((current, ptype))
        if unified is None:
            raise _err(node, f"parameter {name!r} is used as {current} and as {ptype}")
        scope.params[name] = unified

    def argument(self, node: ast.expr, ptype: str, pname: str, scope: _Scope) -> ArgValue:
        if isinstance(node, ast.Starred):
            raise _err(node, "*args are not allowed")
        if isinstance(node, ast.Name) and node.id in scope.params:
            self.constrain(scope, node.id, ptype, node)
            return ParamRef(name=node.id)
        return self.coerce(self.literal(node), ptype, pname, node)

    def bind(
        self, call: ast.Call, name: str, params: Sequence[tuple[str, str, bool]], scope: _Scope
    ) -> dict[str, ArgValue]:
        """Arguments of a skill or composite call, by parameter name, in parameter order."""
        if len(call.args) > len(params):
            raise _err(call, f"{name}() takes {len(params)} arguments, {len(call.args)} given")
        args: dict[str, ArgValue] = {}
        for (pname, ptype, _), arg in zip(params, call.args, strict=False):
            args[pname] = self.argument(arg, ptype, pname, scope)
        by_name = {p[0]: p for p in params}
        for kw in call.keywords:
            if kw.arg is None:
                raise _err(kw.value, "**kwargs are not allowed")
            named = by_name.get(kw.arg)
            if named is None:
                raise _err(kw.value, f"{name}() has no parameter {kw.arg!r}")
            if kw.arg in args:
                raise _err(kw.value, f"{name}() got parameter {kw.arg!r} twice")
            args[kw.arg] = self.argument(kw.value, named[1], named[0], scope)
        missing = [p[0] for p in params if p[2] and p[0] not in args]
        if missing:
            raise _err(call, f"{name}() is missing {', '.join(missing)}")
        return {p[0]: args[p[0]] for p in params if p[0] in args}

    # ------------------------------------------------------------ expressions
    def condition(self, node: ast.expr, scope: _Scope) -> Expr:
        budget = [MAX_EXPR_NODES]
        expr, kind = self.expr(node, scope, budget)
        if kind == "any" and isinstance(expr, ParamRef):
            self.constrain(scope, expr.name, "bool", node)
        elif kind != "bool":
            raise _err(node, f"a condition must be true or false, not a {kind}")
        return expr

    def expect(self, node: ast.expr, want: str, scope: _Scope, budget: list[int]) -> Expr:
        expr, kind = self.expr(node, scope, budget)
        if kind == "any" and isinstance(expr, ParamRef):
            self.constrain(scope, expr.name, _type_of_kind(want), node)
            return expr
        if kind != want:
            raise _err(node, f"expected a {want}, not a {kind}")
        return expr

    def expr(self, node: ast.expr, scope: _Scope, budget: list[int]) -> tuple[Expr, str]:
        budget[0] -= 1
        if budget[0] < 0:
            raise _err(node, f"condition has more than {MAX_EXPR_NODES} parts")
        if isinstance(node, ast.Constant):
            v = self.literal(node)
            if isinstance(v, bool):
                return Const(value=v), "bool"
            if isinstance(v, str):
                return Const(value=v), "text"
            return Const(value=float(v)), "number"
        if isinstance(node, ast.Name):
            if node.id in scope.params:
                return ParamRef(name=node.id), _value_kind(scope.params[node.id])
            if node.id in PREDICATES or node.id in self.specs or node.id in self.monitor_names:
                raise _err(node, f"{node.id} is not a value: call it, {node.id}(...)")
            raise _err(node, f"unknown name {node.id!r}")
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.Not):
                return Not(operand=self.expect(node.operand, "bool", scope, budget)), "bool"
            if isinstance(node.op, ast.USub):
                if isinstance(node.operand, ast.Constant) and type(node.operand.value) in (int, float):
                    return Const(value=-float(cast(float, self.literal(node.operand)))), "number"
                return Neg(operand=self.expect(node.operand, "number", scope, budget)), "number"
            if isinstance(node.op, ast.UAdd):
                return self.expect(node.operand, "number", scope, budget), "number"
            raise _err(node, "the ~ operator is not allowed")
        if isinstance(node, ast.BoolOp):
            op = "and" if isinstance(node.op, ast.And) else "or"
            return BoolOp(op=op, values=[self.expect(v, "bool", scope, budget) for v in node.values]), "bool"
        if isinstance(node, ast.Compare):
            return self.compare(node, scope, budget), "bool"
        if isinstance(node, ast.BinOp):
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
            arith = ops.get(type(node.op))
            if arith is None:
                raise _err(node, f"only + - * / are allowed, not {type(node.op).__name__}")
            left = self.expect(node.left, "number", scope, budget)
            right = self.expect(node.right, "number", scope, budget)
            return Arith(op=arith, left=left, right=right), "number"  # type: ignore[arg-type]
        if isinstance(node, ast.Call):
            return self.predicate(node, scope, budget)
        if isinstance(node, ast.Attribute):
            raise _err(node, "attribute access is not allowed")
        if isinstance(node, ast.Subscript):
            raise _err(node, "indexing is not allowed (use x(), y(), z() for a pose's coordinates)")
        raise _err(node, f"{type(node).__name__} is not allowed in a condition")

    def compare(self, node: ast.Compare, scope: _Scope, budget: list[int]) -> Compare:
        names = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
        ops: list[str] = []
        for op in node.ops:
            sym = names.get(type(op))
            if sym is None:
                raise _err(node, f"comparison {type(op).__name__} is not allowed (use < <= > >= == !=)")
            ops.append(sym)
        operands = [node.left, *node.comparators]
        compiled = [self.expr(o, scope, budget) for o in operands]
        for i, sym in enumerate(ops):
            (a, ka), (b, kb) = compiled[i], compiled[i + 1]
            want = "number" if sym not in ("==", "!=") else (ka if ka != "any" else kb)
            if want == "pose":
                raise _err(operands[i], "poses cannot be compared; use distance() or near()")
            for e, k, where in ((a, ka, operands[i]), (b, kb, operands[i + 1])):
                if k == "any" and want != "any" and isinstance(e, ParamRef):
                    self.constrain(scope, e.name, _type_of_kind(want), where)
                elif want != "any" and k not in (want, "any"):
                    raise _err(where, f"cannot compare a {k} with {sym} here (expected a {want})")
        return Compare(
            left=compiled[0][0],
            ops=ops,  # type: ignore[arg-type]
            comparators=[c[0] for c in compiled[1:]],
        )

    def predicate(self, node: ast.Call, scope: _Scope, budget: list[int]) -> tuple[Expr, str]:
        if not isinstance(node.func, ast.Name):
            raise _err(node, f"only predicates can be called in a condition, not {_callee(node.func)}")
        name = node.func.id
        spec = PREDICATES.get(name)
        if spec is None:
            if name in self.specs or name in self.composite_defs:
                raise _err(node, f"{name} is a skill: skill calls are steps, not part of a condition")
            if name == "bounded":
                raise _err(node, "bounded(cond, N) is only for a while condition")
            raise _err(node, f"unknown predicate {name!r} (predicates: {', '.join(PREDICATES)})")
        if len(node.args) > len(spec.args):
            raise _err(node, f"{name}() takes {len(spec.args)} arguments, {len(node.args)} given")
        given: dict[str, ast.expr] = {}
        for pa, arg in zip(spec.args, node.args, strict=False):
            if isinstance(arg, ast.Starred):
                raise _err(arg, "*args are not allowed")
            given[pa.name] = arg
        by_name = {pa.name: pa for pa in spec.args}
        for kw in node.keywords:
            if kw.arg is None:
                raise _err(kw.value, "**kwargs are not allowed")
            if kw.arg not in by_name:
                raise _err(kw.value, f"{name}() has no parameter {kw.arg!r}")
            if kw.arg in given:
                raise _err(kw.value, f"{name}() got parameter {kw.arg!r} twice")
            given[kw.arg] = kw.value
        args: list[Expr] = []
        for pa in spec.args:
            given_arg = given.get(pa.name)
            if given_arg is None:
                if pa.required:
                    raise _err(node, f"{name}() is missing {pa.name}")
                args.append(Const(value=pa.default if pa.default is not None else ""))
                continue
            args.append(self.pred_arg(given_arg, pa.kind, f"{name}() {pa.name}", scope, budget))
        return Pred(name=name, args=args), spec.returns

    def pred_arg(self, arg: ast.expr, kind: str, what: str, scope: _Scope, budget: list[int]) -> Expr:
        if kind in ("object", "text") or (kind == "pose" and not isinstance(arg, ast.Call)):
            # an object (or text) is a string literal or a parameter; an object where a pose goes means its pose
            if isinstance(arg, ast.Name) and arg.id in scope.params:
                self.constrain(scope, arg.id, "str" if kind == "text" else "object", arg)
                obj: Expr = ParamRef(name=arg.id)
            elif isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                text = cast(str, self.literal(arg))
                if kind != "text":
                    self.check_object(text, arg)
                obj = Const(value=text)
            else:
                raise _err(arg, f"{what} must be {'a string' if kind == 'text' else 'an object name'}")
            budget[0] -= 1
            return Pred(name="pose", args=[obj]) if kind == "pose" else obj
        return self.expect(arg, kind, scope, budget)

    # ------------------------------------------------------------ statements
    def block(
        self, stmts: Sequence[ast.stmt], scope: _Scope, depth: int
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        """Compile a block: its first node id, the open `next` slots of its last nodes, whether it ends in a jump."""
        head: str | None = None
        tails: list[tuple[str, str]] = []
        ended: ast.stmt | None = None
        for stmt in stmts:
            if _is_docstring(stmt) or isinstance(stmt, ast.Pass):
                continue
            if ended is not None:
                raise _err(stmt, "unreachable: nothing runs after jump, break, continue, exit, retry or escalate")
            first, open_slots, terminal = self.statement(stmt, scope, depth)
            if first is None:
                continue
            if head is None:
                head = first
            else:
                self.patch(tails, first)
            tails = open_slots
            if terminal:
                ended = stmt
        return head, tails, ended is not None

    def statement(self, stmt: ast.stmt, scope: _Scope, depth: int) -> tuple[str | None, list[tuple[str, str]], bool]:
        """(first node, open slots, ends the block)."""
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call):
            return self.call_statement(stmt, stmt.value, scope)
        if isinstance(stmt, ast.If):
            return self.if_statement(stmt, scope, depth)
        if isinstance(stmt, (ast.For, ast.While)):
            return self.loop(stmt, scope, depth)
        if isinstance(stmt, (ast.Break, ast.Continue)):
            if not scope.loops:
                raise _err(stmt, f"{'break' if isinstance(stmt, ast.Break) else 'continue'} outside a loop")
            loop = scope.loops[-1]
            if isinstance(stmt, ast.Continue):
                nid = self.new("jump", stmt, target=loop["head"], role="continue")
            else:
                nid = self.new("jump", stmt, target="", role="break")
                loop["breaks"].append(nid)
            return nid, [], True
        if isinstance(stmt, ast.Expr):
            raise _err(stmt, f"a statement must be a skill call, not {type(stmt.value).__name__}")
        if isinstance(stmt, ast.Return):
            raise _err(stmt, "return is only for monitors; use exit() to end the program")
        if isinstance(stmt, (ast.Import, ast.ImportFrom)):
            raise _err(stmt, "imports are not allowed")
        if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            raise _err(stmt, "functions are defined at the top level only")
        if isinstance(stmt, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            raise _err(stmt, "assignments are not allowed (a program has no variables)")
        raise _err(stmt, f"{type(stmt).__name__} statements are not allowed")

    def describe(self, nid: str, stmt: ast.AST) -> None:
        data = self.nodes[nid]
        comment = self.comments.get(getattr(stmt, "lineno", 0))
        if comment:
            data["description"] = comment

    def call_statement(
        self, stmt: ast.Expr, call: ast.Call, scope: _Scope
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        if not isinstance(call.func, ast.Name):
            raise _err(call, f"only skills can be called by name, not {_callee(call.func)}")
        name = call.func.id
        if name in CONTROL:
            return self.control(stmt, call, name, scope)
        if name in self.specs:
            spec = self.specs[name]
            params: list[tuple[str, str, bool]] = [(p.name, p.type, p.required) for p in spec.params]
            nid = self.new("skill", stmt, skill=name, args=self.bind(call, name, params, scope))
        elif name in self.functions:
            f = self.functions[name]
            params = [(p.name, p.type, True) for p in f.params]
            nid = self.new("call", stmt, function=name, args=self.bind(call, name, params, scope))
        elif name in PREDICATES:
            raise _err(call, f"{name}() is a predicate: use it in an if/while condition or a monitor, not as a step")
        elif name in self.monitor_names:
            raise _err(call, f"{name} is a monitor: the executor runs it, a program does not call it")
        elif name == "main":
            raise _err(call, "main() cannot be called; jump('main') starts it over")
        elif name in ("bounded", "range"):
            raise _err(call, f"{name}() is only allowed in a loop header")
        else:
            raise _err(call, f"unknown skill {name!r} (skills: {', '.join(sorted(self.specs))})")
        self.describe(nid, stmt)
        return nid, [(nid, "next")], False

    def control(
        self, stmt: ast.Expr, call: ast.Call, name: str, scope: _Scope
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        for a in call.args:
            if isinstance(a, ast.Starred):
                raise _err(a, "*args are not allowed")
        kwargs = {kw.arg: kw.value for kw in call.keywords}
        if None in kwargs:
            raise _err(call, "**kwargs are not allowed")
        allowed = {"jump": ({"label", "max_jumps"}, 2), "label": ({"name"}, 1), "escalate": ({"reason"}, 1)}
        names, most = allowed.get(name, (set(), 0))
        if len(call.args) > most:
            raise _err(call, f"{name}() takes {most} arguments, {len(call.args)} given")
        for k, v in kwargs.items():
            if k not in names:
                raise _err(v, f"{name}() has no parameter {k!r}")
        positional = {"jump": ["label", "max_jumps"], "label": ["name"], "escalate": ["reason"]}.get(name, [])
        argv: dict[str, ast.expr] = dict(zip(positional, call.args, strict=False))
        for k, v in kwargs.items():
            if k in argv:
                raise _err(v, f"{name}() got parameter {k!r} twice")
            argv[cast(str, k)] = v
        if name == "exit":
            nid = self.new("exit", stmt)
            return nid, [], True
        if name == "retry":
            if scope.role != "handler":
                raise _err(call, "retry() is only allowed in a @handler")
            nid = self.new("retry", stmt)
            return nid, [], True
        if name == "escalate":
            reason = self.literal(argv["reason"]) if "reason" in argv else ""
            if not isinstance(reason, str):
                raise _err(argv["reason"], "escalate() takes a reason string")
            nid = self.new("escalate", stmt, reason=reason)
            self.describe(nid, stmt)
            return nid, [], True
        key = "label" if name == "jump" else "name"
        if key not in argv:
            raise _err(call, f"{name}() needs a label name")
        label = self.label_name(argv[key])
        if name == "label":
            if label in self.labels:
                raise _err(argv[key], f"label {label!r} is defined twice")
            if label in self.top_names:
                raise _err(argv[key], f"label {label!r} has the name of a function")
            if len(self.labels) >= MAX_LABELS:
                raise _err(call, f"more than {MAX_LABELS} labels")
            nid = self.new("label", stmt, name=label, scope=scope.name)
            self.describe(nid, stmt)
            self.labels[label] = (nid, scope.name)
            return nid, [(nid, "next")], False
        bound = DEFAULT_JUMP_BOUND
        if "max_jumps" in argv:
            bound = self.int_literal(argv["max_jumps"], "max_jumps", 1, MAX_JUMP_BOUND)
        nid = self.new("jump", stmt, target="", label=label, role="jump", max_jumps=bound)
        self.describe(nid, stmt)
        self.jumps.append(_PendingJump(nid, label, scope, argv[key]))
        return nid, [], True

    def label_name(self, node: ast.expr) -> str:
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)):
            raise _err(node, "a label name is a string literal")
        if not _NAME.match(node.value) or len(node.value) > MAX_NAME:
            raise _err(node, f"label {node.value[:MAX_NAME]!r} is not a name (letters, digits, _; at most {MAX_NAME})")
        return node.value

    def if_statement(self, stmt: ast.If, scope: _Scope, depth: int) -> tuple[str | None, list[tuple[str, str]], bool]:
        if depth >= MAX_BLOCK_DEPTH:
            raise _err(stmt, f"if/for/while nested more than {MAX_BLOCK_DEPTH} deep")
        cond = self.condition(stmt.test, scope)
        nid = self.new("if", stmt, cond=cond, then=None, orelse=None)
        self.describe(nid, stmt)
        then_head, then_tails, then_ends = self.block(stmt.body, scope, depth + 1)
        else_head, else_tails, else_ends = self.block(stmt.orelse, scope, depth + 1)
        self.nodes[nid]["then"] = then_head
        self.nodes[nid]["orelse"] = else_head
        # an IF whose branches both end in jump/exit/... does not fall through (its `next` is only the join)
        falls_through = not (then_ends and else_ends)
        return nid, [(nid, "next"), *then_tails, *else_tails], not falls_through

    def loop(
        self, stmt: ast.For | ast.While, scope: _Scope, depth: int
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        if depth >= MAX_BLOCK_DEPTH:
            raise _err(stmt, f"if/for/while nested more than {MAX_BLOCK_DEPTH} deep")
        if stmt.orelse:
            raise _err(stmt.orelse[0], "loops have no else")
        if isinstance(stmt, ast.For):
            if not isinstance(stmt.target, ast.Name):
                raise _err(stmt.target, "a for loop is `for _ in range(N):`")
            it = stmt.iter
            if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range"):
                raise _err(it, "a for loop iterates over range(N) only, N a literal")
            if len(it.args) != 1 or it.keywords:
                raise _err(it, "range() takes one literal argument here: range(N)")
            bound = self.int_literal(it.args[0], "the loop count", 1, MAX_LOOP_BOUND)
            cond: Expr = Const(value=True)
            loop = LoopBound(max_iterations=bound, on_bound="exit_loop", source="for")
        else:
            test, bound = stmt.test, DEFAULT_WHILE_BOUND
            if isinstance(test, ast.Call) and isinstance(test.func, ast.Name) and test.func.id == "bounded":
                if test.keywords and any(k.arg != "max_iterations" for k in test.keywords):
                    raise _err(test, "bounded() takes (condition, max_iterations)")
                parts = [*test.args, *(k.value for k in test.keywords)]
                if len(parts) != 2 or any(isinstance(p, ast.Starred) for p in parts):
                    raise _err(test, "bounded() takes (condition, max_iterations)")
                test = parts[0]
                bound = self.int_literal(parts[1], "max_iterations", 1, MAX_LOOP_BOUND)
            cond = self.condition(test, scope)
            loop = LoopBound(max_iterations=bound, on_bound="anomaly", source="while")
        head = self.new("if", stmt, cond=cond, then=None, orelse=None, loop=loop)
        self.describe(head, stmt)
        info: dict[str, Any] = {"head": head, "breaks": []}
        scope.loops.append(info)
        try:
            body_head, body_tails, _ = self.block(stmt.body, scope, depth + 1)
        finally:
            scope.loops.pop()
        if body_head is None:
            raise _err(stmt, "the loop body has no steps")
        self.nodes[head]["then"] = body_head
        if body_tails:
            back = self.new("jump", stmt, target=head, role="loop", description="loop")
            self.patch(body_tails, back)
        if info["breaks"]:
            end = self.new("label", stmt, name=f"{head}_end", scope=scope.name, implicit=True)
            self.nodes[end]["description"] = "end of loop"
            self.nodes[head]["next"] = end
            for b in info["breaks"]:
                self.nodes[b]["target"] = end
            return head, [(end, "next")], False
        return head, [(head, "next")], False

    # ------------------------------------------------------------ top level
    def signature(self, fn: ast.FunctionDef) -> list[str]:
        a = fn.args
        if a.posonlyargs or a.vararg or a.kwarg or a.kwonlyargs or a.defaults or a.kw_defaults:
            raise _err(fn, f"{fn.name}() takes plain parameters only (no defaults, *args, **kwargs)")
        if getattr(fn, "type_params", None):
            raise _err(fn, "type parameters are not allowed")
        if len(a.args) > MAX_PARAMS:
            raise _err(fn, f"{fn.name}() has more than {MAX_PARAMS} parameters")
        names = []
        for arg in a.args:
            if arg.arg in RESERVED or arg.arg.startswith("__"):
                raise _err(arg, f"{arg.arg!r} cannot be a parameter name")
            names.append(arg.arg)
        return names

    def function(self, fn: ast.FunctionDef, role: str) -> tuple[str | None, list[tuple[str, str]], bool, _Scope]:
        params = self.signature(fn)
        if role != "composite" and params:
            raise _err(fn, f"{fn.name}() takes no arguments")
        scope = _Scope(name=fn.name, role=role, params=dict.fromkeys(params, "any"))
        head: str | None = None
        if fn.name in self.start_labels:
            head = self.new("label", fn, name=fn.name, scope=fn.name, implicit=True)
            self.nodes[head]["description"] = f"start of {fn.name}"
            self.labels[fn.name] = (head, fn.name)
            self.start_labels[fn.name] = head
        body_head, tails, ends = self.block(fn.body, scope, 0)
        if head is None:
            head = body_head
        else:
            self.nodes[head]["next"] = body_head
        return head, tails, ends, scope


def _decorator(fn: ast.FunctionDef) -> tuple[str, ast.expr | None]:
    if not fn.decorator_list:
        return "", None
    if len(fn.decorator_list) > 1:
        raise _err(fn.decorator_list[1], "one decorator at most: @monitor(...) or @handler(...)")
    d = fn.decorator_list[0]
    base = d.func if isinstance(d, ast.Call) else d
    if isinstance(base, ast.Name) and base.id in ("monitor", "handler"):
        return base.id, d
    raise _err(d, "the only decorators are @monitor(every=...) and @handler(monitor)")


def _call_graph(defs: dict[str, ast.FunctionDef]) -> dict[str, list[str]]:
    graph: dict[str, list[str]] = {}
    for name, fn in defs.items():
        called: list[str] = []
        for node in _walk(fn):
            is_call = isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in defs
            if is_call and node.func.id not in called:  # type: ignore[attr-defined]
                called.append(node.func.id)  # type: ignore[attr-defined]
        graph[name] = called
    return graph


def _order(graph: dict[str, list[str]], defs: dict[str, ast.FunctionDef]) -> list[str]:
    """Callees before callers (source order otherwise); recursion and too-deep call chains are errors."""
    order: list[str] = []
    depth: dict[str, int] = {}
    state: dict[str, int] = {}  # 1 visiting, 2 done

    def visit(name: str, chain: list[str]) -> int:
        if state.get(name) == 2:
            return depth[name]
        if state.get(name) == 1:
            cycle = " -> ".join([*chain[chain.index(name) :], name])
            raise _err(defs[chain[-1]], f"composites cannot call themselves: {cycle}")
        state[name] = 1
        d = 1 + max((visit(c, [*chain, name]) for c in graph[name]), default=0)
        if d > MAX_CALL_DEPTH:
            raise _err(defs[name], f"composite calls nested more than {MAX_CALL_DEPTH} deep")
        state[name], depth[name] = 2, d
        order.append(name)
        return d

    for name in defs:
        visit(name, [])
    return order


def _jump_labels(fn: ast.FunctionDef) -> set[str]:
    out = set()
    for node in _walk(fn):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id == "jump"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            out.add(node.args[0].value)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "jump":
            out.update(
                kw.value.value
                for kw in node.keywords
                if kw.arg == "label" and isinstance(kw.value, ast.Constant) and isinstance(kw.value.value, str)
            )
    return out


def parse_het(text: str, skills: Sequence[SkillSpec], objects: Sequence[str] | None = None) -> HetProgram:
    """Parse and validate a program against the skill registry and the scene's objects (None: any name).

    Raises:
        ProgramParseError: with the line and column (1-based) of the first problem.
    """
    _check_size(text)
    tree = _parse(text)
    _check_shape(tree)
    c = _Compiler(text, skills, objects)

    defs: list[tuple[ast.FunctionDef, str, ast.expr | None]] = []
    seen: dict[str, ast.FunctionDef] = {}
    for stmt in tree.body:
        if _is_docstring(stmt):
            continue
        if not isinstance(stmt, ast.FunctionDef):
            what = "imports are not allowed" if isinstance(stmt, (ast.Import, ast.ImportFrom)) else "only def"
            raise _err(
                stmt,
                f"{what}: a program is top-level functions (def main(): and optional composites, "
                "@monitor and @handler functions)",
            )
        if stmt.name in seen:
            raise _err(stmt, f"{stmt.name}() is defined twice")
        if stmt.name != "main" and (stmt.name in RESERVED or stmt.name in PREDICATES or stmt.name in c.specs):
            raise _err(stmt, f"the name {stmt.name!r} is taken by a skill, predicate or keyword")
        if stmt.name.startswith("__"):
            raise _err(stmt, "names starting with __ are not allowed")
        if len(stmt.name) > MAX_NAME:
            raise _err(stmt, f"function name longer than {MAX_NAME} characters")
        seen[stmt.name] = stmt
        role, deco = _decorator(stmt)
        if stmt.name == "main" and role:
            raise _err(stmt, "main() takes no decorators")
        defs.append((stmt, role or ("main" if stmt.name == "main" else "composite"), deco))
    if "main" not in seen:
        raise ProgramParseError("the program has no def main():", 1, 1)

    composites = {fn.name: fn for fn, role, _ in defs if role == "composite"}
    if len(composites) > MAX_FUNCTIONS:
        raise _err(list(composites.values())[MAX_FUNCTIONS], f"more than {MAX_FUNCTIONS} composite functions")
    c.composite_defs = composites
    c.top_names = set(seen)
    monitors_src = [(fn, d) for fn, role, d in defs if role == "monitor"]
    if len(monitors_src) > MAX_MONITORS:
        raise _err(monitors_src[MAX_MONITORS][0], f"more than {MAX_MONITORS} monitors")
    c.monitor_names = {fn.name for fn, _ in monitors_src}

    # jump("f") from inside f (or jump("main") from a handler) targets f's start: give f a start label
    for fn, role, _ in defs:
        for target in _jump_labels(fn):
            if target == fn.name or (role == "handler" and target == "main"):
                c.start_labels[target] = ""

    monitors = [_monitor(c, fn, d) for fn, d in monitors_src]

    order = _order(_call_graph(composites), composites)
    for name in order:
        fn = composites[name]
        head, _, _, scope = c.function(fn, "composite")
        if head is None:
            raise _err(fn, f"{name}() has no steps")
        c.functions[name] = FunctionSpec(
            name=name,
            params=[FunctionParam(name=p, type=cast(ParamType, t)) for p, t in scope.params.items()],
            entry=head,
            description=_docstring(fn),
            line=fn.lineno,
        )
    handlers: dict[str, HandlerSpec] = {}
    for fn, role, deco in defs:
        if role == "main":
            head, _, _, _ = c.function(fn, "main")
            if head is None:
                raise _err(fn, "main() has no steps")
            c.functions["main"] = FunctionSpec(name="main", entry=head, description=_docstring(fn), line=fn.lineno)
        elif role == "handler":
            monitor, runs = _handler_args(c, fn, deco)
            if monitor in handlers:
                raise _err(fn, f"monitor {monitor!r} has two handlers")
            head, tails, ends, _ = c.function(fn, "handler")
            if not ends:  # falling off the end of a handler retries the interrupted node
                implicit = c.new("retry", fn, implicit=True, description="retry() (implicit)")
                c.patch(tails, implicit)
                head = head or implicit
            handlers[monitor] = HandlerSpec(
                name=fn.name, monitor=monitor, entry=head, max_runs=runs, description=_docstring(fn), line=fn.lineno
            )

    for j in c.jumps:
        found = c.labels.get(j.label)
        if found is None:
            known = ", ".join(sorted(c.labels)) or "none"
            raise _err(j.where, f"jump target {j.label!r} is not a label (labels: {known})")
        node_id, label_scope = found
        ok = label_scope == j.scope.name or (j.scope.role == "handler" and label_scope == "main")
        if not ok:
            raise _err(j.where, f"jump({j.label!r}) leaves {j.scope.name}(): a jump stays in its function")
        c.nodes[j.node_id]["target"] = node_id

    functions = {n: c.functions[n] for n in [*order, "main"]}
    for data in c.nodes.values():  # T of every node: its line's comment, else the statement itself
        if not data.get("description"):
            data["description"] = default_description(_NODE_TYPES[data["kind"]].model_validate(data))
    try:
        program = HetProgram.model_validate(
            {
                "nodes": c.nodes,
                "functions": functions,
                "monitors": monitors,
                "handlers": handlers,
                "labels": {name: nid for name, (nid, _) in c.labels.items()},
                "lines_of_code": count_lines_of_code(text),
                "max_steps": MAX_STEPS,
            }
        )
        validate(program)
    except ValueError as exc:  # a compiler bug, never the program's fault; still a clean error
        raise ProgramParseError(f"internal error building the tree: {exc}", 1, 1) from None
    return program


_NODE_TYPES: dict[str, type[Node]] = {
    "skill": SkillNode,
    "call": CallNode,
    "if": IfNode,
    "jump": JumpNode,
    "label": LabelNode,
    "exit": ExitNode,
    "retry": RetryNode,
    "escalate": EscalateNode,
}


def _docstring(fn: ast.FunctionDef) -> str:
    if fn.body and _is_docstring(fn.body[0]):
        return str(cast(ast.Constant, cast(ast.Expr, fn.body[0]).value).value).strip()[:MAX_DOCSTRING]
    return ""


def _monitor(c: _Compiler, fn: ast.FunctionDef, deco: ast.expr | None) -> MonitorSpec:
    if c.signature(fn):
        raise _err(fn, f"monitor {fn.name}() takes no arguments")
    every: float = DEFAULT_EVERY
    if isinstance(deco, ast.Call):
        args = [*deco.args, *(k.value for k in deco.keywords)]
        if len(args) > 1 or any(k.arg != "every" for k in deco.keywords):
            raise _err(deco, "@monitor takes one argument: every=<seconds>")
        if args:
            v = c.literal(args[0])
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not MIN_EVERY <= v <= MAX_EVERY:
                raise _err(args[0], f"every must be a number of seconds between {MIN_EVERY} and {MAX_EVERY}")
            every = float(v)
    body = [s for s in fn.body if not _is_docstring(s)]
    if len(body) != 1 or not isinstance(body[0], ast.Return) or body[0].value is None:
        raise _err(body[0] if body else fn, f"a monitor's body is one `return <condition>`; {fn.name}() is not")
    scope = _Scope(name=fn.name, role="monitor")
    cond = c.condition(body[0].value, scope)
    return MonitorSpec(name=fn.name, every=every, cond=cond, description=_docstring(fn), line=fn.lineno)


def _handler_args(c: _Compiler, fn: ast.FunctionDef, deco: ast.expr | None) -> tuple[str, int]:
    if not isinstance(deco, ast.Call) or not deco.args or len(deco.args) > 1:
        raise _err(deco or fn, "@handler takes the monitor it handles: @handler(monitor_name)")
    target = deco.args[0]
    if isinstance(target, ast.Name):
        monitor = target.id
    elif isinstance(target, ast.Constant) and isinstance(target.value, str):
        monitor = target.value
    else:
        raise _err(target, "@handler takes a monitor's name")
    if monitor not in c.monitor_names:
        known = ", ".join(sorted(c.monitor_names)) or "none"
        raise _err(target, f"unknown monitor {monitor!r} (monitors: {known})")
    runs = DEFAULT_HANDLER_RUNS
    for kw in deco.keywords:
        if kw.arg != "max_runs":
            raise _err(kw.value, "@handler's only option is max_runs=N")
        runs = c.int_literal(kw.value, "max_runs", 1, MAX_HANDLER_RUNS)
    return monitor, runs


__all__ = [
    "DEFAULT_EVERY",
    "DEFAULT_HANDLER_RUNS",
    "DEFAULT_JUMP_BOUND",
    "DEFAULT_WHILE_BOUND",
    "MAX_BLOCK_DEPTH",
    "MAX_LOOP_BOUND",
    "MAX_MONITORS",
    "MAX_NODES",
    "MAX_PROGRAM_CHARS",
    "MAX_STATEMENTS",
    "Node",
    "ValueKind",
    "parse_het",
]
