"""The predicate allowlist and its pure evaluator over a SceneView."""

from __future__ import annotations

import copy
import math

import pytest

from shared.messages import ParamSpec, SkillSpec
from shared.program import (
    PREDICATES,
    Arith,
    BoolOp,
    Compare,
    Const,
    EvaluationError,
    Expr,
    IfNode,
    Neg,
    Not,
    ParamRef,
    Pred,
    SceneView,
    condition,
    evaluate,
    expr_text,
    parse_het,
    predicate_signatures,
)

SKILLS = [
    SkillSpec(name="home", description="go home"),
    SkillSpec(name="grasp", description="grasp", params=[ParamSpec(name="object", type="object")]),
]

# red_block stacked on blue_block; the bin's centre 0.3 m away; pen not visible; red moved 3 cm since located
WORLD = SceneView(
    positions={
        "red_block": (0.50, 0.10, 0.06),
        "blue_block": (0.50, 0.10, 0.02),
        "bin": (0.50, -0.20, 0.05),
        "block_spare": (0.20, 0.20, 0.02),
    },
    holding="red_block",
    gripper=0.04,
    expected={"red_block": (0.50, 0.07, 0.06), "blue_block": (0.50, 0.10, 0.02), "pen": (0.1, 0.1, 0.01)},
    extents={
        "bin": (0.10, 0.10, 0.05),
        "red_block": (0.02, 0.02, 0.02),
        "blue_block": (0.02, 0.02, 0.02),
        "block_spare": (0.02, 0.02, 0.02),
    },
)


def cond(text: str, objects: list[str] | None = None) -> Expr:
    """The condition of `if <text>:` as the parser compiles it."""
    program = parse_het(f"def main():\n    if {text}:\n        home()\n", SKILLS, objects)
    assert program.entry is not None
    head = program.nodes[program.entry]
    assert isinstance(head, IfNode)
    return head.cond


def value(text: str, world: SceneView = WORLD) -> object:
    return evaluate(cond(text), world)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('holding("red_block")', True),
        ('holding("blue_block")', False),
        ("holding()", True),
        ('visible("bin")', True),
        ('visible("pen")', False),
        ('near("red_block", "blue_block")', True),  # 4 cm apart, within the default 5 cm
        ('near("red_block", "blue_block", 0.03)', False),
        ('near(pose("red_block"), point(0.5, 0.1, 0.0), within=0.1)', True),
        ('on_top("red_block", "blue_block")', False),  # held: it rests on nothing, though just above blue
        ('on_top("blue_block", "red_block")', False),
        ('on_top("red_block", "bin")', False),
        ('inside("red_block", "bin")', False),
        ('inside("red_block", "bin", margin=0.3)', True),
        ('moved("red_block")', True),
        ('moved("red_block", tolerance=0.05)', False),
        ('moved("blue_block")', False),
        ("gripper_open()", False),  # 4 cm < the 5 cm default
        ("gripper_open(0.03)", True),
        ('distance(pose("red_block"), expected_pose("red_block")) > 0.02', True),
        ('distance("red_block", "bin") == 0.3', False),  # floats: use a tolerance
        ('abs(distance("red_block", "bin") - 0.30017) < 1e-5', True),
        ('count() == 4 and count("block") == 1 and count("bin") == 1', True),
        ('z(pose("red_block")) > z(pose("blue_block")) + 0.03', True),
        ('x(pose("bin")) == 0.5 and y(pose("bin")) < 0', True),
        ("gripper_width() * 2 == 0.08", True),
        ("-gripper_width() < 0", True),
        ('1 < 2 <= 2 < 3 and not (1 > 2) and (False or visible("bin"))', True),
        ('"a" == "a" and "a" != "b" and True == True', True),
        ("1 / 0 > 0", None),  # division by zero is unknown, not a crash
    ],
)
def test_predicates_over_a_small_scene(text: str, expected: object) -> None:
    assert value(text) == expected


def test_distance_and_pose_values() -> None:
    assert evaluate(cond('distance("red_block", "bin") > 0'), WORLD) is True
    d = evaluate(
        Pred(
            name="distance",
            args=[Pred(name="pose", args=[Const(value="red_block")]), Pred(name="pose", args=[Const(value="bin")])],
        ),
        WORLD,
    )
    assert isinstance(d, float) and math.isclose(d, math.dist((0.5, 0.1, 0.06), (0.5, -0.2, 0.05)))
    assert evaluate(Pred(name="pose", args=[Const(value="bin")]), WORLD) == (0.50, -0.20, 0.05)
    assert evaluate(Pred(name="expected_pose", args=[Const(value="pen")]), WORLD) == (0.1, 0.1, 0.01)
    assert evaluate(Pred(name="point", args=[Const(value=1), Const(value=2), Const(value=3)]), WORLD) == (1.0, 2.0, 3.0)


# ------------------------------------------------------------------ unknown values
@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('visible("pen")', False),  # visibility itself is known
        ('near("pen", "bin")', None),
        ('distance(pose("pen"), expected_pose("pen")) > 0.02', None),
        ('moved("pen")', None),
        ('moved("bin")', None),  # never located: no expected pose
        ('not moved("pen")', None),
        ('moved("pen") and False', False),
        ('moved("pen") and True', None),
        ('moved("pen") or True', True),
        ('moved("pen") or False', None),
        ('z(pose("pen")) + 1 > 0', None),
        ('on_top("pen", "bin")', None),
        ('inside("pen", "bin")', None),
        ('1 < z(pose("pen")) < 2', None),
        ('3 < 2 < z(pose("pen"))', False),  # a chain stops at its first False
    ],
)
def test_unknown_propagates_kleene_style(text: str, expected: object) -> None:
    assert value(text) is expected


def test_a_condition_is_true_only_when_true() -> None:
    assert condition(cond('moved("red_block")'), WORLD) is True
    assert condition(cond('moved("pen")'), WORLD) is False  # unknown
    assert condition(cond('not moved("pen")'), WORLD) is False  # still unknown
    assert condition(cond("gripper_open()"), WORLD) is False


def test_an_empty_world_knows_nothing() -> None:
    empty = SceneView()
    assert value("holding()", empty) is False
    assert value('visible("bin")', empty) is False
    assert value("gripper_open()", empty) is None
    assert value("count() == 0", empty) is True
    assert value('moved("bin")', empty) is None


def test_every_predicate_evaluates_with_its_defaults_on_an_empty_world() -> None:
    samples: dict[str, Expr] = {"object": Const(value="bin"), "text": Const(value="b"), "number": Const(value=1.0)}
    samples["pose"] = Pred(name="point", args=[Const(value=0.0)] * 3)
    for spec in PREDICATES.values():
        args = [samples[a.kind] for a in spec.args]
        result = evaluate(Pred(name=spec.name, args=args), SceneView())
        kinds = {"bool": bool, "number": float, "pose": tuple}
        assert result is None or isinstance(result, kinds[spec.returns]), spec.name


# ------------------------------------------------------------------ parameters, errors, purity
def test_parameters_come_from_the_bindings() -> None:
    expr = Not(operand=Pred(name="holding", args=[ParamRef(name="obj")]))
    assert evaluate(expr, WORLD, {"obj": "blue_block"}) is True
    assert evaluate(expr, WORLD, {"obj": "red_block"}) is False
    assert evaluate(Compare(left=ParamRef(name="h"), ops=[">"], comparators=[Const(value=1)]), WORLD, {"h": 2}) is True
    with pytest.raises(EvaluationError, match="not bound"):
        evaluate(expr, WORLD)


def test_expressions_the_parser_cannot_produce_are_refused() -> None:
    with pytest.raises(EvaluationError, match="not a predicate"):
        evaluate(Pred(name="__import__", args=[Const(value="os")]), WORLD)
    with pytest.raises(EvaluationError, match="not a predicate"):
        evaluate(Pred(name="visible", args=[]), WORLD)


def test_evaluation_is_pure() -> None:
    world = copy.deepcopy(WORLD)
    for text in ['moved("red_block")', 'near("red_block", "bin")', "count() > 1", 'inside("red_block", "bin")']:
        evaluate(cond(text), world)
    assert world == WORLD


def test_arithmetic_overflow_is_unknown() -> None:
    big = Arith(op="*", left=Const(value=1e300), right=Const(value=1e300))
    assert evaluate(big, WORLD) is None
    assert evaluate(Neg(operand=Const(value=2)), WORLD) == -2.0


# ------------------------------------------------------------------ text and signatures
@pytest.mark.parametrize(
    "text",
    [
        "holding()",
        "not holding('red_block')",
        "near(pose('red_block'), pose('bin'), 0.1)",
        "(visible('bin') or holding()) and not (count() > 2.0 or gripper_open(0.02))",
        "holding() and (visible('bin') and True)",
        "1.0 - (2.0 - 3.0) > -1.0 * (z(pose('bin')) + 1.0) / 2.0",
        "-z(pose('bin')) < 0.0",
        "(not holding()) == False",
        "0.0 < x(pose('bin')) <= 1.0",
    ],
)
def test_expression_text_reads_back_as_the_same_expression(text: str) -> None:
    expr = cond(text)
    assert expr_text(expr) == text
    assert cond(expr_text(expr)) == expr


def test_defaults_are_left_out_of_the_text() -> None:
    assert expr_text(cond("near('bin', 'red_block', 0.05)")) == "near(pose('bin'), pose('red_block'))"
    assert expr_text(cond("gripper_open(0.05)")) == "gripper_open()"
    assert expr_text(cond("count('') > 1")) == "count() > 1.0"


def test_the_predicate_list_for_prompts() -> None:
    lines = predicate_signatures()
    assert len(lines) == len(PREDICATES)
    assert "holding(object: object = '') -> bool  # the gripper holds this object (any object when left out)" in lines
    assert any(line.startswith("distance(a: pose, b: pose) -> number") for line in lines)
    expected = {"holding", "visible", "near", "on_top", "inside", "distance", "pose", "expected_pose", "moved"}
    expected |= {"count", "gripper_open", "gripper_width", "x", "y", "z", "point", "abs"}
    expected |= {"new_neighbour", "stray_in", "depth_noise", "gripper_pose", "arm_over"}
    assert set(PREDICATES) == expected


def test_expression_models_round_trip_as_json() -> None:
    from pydantic import TypeAdapter

    adapter: TypeAdapter[Expr] = TypeAdapter(Expr)
    expr = cond("(visible('bin') or holding()) and not 1.0 + z(pose('bin')) > -2.0")
    assert adapter.validate_json(adapter.dump_json(expr)) == expr
    assert isinstance(expr, BoolOp)


# ------------------------------------------------------------------ the predicates the tier-1 monitors use
def test_new_neighbour_is_something_that_came_near_since_the_locate() -> None:
    located = {"red_block": {"red_block": (0.5, 0.1, 0.02), "blue_block": (0.3, 0.1, 0.02)}}
    base = {"red_block": (0.5, 0.1, 0.02), "blue_block": (0.3, 0.1, 0.02)}
    kw = {"expected": {"red_block": (0.5, 0.1, 0.02)}, "located_scene": located}
    assert value('new_neighbour("red_block")', SceneView(positions=base, **kw)) is False
    crowded = {**base, "obstacle_1": (0.545, 0.1, 0.03)}
    assert value('new_neighbour("red_block")', SceneView(positions=crowded, **kw)) is True
    assert value('new_neighbour("red_block", 0.04)', SceneView(positions=crowded, **kw)) is False
    # A neighbour already there at the locate is not new; one that moved in is.
    near_at_locate = {"red_block": {**located["red_block"], "obstacle_1": (0.545, 0.1, 0.03)}}
    assert (
        value('new_neighbour("red_block")', SceneView(positions=crowded, **{**kw, "located_scene": near_at_locate}))
        is False
    )
    moved_in = {**base, "blue_block": (0.46, 0.1, 0.02)}
    assert value('new_neighbour("red_block")', SceneView(positions=moved_in, **kw)) is True
    # The held object does not count (it is carried past on purpose); nothing is known before a locate.
    assert value('new_neighbour("red_block")', SceneView(positions=moved_in, holding="blue_block", **kw)) is False
    assert value('new_neighbour("red_block")', SceneView(positions=crowded)) is None


def test_stray_in_is_something_the_plan_did_not_put_in_the_container() -> None:
    box = (0.2, 0.6, 0.07)
    scene = {"storage_box": box, "toy": (0.0, 0.3, 0.025)}
    kw = {"extents": {"storage_box": (0.15, 0.15, 0.07)}, "located_scene": {"storage_box": scene}}
    assert value('stray_in("storage_box", "toy")', SceneView(positions=scene, **kw)) is False
    # The planned item in the box is allowed; so is what is held (carried over the box on purpose).
    toy_in = {**scene, "toy": (0.22, 0.62, 0.025)}
    assert value('stray_in("storage_box", "toy")', SceneView(positions=toy_in, **kw)) is False
    assert value('stray_in("storage_box")', SceneView(positions=toy_in, **kw)) is True
    assert value('stray_in("storage_box")', SceneView(positions=toy_in, holding="toy", **kw)) is False
    obstacle = {**scene, "obstacle_2": (0.2, 0.6, 0.046)}
    assert value('stray_in("storage_box", "toy")', SceneView(positions=obstacle, **kw)) is True
    assert value('stray_in("storage_box", "toy, obstacle_2")', SceneView(positions=obstacle, **kw)) is False
    # Beside the box is not in it; what was in it when it was located is not new; nothing is known before.
    beside = {**scene, "obstacle_2": (0.4, 0.6, 0.046)}
    assert value('stray_in("storage_box", "toy")', SceneView(positions=beside, **kw)) is False
    there = {**kw, "located_scene": {"storage_box": obstacle}}
    assert value('stray_in("storage_box", "toy")', SceneView(positions=obstacle, **there)) is False
    assert value('stray_in("storage_box", "toy")', SceneView(positions=obstacle)) is None
    no_size = {"located_scene": kw["located_scene"]}
    assert value('stray_in("storage_box", "toy")', SceneView(positions=obstacle, **no_size)) is None


def test_depth_noise_gripper_pose_and_arm_over() -> None:
    w = SceneView(positions={"red_block": (0.5, 0.1, 0.02)}, depth_noise=0.004, tcp=(0.45, 0.1, 0.3))
    assert value("depth_noise() > 0.0015", w) is True
    assert value("depth_noise() > 0.0015", SceneView()) is None  # unknown: a monitor over it does not fire
    assert value("z(gripper_pose()) > 0.29", w) is True
    assert value('arm_over("red_block")', w) is True  # 5 cm away horizontally, whatever the height
    assert value('arm_over("red_block", 0.04)', w) is False
    assert value('arm_over("red_block")', SceneView(positions=w.positions)) is None


def test_on_top_and_inside_need_perceived_sizes_and_assume_none() -> None:
    """No default size: an object whose extents perception did not give makes them unknown, not guessed."""
    sizeless = SceneView(positions={"a": (0.5, 0.1, 0.06), "b": (0.5, 0.1, 0.02)})
    assert evaluate(cond('on_top("a", "b")', ["a", "b"]), sizeless) is None
    assert evaluate(cond('inside("a", "b")', ["a", "b"]), sizeless) is None
    sized = SceneView(positions=sizeless.positions, extents={"a": (0.02, 0.02, 0.02), "b": (0.02, 0.02, 0.02)})
    assert evaluate(cond('on_top("a", "b")', ["a", "b"]), sized) is True
    apart = SceneView(positions={"a": (0.5, 0.1, 0.14), "b": (0.5, 0.1, 0.02)}, extents=sized.extents)
    assert evaluate(cond('on_top("a", "b")', ["a", "b"]), apart) is False  # 12 cm above is not resting on it


def test_what_the_gripper_holds_rests_on_nothing_even_hidden_under_the_fingers() -> None:
    """A monitor's `and not on_top(held, base)` must not go unknown while the fingers hide the held block: on_top
    is false for what the gripper holds, whether perception sees it or not."""
    hidden = SceneView(positions={"b": (0.5, 0.1, 0.02)}, extents={"b": (0.02, 0.02, 0.02)}, holding="a")
    assert evaluate(cond('on_top("a", "b")', ["a", "b"]), hidden) is False
    assert evaluate(cond('on_top("b", "a")', ["a", "b"]), hidden) is False
    assert evaluate(cond('on_top("a", "b")', ["a", "b"]), SceneView(positions=hidden.positions)) is None
