"""The expression tree of conditions and monitors: literals, parameters, predicates, logic, comparisons, arithmetic.

Values are `bool`, `float`, `str` (object names, text), a pose `(x, y, z)` in metres (world frame, position only),
or `None` for "unknown". The allowlist of predicates and the evaluator are shared/program/predicates.py.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

Literal_ = str | int | float | bool


class _Expr(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Const(_Expr):
    kind: Literal["const"] = "const"
    value: bool | int | float | str


class ParamRef(_Expr):
    """A parameter of the enclosing composite; bound when the composite is called."""

    kind: Literal["param"] = "param"
    name: str


class Pred(_Expr):
    """A call of an allowlisted predicate; `args` holds every argument of its signature (defaults filled in)."""

    kind: Literal["pred"] = "pred"
    name: str
    args: list[Expr] = Field(default_factory=list)


class Not(_Expr):
    kind: Literal["not"] = "not"
    operand: Expr


class BoolOp(_Expr):
    kind: Literal["boolop"] = "boolop"
    op: Literal["and", "or"]
    values: list[Expr]


CompareOp = Literal["<", "<=", ">", ">=", "==", "!="]


class Compare(_Expr):
    """`left ops[0] comparators[0] ops[1] comparators[1] ...`, Python's chained comparison."""

    kind: Literal["compare"] = "compare"
    left: Expr
    ops: list[CompareOp]
    comparators: list[Expr]


class Arith(_Expr):
    kind: Literal["arith"] = "arith"
    op: Literal["+", "-", "*", "/"]
    left: Expr
    right: Expr


class Neg(_Expr):
    kind: Literal["neg"] = "neg"
    operand: Expr


Expr = Annotated[Const | ParamRef | Pred | Not | BoolOp | Compare | Arith | Neg, Field(discriminator="kind")]

for _cls in (Pred, Not, BoolOp, Compare, Arith, Neg):
    _cls.model_rebuild()
