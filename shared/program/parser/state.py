"""The compiler's state: the node table under construction, scopes, labels and the jumps still to resolve."""

from __future__ import annotations

import ast
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from shared.program.parser.limits import (
    MAX_NODES,
)
from shared.program.parser.source import (
    comments,
    err,
)
from shared.program.tree import (
    FunctionSpec,
)


class ParamSignature(Protocol):
    """What the parser needs of a skill's parameter (the bus's ParamSpec has it)."""

    @property
    def name(self) -> str: ...

    @property
    def type(self) -> str: ...

    @property
    def required(self) -> bool: ...


class SkillSignature(Protocol):
    """What the parser needs of a skill: its name and parameters (the bus's SkillSpec has them)."""

    @property
    def name(self) -> str: ...

    @property
    def params(self) -> Sequence[ParamSignature]: ...


@dataclass
class Scope:
    name: str
    role: str  # "main", "composite", "handler"
    params: dict[str, str] = field(default_factory=dict)  # name -> ParamType, inferred from use
    loops: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class PendingJump:
    node_id: str
    label: str
    scope: Scope
    where: ast.AST


class CompilerState:
    def __init__(self, text: str, skills: Sequence[SkillSignature], objects: Sequence[str] | None) -> None:
        self.specs = {s.name: s for s in skills}
        self.objects = list(objects) if objects is not None else None
        self.comments = comments(text)
        self.nodes: dict[str, dict[str, Any]] = {}
        self.functions: dict[str, FunctionSpec] = {}
        self.composite_defs: dict[str, ast.FunctionDef] = {}
        self.monitor_names: set[str] = set()
        self.top_names: set[str] = set()
        self.labels: dict[str, tuple[str, str]] = {}  # name -> (node id, scope name)
        self.jumps: list[PendingJump] = []
        self.start_labels: dict[str, str] = {}  # function name -> implicit LabelNode id
        self.counter = 0

    # ------------------------------------------------------------ nodes
    def new(self, kind: str, where: ast.AST | None, **fields: Any) -> str:
        self.counter += 1
        if self.counter > MAX_NODES:
            raise err(where or ast.Pass(), f"the program compiles to more than {MAX_NODES} nodes")
        node_id = f"n{self.counter}"
        line = getattr(where, "lineno", 0) if where is not None else 0
        col = getattr(where, "col_offset", -1) + 1 if where is not None else 0
        self.nodes[node_id] = {"kind": kind, "id": node_id, "line": line, "col": col, "next": None, **fields}
        return node_id

    def patch(self, tails: list[tuple[str, str]], target: str | None) -> None:
        for node_id, slot in tails:
            self.nodes[node_id][slot] = target
