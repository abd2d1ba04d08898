"""Compiling expressions: literals and their types, call arguments, conditions, comparisons, predicates."""

from __future__ import annotations

import ast
import math
from collections.abc import Sequence
from typing import cast

from shared.program.expr import Arith, BoolOp, Compare, Const, Expr, Neg, Not, ParamRef, Pred
from shared.program.parser.limits import (
    MAX_ABS_NUMBER,
    MAX_EXPR_NODES,
    MAX_STRING_LITERAL,
)
from shared.program.parser.source import (
    callee,
    err,
    type_of_kind,
    value_kind,
)
from shared.program.parser.state import CompilerState, Scope
from shared.program.predicates import PREDICATES
from shared.program.tree import (
    ArgLiteral,
    ArgValue,
)

# A parameter used as two types takes the narrower one: an object name is a string, an int is a number.
UNIFY: dict[tuple[str, str], str] = {("object", "str"): "object", ("str", "object"): "object"}
UNIFY |= {("float", "int"): "int", ("int", "float"): "int"}


class ExpressionCompiler(CompilerState):
    """Literals and their types, call arguments, conditions, comparisons and predicate calls."""

    def literal(self, node: ast.expr, max_len: int = MAX_STRING_LITERAL) -> ArgLiteral:
        if isinstance(node, ast.Constant) and node.value is None:
            raise err(node, "None is not a value here")
        value_node, negate = node, False
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            value_node, negate = node.operand, isinstance(node.op, ast.USub)
            if not (isinstance(value_node, ast.Constant) and type(value_node.value) in (int, float)):
                raise err(node, "only a number can be negated")
        if not isinstance(value_node, ast.Constant) or type(value_node.value) not in (str, int, float, bool):
            raise err(node, f"arguments must be literals (strings, numbers, True/False), not {type(node).__name__}")
        v = cast(ArgLiteral, value_node.value)
        if isinstance(v, str):
            if len(v) > max_len:
                raise err(node, f"string literal longer than {max_len} characters")
            return v
        if isinstance(v, bool):
            return v
        if not math.isfinite(v) or abs(v) > MAX_ABS_NUMBER:
            raise err(node, f"number out of range (finite, at most {MAX_ABS_NUMBER:g} in size)")
        return -v if negate else v

    def int_literal(self, node: ast.expr, what: str, lo: int, hi: int) -> int:
        v = self.literal(node)
        if isinstance(v, bool) or not isinstance(v, int):
            raise err(node, f"{what} must be an integer literal")
        if not lo <= v <= hi:
            raise err(node, f"{what} must be between {lo} and {hi}, not {v}")
        return v

    def coerce(self, value: ArgLiteral, ptype: str, pname: str, node: ast.AST) -> ArgLiteral:
        if ptype == "any":
            return value
        if ptype in ("object", "str"):
            if not isinstance(value, str):
                raise err(node, f"parameter {pname!r} must be a string")
            if ptype == "object":
                self.check_object(value, node)
            return value
        if ptype == "bool":
            if not isinstance(value, bool):
                raise err(node, f"parameter {pname!r} must be True or False")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise err(node, f"parameter {pname!r} must be a number")
        if ptype == "int":
            if not isinstance(value, int):
                raise err(node, f"parameter {pname!r} must be an integer")
            return value
        return float(value)

    def check_object(self, name: str, node: ast.AST) -> None:
        if self.objects is not None and name not in self.objects:
            known = ", ".join(self.objects) or "none"
            raise err(node, f"unknown object {name!r} (objects in the scene: {known})")

    def constrain(self, scope: Scope, name: str, ptype: str, node: ast.AST) -> None:
        current = scope.params[name]
        if current == "any" or current == ptype or ptype == "any":
            scope.params[name] = ptype if current == "any" else current
            return
        unified = UNIFY.get((current, ptype))
        if unified is None:
            raise err(node, f"parameter {name!r} is used as {current} and as {ptype}")
        scope.params[name] = unified

    def argument(self, node: ast.expr, ptype: str, pname: str, scope: Scope) -> ArgValue:
        if isinstance(node, ast.Starred):
            raise err(node, "*args are not allowed")
        if isinstance(node, ast.Name) and node.id in scope.params:
            self.constrain(scope, node.id, ptype, node)
            return ParamRef(name=node.id)
        return self.coerce(self.literal(node), ptype, pname, node)

    def bind(
        self, call: ast.Call, name: str, params: Sequence[tuple[str, str, bool]], scope: Scope
    ) -> dict[str, ArgValue]:
        """Arguments of a skill or composite call, by parameter name, in parameter order."""
        if len(call.args) > len(params):
            raise err(call, f"{name}() takes {len(params)} arguments, {len(call.args)} given")
        args: dict[str, ArgValue] = {}
        for (pname, ptype, _), arg in zip(params, call.args, strict=False):
            args[pname] = self.argument(arg, ptype, pname, scope)
        by_name = {p[0]: p for p in params}
        for kw in call.keywords:
            if kw.arg is None:
                raise err(kw.value, "**kwargs are not allowed")
            named = by_name.get(kw.arg)
            if named is None:
                raise err(kw.value, f"{name}() has no parameter {kw.arg!r}")
            if kw.arg in args:
                raise err(kw.value, f"{name}() got parameter {kw.arg!r} twice")
            args[kw.arg] = self.argument(kw.value, named[1], named[0], scope)
        missing = [p[0] for p in params if p[2] and p[0] not in args]
        if missing:
            raise err(call, f"{name}() is missing {', '.join(missing)}")
        return {p[0]: args[p[0]] for p in params if p[0] in args}

    # ------------------------------------------------------------ expressions
    def condition(self, node: ast.expr, scope: Scope) -> Expr:
        budget = [MAX_EXPR_NODES]
        expr, kind = self.expr(node, scope, budget)
        if kind == "any" and isinstance(expr, ParamRef):
            self.constrain(scope, expr.name, "bool", node)
        elif kind != "bool":
            raise err(node, f"a condition must be true or false, not a {kind}")
        return expr

    def expect(self, node: ast.expr, want: str, scope: Scope, budget: list[int]) -> Expr:
        expr, kind = self.expr(node, scope, budget)
        if kind == "any" and isinstance(expr, ParamRef):
            self.constrain(scope, expr.name, type_of_kind(want), node)
            return expr
        if kind != want:
            raise err(node, f"expected a {want}, not a {kind}")
        return expr

    def expr(self, node: ast.expr, scope: Scope, budget: list[int]) -> tuple[Expr, str]:
        budget[0] -= 1
        if budget[0] < 0:
            raise err(node, f"condition has more than {MAX_EXPR_NODES} parts")
        if isinstance(node, ast.Constant):
            v = self.literal(node)
            if isinstance(v, bool):
                return Const(value=v), "bool"
            if isinstance(v, str):
                return Const(value=v), "text"
            return Const(value=float(v)), "number"
        if isinstance(node, ast.Name):
            if node.id in scope.params:
                return ParamRef(name=node.id), value_kind(scope.params[node.id])
            if node.id in PREDICATES or node.id in self.specs or node.id in self.monitor_names:
                raise err(node, f"{node.id} is not a value: call it, {node.id}(...)")
            raise err(node, f"unknown name {node.id!r}")
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.Not):
                return Not(operand=self.expect(node.operand, "bool", scope, budget)), "bool"
            if isinstance(node.op, ast.USub):
                if isinstance(node.operand, ast.Constant) and type(node.operand.value) in (int, float):
                    return Const(value=-float(cast(float, self.literal(node.operand)))), "number"
                return Neg(operand=self.expect(node.operand, "number", scope, budget)), "number"
            if isinstance(node.op, ast.UAdd):
                return self.expect(node.operand, "number", scope, budget), "number"
            raise err(node, "the ~ operator is not allowed")
        if isinstance(node, ast.BoolOp):
            op = "and" if isinstance(node.op, ast.And) else "or"
            return BoolOp(op=op, values=[self.expect(v, "bool", scope, budget) for v in node.values]), "bool"
        if isinstance(node, ast.Compare):
            return self.compare(node, scope, budget), "bool"
        if isinstance(node, ast.BinOp):
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
            arith = ops.get(type(node.op))
            if arith is None:
                raise err(node, f"only + - * / are allowed, not {type(node.op).__name__}")
            left = self.expect(node.left, "number", scope, budget)
            right = self.expect(node.right, "number", scope, budget)
            return Arith(op=arith, left=left, right=right), "number"  # type: ignore[arg-type]
        if isinstance(node, ast.Call):
            return self.predicate(node, scope, budget)
        if isinstance(node, ast.Attribute):
            raise err(node, "attribute access is not allowed")
        if isinstance(node, ast.Subscript):
            raise err(node, "indexing is not allowed (use x(), y(), z() for a pose's coordinates)")
        raise err(node, f"{type(node).__name__} is not allowed in a condition")

    def compare(self, node: ast.Compare, scope: Scope, budget: list[int]) -> Compare:
        names = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
        ops: list[str] = []
        for op in node.ops:
            sym = names.get(type(op))
            if sym is None:
                raise err(node, f"comparison {type(op).__name__} is not allowed (use < <= > >= == !=)")
            ops.append(sym)
        operands = [node.left, *node.comparators]
        compiled = [self.expr(o, scope, budget) for o in operands]
        for i, sym in enumerate(ops):
            (a, ka), (b, kb) = compiled[i], compiled[i + 1]
            want = "number" if sym not in ("==", "!=") else (ka if ka != "any" else kb)
            if want == "pose":
                raise err(operands[i], "poses cannot be compared; use distance() or near()")
            for e, k, where in ((a, ka, operands[i]), (b, kb, operands[i + 1])):
                if k == "any" and want != "any" and isinstance(e, ParamRef):
                    self.constrain(scope, e.name, type_of_kind(want), where)
                elif want != "any" and k not in (want, "any"):
                    raise err(where, f"cannot compare a {k} with {sym} here (expected a {want})")
        return Compare(
            left=compiled[0][0],
            ops=ops,  # type: ignore[arg-type]
            comparators=[c[0] for c in compiled[1:]],
        )

    def predicate(self, node: ast.Call, scope: Scope, budget: list[int]) -> tuple[Expr, str]:
        if not isinstance(node.func, ast.Name):
            raise err(node, f"only predicates can be called in a condition, not {callee(node.func)}")
        name = node.func.id
        spec = PREDICATES.get(name)
        if spec is None:
            if name in self.specs or name in self.composite_defs:
                raise err(node, f"{name} is a skill: skill calls are steps, not part of a condition")
            if name == "bounded":
                raise err(node, "bounded(cond, N) is only for a while condition")
            raise err(node, f"unknown predicate {name!r} (predicates: {', '.join(PREDICATES)})")
        if len(node.args) > len(spec.args):
            raise err(node, f"{name}() takes {len(spec.args)} arguments, {len(node.args)} given")
        given: dict[str, ast.expr] = {}
        for pa, arg in zip(spec.args, node.args, strict=False):
            if isinstance(arg, ast.Starred):
                raise err(arg, "*args are not allowed")
            given[pa.name] = arg
        by_name = {pa.name: pa for pa in spec.args}
        for kw in node.keywords:
            if kw.arg is None:
                raise err(kw.value, "**kwargs are not allowed")
            if kw.arg not in by_name:
                raise err(kw.value, f"{name}() has no parameter {kw.arg!r}")
            if kw.arg in given:
                raise err(kw.value, f"{name}() got parameter {kw.arg!r} twice")
            given[kw.arg] = kw.value
        args: list[Expr] = []
        for pa in spec.args:
            given_arg = given.get(pa.name)
            if given_arg is None:
                if pa.required:
                    raise err(node, f"{name}() is missing {pa.name}")
                args.append(Const(value=pa.default if pa.default is not None else ""))
                continue
            args.append(self.pred_arg(given_arg, pa.kind, f"{name}() {pa.name}", scope, budget))
        return Pred(name=name, args=args), spec.returns

    def pred_arg(self, arg: ast.expr, kind: str, what: str, scope: Scope, budget: list[int]) -> Expr:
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
                raise err(arg, f"{what} must be {'a string' if kind == 'text' else 'an object name'}")
            budget[0] -= 1
            return Pred(name="pose", args=[obj]) if kind == "pose" else obj
        return self.expect(arg, kind, scope, budget)
