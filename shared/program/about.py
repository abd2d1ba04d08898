"""What a monitor is about: the objects its firing condition tests, not those of its `unless` clause.

The language has no `unless` keyword. A monitor's condition is a conjunction, and what exempts a case is written
as one more conjunct under `not`: the offline planner's stacking monitors read
`not holding("red_block") and moved("red_block", 0.03) and not on_top("red_block", "blue_block")` (its
`_unless`), so `objects_in` finds both blocks in every one of them, though `red_block_moved` watches the red
block only. Syntax alone cannot tell such a clause from a firing test under `not` (`not visible("red_block")` is
the occlusion monitor's test), so the rule is about what the conjuncts share:

- every conjunct must hold for the monitor to fire, so the objects it watches are those that every conjunct
  naming an object tests; a conjunct that also names another object (`on_top(red, blue)`) narrows *when* it
  fires, not *what* it is about;
- where the conjuncts share no object (`moved("red_block") and not holding("blue_block")`), the conjuncts not
  under `not` are the firing test (the negated ones are the exemptions), and failing that, all of them;
- an `or` fires on any branch: it is about the objects of each branch (each read by the same rule).
"""

from __future__ import annotations

from collections.abc import Iterable

from shared.program.expr import BoolOp, Expr, Not
from shared.program.predicates import objects_in


def conjuncts(expr: Expr) -> list[Expr]:
    """The top-level clauses of a conjunction (nested `and`s flattened); a condition that is not one: itself."""
    if isinstance(expr, BoolOp) and expr.op == "and":
        return [c for v in expr.values for c in conjuncts(v)]
    return [expr]


def firing_objects(expr: Expr) -> list[str]:
    """The objects a monitor's condition fires about, in the order they first appear (see the module's rule)."""
    if _is_or(expr):
        assert isinstance(expr, BoolOp)
        return _unique(name for branch in expr.values for name in firing_objects(branch))
    named = [(c, firing_objects(c) if _is_or(c) else objects_in(c)) for c in conjuncts(expr)]
    named = [(c, objs) for c, objs in named if objs]
    if not named:
        return []
    shared = set(named[0][1]).intersection(*(objs for _, objs in named[1:]))
    if shared:
        return [n for n in named[0][1] if n in shared]
    plain = [objs for c, objs in named if not isinstance(c, Not)] or [objs for _, objs in named]
    return _unique(n for objs in plain for n in objs)


def _is_or(expr: Expr) -> bool:
    return isinstance(expr, BoolOp) and expr.op == "or"


def _unique(names: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(names))
