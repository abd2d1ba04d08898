"""The hierarchical execution tree (HET) and the monitors and handlers (MAH tier 1) of a FrankenBot program.

The tree is a flat table of nodes linked by id. Each node is the paper's 3-tuple (T, A, C): `description` (T),
its parameters (A: `args`, `cond`, `target`, ...), and its child mapping (C) as explicit links: `next` for
every node, `then`/`orelse` for an IF, `target` for a JUMP. `parse_het` (shared/het_parser.py) builds it.

Execution contract (the executor is a pre-order traversal state machine over this table):

State: the current node id and a call stack of frames (function name, parameter bindings, return node id).
Start at `functions["main"].entry` with an empty frame. At each step, look the node up and:

- SkillNode: resolve `args` (a ParamRef takes the value bound in the current frame), run the skill; on success go
  to `next`; a failure is an anomaly for tier 2.
- CallNode: resolve `args`, push a frame (function, bindings = resolved args, return = `next`), go to the
  function's `entry`.
- IfNode without `loop`: `condition(cond)` true -> `then`, else -> `orelse`; a None branch means `next`.
- IfNode with `loop` (a compiled for/while): keep a counter per loop node. Arriving by a JumpNode whose role is
  "loop" or "continue" and whose target is this node keeps the counter; arriving any other way resets it to 0.
  Then: condition false -> `next`. True and counter < loop.max_iterations -> counter += 1, go to `then`.
  True and the bound is reached -> `loop.on_bound`: "exit_loop" goes to `next` (a `for` ran its N times);
  "anomaly" raises a loop-bound anomaly for tier 2 (a `while` whose condition still holds). A counter never set
  counts as 0 (a jump to a label inside a loop body).
- JumpNode: go to `target`. Role "jump" (an explicit `jump(...)`) is counted per node over the whole run; once
  taken `max_jumps` times, taking it again is a jump-bound anomaly for tier 2. Roles "loop"/"continue" (to the
  loop's IfNode) and "break" (to the loop's end LabelNode) are bounded by the loop and not counted. A jump whose
  target lies in another scope (a handler jumping into main) first unwinds the call stack to main's frame.
- LabelNode: nothing; go to `next`.
- ExitNode: stop; success is the executor's success check.
- EscalateNode: raise an anomaly with `reason` for tier 2.
- RetryNode (handlers only): end the handler and re-run, from its start, the node the handler interrupted.
- `next` is None: the end of the function: pop the frame and continue at its return node; popping main's frame
  ends the program (then the success check). The end of a handler block is an implicit RetryNode the parser adds.

Monitors run concurrently (every `every` seconds over the scene-metadata stream); when `condition(cond)` is true,
the executor preempts the running node (cancels the skill) and runs `handlers[monitor].entry` in a handler
scope on top of the interrupted stack. A handler may run at most `max_runs` times per program run; one more
trigger, or a monitor with no handler, is an anomaly for tier 2. Suggested: monitors are paused while a handler
runs. `max_steps` bounds the number of nodes visited in one run (a backstop; the bounds above already make every
program terminate, since composites cannot recurse).

Runtime edits (tier 2): `insert_after`, `insert_before` and `replace_node` return a new HetProgram with linked
sequential nodes; they never change node ids already in the table.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.predicates import Const, Expr, ParamRef, expr_text

DEFAULT_WHILE_BOUND = 10  # iterations of a `while` without bounded(cond, N)
DEFAULT_JUMP_BOUND = 5  # times one jump(...) may be taken per run without max_jumps=N
DEFAULT_HANDLER_RUNS = 3  # runs of one handler per program run without max_runs=N

ArgLiteral = str | int | float | bool
ArgValue = ArgLiteral | ParamRef
ParamType = Literal["object", "str", "float", "int", "bool", "any"]


class _Node(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    id: str
    description: str = ""
    line: int = 0
    col: int = 0
    next: str | None = None


class SkillNode(_Node):
    """Atomic operation: a skill of the brainstem."""

    kind: Literal["skill"] = "skill"
    skill: str
    args: dict[str, ArgValue] = Field(default_factory=dict)


class CallNode(_Node):
    """Composite operation: a call of a function defined in the program (itself a tree)."""

    kind: Literal["call"] = "call"
    function: str
    args: dict[str, ArgValue] = Field(default_factory=dict)


class LoopBound(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    max_iterations: int
    on_bound: Literal["exit_loop", "anomaly"]
    source: Literal["for", "while"]


class IfNode(_Node):
    """IF branch; with `loop` set, the head of a compiled for/while loop (its body ends in a JUMP back here)."""

    kind: Literal["if"] = "if"
    cond: Expr
    then: str | None = None
    orelse: str | None = None
    loop: LoopBound | None = None


class JumpNode(_Node):
    kind: Literal["jump"] = "jump"
    target: str
    label: str = ""
    role: Literal["jump", "loop", "continue", "break"] = "jump"
    max_jumps: int | None = None


class LabelNode(_Node):
    """A jump target; does nothing. `implicit` for the ones the compiler adds (function start, loop end)."""

    kind: Literal["label"] = "label"
    name: str
    scope: str
    implicit: bool = False


class ExitNode(_Node):
    kind: Literal["exit"] = "exit"


class RetryNode(_Node):
    kind: Literal["retry"] = "retry"
    implicit: bool = False


class EscalateNode(_Node):
    kind: Literal["escalate"] = "escalate"
    reason: str = ""


Node = Annotated[
    SkillNode | CallNode | IfNode | JumpNode | LabelNode | ExitNode | RetryNode | EscalateNode,
    Field(discriminator="kind"),
]
SEQUENTIAL_KINDS = frozenset({"skill", "call", "label", "exit", "escalate"})
TERMINAL_KINDS = frozenset({"jump", "exit", "retry", "escalate"})


class FunctionParam(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    type: ParamType = "any"


class FunctionSpec(BaseModel):
    """main or a composite operation: a block of nodes with parameters bound at call time."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    params: list[FunctionParam] = Field(default_factory=list)
    entry: str | None = None
    description: str = ""
    line: int = 0


class MonitorSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    every: float
    cond: Expr
    description: str = ""
    line: int = 0


class HandlerSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    monitor: str
    entry: str | None = None
    max_runs: int = DEFAULT_HANDLER_RUNS
    description: str = ""
    line: int = 0


class HetProgram(BaseModel):
    """A parsed, validated program: the node table, its functions (main included), monitors and handlers."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    nodes: dict[str, Node]
    functions: dict[str, FunctionSpec]
    monitors: list[MonitorSpec] = Field(default_factory=list)
    handlers: dict[str, HandlerSpec] = Field(default_factory=dict, description="by monitor name")
    labels: dict[str, str] = Field(
        default_factory=dict, description="jump targets: label name (or function name) -> LabelNode id"
    )
    lines_of_code: int = 0
    max_steps: int = 10_000

    @property
    def entry(self) -> str | None:
        return self.functions["main"].entry

    def node(self, node_id: str) -> Node:
        return self.nodes[node_id]

    def block(self, start: str | None, stop: str | None = None) -> Iterator[Node]:
        """The nodes of one block in order: from `start` along `next` until `stop`, None, or a terminal node."""
        seen: set[str] = set()
        current = start
        while current is not None and current != stop and current not in seen:
            seen.add(current)
            node = self.nodes[current]
            yield node
            if node.kind in TERMINAL_KINDS:
                return
            current = node.next

    def to_text(self) -> str:
        return to_text(self)


# ---------------------------------------------------------------- links
def links(node: Node) -> dict[str, str | None]:
    """The node's child mapping C: outcome -> next node id (None: the end of the enclosing block's function)."""
    if isinstance(node, IfNode):
        return {"then": node.then, "orelse": node.orelse, "next": node.next}
    if isinstance(node, JumpNode):
        return {"target": node.target}
    if isinstance(node, (ExitNode, RetryNode, EscalateNode)):
        return {}
    return {"next": node.next}


def validate(program: HetProgram) -> None:
    """Every link names a node in the table; raises ValueError otherwise."""
    ids = set(program.nodes)
    for node_id, node in program.nodes.items():
        if node.id != node_id:
            raise ValueError(f"node {node_id!r} has id {node.id!r}")
        refs = [node.next, *links(node).values()]
        for ref in refs:
            if ref is not None and ref not in ids:
                raise ValueError(f"node {node_id!r} links to missing node {ref!r}")
    entries = [(f.name, f.entry) for f in program.functions.values()]
    entries += [(h.name, h.entry) for h in program.handlers.values()]
    for name, entry in entries:
        if entry is not None and entry not in ids:
            raise ValueError(f"{name} starts at missing node {entry!r}")


# ---------------------------------------------------------------- runtime edits
class HetEditError(ValueError):
    """An edit the tree cannot take (unknown anchor, a structural node, a duplicate id)."""


def fresh_ids(program: HetProgram, n: int, prefix: str = "e") -> list[str]:
    """`n` node ids not yet in the table: e1, e2, ..."""
    out: list[str] = []
    k = 1
    while len(out) < n:
        candidate = f"{prefix}{k}"
        if candidate not in program.nodes:
            out.append(candidate)
        k += 1
    return out


def _chain(program: HetProgram, new: Sequence[Node], then: str | None) -> list[Node]:
    if not new:
        raise HetEditError("nothing to insert")
    for n in new:
        if n.kind not in SEQUENTIAL_KINDS:
            raise HetEditError(f"only sequential nodes can be inserted, not {n.kind}")
        if n.id in program.nodes:
            raise HetEditError(f"node id {n.id!r} is already in the tree")
    if len({n.id for n in new}) != len(new):
        raise HetEditError("inserted node ids repeat")
    ids = [n.id for n in new[1:]] + [then]
    return [n.model_copy(update={"next": nxt}) for n, nxt in zip(new, ids, strict=True)]


def _redirect(program: HetProgram, old: str, new: str) -> tuple[dict[str, Node], dict[str, FunctionSpec], dict]:
    """Structural links (next, then, orelse, entries) that point at `old` now point at `new`; jumps keep theirs."""
    nodes: dict[str, Node] = {}
    for nid, n in program.nodes.items():
        update: dict[str, str] = {}
        if n.next == old:
            update["next"] = new
        if isinstance(n, IfNode):
            if n.then == old:
                update["then"] = new
            if n.orelse == old:
                update["orelse"] = new
        nodes[nid] = n.model_copy(update=update) if update else n
    functions = {
        k: (f.model_copy(update={"entry": new}) if f.entry == old else f) for k, f in program.functions.items()
    }
    handlers = {k: (h.model_copy(update={"entry": new}) if h.entry == old else h) for k, h in program.handlers.items()}
    return nodes, functions, handlers


def insert_after(program: HetProgram, anchor: str, new: Sequence[Node]) -> HetProgram:
    """Run `new` (in order) right after the sequential node `anchor`."""
    node = program.nodes.get(anchor)
    if node is None:
        raise HetEditError(f"no node {anchor!r}")
    if node.kind not in SEQUENTIAL_KINDS or node.kind in ("exit", "escalate"):
        raise HetEditError(f"cannot insert after a {node.kind} node")
    chain = _chain(program, new, node.next)
    nodes = dict(program.nodes)
    nodes[anchor] = node.model_copy(update={"next": chain[0].id})
    nodes.update({n.id: n for n in chain})
    return program.model_copy(update={"nodes": nodes})


def insert_before(program: HetProgram, anchor: str, new: Sequence[Node]) -> HetProgram:
    """Run `new` right before `anchor`: every structural link to `anchor` now leads to the first new node."""
    if anchor not in program.nodes:
        raise HetEditError(f"no node {anchor!r}")
    chain = _chain(program, new, anchor)
    nodes, functions, handlers = _redirect(program, anchor, chain[0].id)
    nodes.update({n.id: n for n in chain})
    return program.model_copy(update={"nodes": nodes, "functions": functions, "handlers": handlers})


def replace_node(program: HetProgram, target: str, new: Sequence[Node]) -> HetProgram:
    """Replace the skill/call node `target` with the sequence `new` (e.g. one grasp by locate, move, grasp)."""
    node = program.nodes.get(target)
    if node is None:
        raise HetEditError(f"no node {target!r}")
    if node.kind not in ("skill", "call"):
        raise HetEditError(f"only skill and call nodes can be replaced, not {node.kind}")
    chain = _chain(program, new, node.next)
    nodes, functions, handlers = _redirect(program, target, chain[0].id)
    del nodes[target]
    nodes.update({n.id: n for n in chain})
    return program.model_copy(update={"nodes": nodes, "functions": functions, "handlers": handlers})


# ---------------------------------------------------------------- text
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


__all__ = [
    "DEFAULT_HANDLER_RUNS",
    "DEFAULT_JUMP_BOUND",
    "DEFAULT_WHILE_BOUND",
    "ArgValue",
    "CallNode",
    "Const",
    "EscalateNode",
    "ExitNode",
    "FunctionParam",
    "FunctionSpec",
    "HandlerSpec",
    "HetEditError",
    "HetProgram",
    "IfNode",
    "JumpNode",
    "LabelNode",
    "LoopBound",
    "MonitorSpec",
    "Node",
    "ParamRef",
    "RetryNode",
    "SkillNode",
    "default_description",
    "describe",
    "fresh_ids",
    "insert_after",
    "insert_before",
    "links",
    "replace_node",
    "to_text",
    "validate",
]
