"""The hierarchical execution tree (HET) and the monitors and handlers (MAH tier 1) of a FrankenBot program.

The tree is a flat table of nodes linked by id. Each node is the paper's 3-tuple (T, A, C): `description` (T),
its parameters (A: `args`, `cond`, `target`, ...), and its child mapping (C) as explicit links: `next` for
every node, `then`/`orelse` for an IF, `target` for a JUMP. `parse_het` (shared/program/parser) builds it;
shared/program/printer.py writes it back as text.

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

Runtime edits (tier 2, shared/program/edits.py): `insert_after`, `insert_before` and `replace_node` return a new
HetProgram with linked sequential nodes; they never change node ids already in the table.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from shared.program.expr import Expr, ParamRef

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
