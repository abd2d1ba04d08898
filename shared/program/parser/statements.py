"""Compiling statements into HET nodes: calls, control statements, if/elif/else, bounded for/while loops."""

from __future__ import annotations

import ast
from collections.abc import Sequence
from typing import Any, cast

from shared.program.expr import Const, Expr
from shared.program.parser.expressions import ExpressionCompiler
from shared.program.parser.limits import (
    CONTROL,
    MAX_BLOCK_DEPTH,
    MAX_JUMP_BOUND,
    MAX_LABELS,
    MAX_LOOP_BOUND,
    MAX_NAME,
    NAME_RE,
)
from shared.program.parser.source import (
    callee,
    err,
    is_docstring,
)
from shared.program.parser.state import PendingJump, Scope
from shared.program.predicates import PREDICATES
from shared.program.tree import (
    DEFAULT_JUMP_BOUND,
    DEFAULT_WHILE_BOUND,
    LoopBound,
)


class StatementCompiler(ExpressionCompiler):
    """Blocks and statements: skill and composite calls, control (jump, label, exit, retry, escalate), if, loops."""

    def block(
        self, stmts: Sequence[ast.stmt], scope: Scope, depth: int
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        """Compile a block: its first node id, the open `next` slots of its last nodes, whether it ends in a jump."""
        head: str | None = None
        tails: list[tuple[str, str]] = []
        ended: ast.stmt | None = None
        for stmt in stmts:
            if is_docstring(stmt) or isinstance(stmt, ast.Pass):
                continue
            if ended is not None:
                raise err(stmt, "unreachable: nothing runs after jump, break, continue, exit, retry or escalate")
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

    def statement(self, stmt: ast.stmt, scope: Scope, depth: int) -> tuple[str | None, list[tuple[str, str]], bool]:
        """(first node, open slots, ends the block)."""
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call):
            return self.call_statement(stmt, stmt.value, scope)
        if isinstance(stmt, ast.If):
            return self.if_statement(stmt, scope, depth)
        if isinstance(stmt, (ast.For, ast.While)):
            return self.loop(stmt, scope, depth)
        if isinstance(stmt, (ast.Break, ast.Continue)):
            if not scope.loops:
                raise err(stmt, f"{'break' if isinstance(stmt, ast.Break) else 'continue'} outside a loop")
            loop = scope.loops[-1]
            if isinstance(stmt, ast.Continue):
                nid = self.new("jump", stmt, target=loop["head"], role="continue")
            else:
                nid = self.new("jump", stmt, target="", role="break")
                loop["breaks"].append(nid)
            return nid, [], True
        if isinstance(stmt, ast.Expr):
            raise err(stmt, f"a statement must be a skill call, not {type(stmt.value).__name__}")
        if isinstance(stmt, ast.Return):
            raise err(stmt, "return is only for monitors; use exit() to end the program")
        if isinstance(stmt, (ast.Import, ast.ImportFrom)):
            raise err(stmt, "imports are not allowed")
        if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            raise err(stmt, "functions are defined at the top level only")
        if isinstance(stmt, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            raise err(stmt, "assignments are not allowed (a program has no variables)")
        raise err(stmt, f"{type(stmt).__name__} statements are not allowed")

    def describe(self, nid: str, stmt: ast.AST) -> None:
        data = self.nodes[nid]
        comment = self.comments.get(getattr(stmt, "lineno", 0))
        if comment:
            data["description"] = comment

    def call_statement(
        self, stmt: ast.Expr, call: ast.Call, scope: Scope
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        if not isinstance(call.func, ast.Name):
            raise err(call, f"only skills can be called by name, not {callee(call.func)}")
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
            raise err(call, f"{name}() is a predicate: use it in an if/while condition or a monitor, not as a step")
        elif name in self.monitor_names:
            raise err(call, f"{name} is a monitor: the executor runs it, a program does not call it")
        elif name == "main":
            raise err(call, "main() cannot be called; jump('main') starts it over")
        elif name in ("bounded", "range"):
            raise err(call, f"{name}() is only allowed in a loop header")
        else:
            raise err(call, f"unknown skill {name!r} (skills: {', '.join(sorted(self.specs))})")
        self.describe(nid, stmt)
        return nid, [(nid, "next")], False

    def control(
        self, stmt: ast.Expr, call: ast.Call, name: str, scope: Scope
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        for a in call.args:
            if isinstance(a, ast.Starred):
                raise err(a, "*args are not allowed")
        kwargs = {kw.arg: kw.value for kw in call.keywords}
        if None in kwargs:
            raise err(call, "**kwargs are not allowed")
        allowed = {"jump": ({"label", "max_jumps"}, 2), "label": ({"name"}, 1), "escalate": ({"reason"}, 1)}
        names, most = allowed.get(name, (set(), 0))
        if len(call.args) > most:
            raise err(call, f"{name}() takes {most} arguments, {len(call.args)} given")
        for k, v in kwargs.items():
            if k not in names:
                raise err(v, f"{name}() has no parameter {k!r}")
        positional = {"jump": ["label", "max_jumps"], "label": ["name"], "escalate": ["reason"]}.get(name, [])
        argv: dict[str, ast.expr] = dict(zip(positional, call.args, strict=False))
        for k, v in kwargs.items():
            if k in argv:
                raise err(v, f"{name}() got parameter {k!r} twice")
            argv[cast(str, k)] = v
        if name == "exit":
            nid = self.new("exit", stmt)
            return nid, [], True
        if name == "retry":
            if scope.role != "handler":
                raise err(call, "retry() is only allowed in a @handler")
            nid = self.new("retry", stmt)
            return nid, [], True
        if name == "escalate":
            reason = self.literal(argv["reason"]) if "reason" in argv else ""
            if not isinstance(reason, str):
                raise err(argv["reason"], "escalate() takes a reason string")
            nid = self.new("escalate", stmt, reason=reason)
            self.describe(nid, stmt)
            return nid, [], True
        key = "label" if name == "jump" else "name"
        if key not in argv:
            raise err(call, f"{name}() needs a label name")
        label = self.label_name(argv[key])
        if name == "label":
            if label in self.labels:
                raise err(argv[key], f"label {label!r} is defined twice")
            if label in self.top_names:
                raise err(argv[key], f"label {label!r} has the name of a function")
            if len(self.labels) >= MAX_LABELS:
                raise err(call, f"more than {MAX_LABELS} labels")
            nid = self.new("label", stmt, name=label, scope=scope.name)
            self.describe(nid, stmt)
            self.labels[label] = (nid, scope.name)
            return nid, [(nid, "next")], False
        bound = DEFAULT_JUMP_BOUND
        if "max_jumps" in argv:
            bound = self.int_literal(argv["max_jumps"], "max_jumps", 1, MAX_JUMP_BOUND)
        nid = self.new("jump", stmt, target="", label=label, role="jump", max_jumps=bound)
        self.describe(nid, stmt)
        self.jumps.append(PendingJump(nid, label, scope, argv[key]))
        return nid, [], True

    def label_name(self, node: ast.expr) -> str:
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)):
            raise err(node, "a label name is a string literal")
        if not NAME_RE.match(node.value) or len(node.value) > MAX_NAME:
            raise err(node, f"label {node.value[:MAX_NAME]!r} is not a name (letters, digits, _; at most {MAX_NAME})")
        return node.value

    def if_statement(self, stmt: ast.If, scope: Scope, depth: int) -> tuple[str | None, list[tuple[str, str]], bool]:
        if depth >= MAX_BLOCK_DEPTH:
            raise err(stmt, f"if/for/while nested more than {MAX_BLOCK_DEPTH} deep")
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
        self, stmt: ast.For | ast.While, scope: Scope, depth: int
    ) -> tuple[str | None, list[tuple[str, str]], bool]:
        if depth >= MAX_BLOCK_DEPTH:
            raise err(stmt, f"if/for/while nested more than {MAX_BLOCK_DEPTH} deep")
        if stmt.orelse:
            raise err(stmt.orelse[0], "loops have no else")
        if isinstance(stmt, ast.For):
            if not isinstance(stmt.target, ast.Name):
                raise err(stmt.target, "a for loop is `for _ in range(N):`")
            it = stmt.iter
            if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range"):
                raise err(it, "a for loop iterates over range(N) only, N a literal")
            if len(it.args) != 1 or it.keywords:
                raise err(it, "range() takes one literal argument here: range(N)")
            bound = self.int_literal(it.args[0], "the loop count", 1, MAX_LOOP_BOUND)
            cond: Expr = Const(value=True)
            loop = LoopBound(max_iterations=bound, on_bound="exit_loop", source="for")
        else:
            test, bound = stmt.test, DEFAULT_WHILE_BOUND
            if isinstance(test, ast.Call) and isinstance(test.func, ast.Name) and test.func.id == "bounded":
                if test.keywords and any(k.arg != "max_iterations" for k in test.keywords):
                    raise err(test, "bounded() takes (condition, max_iterations)")
                parts = [*test.args, *(k.value for k in test.keywords)]
                if len(parts) != 2 or any(isinstance(p, ast.Starred) for p in parts):
                    raise err(test, "bounded() takes (condition, max_iterations)")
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
            raise err(stmt, "the loop body has no steps")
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
