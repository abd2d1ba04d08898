"""The program language a VLM writes: Python syntax, parsed with `ast` into a typed tree, never executed.

- `tree`: the hierarchical execution tree (HET): nodes, functions, monitors and handlers, and its links.
- `expr`: the expression tree of conditions; `predicates`: the allowlist of predicates, what they see of the
  world (`SceneView`) and the pure evaluator.
- `parser`: program text -> HetProgram (source checks, expressions, statements, the top level).
- `printer`: HetProgram -> program text; `edits`: tier-2 runtime edits of a tree.
- `about`: what a monitor is about (the objects its firing condition tests, not its `unless` clause).
- `answer`: the program out of a VLM's answer (structured JSON or a fenced block) and its size.
"""

from shared.program.about import firing_objects
from shared.program.answer import PROGRAM_SCHEMA, count_lines_of_code, extract_program_text
from shared.program.edits import HetEditError, fresh_ids, insert_after, insert_before, replace_node
from shared.program.expr import Arith, BoolOp, Compare, Const, Expr, Neg, Not, ParamRef, Pred
from shared.program.parser import parse_het
from shared.program.predicates import (
    PREDICATES,
    EvaluationError,
    SceneView,
    condition,
    evaluate,
    objects_in,
    predicate_signatures,
    uses_predicate,
)
from shared.program.printer import call_text, default_description, describe, expr_text, statement_text, to_text
from shared.program.shape import flat_violation
from shared.program.tree import (
    DEFAULT_HANDLER_RUNS,
    DEFAULT_JUMP_BOUND,
    DEFAULT_WHILE_BOUND,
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
    RetryNode,
    SkillNode,
    links,
    validate,
)

__all__ = [
    "DEFAULT_HANDLER_RUNS",
    "DEFAULT_JUMP_BOUND",
    "DEFAULT_WHILE_BOUND",
    "PREDICATES",
    "PROGRAM_SCHEMA",
    "ArgValue",
    "Arith",
    "BoolOp",
    "CallNode",
    "Compare",
    "Const",
    "EscalateNode",
    "EvaluationError",
    "ExitNode",
    "Expr",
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
    "Neg",
    "Node",
    "Not",
    "ParamRef",
    "Pred",
    "RetryNode",
    "SceneView",
    "SkillNode",
    "call_text",
    "condition",
    "count_lines_of_code",
    "default_description",
    "describe",
    "evaluate",
    "expr_text",
    "extract_program_text",
    "firing_objects",
    "flat_violation",
    "fresh_ids",
    "insert_after",
    "insert_before",
    "links",
    "objects_in",
    "parse_het",
    "predicate_signatures",
    "replace_node",
    "statement_text",
    "to_text",
    "uses_predicate",
    "validate",
]
