"""The HET parser: program text -> typed tree with monitors and handlers; everything else a located error."""

from __future__ import annotations

import builtins
import contextlib
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from shared.errors import FrankenBotError, ProgramParseError
from shared.messages import ParamSpec, SkillSpec
from shared.program import (
    DEFAULT_JUMP_BOUND,
    DEFAULT_WHILE_BOUND,
    BoolOp,
    CallNode,
    Compare,
    Const,
    EscalateNode,
    ExitNode,
    HetEditError,
    HetProgram,
    IfNode,
    JumpNode,
    LabelNode,
    LoopBound,
    Not,
    ParamRef,
    Pred,
    RetryNode,
    SkillNode,
    default_description,
    describe,
    fresh_ids,
    insert_after,
    insert_before,
    links,
    parse_het,
    replace_node,
    to_text,
    validate,
)
from shared.program.parser.limits import DEFAULT_EVERY, MAX_BLOCK_DEPTH, MAX_MONITORS, MAX_PROGRAM_CHARS, MAX_STATEMENTS

_OBJ = ParamSpec(name="object", type="object")
SKILLS = [
    SkillSpec(name="locate", description="find an object", params=[_OBJ]),
    SkillSpec(
        name="move_above",
        description="hover over an object",
        params=[_OBJ, ParamSpec(name="height", type="float", required=False, default=0.1)],
    ),
    SkillSpec(name="grasp", description="close on an object", params=[_OBJ]),
    SkillSpec(
        name="place_on",
        description="put the held object on another",
        params=[_OBJ, ParamSpec(name="target", type="object")],
    ),
    SkillSpec(
        name="lift", description="raise", params=[ParamSpec(name="height", type="float", required=False, default=0.15)]
    ),
    SkillSpec(name="wait", description="pause", params=[ParamSpec(name="steps", type="int")]),
    SkillSpec(name="say", description="log a line", params=[ParamSpec(name="text", type="str")]),
    SkillSpec(name="release", description="open the gripper"),
    SkillSpec(name="home", description="go home"),
]
OBJECTS = ["red_block", "blue_block", "bin"]


def parse(text: str, objects: list[str] | None = OBJECTS) -> HetProgram:
    return parse_het(textwrap.dedent(text), SKILLS, objects)


def body(*lines: str) -> str:
    """A main() holding `lines`, each at line 2, 3, ... (column 5 for an unindented line)."""
    return "def main():\n" + "".join(f"    {ln}\n" for ln in lines)


def at(p: HetProgram, node_id: str | None) -> Any:
    """The node with this id (typed Any: tests look at the fields of whichever kind it is)."""
    assert node_id is not None
    return p.nodes[node_id]


def chain(p: HetProgram, start: str | None) -> list[Any]:
    return list(p.block(start))


SKETCH = """\
@monitor(every=0.05)
def red_moved():
    return distance(pose("red_block"), expected_pose("red_block")) > 0.02

@handler(red_moved)
def relocate_red():
    locate("red_block")
    retry()

def main():
    locate("red_block")
    pick("red_block")
    if not holding("red_block"):
        jump("main")
    place_on("red_block", "blue_block")
"""


# ------------------------------------------------------------------ the design sketch
def test_the_design_sketch() -> None:
    skills = [*SKILLS, SkillSpec(name="pick", description="pick up", params=[_OBJ])]
    p = parse_het(SKETCH, skills, OBJECTS)
    (m,) = p.monitors
    assert (m.name, m.every, m.line) == ("red_moved", 0.05, 2)
    assert m.cond == Compare(
        left=Pred(
            name="distance",
            args=[
                Pred(name="pose", args=[Const(value="red_block")]),
                Pred(name="expected_pose", args=[Const(value="red_block")]),
            ],
        ),
        ops=[">"],
        comparators=[Const(value=0.02)],
    )
    h = p.handlers["red_moved"]
    assert (h.name, h.monitor, h.max_runs) == ("relocate_red", "red_moved", 3)
    handler_nodes = chain(p, h.entry)
    assert [n.kind for n in handler_nodes] == ["skill", "retry"]
    assert handler_nodes[1].implicit is False
    main = chain(p, p.entry)
    start = main[0]
    assert isinstance(start, LabelNode) and start.implicit and start.name == "main"
    assert [n.kind for n in main] == ["label", "skill", "skill", "if", "skill"]
    branch = main[3]
    assert isinstance(branch, IfNode) and branch.loop is None and branch.orelse is None
    assert branch.cond == Not(operand=Pred(name="holding", args=[Const(value="red_block")]))
    jump = at(p, branch.then)
    assert isinstance(jump, JumpNode)
    assert (jump.target, jump.role, jump.max_jumps, jump.label) == (start.id, "jump", DEFAULT_JUMP_BOUND, "main")
    assert branch.next == main[4].id and main[4].next is None
    assert p.labels == {"main": start.id}
    assert p.lines_of_code == 13
    validate(p)


def test_the_sketch_text_is_deterministic_and_reads_back() -> None:
    skills = [*SKILLS, SkillSpec(name="pick", description="pick up", params=[_OBJ])]
    p = parse_het(SKETCH, skills, OBJECTS)
    assert to_text(p) == textwrap.dedent(
        """\
        @monitor(every=0.05)
        def red_moved():
            return distance(pose('red_block'), expected_pose('red_block')) > 0.02

        @handler(red_moved)
        def relocate_red():
            locate(object='red_block')
            retry()

        def main():
            locate(object='red_block')
            pick(object='red_block')
            if not holding('red_block'):
                jump('main')
            place_on(object='red_block', target='blue_block')
        """
    )
    again = parse_het(to_text(p), skills, OBJECTS)
    assert to_text(again) == to_text(p)


# ------------------------------------------------------------------ sequences, descriptions, positions
def test_a_sequence_links_by_next() -> None:
    p = parse(
        """
        def main():
            \"\"\"Pick up the red block.\"\"\"
            locate("red_block")  # find the red block
            move_above("red_block", 0.05)
            grasp(object="red_block")
            lift(height=0.2)
            release()
        """
    )
    nodes = chain(p, p.entry)
    assert [n.id for n in nodes] == ["n1", "n2", "n3", "n4", "n5"]
    assert [n.next for n in nodes] == ["n2", "n3", "n4", "n5", None]
    assert nodes[0] == SkillNode(
        id="n1",
        skill="locate",
        args={"object": "red_block"},
        description="find the red block",
        line=4,
        col=5,
        next="n2",
    )
    assert nodes[1].args == {"object": "red_block", "height": 0.05}
    assert nodes[1].description == "move_above('red_block', 0.05)"
    assert nodes[3].args == {"height": 0.2} and type(nodes[3].args["height"]) is float
    assert p.functions["main"].description == "Pick up the red block."
    assert p.lines_of_code == 7
    assert p.max_steps > 0


def test_integer_and_string_parameters_are_checked() -> None:
    p = parse(body("wait(3)", 'say("hello")'))
    assert chain(p, p.entry)[0].args == {"steps": 3}
    with pytest.raises(ProgramParseError, match="must be an integer"):
        parse(body("wait(2.5)"))
    with pytest.raises(ProgramParseError, match="must be a string"):
        parse(body("say(1)"))


def test_without_a_scene_any_object_name_is_accepted() -> None:
    p = parse(body('locate("green_cup")', 'if visible("mug"):', "    release()"), objects=None)
    assert chain(p, p.entry)[0].args == {"object": "green_cup"}


def test_a_program_round_trips_as_json() -> None:
    p = parse(SKETCH.replace('pick("red_block")', 'grasp("red_block")'))
    assert HetProgram.model_validate_json(p.model_dump_json()) == p


# ------------------------------------------------------------------ if / elif / else
def test_nested_ifs_join_at_the_next_statement() -> None:
    p = parse(
        body(
            'if holding("red_block"):',
            '    if near("red_block", "blue_block", 0.1):',
            '        place_on("red_block", "blue_block")',
            "    else:",
            '        move_above("blue_block")',
            'elif visible("red_block"):',
            '    grasp("red_block")',
            "else:",
            '    locate("red_block")',
            "home()",
        )
    )
    outer = at(p, p.entry)
    assert isinstance(outer, IfNode)
    home = next(n for n in p.nodes.values() if isinstance(n, SkillNode) and n.skill == "home")
    assert outer.next == home.id
    inner = at(p, outer.then)
    assert isinstance(inner, IfNode) and inner.next == home.id
    assert inner.cond == Pred(
        name="near",
        args=[
            Pred(name="pose", args=[Const(value="red_block")]),
            Pred(name="pose", args=[Const(value="blue_block")]),
            Const(value=0.1),
        ],
    )
    assert at(p, inner.then).next == home.id
    assert at(p, inner.orelse).next == home.id
    elif_ = at(p, outer.orelse)
    assert isinstance(elif_, IfNode) and elif_.next == home.id
    assert at(p, elif_.then).skill == "grasp"
    assert at(p, elif_.orelse).skill == "locate"
    assert links(outer) == {"then": outer.then, "orelse": outer.orelse, "next": home.id}
    text = to_text(p)
    assert "elif visible('red_block'):" in text and text.count("else:") == 2
    assert to_text(parse(text)) == text


def test_an_empty_branch_is_none_and_means_next() -> None:
    p = parse(body('if visible("red_block"):', "    pass", "else:", '    locate("red_block")', "home()"))
    head = at(p, p.entry)
    assert isinstance(head, IfNode) and head.then is None and head.orelse is not None
    assert "    if visible('red_block'):\n        pass\n    else:" in to_text(p)


def test_conditions_with_and_or_comparisons_and_arithmetic() -> None:
    p = parse(
        body(
            'if (holding() or not gripper_open()) and count("block") >= 2'
            ' and 0 < z(pose("red_block")) - 0.01 * 2 <= 0.5:',
            "    release()",
        )
    )
    cond = at(p, p.entry).cond
    assert isinstance(cond, BoolOp) and cond.op == "and" and len(cond.values) == 3
    assert cond.values[0] == BoolOp(
        op="or",
        values=[
            Pred(name="holding", args=[Const(value="")]),
            Not(operand=Pred(name="gripper_open", args=[Const(value=0.05)])),
        ],
    )
    chained = cond.values[2]
    assert isinstance(chained, Compare) and chained.ops == ["<", "<="]
    text = to_text(p)
    assert (
        "if (holding() or not gripper_open()) and count('block') >= 2.0 and 0.0 < z(pose('red_block')) - 0.01 * 2.0"
        " <= 0.5:" in text
    )
    assert to_text(parse(text)) == text


# ------------------------------------------------------------------ loops
def test_for_range_compiles_to_if_and_jump_with_its_bound() -> None:
    p = parse(body("for _ in range(3):", '    locate("red_block")', '    grasp("red_block")', "home()"))
    head, first, second, back = (at(p, i) for i in ("n1", "n2", "n3", "n4"))
    assert isinstance(head, IfNode)
    assert head.loop == LoopBound(max_iterations=3, on_bound="exit_loop", source="for")
    assert head.cond == Const(value=True)
    assert head.then == first.id and first.next == second.id and second.next == back.id
    assert isinstance(back, JumpNode) and (back.role, back.target, back.max_jumps) == ("loop", head.id, None)
    assert at(p, head.next).skill == "home"
    assert head.description == "repeat 3 times"


def test_while_has_a_default_bound_and_bounded_overrides_it() -> None:
    p = parse(body('while not holding("red_block"):', '    grasp("red_block")'))
    head = at(p, p.entry)
    assert isinstance(head, IfNode)
    assert head.loop == LoopBound(max_iterations=DEFAULT_WHILE_BOUND, on_bound="anomaly", source="while")
    assert head.cond == Not(operand=Pred(name="holding", args=[Const(value="red_block")]))
    back = at(p, at(p, head.then).next)
    assert isinstance(back, JumpNode) and back.target == head.id and head.next is None
    for header in (
        'while bounded(not holding("red_block"), 4):',
        'while bounded(not holding("red_block"), max_iterations=4):',
    ):
        p = parse(body(header, '    grasp("red_block")'))
        assert at(p, p.entry).loop.max_iterations == 4
        assert "while bounded(not holding('red_block'), 4):" in to_text(p)


def test_break_goes_to_the_loop_end_and_continue_to_its_head() -> None:
    p = parse(
        body(
            "for _ in range(5):",
            '    grasp("red_block")',
            '    if holding("red_block"):',
            "        break",
            '    if not visible("red_block"):',
            '        locate("red_block")',
            "        continue",
            "    lift()",
            "home()",
        )
    )
    head = at(p, p.entry)
    assert isinstance(head, IfNode) and head.loop is not None
    end = at(p, head.next)
    assert isinstance(end, LabelNode) and end.implicit
    assert at(p, end.next).skill == "home"
    jumps = {n.role: n for n in p.nodes.values() if isinstance(n, JumpNode)}
    assert jumps["break"].target == end.id
    assert jumps["continue"].target == head.id
    assert jumps["loop"].target == head.id
    text = to_text(p)
    assert "break" in text and "continue" in text and "end" not in text
    assert to_text(parse(text)) == text


def test_nested_loops_have_their_own_heads() -> None:
    p = parse(body("for _ in range(2):", "    for _ in range(3):", "        lift()", "    home()"))
    outer, inner = at(p, "n1"), at(p, "n2")
    assert isinstance(outer, IfNode) and isinstance(inner, IfNode)
    assert outer.then == inner.id
    back_inner = at(p, at(p, inner.then).next)
    assert isinstance(back_inner, JumpNode) and back_inner.target == inner.id
    home = at(p, inner.next)
    assert home.skill == "home"
    assert at(p, home.next).target == outer.id
    assert to_text(parse(to_text(p))) == to_text(p)


# ------------------------------------------------------------------ composites
def test_composites_bind_parameters_at_call_time_and_infer_their_types() -> None:
    p = parse(
        """
        def main():
            pick_and_place("red_block", "blue_block", 0.08)
            pick_and_place(obj="blue_block", target="bin", height=1)

        def pick_and_place(obj, target, height):
            \"\"\"Pick obj up and put it on target.\"\"\"
            hover(obj, height)
            grasp(obj)
            if not holding(obj):
                escalate("grasp failed")
            place_on(obj, target)

        def hover(o, h):
            locate(o)
            move_above(o, h)
        """
    )
    assert list(p.functions) == ["hover", "pick_and_place", "main"]  # callees first
    pp = p.functions["pick_and_place"]
    assert [(q.name, q.type) for q in pp.params] == [("obj", "object"), ("target", "object"), ("height", "float")]
    assert pp.description == "Pick obj up and put it on target."
    calls = chain(p, p.entry)
    assert calls[0] == CallNode(
        id=calls[0].id,
        function="pick_and_place",
        args={"obj": "red_block", "target": "blue_block", "height": 0.08},
        description="pick_and_place('red_block', 'blue_block', 0.08)",
        line=3,
        col=5,
        next=calls[1].id,
    )
    assert calls[1].args == {"obj": "blue_block", "target": "bin", "height": 1.0}
    inner = chain(p, pp.entry)
    assert inner[0] == CallNode(
        id=inner[0].id,
        function="hover",
        args={"o": ParamRef(name="obj"), "h": ParamRef(name="height")},
        description="hover(obj, height)",
        line=8,
        col=5,
        next=inner[1].id,
    )
    assert inner[2].cond == Not(operand=Pred(name="holding", args=[ParamRef(name="obj")]))
    assert isinstance(p.nodes[inner[2].then], EscalateNode)
    assert inner[3].args == {"object": ParamRef(name="obj"), "target": ParamRef(name="target")}
    text = to_text(p)
    assert "def pick_and_place(obj, target, height):" in text
    assert to_text(parse(text)) == text


@pytest.mark.parametrize(
    ("call", "words"),
    [
        ('pick_up("green_cup")', "unknown object 'green_cup'"),
        ("pick_up(3)", "must be a string"),
        ("pick_up()", "missing obj"),
        ('pick_up("red_block", "blue_block")', "takes 1 arguments, 2 given"),
        ("pick_up(thing=1)", "no parameter 'thing'"),
    ],
)
def test_composite_calls_are_checked_against_the_inferred_parameters(call: str, words: str) -> None:
    text = "def pick_up(obj):\n    grasp(obj)\n" + body(call)
    with pytest.raises(ProgramParseError) as info:
        parse(text)
    assert words in info.value.message
    assert (info.value.line, info.value.col) >= (4, 5)


def test_a_parameter_used_as_two_types_is_an_error() -> None:
    with pytest.raises(ProgramParseError) as info:
        parse("def f(x):\n    grasp(x)\n    lift(x)\n" + body('f("red_block")'))
    assert (info.value.line, info.value.col) == (3, 10)
    assert "used as object and as float" in info.value.message


def test_an_unused_parameter_accepts_any_literal() -> None:
    p = parse("def f(x):\n    home()\n" + body("f(1)", 'f("any")'))
    assert p.functions["f"].params[0].type == "any"


@pytest.mark.parametrize(
    ("text", "where", "words"),
    [
        ("def f():\n    f()\n" + body("f()"), (1, 1), "cannot call themselves: f -> f"),
        ("def f():\n    g()\ndef g():\n    f()\n" + body("f()"), (3, 1), "f -> g -> f"),
    ],
)
def test_recursion_is_rejected(text: str, where: tuple[int, int], words: str) -> None:
    with pytest.raises(ProgramParseError) as info:
        parse(text)
    assert words in info.value.message and (info.value.line, info.value.col) == where


def test_call_chains_are_bounded() -> None:
    defs = "".join(f"def f{i}():\n    f{i + 1}()\n" for i in range(9)) + "def f9():\n    home()\n"
    with pytest.raises(ProgramParseError, match="nested more than 8 deep"):
        parse(defs + body("f0()"))


# ------------------------------------------------------------------ labels, jumps, exit, escalate
def test_labels_and_bounded_jumps() -> None:
    p = parse(
        body(
            'label("grasp_step")',
            'grasp("red_block")',
            'if not holding("red_block"):',
            '    jump("grasp_step", max_jumps=2)',
            'if holding("red_block"):',
            '    jump("done")',
            "home()",
            'label("done")',
            "exit()",
        )
    )
    grasp_label = p.nodes[p.labels["grasp_step"]]
    assert isinstance(grasp_label, LabelNode) and grasp_label.scope == "main" and not grasp_label.implicit
    jumps = [n for n in p.nodes.values() if isinstance(n, JumpNode)]
    assert [(j.label, j.target, j.max_jumps) for j in jumps] == [
        ("grasp_step", p.labels["grasp_step"], 2),
        ("done", p.labels["done"], DEFAULT_JUMP_BOUND),
    ]
    assert isinstance(chain(p, p.entry)[-1], ExitNode)
    text = to_text(p)
    assert "jump('grasp_step', max_jumps=2)" in text and "label('done')" in text
    assert to_text(parse(text)) == text


def test_a_composite_may_restart_itself_with_a_jump() -> None:
    p = parse("def f():\n    grasp('red_block')\n    if not holding('red_block'):\n        jump('f')\n" + body("f()"))
    start = at(p, p.functions["f"].entry)
    assert isinstance(start, LabelNode) and start.implicit and start.scope == "f"


def test_escalate_and_exit_end_their_block() -> None:
    p = parse(body('if not visible("red_block"):', '    escalate("the red block is gone")', "exit()"))
    esc = at(p, at(p, p.entry).then)
    assert esc == EscalateNode(
        id=esc.id, reason="the red block is gone", description="escalate('the red block is gone')", line=3, col=9
    )
    assert isinstance(at(p, at(p, p.entry).next), ExitNode)


# ------------------------------------------------------------------ monitors and handlers
def test_monitors_and_handlers() -> None:
    p = parse(
        """
        @monitor(every=0.1)
        def dropped():
            \"\"\"The block fell out of the gripper.\"\"\"
            return not holding("red_block") and z(pose("red_block")) < 0.03

        @monitor
        def occluded():
            return not visible("red_block")

        @monitor(0.5)
        def unwatched():
            return count() > 3

        @handler(dropped, max_runs=5)
        def regrasp():
            if visible("red_block"):
                locate("red_block")
                grasp("red_block")
                jump("carry")
            else:
                escalate("lost it")

        @handler("occluded")
        def wait_for_it():
            home()

        def main():
            locate("red_block")
            grasp("red_block")
            label("carry")
            place_on("red_block", "blue_block")
        """
    )
    assert [(m.name, m.every) for m in p.monitors] == [
        ("dropped", 0.1),
        ("occluded", DEFAULT_EVERY),
        ("unwatched", 0.5),
    ]
    assert p.monitors[0].description == "The block fell out of the gripper."
    assert set(p.handlers) == {"dropped", "occluded"}  # a monitor without a handler goes to tier 2
    regrasp = p.handlers["dropped"]
    assert regrasp.max_runs == 5
    assert not any(isinstance(n, RetryNode) for n in p.block(regrasp.entry))  # both branches end: no implicit retry
    jump = next(n for n in p.nodes.values() if isinstance(n, JumpNode))
    assert jump.target == p.labels["carry"]  # a handler may jump into main
    wait = chain(p, p.handlers["occluded"].entry)
    assert [n.kind for n in wait] == ["skill", "retry"] and wait[1].implicit  # falling off the end retries
    text = to_text(p)
    assert "@handler(dropped, max_runs=5)" in text and "@monitor(every=0.05)" in text
    assert "retry()" not in text  # the implicit one is not written out
    assert to_text(parse(text)) == text


def test_an_empty_handler_is_just_a_retry() -> None:
    p = parse("@monitor(every=0.05)\ndef m():\n    return True\n@handler(m)\ndef h():\n    pass\n" + body("home()"))
    entry = at(p, p.handlers["m"].entry)
    assert isinstance(entry, RetryNode) and entry.implicit


def test_a_handler_may_restart_main() -> None:
    p = parse(
        "@monitor(every=0.05)\ndef m():\n    return True\n@handler(m)\ndef h():\n    jump('main')\n" + body("home()")
    )
    start = at(p, p.entry)
    assert isinstance(start, LabelNode) and start.name == "main"
    assert at(p, p.handlers["m"].entry).target == start.id


# ------------------------------------------------------------------ runtime edits
def test_insert_after_before_and_replace() -> None:
    p = parse(
        body('locate("red_block")', 'if holding("red_block"):', '    place_on("red_block", "blue_block")', "home()")
    )
    a, b = fresh_ids(p, 2)
    assert (a, b) == ("e1", "e2")
    new = [SkillNode(id=a, skill="locate", args={"object": "blue_block"}), SkillNode(id=b, skill="lift")]
    q = insert_after(p, "n1", new)
    validate(q)
    assert [n.id for n in q.block(q.entry)] == ["n1", "e1", "e2", "n2", "n4"]
    assert at(p, "n1").next == "n2"  # the original is unchanged
    # before the first node of a branch: the IF's `then` leads to the new node
    r = insert_before(q, "n3", [SkillNode(id="e3", skill="move_above", args={"object": "blue_block"})])
    assert at(r, "n2").then == "e3" and at(r, "e3").next == "n3"
    # before the entry of main
    s = insert_before(r, "n1", [SkillNode(id="e4", skill="home")])
    assert s.entry == "e4"
    # one grasp becomes locate -> grasp
    t = replace_node(
        s,
        "n3",
        [
            SkillNode(id="e5", skill="locate", args={"object": "red_block"}),
            SkillNode(id="e6", skill="grasp", args={"object": "red_block"}),
        ],
    )
    assert "n3" not in t.nodes and at(t, "e3").next == "e5" and at(t, "e6").next == "n4"
    validate(t)
    text = to_text(t)
    assert text == textwrap.dedent(
        """\
        def main():
            home()
            locate(object='red_block')
            locate(object='blue_block')
            lift()
            if holding('red_block'):
                move_above(object='blue_block')
                locate(object='red_block')
                grasp(object='red_block')
            home()
        """
    )
    assert [d["id"] for d in describe(t)][:3] == ["n1", "n2", "n4"]


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda p: insert_after(p, "nope", [SkillNode(id="e1", skill="home")]), "no node"),
        (lambda p: insert_after(p, "n1", [SkillNode(id="n2", skill="home")]), "already in the tree"),
        (lambda p: insert_after(p, "n2", [SkillNode(id="e1", skill="home")]), "cannot insert after a if"),
        (lambda p: insert_after(p, "n1", [ExitNode(id="e1"), ExitNode(id="e1")]), "repeat"),
        (lambda p: insert_after(p, "n1", [RetryNode(id="e1")]), "only sequential"),
        (lambda p: insert_after(p, "n1", []), "nothing"),
        (lambda p: replace_node(p, "n2", [SkillNode(id="e1", skill="home")]), "only skill and call"),
    ],
)
def test_edits_the_tree_cannot_take(edit: Any, words: str) -> None:
    p = parse(body("home()", 'if holding("red_block"):', "    release()"))
    with pytest.raises(HetEditError, match=words):
        edit(p)


def test_validate_finds_dangling_links() -> None:
    p = parse(body("home()", "release()"))
    broken = p.model_copy(update={"nodes": {**p.nodes, "n1": at(p, "n1").model_copy(update={"next": "n9"})}})
    with pytest.raises(ValueError, match="missing node 'n9'"):
        validate(broken)


def test_every_node_has_its_default_description() -> None:
    p = parse(SKETCH.replace('pick("red_block")', 'grasp("red_block")'))
    for n in p.nodes.values():
        assert n.description == default_description(n) or n.description.startswith("start of")


# ------------------------------------------------------------------ rejected programs
def mon(cond: str) -> str:
    return f"@monitor(every=0.05)\ndef m():\n    return {cond}\n" + body("home()")


# One row per rejected program (rows alike on purpose: each differs in the program, the position and the message).
REJECTED: dict[str, tuple[str, tuple[int, int], str]] = {
    "unknown skill": (body("home()", 'fly("red_block")'), (3, 5), "unknown skill 'fly'"),
    "unknown object": (body('grasp("green_cup")'), (2, 11), "unknown object 'green_cup'"),
    "unknown object in a condition": (
        body('if holding("green_cup"):', "    home()"),
        (2, 16),
        "unknown object 'green_cup'",
    ),
    "too many arguments": (body('grasp("red_block", "blue_block")'), (2, 5), "takes 1 arguments, 2 given"),
    "missing argument": (body("grasp()"), (2, 5), "missing object"),
    "unknown keyword": (body('grasp(obj="red_block")'), (2, 15), "no parameter 'obj'"),
    "argument twice": (body('grasp("red_block", object="red_block")'), (2, 31), "twice"),
    "string for a number": (body('lift("high")'), (2, 10), "must be a number"),
    "no main": ("def plan():\n    home()\n", (1, 1), "def main"),
    "empty text": ("", (1, 1), "def main"),
    "main twice": (body("home()") + body("home()"), (3, 1), "defined twice"),
    "main with arguments": ("def main(x):\n    home()\n", (1, 1), "takes no arguments"),
    "main with a decorator": ("@monitor\ndef main():\n    home()\n", (2, 1), "no decorators"),
    "empty main": ('def main():\n    """nothing"""\n', (1, 1), "no steps"),
    "calling main": (body("home()", "main()"), (3, 5), "cannot be called"),
    "assignment": (body("x = 1"), (2, 5), "assignments are not allowed"),
    "return in main": (body("return"), (2, 5), "use exit()"),
    "nested def": (body("def f():", "    pass"), (2, 5), "top level only"),
    "import in main": (body("import os"), (2, 5), "imports are not allowed"),
    "top-level import": ("import os\n" + body("home()"), (1, 1), "imports are not allowed"),
    "top-level call": ("home()\n" + body("home()"), (1, 1), "only def"),
    "class": ("class Main:\n    pass\n", (1, 1), "only def"),
    "async def": ("async def main():\n    home()\n", (1, 1), "only def"),
    "with": (body("with x:", "    home()"), (2, 5), "With statements are not allowed"),
    "try": (body("try:", "    home()", "except Exception:", "    pass"), (2, 5), "Try statements are not allowed"),
    "match": (body("match x:", "    case 1:", "        home()"), (2, 5), "Match statements are not allowed"),
    "global": (body("global x"), (2, 5), "Global statements"),
    "attribute call": (body('os.system("ls")'), (2, 5), "no attribute access"),
    "predicate as a step": (body('holding("red_block")'), (2, 5), "holding() is a predicate"),
    "skill in a condition": (body('if grasp("red_block"):', "    home()"), (2, 8), "grasp is a skill"),
    "composite in a condition": ("def f():\n    home()\n" + body("if f():", "    home()"), (4, 8), "f is a skill"),
    "unknown predicate": (body('if shiny("red_block"):', "    home()"), (2, 8), "unknown predicate 'shiny'"),
    "a number as a condition": (body('if distance("red_block", "bin"):', "    home()"), (2, 8), "not a number"),
    "a pose compared": (body('if pose("red_block") > 1:', "    home()"), (2, 8), "cannot compare a pose"),
    "poses equal": (body('if pose("red_block") == pose("bin"):', "    home()"), (2, 8), "poses cannot be compared"),
    "a name in a condition": (body("if ready:", "    home()"), (2, 8), "unknown name 'ready'"),
    "an object as a number": (
        body('if near("red_block", "bin", "far"):', "    home()"),
        (2, 33),
        "expected a number, not a text",
    ),
    "a number as an object": (body("if visible(3):", "    home()"), (2, 16), "must be an object name"),
    "in": (body('if "red_block" in holding():', "    home()"), (2, 8), "comparison In"),
    "is": (body("if holding() is True:", "    home()"), (2, 8), "comparison Is"),
    "power": (body("if 2 ** 3 > 1:", "    home()"), (2, 8), "not Pow"),
    "subscript": (body('if pose("red_block")[2] > 0:', "    home()"), (2, 8), "indexing"),
    "attribute in a condition": (body("if x.y:", "    home()"), (2, 8), "attribute access"),
    "None": (body("lift(None)"), (2, 10), "None"),
    "a name as an argument": (body("grasp(red_block)"), (2, 11), "not Name"),
    "a call as an argument": (body('grasp(locate("red_block"))'), (2, 11), "not Call"),
    "retry in main": (body("retry()"), (2, 5), "only allowed in a @handler"),
    "break outside a loop": (body("break"), (2, 5), "outside a loop"),
    "unreachable": (body("exit()", "home()"), (3, 5), "unreachable"),
    "unknown label": (body('jump("nowhere")'), (2, 10), "not a label"),
    "label twice": (body('label("a")', 'label("a")'), (3, 11), "defined twice"),
    "label named like a function": (body('label("main")'), (2, 11), "name of a function"),
    "label not a name": (body('label("a b")'), (2, 11), "not a name"),
    "jump out of a composite": ("def f():\n    jump('top')\n" + body('label("top")', "f()"), (2, 10), "a jump stays"),
    "jump bound too big": (body('label("a")', 'jump("a", max_jumps=1000)'), (3, 25), "between 1 and 50"),
    "for over a list": (body('for o in ["a"]:', "    home()"), (2, 14), "range(N) only"),
    "for range(a, b)": (body("for _ in range(1, 3):", "    home()"), (2, 14), "one literal argument"),
    "for range(0)": (body("for _ in range(0):", "    home()"), (2, 20), "between 1 and 100"),
    "for range too big": (body("for _ in range(1000):", "    home()"), (2, 20), "between 1 and 100"),
    "for range(float)": (body("for _ in range(2.5):", "    home()"), (2, 20), "integer literal"),
    "for else": (body("for _ in range(2):", "    home()", "else:", "    home()"), (5, 9), "no else"),
    "empty loop": (body("for _ in range(2):", "    pass"), (2, 5), "no steps"),
    "while bound too big": (body('while bounded(visible("bin"), 101):', "    home()"), (2, 35), "between 1 and 100"),
    "bounded elsewhere": (body('if bounded(visible("bin"), 3):', "    home()"), (2, 8), "only for a while"),
    "nesting too deep": (
        "def main():\n"
        + "".join("    " * (i + 1) + "if True:\n" for i in range(MAX_BLOCK_DEPTH + 1))
        + "    " * 10
        + "home()\n",
        (10, 37),
        "nested more than 8 deep",
    ),
    "monitor with a statement": (
        "@monitor(every=0.05)\ndef m():\n    home()\n" + body("home()"),
        (3, 5),
        "one `return",
    ),
    "monitor every too small": (
        "@monitor(every=0.0001)\ndef m():\n    return True\n" + body("home()"),
        (1, 16),
        "between",
    ),
    "monitor every a string": (
        '@monitor(every="fast")\ndef m():\n    return True\n' + body("home()"),
        (1, 16),
        "number of seconds",
    ),
    "monitor option": (
        "@monitor(every=0.1, hz=2)\ndef m():\n    return True\n" + body("home()"),
        (1, 2),
        "one argument",
    ),
    "monitor returns a number": (mon('distance("red_block", "bin")'), (3, 12), "not a number"),
    "monitor with arguments": (
        "@monitor(every=0.1)\ndef m(x):\n    return True\n" + body("home()"),
        (2, 1),
        "takes no arguments",
    ),
    "handler of nothing": (
        "@handler(ghost)\ndef h():\n    home()\n" + body("home()"),
        (1, 10),
        "unknown monitor 'ghost'",
    ),
    "handler without a monitor": (
        "@handler\ndef h():\n    home()\n" + body("home()"),
        (1, 2),
        "@handler takes the monitor",
    ),
    "two handlers": (
        mon("True") + "@handler(m)\ndef a():\n    home()\n@handler(m)\ndef b():\n    home()\n",
        (10, 1),
        "two handlers",
    ),
    "handler option": (mon("True") + "@handler(m, retries=2)\ndef a():\n    home()\n", (6, 21), "max_runs"),
    "other decorator": ("@property\ndef f():\n    home()\n" + body("home()"), (1, 2), "the only decorators"),
    "two decorators": (mon("True").replace("def m", "@monitor\ndef m"), (2, 2), "one decorator"),
    "function named like a skill": ("def grasp(o):\n    home()\n" + body("home()"), (1, 1), "taken by a skill"),
    "function named like a predicate": (
        "def holding():\n    home()\n" + body("home()"),
        (1, 1),
        "taken by a skill, predicate",
    ),
    "dunder function": ("def __init__():\n    home()\n" + body("home()"), (1, 1), "__"),
    "parameter default": ("def f(o='a'):\n    home()\n" + body("f()"), (1, 1), "no defaults"),
    "varargs": ("def f(*o):\n    home()\n" + body("f()"), (1, 1), "no defaults, *args"),
    "infinite float": (body("lift(1e999)"), (2, 10), "out of range"),
    "huge number": (body("lift(1e12)"), (2, 10), "out of range"),
    "long string": (body('locate("' + "x" * 300 + '")'), (2, 12), "longer than 256"),
    "syntax error": ("def main(:\n    home()\n", (1, 10), "syntax error"),
    "bad indentation": ("def main():\nhome()\n", (2, 1), "syntax error"),
}


@pytest.mark.parametrize("case", sorted(REJECTED))
def test_rejected_with_line_and_column(case: str) -> None:
    text, where, words = REJECTED[case]
    with pytest.raises(ProgramParseError) as info:
        parse_het(text, SKILLS, OBJECTS)
    err = info.value
    assert isinstance(err, FrankenBotError)
    assert words in err.message, err.message
    assert (err.line, err.col) == where, str(err)
    assert str(err).startswith(f"line {err.line}, column {err.col}: ")


def test_too_many_monitors() -> None:
    monitors = "".join(f"@monitor(every=0.1)\ndef m{i}():\n    return True\n" for i in range(MAX_MONITORS + 1))
    with pytest.raises(ProgramParseError) as info:
        parse_het(monitors + body("home()"), SKILLS, OBJECTS)
    assert "more than 16 monitors" in info.value.message
    assert info.value.line == 3 * MAX_MONITORS + 2


def test_the_statement_limit_names_the_first_statement_over_it() -> None:
    with pytest.raises(ProgramParseError) as info:
        parse_het(body(*["home()"] * MAX_STATEMENTS), SKILLS, OBJECTS)
    assert (info.value.line, info.value.col) == (MAX_STATEMENTS + 1, 5)  # def main() is statement 1
    assert len(chain(parse_het(body(*["home()"] * (MAX_STATEMENTS - 1)), SKILLS, OBJECTS), "n1")) == MAX_STATEMENTS - 1


# ------------------------------------------------------------------ hostile programs
HOSTILE: dict[str, str] = {
    "import": "import os\n" + body("home()"),
    "from import": "from os import system\n" + body("home()"),
    "import inside main": body("import subprocess"),
    "__import__ as a step": body('__import__("os").system("touch /tmp/fb_pwned")'),
    "__import__ in a condition": body('if __import__("os"):', "    home()"),
    "exec": body('exec("import os")'),
    "eval": body('eval("1+1")'),
    "open": body('open("/tmp/fb_pwned", "w")'),
    "compile": body('compile("1", "f", "eval")'),
    "getattr": body('if getattr(home, "__globals__"):', "    home()"),
    "globals": body("if globals():", "    home()"),
    "dunder attribute chain": body("if ().__class__.__bases__[0].__subclasses__():", "    home()"),
    "attribute chain call": body('os.path.join("a", "b")'),
    "dunder name": body("if __builtins__:", "    home()"),
    "lambda": body("if (lambda: True)():", "    home()"),
    "lambda argument": body("lift(lambda: 1)"),
    "list comprehension": body("if [x for x in range(9)]:", "    home()"),
    "set comprehension": body("if {x for x in range(9)}:", "    home()"),
    "dict comprehension": body("if {x: 1 for x in range(9)}:", "    home()"),
    "generator": body("if any(x for x in range(9)):", "    home()"),
    "walrus": body("if (x := holding()):", "    home()"),
    "f-string": body('locate(f"{red_block}")'),
    "starred": body("lift(*[0.1])"),
    "yield": body("yield 1"),
    "await": body("await home()"),
    "raise": body("raise SystemExit"),
    "del": body("del x"),
    "assert": body("assert False"),
    "decorator call": "@open('/tmp/fb_pwned', 'w')\ndef main():\n    home()\n",
    "monitor option call": "@monitor(every=open('/tmp/fb_pwned', 'w'))\ndef m():\n    return True\n" + body("home()"),
    "default argument": "def f(x=open('/tmp/fb_pwned', 'w')):\n    home()\n" + body("f()"),
    "annotation": "def f(x: open('/tmp/fb_pwned', 'w')):\n    home()\n" + body("f(1)") + "x = 1\n",
    "class": "class A:\n    def __del__(self):\n        open('/tmp/fb_pwned', 'w')\n" + body("home()"),
    "deep parentheses": body("if " + "(" * 10_000 + "True" + ")" * 10_000 + ":", "    home()"),
    "deep not": body("if " + "not " * 5_000 + "True:", "    home()"),
    "deep unary minus": body("if " + "-" * 16_000 + "1 > 0:", "    home()"),
    "long addition": body("if " + "1+" * 10_000 + "1 > 0:", "    home()"),
    "long and-chain": body("if " + " and ".join(["True"] * 2_000) + ":", "    home()"),
    "deep nested calls": body("home(" * 150 + ")" * 150),
    "deep nested lists": body("lift(" + "[" * 150 + "]" * 150 + ")"),
    "deep indentation": "def main():\n"
    + "".join("    " * (i + 1) + "if True:\n" for i in range(99))
    + "    " * 100
    + "home()\n",
    "nine nested ifs": "def main():\n"
    + "".join("    " * (i + 1) + "if True:\n" for i in range(9))
    + "    " * 10
    + "home()\n",
    "huge power": body("if 9 ** 9 ** 9 > 1:", "    home()"),
    "huge shift": body("if 1 << 100000 > 1:", "    home()"),
    "huge repetition": body('if "x" * 10 ** 9 == "x":', "    home()"),
    "many digits": body("lift(" + "9" * 5_000 + ")"),
    "huge string": body('locate("' + "x" * (MAX_PROGRAM_CHARS - 100) + '")'),
    "huge float": body("lift(1e999)"),
    "million statements": body(*["home()"] * 1_000_000),
    "just over the size limit": body("home()" + " " * MAX_PROGRAM_CHARS),
    "too many lines": "def main():\n" + "\n" * 1_000 + "    home()\n",
    "too many statements": body(*["home()"] * (MAX_STATEMENTS + 1)),
    "many loops": body(*(["for _ in range(100):", "    lift()"] * 201)),
    "null byte": body("home()\x00"),
    "opening parentheses only": "(" * 10_000,
    "bytes literal": body('say(b"x")'),
    "ellipsis": body("lift(...)"),
    "complex literal": body("lift(1j)"),
    "recursion": "def f():\n    f()\n" + body("f()"),
}


@contextlib.contextmanager
def no_builtins() -> Iterator[list[str]]:
    """exec, eval, open, __import__ and friends raise (and are logged) inside the block.

    Restored at the block's end, before pytest reports anything (pytest itself imports while reporting).
    """
    calls: list[str] = []
    saved = {name: getattr(builtins, name) for name in ("exec", "eval", "open", "__import__", "breakpoint", "input")}

    def make(name: str) -> Any:
        def boom(*args: Any, **kwargs: Any) -> Any:
            calls.append(name)
            raise AssertionError(f"the parser called {name}")

        return boom

    try:
        for name in saved:
            setattr(builtins, name, make(name))
        yield calls
    finally:
        for name, fn in saved.items():
            setattr(builtins, name, fn)


@pytest.mark.timeout(5)
@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_programs_are_refused_quickly_without_side_effects(case: str) -> None:
    error: ProgramParseError | None = None
    t0 = time.perf_counter()
    with no_builtins() as calls:
        try:
            parse_het(HOSTILE[case], SKILLS, OBJECTS)
        except ProgramParseError as exc:
            error = exc
    elapsed = time.perf_counter() - t0
    assert calls == []
    assert error is not None, f"{case} was accepted"
    info = pytest.ExceptionInfo.from_exception(error)
    assert info.value.line >= 1 and info.value.col >= 1
    assert info.value.message
    assert elapsed < 2.0, f"{case} took {elapsed:.2f} s"
    assert not Path("/tmp/fb_pwned").exists()


def test_valid_programs_parse_with_the_dangerous_builtins_gone() -> None:
    skills = [*SKILLS, SkillSpec(name="pick", description="pick up", params=[_OBJ])]
    with no_builtins() as calls:
        p = parse_het(SKETCH, skills, OBJECTS)
        text = to_text(parse_het(to_text(p), skills, OBJECTS))
    assert calls == []
    assert text == to_text(p)


def test_the_program_is_never_executed(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    attempts = [
        f'import os\nos.system("touch {marker}")\n' + body("home()"),
        body(f'open("{marker}", "w")'),
        body(f'if open("{marker}", "w"):', "    home()"),
        f'@monitor(every=0.05)\ndef m():\n    return open("{marker}", "w")\n' + body("home()"),
        f'def main(x=open("{marker}", "w")):\n    home()\n',
    ]
    for text in attempts:
        with pytest.raises(ProgramParseError):
            parse_het(text, SKILLS, OBJECTS)
    assert not marker.exists()


@pytest.mark.timeout(5)
def test_a_large_valid_program_parses_quickly() -> None:
    lines = []
    for i in range(50):
        lines += [
            f'label("step{i}")',
            "for _ in range(3):",
            '    grasp("red_block")',
            '    if holding("red_block"):',
            "        break",
        ]
        lines += ['if not near("red_block", "blue_block"):', f'    jump("step{i}")']
    text = body(*lines)
    t0 = time.perf_counter()
    p = parse_het(text, SKILLS, OBJECTS)
    assert time.perf_counter() - t0 < 1.0
    assert len(p.labels) == 50 and len(p.nodes) == 450
    assert to_text(parse_het(to_text(p), SKILLS, OBJECTS)) == to_text(p)
