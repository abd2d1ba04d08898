"""The predicate language of FrankenBot programs: typed expressions, the allowlist of predicates, a pure evaluator.

Conditions of `if`/`while` and the bodies of `@monitor` functions are expressions built only from:

- literals (numbers, strings, True/False), parameters of the enclosing composite (`ParamRef`);
- calls of the predicates in `PREDICATES` (nothing else can be called);
- `not`, `and`, `or`, comparisons (`<`, `<=`, `>`, `>=`, `==`, `!=`, chained), and `+ - * /` on numbers.

Values are `bool`, `float`, `str` (object names, text), a pose `(x, y, z)` in metres (world frame, position only),
or `None` for "unknown" (an object that is not visible, a pose that was never recorded). Unknown propagates
(Kleene logic): `not None` is None, `None and False` is False, `None or True` is True, a comparison or
arithmetic with None is None. `condition()` is what the executor uses: only True counts as true.

`evaluate` never raises on a world that lacks data (that is unknown), never executes anything, and never
touches anything but its arguments.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Literal

from shared.program.expr import Arith, BoolOp, Compare, Const, Expr, Literal_, Neg, Not, ParamRef, Pred

Vec3 = tuple[float, float, float]
Value = bool | float | str | Vec3 | None

ArgKind = Literal["object", "number", "pose", "text"]
ValueKind = Literal["bool", "number", "pose", "text"]


# ---------------------------------------------------------------- what the executor knows of the world
@dataclass(frozen=True)
class SceneView:
    """The world as a predicate sees it; the executor fills it from scene metadata at each evaluation.

    positions: visible objects only (an absent name is "not visible"), perception's estimate in metres.
    holding: the object the gripper holds, or None.
    gripper: finger opening in metres, or None when unknown.
    expected: the pose the executor recorded for each object at its last `locate` (u_t of the paper).
    extents: half-sizes (m) per object along the world axes, as perceived, used by `on_top` and `inside`; an
        object without them makes those predicates unknown (no size is assumed).
    located_scene: per located object, where everything visible was when it was located.
    depth_noise: the frame's quality from perception (RMS depth residual on the table, m), None if unknown.
    tcp: the tool centre point's position from the robot state, None if unknown.
    """

    positions: Mapping[str, Vec3] = field(default_factory=dict)
    holding: str | None = None
    gripper: float | None = None
    expected: Mapping[str, Vec3] = field(default_factory=dict)
    extents: Mapping[str, Vec3] = field(default_factory=dict)
    located_scene: Mapping[str, Mapping[str, Vec3]] = field(default_factory=dict)
    depth_noise: float | None = None
    tcp: Vec3 | None = None


# A frame's depth_noise above this (m): a noisy sensor. A clean frame's table lies within about 0.4 mm of its plane;
# the simulated sensor_noise anomaly's, about 4 mm. Perception filters such a frame; a program's monitors read it.
NOISY_FRAME = 0.0015


# ---------------------------------------------------------------- the allowlist
@dataclass(frozen=True)
class PredArg:
    name: str
    kind: ArgKind
    required: bool = True
    default: float | str | None = None
    """Filled in by the parser when the argument is left out ("" for `holding`'s object means "anything")."""


@dataclass(frozen=True)
class PredicateSpec:
    name: str
    args: tuple[PredArg, ...]
    returns: ValueKind
    description: str
    fn: Callable[..., Value] = field(repr=False, compare=False)

    def signature(self) -> str:
        parts = []
        for a in self.args:
            parts.append(f"{a.name}: {a.kind}" + ("" if a.required else f" = {a.default!r}"))
        return f"{self.name}({', '.join(parts)}) -> {self.returns}"


def _dist(a: Vec3, b: Vec3) -> float:
    return math.dist(a, b)


def _holding(w: SceneView, obj: str) -> Value:
    return w.holding is not None if obj == "" else w.holding == obj


def _visible(w: SceneView, obj: str) -> Value:
    return obj in w.positions


def _near(w: SceneView, a: Vec3 | None, b: Vec3 | None, within: float | None) -> Value:
    if a is None or b is None or within is None:
        return None
    return _dist(a, b) <= within


def _on_top(w: SceneView, a: str, b: str, xy_tol: float | None) -> Value:
    if w.holding is not None and w.holding in (a, b):
        return (
            False  # what the gripper holds rests on nothing, and nothing rests on it (hidden under the fingers or not)
        )
    pa, pb = w.positions.get(a), w.positions.get(b)
    if pa is None or pb is None or xy_tol is None:
        return None
    ea, eb = w.extents.get(a), w.extents.get(b)
    if ea is None or eb is None:
        return None
    ha, hb = ea[2], eb[2]
    dz = pa[2] - pb[2]
    return math.hypot(pa[0] - pb[0], pa[1] - pb[1]) <= xy_tol and 0.0 < dz <= ha + hb + xy_tol


def _inside(w: SceneView, a: str, container: str, margin: float | None) -> Value:
    pa, pc = w.positions.get(a), w.positions.get(container)
    if pa is None or pc is None or margin is None:
        return None
    half = w.extents.get(container)
    if half is None:
        return None
    return all(abs(pa[i] - pc[i]) <= half[i] + margin for i in range(3))


def _distance(w: SceneView, a: Vec3 | None, b: Vec3 | None) -> Value:
    return None if a is None or b is None else _dist(a, b)


def _pose(w: SceneView, obj: str) -> Value:
    return w.positions.get(obj)


def _expected_pose(w: SceneView, obj: str) -> Value:
    return w.expected.get(obj)


def _moved(w: SceneView, obj: str, tolerance: float | None) -> Value:
    now, then = w.positions.get(obj), w.expected.get(obj)
    if now is None or then is None or tolerance is None:
        return None
    return _dist(now, then) > tolerance


def _xy_dist(a: Vec3, b: Vec3) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _new_neighbour(w: SceneView, obj: str, within: float | None) -> Value:
    at = w.positions.get(obj) or w.expected.get(obj)
    then, before = w.expected.get(obj), w.located_scene.get(obj)
    if at is None or then is None or before is None or within is None:
        return None
    for name, p in w.positions.items():
        if name == obj or name == w.holding or _xy_dist(p, at) > within:
            continue
        if name not in before or _xy_dist(before[name], then) > within:
            return True
    return False


def _stray_in(w: SceneView, container: str, allowed: str | None) -> Value:
    """Something the plan did not put there lies in the container: inside its perceived box, not held, not among
    `allowed`, and not already there when the container was located."""
    at, half, before = w.positions.get(container), w.extents.get(container), w.located_scene.get(container)
    if at is None or half is None or before is None or allowed is None:
        return None
    ok = {container, *(a.strip() for a in allowed.split(",") if a.strip())}

    def within(p: Vec3) -> bool:
        return abs(p[0] - at[0]) <= half[0] and abs(p[1] - at[1]) <= half[1] and p[2] <= at[2] + half[2]

    for name, p in w.positions.items():
        if name in ok or name == w.holding or not within(p):
            continue
        if name not in before or not within(before[name]):
            return True
    return False


def _depth_noise(w: SceneView) -> Value:
    return w.depth_noise


def _gripper_pose(w: SceneView) -> Value:
    return w.tcp


def _arm_over(w: SceneView, obj: str, within: float | None) -> Value:
    at = w.positions.get(obj) or w.expected.get(obj)
    if at is None or w.tcp is None or within is None:
        return None
    return _xy_dist(w.tcp, at) <= within


def _count(w: SceneView, prefix: str) -> Value:
    return float(sum(1 for name in w.positions if name.startswith(prefix)))


def _gripper_open(w: SceneView, threshold: float | None) -> Value:
    return None if w.gripper is None or threshold is None else w.gripper >= threshold


def _gripper_width(w: SceneView) -> Value:
    return w.gripper


def _axis(i: int) -> Callable[[SceneView, Vec3 | None], Value]:
    def fn(w: SceneView, p: Vec3 | None) -> Value:
        return None if p is None else p[i]

    return fn


def _point(w: SceneView, x: float | None, y: float | None, z: float | None) -> Value:
    return None if x is None or y is None or z is None else (x, y, z)


def _abs(w: SceneView, v: float | None) -> Value:
    return None if v is None else abs(v)


_O: ArgKind = "object"
_N: ArgKind = "number"
_P: ArgKind = "pose"
PREDICATES: dict[str, PredicateSpec] = {
    s.name: s
    for s in (
        PredicateSpec(
            "holding",
            (PredArg("object", _O, False, ""),),
            "bool",
            "the gripper holds this object (any object when left out)",
            _holding,
        ),
        PredicateSpec("visible", (PredArg("object", _O),), "bool", "perception sees the object now", _visible),
        PredicateSpec(
            "near",
            (PredArg("a", _P), PredArg("b", _P), PredArg("within", _N, False, 0.05)),
            "bool",
            "the two poses are at most `within` metres apart",
            _near,
        ),
        PredicateSpec(
            "on_top",
            (PredArg("object", _O), PredArg("base", _O), PredArg("xy_tol", _N, False, 0.03)),
            "bool",
            "object rests on base: centres within xy_tol horizontally, object above base by at most their heights",
            _on_top,
        ),
        PredicateSpec(
            "inside",
            (PredArg("object", _O), PredArg("container", _O), PredArg("margin", _N, False, 0.0)),
            "bool",
            "the object's centre lies within the container's box (half-extents + margin)",
            _inside,
        ),
        PredicateSpec(
            "distance", (PredArg("a", _P), PredArg("b", _P)), "number", "Euclidean distance in metres", _distance
        ),
        PredicateSpec(
            "pose", (PredArg("object", _O),), "pose", "the object's position now (unknown if not visible)", _pose
        ),
        PredicateSpec(
            "expected_pose",
            (PredArg("object", _O),),
            "pose",
            "the object's position recorded at its last locate (unknown before one)",
            _expected_pose,
        ),
        PredicateSpec(
            "moved",
            (PredArg("object", _O), PredArg("tolerance", _N, False, 0.02)),
            "bool",
            "the object is more than `tolerance` metres from its expected pose",
            _moved,
        ),
        PredicateSpec(
            "new_neighbour",
            (PredArg("object", _O), PredArg("within", _N, False, 0.06)),
            "bool",
            "something not held has come within `within` metres (horizontally) of the object since its last locate",
            _new_neighbour,
        ),
        PredicateSpec(
            "stray_in",
            (PredArg("container", _O), PredArg("allowed", "text", False, "")),
            "bool",
            "something not held and not among `allowed` (comma-separated names) has come inside the container's "
            "perceived box since its last locate",
            _stray_in,
        ),
        PredicateSpec(
            "depth_noise",
            (),
            "number",
            "the camera frame's depth noise: RMS height (m) of the bare table's points off its plane (~0.0004 clean)",
            _depth_noise,
        ),
        PredicateSpec("gripper_pose", (), "pose", "the tool centre point's position now", _gripper_pose),
        PredicateSpec(
            "arm_over",
            (PredArg("object", _O), PredArg("within", _N, False, 0.12)),
            "bool",
            "the gripper is within `within` metres horizontally of the object (so it may hide it from the camera)",
            _arm_over,
        ),
        PredicateSpec(
            "count",
            (PredArg("prefix", "text", False, ""),),
            "number",
            "how many visible objects have a name starting with prefix (all when left out)",
            _count,
        ),
        PredicateSpec(
            "gripper_open",
            (PredArg("threshold", _N, False, 0.05),),
            "bool",
            "the finger opening is at least threshold metres",
            _gripper_open,
        ),
        PredicateSpec("gripper_width", (), "number", "the finger opening in metres", _gripper_width),
        PredicateSpec("x", (PredArg("p", _P),), "number", "x coordinate of a pose", _axis(0)),
        PredicateSpec("y", (PredArg("p", _P),), "number", "y coordinate of a pose", _axis(1)),
        PredicateSpec("z", (PredArg("p", _P),), "number", "z coordinate (height) of a pose", _axis(2)),
        PredicateSpec(
            "point",
            (PredArg("x", _N), PredArg("y", _N), PredArg("z", _N)),
            "pose",
            "a fixed position in metres, world frame",
            _point,
        ),
        PredicateSpec("abs", (PredArg("value", _N),), "number", "absolute value", _abs),
    )
}


def predicate_signatures() -> list[str]:
    """One line per predicate, for prompts."""
    return [f"{s.signature()}  # {s.description}" for s in PREDICATES.values()]


# ---------------------------------------------------------------- evaluation
class EvaluationError(ValueError):
    """The expression is not one the parser can produce (unknown predicate, unbound parameter)."""


def _num(v: Value) -> float | None:
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def _truth(v: Value) -> bool | None:
    return v if isinstance(v, bool) else None


def _compare(op: str, a: Value, b: Value) -> bool | None:
    if a is None or b is None:
        return None
    if op == "==":
        return a == b
    if op == "!=":
        return a != b
    x, y = _num(a), _num(b)
    if x is None or y is None:
        return None
    if op == "<":
        return x < y
    if op == "<=":
        return x <= y
    if op == ">":
        return x > y
    return x >= y


def evaluate(expr: Expr, world: SceneView, bindings: Mapping[str, Literal_] | None = None) -> Value:
    """The value of `expr` in `world`; `bindings` gives the composite's parameters. Pure: reads its arguments only."""
    if isinstance(expr, Const):
        v = expr.value
        return float(v) if isinstance(v, int) and not isinstance(v, bool) else v
    if isinstance(expr, ParamRef):
        if bindings is None or expr.name not in bindings:
            raise EvaluationError(f"parameter {expr.name!r} is not bound")
        b = bindings[expr.name]
        return float(b) if isinstance(b, int) and not isinstance(b, bool) else b
    if isinstance(expr, Pred):
        spec = PREDICATES.get(expr.name)
        if spec is None or len(expr.args) != len(spec.args):
            raise EvaluationError(f"not a predicate call: {expr.name}/{len(expr.args)}")
        args = [evaluate(a, world, bindings) for a in expr.args]
        for a, sa in zip(args, spec.args, strict=True):
            if a is None and sa.kind in ("object", "text") and sa.required:
                return None
        return spec.fn(world, *args)
    if isinstance(expr, Not):
        t = _truth(evaluate(expr.operand, world, bindings))
        return None if t is None else not t
    if isinstance(expr, BoolOp):
        unknown = False
        for sub in expr.values:
            t = _truth(evaluate(sub, world, bindings))
            if t is None:
                unknown = True
            elif t is (expr.op == "or"):
                return t  # True decides an `or`, False decides an `and`
        return None if unknown else expr.op == "and"
    if isinstance(expr, Compare):
        left = evaluate(expr.left, world, bindings)
        result: bool | None = True
        for op, comp in zip(expr.ops, expr.comparators, strict=True):
            right = evaluate(comp, world, bindings)
            r = _compare(op, left, right)
            if r is False:
                return False
            if r is None:
                result = None
            left = right
        return result
    if isinstance(expr, Arith):
        x, y = _num(evaluate(expr.left, world, bindings)), _num(evaluate(expr.right, world, bindings))
        if x is None or y is None:
            return None
        if expr.op == "+":
            return x + y
        if expr.op == "-":
            return x - y
        if expr.op == "*":
            product = x * y
            return product if math.isfinite(product) else None
        return None if y == 0 else x / y
    if isinstance(expr, Neg):
        n = _num(evaluate(expr.operand, world, bindings))
        return None if n is None else -n
    raise EvaluationError(f"not an expression: {type(expr).__name__}")


def condition(expr: Expr, world: SceneView, bindings: Mapping[str, Literal_] | None = None) -> bool:
    """An if/while/monitor condition: true only when the expression is True (unknown counts as false)."""
    return evaluate(expr, world, bindings) is True


def subexpressions(expr: Expr) -> Iterator[Expr]:
    """Every part of an expression, itself first, in source order."""
    stack: list[Expr] = [expr]
    while stack:
        e = stack.pop()
        yield e
        if isinstance(e, Pred):
            parts: list[Expr] = list(e.args)
        elif isinstance(e, Not | Neg):
            parts = [e.operand]
        elif isinstance(e, BoolOp):
            parts = list(e.values)
        elif isinstance(e, Compare):
            parts = [e.left, *e.comparators]
        elif isinstance(e, Arith):
            parts = [e.left, e.right]
        else:
            parts = []
        stack.extend(reversed(parts))


def objects_in(expr: Expr) -> list[str]:
    """The object names a condition is about: the literal object (and pose) arguments of its predicates."""
    found: list[str] = []
    for e in subexpressions(expr):
        spec = PREDICATES.get(e.name) if isinstance(e, Pred) else None
        if spec is None or not isinstance(e, Pred):
            continue
        for a, arg in zip(spec.args, e.args, strict=False):
            name = arg.value if isinstance(arg, Const) and isinstance(arg.value, str) else ""
            if a.kind in ("object", "pose") and name and name not in found:
                found.append(name)
    return found


def uses_predicate(expr: Expr, name: str) -> bool:
    """Whether a condition calls the predicate `name` anywhere."""
    return any(isinstance(e, Pred) and e.name == name for e in subexpressions(expr))
