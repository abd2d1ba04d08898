"""Program text from the tree: deterministic, parseable back into the same tree (runtime edits included)."""

from __future__ import annotations

from shared.program.expr import Arith, BoolOp, Compare, Const, Expr, Literal_, Neg, Not, ParamRef, Pred
from shared.program.predicates import PREDICATES, EvaluationError
from shared.program.tree import (
    DEFAULT_HANDLER_RUNS,
    DEFAULT_JUMP_BOUND,
    DEFAULT_WHILE_BOUND,
    ArgValue,
    CallNode,
    ExitNode,
    FunctionSpec,
    HetProgram,
    IfNode,
    JumpNode,
    LabelNode,
    Node,
    RetryNode,
    SkillNode,
    links,
)


def _arg_text(v: ArgValue) -> str:
    return v.name if isinstance(v, ParamRef) else repr(v)


def call_text(name: str, args: dict[str, ArgValue], keywords: bool) -> str:
    if keywords:
        return f"{name}({', '.join(f'{k}={_arg_text(v)}' for k, v in args.items())})"
    return f"{name}({', '.join(_arg_text(v) for v in args.values())})"


def _bounded(node: IfNode, default_while_bound: int) -> str:
    assert node.loop is not None
    if node.loop.source == "for":
        return f"for _ in range({node.loop.max_iterations}):"
    cond = expr_text(node.cond)
    if node.loop.max_iterations == default_while_bound:
        return f"while {cond}:"
    return f"while bounded({cond}, {node.loop.max_iterations}):"


def statement_text(node: Node, program: HetProgram | None = None) -> str:
    """One line of program text for a node (the IF head for an IF), e.g. for events."""
    if isinstance(node, SkillNode):
        return call_text(node.skill, node.args, keywords=True)
    if isinstance(node, CallNode):
        return call_text(node.function, node.args, keywords=False)
    if isinstance(node, IfNode):
        if node.loop is not None:
            return _bounded(node, DEFAULT_WHILE_BOUND)
        return f"if {expr_text(node.cond)}:"
    if isinstance(node, JumpNode):
        if node.role == "jump":
            extra = "" if node.max_jumps in (None, DEFAULT_JUMP_BOUND) else f", max_jumps={node.max_jumps}"
            return f"jump({node.label!r}{extra})"
        return "continue" if node.role in ("loop", "continue") else "break"
    if isinstance(node, LabelNode):
        return f"label({node.name!r})"
    if isinstance(node, ExitNode):
        return "exit()"
    if isinstance(node, RetryNode):
        return "retry()"
    return f"escalate({node.reason!r})"


def _emit(program: HetProgram, start: str | None, stop: str | None, depth: int, out: list[str]) -> None:
    pad = "    " * depth
    count = 0
    for node in program.block(start, stop):
        if (isinstance(node, LabelNode) and node.implicit) or (isinstance(node, RetryNode) and node.implicit):
            continue
        if isinstance(node, JumpNode) and node.role == "loop":
            continue  # the back edge is the loop itself
        line = statement_text(node)
        if node.description and node.description != default_description(node):
            line += "  # " + " ".join(node.description.split())  # one line, whatever an edit put there
        out.append(pad + line)
        count += 1
        while isinstance(node, IfNode):
            _emit(program, node.then, node.id if node.loop else node.next, depth + 1, out)
            if node.orelse is None:
                break
            inner = program.nodes[node.orelse]
            if (
                isinstance(inner, IfNode)
                and inner.loop is None
                and inner.next == node.next
                and inner.description == default_description(inner)
            ):
                out.append(pad + "el" + statement_text(inner))  # an `else:` holding only an `if` is an `elif`
                node = inner
                continue
            out.append(pad + "else:")
            _emit(program, node.orelse, node.next, depth + 1, out)
            break
    if count == 0:
        out.append(pad + "pass")


def default_description(node: Node) -> str:
    """The description (T) a node gets when its source line has no trailing comment."""
    if isinstance(node, SkillNode):
        return call_text(node.skill, node.args, keywords=False)
    if isinstance(node, CallNode):
        return call_text(node.function, node.args, keywords=False)
    if isinstance(node, IfNode):
        if node.loop is None:
            return f"if {expr_text(node.cond)}"
        if node.loop.source == "for":
            return f"repeat {node.loop.max_iterations} times"
        return f"while {expr_text(node.cond)} (at most {node.loop.max_iterations} times)"
    return statement_text(node)


def _params(spec: FunctionSpec) -> str:
    return ", ".join(p.name for p in spec.params)


def to_text(program: HetProgram) -> str:
    """Deterministic program text of the tree (runtime edits included); `parse_het` reads it back."""
    out: list[str] = []
    for m in program.monitors:
        out.append(f"@monitor(every={m.every!r})")
        out.append(f"def {m.name}():")
        if m.description:
            out.append(f"    {m.description!r}")
        out.append(f"    return {expr_text(m.cond)}")
        out.append("")
    for h in program.handlers.values():
        extra = "" if h.max_runs == DEFAULT_HANDLER_RUNS else f", max_runs={h.max_runs}"
        out.append(f"@handler({h.monitor}{extra})")
        out.append(f"def {h.name}():")
        if h.description:
            out.append(f"    {h.description!r}")
        _emit(program, h.entry, None, 1, out)
        out.append("")
    names = [n for n in program.functions if n != "main"] + ["main"]
    for name in names:
        f = program.functions[name]
        out.append(f"def {f.name}({_params(f)}):")
        if f.description:
            out.append(f"    {f.description!r}")
        _emit(program, f.entry, None, 1, out)
        out.append("")
    return "\n".join(out).rstrip("\n") + "\n"


def describe(program: HetProgram) -> list[dict[str, object]]:
    """The node table as plain, ordered dicts (id, kind, description, links), for events."""
    return [
        {"id": n.id, "kind": n.kind, "description": n.description, "line": n.line, **links(n)}
        for n in program.nodes.values()
    ]


_PREC = {"or": 1, "and": 2, "not": 3, "compare": 4, "+": 5, "-": 5, "*": 6, "/": 6, "neg": 7, "atom": 8}


def _lit(v: Literal_) -> str:
    return repr(v)


def expr_text(expr: Expr) -> str:
    """Deterministic source text of an expression, parseable back into the same expression."""
    return _text(expr)[0]


def _text(e: Expr) -> tuple[str, int]:
    if isinstance(e, Const):
        return _lit(e.value), _PREC["atom"]
    if isinstance(e, ParamRef):
        return e.name, _PREC["atom"]
    if isinstance(e, Pred):
        args = list(e.args)
        spec = PREDICATES.get(e.name)
        if spec is not None and len(args) == len(spec.args):
            # trailing arguments equal to their defaults are left out: holding(), near(a, b)
            while args and isinstance(args[-1], Const) and not spec.args[len(args) - 1].required:
                d, v = spec.args[len(args) - 1].default, args[-1].value
                if isinstance(v, bool) or v != d or type(v) is not type(d):
                    break
                args.pop()
        return f"{e.name}({', '.join(_text(a)[0] for a in args)})", _PREC["atom"]
    if isinstance(e, Not):
        return "not " + _wrap(e.operand, _PREC["not"]), _PREC["not"]
    if isinstance(e, BoolOp):
        p = _PREC[e.op]
        return f" {e.op} ".join(_wrap(v, p + 1) for v in e.values), p
    if isinstance(e, Compare):
        p = _PREC["compare"]
        parts = [_wrap(e.left, p + 1)]
        for op, c in zip(e.ops, e.comparators, strict=True):
            parts += [op, _wrap(c, p + 1)]
        return " ".join(parts), p
    if isinstance(e, Arith):
        p = _PREC[e.op]
        return f"{_wrap(e.left, p)} {e.op} {_wrap(e.right, p + 1)}", p
    if isinstance(e, Neg):
        return "-" + _wrap(e.operand, _PREC["neg"]), _PREC["neg"]
    raise EvaluationError(f"not an expression: {type(e).__name__}")


def _wrap(e: Expr, min_prec: int) -> str:
    s, p = _text(e)
    return s if p >= min_prec else f"({s})"
