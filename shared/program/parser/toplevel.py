"""The top level of a program: its functions, monitors and handlers, jump resolution, and parse_het."""

from __future__ import annotations

import ast
from collections.abc import Sequence
from typing import cast

from shared.errors import ProgramParseError
from shared.program.answer import count_lines_of_code
from shared.program.parser.limits import (
    DEFAULT_EVERY,
    MAX_CALL_DEPTH,
    MAX_DOCSTRING,
    MAX_EVERY,
    MAX_FUNCTIONS,
    MAX_HANDLER_RUNS,
    MAX_MONITORS,
    MAX_NAME,
    MAX_PARAMS,
    MAX_STEPS,
    MIN_EVERY,
    RESERVED,
)
from shared.program.parser.source import (
    check_shape,
    check_size,
    err,
    is_docstring,
    parse_text,
    walk,
)
from shared.program.parser.state import Scope, SkillSignature
from shared.program.parser.statements import StatementCompiler
from shared.program.predicates import PREDICATES
from shared.program.printer import default_description
from shared.program.tree import (
    DEFAULT_HANDLER_RUNS,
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
    MonitorSpec,
    Node,
    ParamType,
    RetryNode,
    SkillNode,
    validate,
)


class Compiler(StatementCompiler):
    """The whole program compiler: function signatures and bodies on top of statements and expressions."""

    def signature(self, fn: ast.FunctionDef) -> list[str]:
        a = fn.args
        if a.posonlyargs or a.vararg or a.kwarg or a.kwonlyargs or a.defaults or a.kw_defaults:
            raise err(fn, f"{fn.name}() takes plain parameters only (no defaults, *args, **kwargs)")
        if getattr(fn, "type_params", None):
            raise err(fn, "type parameters are not allowed")
        if len(a.args) > MAX_PARAMS:
            raise err(fn, f"{fn.name}() has more than {MAX_PARAMS} parameters")
        names = []
        for arg in a.args:
            if arg.arg in RESERVED or arg.arg.startswith("__"):
                raise err(arg, f"{arg.arg!r} cannot be a parameter name")
            names.append(arg.arg)
        return names

    def function(self, fn: ast.FunctionDef, role: str) -> tuple[str | None, list[tuple[str, str]], bool, Scope]:
        params = self.signature(fn)
        if role != "composite" and params:
            raise err(fn, f"{fn.name}() takes no arguments")
        scope = Scope(name=fn.name, role=role, params=dict.fromkeys(params, "any"))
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
        raise err(fn.decorator_list[1], "one decorator at most: @monitor(...) or @handler(...)")
    d = fn.decorator_list[0]
    base = d.func if isinstance(d, ast.Call) else d
    if isinstance(base, ast.Name) and base.id in ("monitor", "handler"):
        return base.id, d
    raise err(d, "the only decorators are @monitor(every=...) and @handler(monitor)")


def _call_graph(defs: dict[str, ast.FunctionDef]) -> dict[str, list[str]]:
    graph: dict[str, list[str]] = {}
    for name, fn in defs.items():
        called: list[str] = []
        for node in walk(fn):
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
            raise err(defs[chain[-1]], f"composites cannot call themselves: {cycle}")
        state[name] = 1
        d = 1 + max((visit(c, [*chain, name]) for c in graph[name]), default=0)
        if d > MAX_CALL_DEPTH:
            raise err(defs[name], f"composite calls nested more than {MAX_CALL_DEPTH} deep")
        state[name], depth[name] = 2, d
        order.append(name)
        return d

    for name in defs:
        visit(name, [])
    return order


def _jump_labels(fn: ast.FunctionDef) -> set[str]:
    out = set()
    for node in walk(fn):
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


def parse_het(text: str, skills: Sequence[SkillSignature], objects: Sequence[str] | None = None) -> HetProgram:
    """Parse and validate a program against the skill registry and the scene's objects (None: any name).

    Raises:
        ProgramParseError: with the line and column (1-based) of the first problem.
    """
    check_size(text)
    tree = parse_text(text)
    check_shape(tree)
    c = Compiler(text, skills, objects)

    defs: list[tuple[ast.FunctionDef, str, ast.expr | None]] = []
    seen: dict[str, ast.FunctionDef] = {}
    for stmt in tree.body:
        if is_docstring(stmt):
            continue
        if not isinstance(stmt, ast.FunctionDef):
            what = "imports are not allowed" if isinstance(stmt, (ast.Import, ast.ImportFrom)) else "only def"
            raise err(
                stmt,
                f"{what}: a program is top-level functions (def main(): and optional composites, "
                "@monitor and @handler functions)",
            )
        if stmt.name in seen:
            raise err(stmt, f"{stmt.name}() is defined twice")
        if stmt.name != "main" and (stmt.name in RESERVED or stmt.name in PREDICATES or stmt.name in c.specs):
            raise err(stmt, f"the name {stmt.name!r} is taken by a skill, predicate or keyword")
        if stmt.name.startswith("__"):
            raise err(stmt, "names starting with __ are not allowed")
        if len(stmt.name) > MAX_NAME:
            raise err(stmt, f"function name longer than {MAX_NAME} characters")
        seen[stmt.name] = stmt
        role, deco = _decorator(stmt)
        if stmt.name == "main" and role:
            raise err(stmt, "main() takes no decorators")
        defs.append((stmt, role or ("main" if stmt.name == "main" else "composite"), deco))
    if "main" not in seen:
        raise ProgramParseError("the program has no def main():", 1, 1)

    composites = {fn.name: fn for fn, role, _ in defs if role == "composite"}
    if len(composites) > MAX_FUNCTIONS:
        raise err(list(composites.values())[MAX_FUNCTIONS], f"more than {MAX_FUNCTIONS} composite functions")
    c.composite_defs = composites
    c.top_names = set(seen)
    monitors_src = [(fn, d) for fn, role, d in defs if role == "monitor"]
    if len(monitors_src) > MAX_MONITORS:
        raise err(monitors_src[MAX_MONITORS][0], f"more than {MAX_MONITORS} monitors")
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
            raise err(fn, f"{name}() has no steps")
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
                raise err(fn, "main() has no steps")
            c.functions["main"] = FunctionSpec(name="main", entry=head, description=_docstring(fn), line=fn.lineno)
        elif role == "handler":
            monitor, runs = _handler_args(c, fn, deco)
            if monitor in handlers:
                raise err(fn, f"monitor {monitor!r} has two handlers")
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
            raise err(j.where, f"jump target {j.label!r} is not a label (labels: {known})")
        node_id, label_scope = found
        ok = label_scope == j.scope.name or (j.scope.role == "handler" and label_scope == "main")
        if not ok:
            raise err(j.where, f"jump({j.label!r}) leaves {j.scope.name}(): a jump stays in its function")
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
    if fn.body and is_docstring(fn.body[0]):
        return str(cast(ast.Constant, cast(ast.Expr, fn.body[0]).value).value).strip()[:MAX_DOCSTRING]
    return ""


def _monitor(c: Compiler, fn: ast.FunctionDef, deco: ast.expr | None) -> MonitorSpec:
    if c.signature(fn):
        raise err(fn, f"monitor {fn.name}() takes no arguments")
    every: float = DEFAULT_EVERY
    if isinstance(deco, ast.Call):
        args = [*deco.args, *(k.value for k in deco.keywords)]
        if len(args) > 1 or any(k.arg != "every" for k in deco.keywords):
            raise err(deco, "@monitor takes one argument: every=<seconds>")
        if args:
            v = c.literal(args[0])
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not MIN_EVERY <= v <= MAX_EVERY:
                raise err(args[0], f"every must be a number of seconds between {MIN_EVERY} and {MAX_EVERY}")
            every = float(v)
    body = [s for s in fn.body if not is_docstring(s)]
    if len(body) != 1 or not isinstance(body[0], ast.Return) or body[0].value is None:
        raise err(body[0] if body else fn, f"a monitor's body is one `return <condition>`; {fn.name}() is not")
    scope = Scope(name=fn.name, role="monitor")
    cond = c.condition(body[0].value, scope)
    return MonitorSpec(name=fn.name, every=every, cond=cond, description=_docstring(fn), line=fn.lineno)


def _handler_args(c: Compiler, fn: ast.FunctionDef, deco: ast.expr | None) -> tuple[str, int]:
    if not isinstance(deco, ast.Call) or not deco.args or len(deco.args) > 1:
        raise err(deco or fn, "@handler takes the monitor it handles: @handler(monitor_name)")
    target = deco.args[0]
    if isinstance(target, ast.Name):
        monitor = target.id
    elif isinstance(target, ast.Constant) and isinstance(target.value, str):
        monitor = target.value
    else:
        raise err(target, "@handler takes a monitor's name")
    if monitor not in c.monitor_names:
        known = ", ".join(sorted(c.monitor_names)) or "none"
        raise err(target, f"unknown monitor {monitor!r} (monitors: {known})")
    runs = DEFAULT_HANDLER_RUNS
    for kw in deco.keywords:
        if kw.arg != "max_runs":
            raise err(kw.value, "@handler's only option is max_runs=N")
        runs = c.int_literal(kw.value, "max_runs", 1, MAX_HANDLER_RUNS)
    return monitor, runs
