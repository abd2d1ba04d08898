"""The offline planner: the phrasings it understands for each task, the programs it writes, what it refuses."""

from __future__ import annotations

import math
import re

import pytest

from services.planner.offline import RULES, Rule, program_for
from shared.errors import PlannerRefused
from shared.intent import TASKS
from shared.messages import ParamSpec, SkillSpec, Workspace
from shared.program import IfNode, SkillNode, extract_program_text, parse_het
from shared.tasks import reference_program


def _obj(name: str = "object") -> ParamSpec:
    return ParamSpec(name=name, type="object")


def _optional(*names: str) -> list[ParamSpec]:
    """Optional float parameters."""
    return [ParamSpec(name=n, type="float", required=False) for n in names]


def _skill(name: str, *params: ParamSpec) -> SkillSpec:
    return SkillSpec(name=name, description="", params=list(params))


OBJ = _obj()
SKILLS = [
    _skill("locate", OBJ),
    _skill("move_above", OBJ, *_optional("height")),
    _skill("grasp", OBJ),
    _skill("lift", *_optional("height")),
    _skill("wait", *_optional("seconds")),
    _skill("place_on", OBJ, _obj("target")),
    _skill("place_in", OBJ, _obj("container"), *_optional("dx", "dy")),
    _skill("push", OBJ, *_optional("dx", "dy")),
    _skill("press", OBJ, *_optional("depth")),
    _skill("home"),
    _skill("release"),
    _skill("move_to", *[ParamSpec(name=n, type="float") for n in "xyz"]),
    _skill("place_at", OBJ, *[ParamSpec(name=n, type="float") for n in "xy"]),
    _skill("approach", _obj("target"), *_optional("height")),
    _skill("insert", OBJ, *_optional("depth", "force")),
    _skill("place_upright", OBJ, _obj("container")),
    _skill("pour", OBJ, _obj("target"), *_optional("angle")),
]
# The scenes' object names, as robot-sim announces them.
OBJECTS = {
    "block_picking": ["red_block", "green_block", "blue_block"],
    "block_stacking": ["red_block", "blue_block", "green_block"],
    "drawer_closing": ["drawer"],
    "button_pressing": ["button"],
    "toy_storing": ["toy", "storage_box"],
    "shoes_packing": ["left_shoe", "right_shoe", "shoebox"],
    "trash_sorting": ["can_1", "can_2", "paper_1", "paper_2", "recycling_bin", "paper_bin"],
    "usb_plugging": ["usb_plug", "usb_port"],
    "pen_reorienting": ["pen", "pen_holder"],
    "tea_pouring": ["teapot", "cup"],
}
PHRASINGS = {
    "block_picking": [
        "pick up the red block",
        "Pick up the green cube.",
        "grab the blue block",
        "please lift the red block up",
    ],
    "block_stacking": [
        "stack the red block on the blue block",
        "put the red cube on top of the blue cube",
        "place the green block onto the red block",
        "Could you stack the blue block on the green block?",
        "place the red cube onto the blue one",
    ],
    "drawer_closing": ["close the drawer", "shut the drawer", "push the drawer closed", "Please close the drawer."],
    "button_pressing": ["press the button", "push the button", "hit the button!", "click the switch"],
    "toy_storing": [
        "put the toy in the box",
        "store the toy",
        "place the toy into the storage bin",
        "put the toy away",
    ],
    "shoes_packing": ["pack the shoes", "pack both shoes into the shoebox", "put the shoes in the box"],
    "trash_sorting": [
        "sort the trash",
        "sort out the garbage",
        "sort the rubbish into the bins",
        "put the cans in the recycling bin and the paper in the paper bin",
        "put the rubbish in the right bins",
    ],
    "usb_plugging": [
        "plug in the usb",
        "insert the usb plug into the port",
        "plug the usb cable into the socket",
        "connect the usb",
        "Please connect the USB connector to the slot.",
        "insert the plug into the socket",
    ],
    "pen_reorienting": [
        "put the pen in the pen holder",
        "stand the pen up in the holder",
        "reorient the pen",
        "place the pen upright in the cup",
        "Put the pencil into the pencil pot.",
        "please stand the marker upright in the cup",
        "put the pen back in its holder",
        "stand the pen up",
    ],
    "tea_pouring": [
        "pour the tea into the cup",
        "pour the tea",
        "pour the contents of the teapot into the target cup",
        "fill the cup",
        "Fill the mug with tea.",
        "please pour water into the glass",
        "empty the teapot into the cup",
        "pour me a cup of tea",
        "fill up the glass with water from the kettle",
    ],
}


def skills_of(instruction: str, objects: list[str]) -> list[tuple[str, dict[str, object]]]:
    program = parse_het(extract_program_text(program_for(instruction, objects)), SKILLS, objects)
    return [(n.skill, dict(n.args)) for n in program.block(program.entry) if isinstance(n, SkillNode)]


def test_every_rule_has_phrasings_here() -> None:
    assert {r.name for r in RULES} == set(PHRASINGS)


def test_every_intent_the_normalizer_reads_has_its_rule() -> None:
    assert {r.intent: r.name for r in RULES} == TASKS


@pytest.mark.parametrize(("scene", "instruction"), [(s, p) for s, ps in PHRASINGS.items() for p in ps])
def test_each_phrasing_gives_a_valid_program(scene: str, instruction: str) -> None:
    steps = skills_of(instruction, OBJECTS[scene])
    assert steps, instruction
    used = {v for _, args in steps for v in args.values() if isinstance(v, str)}
    assert used <= set(OBJECTS[scene])  # only names the scene has


def test_stacking_names_the_blocks_of_the_instruction() -> None:
    steps = skills_of("put the green block onto the red block", OBJECTS["block_stacking"])
    assert ("place_on", {"object": "green_block", "target": "red_block"}) in steps
    steps = skills_of("place the blue cube onto the red one", OBJECTS["block_stacking"])
    assert ("place_on", {"object": "blue_block", "target": "red_block"}) in steps


def test_trash_goes_to_the_bin_of_its_kind() -> None:
    steps = skills_of("sort the trash", OBJECTS["trash_sorting"])
    placed = {args["object"]: args["container"] for skill, args in steps if skill == "place_in"}
    assert placed == {
        "can_1": "recycling_bin",
        "can_2": "recycling_bin",
        "paper_1": "paper_bin",
        "paper_2": "paper_bin",
    }


def test_multi_item_tasks_locate_everything_before_the_first_grasp() -> None:
    for scene in ("shoes_packing", "trash_sorting"):
        steps = [s for s, _ in skills_of(PHRASINGS[scene][0], OBJECTS[scene])]
        first_grasp = steps.index("grasp")
        assert "locate" not in steps[first_grasp:] and steps[:first_grasp] == ["locate"] * first_grasp


def test_pick_and_stack_programs_carry_monitors_for_the_predictable_anomalies() -> None:
    program = parse_het(
        extract_program_text(program_for("stack the red block on the blue block", OBJECTS["block_stacking"])),
        SKILLS,
        OBJECTS["block_stacking"],
    )
    # sensor noise, displacement (both blocks), pose deviation (both), occlusion and collision of the one to grasp
    expected = {"sensor_noisy", "red_block_moved", "blue_block_moved", "red_block_nudged", "blue_block_nudged"}
    expected |= {"red_block_hidden", "red_block_crowded"}
    expected |= {"blue_block_on_red_block"}  # topology change: the base put on the block to stack, any time
    assert {m.name for m in program.monitors} == expected
    assert set(program.handlers) == expected
    assert program.monitors[0].name == "sensor_noisy"  # looked at first: noisy frames make positions jump
    pick = parse_het(
        extract_program_text(program_for("pick up the red block", OBJECTS["block_picking"])),
        SKILLS,
        OBJECTS["block_picking"],
    )
    assert {m.name for m in pick.monitors} == {
        "sensor_noisy",
        "red_block_moved",
        "red_block_nudged",
        "red_block_hidden",
        "red_block_crowded",
    }


@pytest.mark.parametrize(
    ("instruction", "objects", "words"),
    [
        ("make me a sandwich", OBJECTS["block_picking"], ["does not understand", "FB_VLM_BASE_URL", "sort the trash"]),
        ("pick up the purple block", OBJECTS["block_picking"], ["no purple_block", "red_block"]),
        ("stack the red block on the red block", OBJECTS["block_stacking"], ["on itself"]),
        ("close the drawer", OBJECTS["block_picking"], ["no drawer"]),
        ("sort the trash", OBJECTS["block_picking"], ["no trash"]),
        (
            "don't close the drawer",
            OBJECTS["drawer_closing"],
            ["does not understand", "a negation", "close the drawer"],
        ),
        ("unstack the red block from the blue block", OBJECTS["block_stacking"], ["does not understand", "'unstack'"]),
        ("put the cans in the paper bin and the paper in the recycling bin", OBJECTS["trash_sorting"], ["paper_bin"]),
    ],
)
def test_what_it_cannot_do_is_refused_with_a_reason(instruction: str, objects: list[str], words: list[str]) -> None:
    with pytest.raises(PlannerRefused) as info:
        program_for(instruction, objects)
    for word in words:
        assert word in str(info.value)


def test_a_replan_sets_down_what_sits_on_the_base_first() -> None:
    seen = {
        "blue_block": (0.20, 0.45, 0.02),
        "obstacle_2": (0.20, 0.45, 0.08),
        "red_block": (0.20, 0.45, 0.14),
        "green_block": (0.05, 0.35, 0.02),
    }
    objects = [*OBJECTS["block_stacking"], "obstacle_2"]
    text = program_for("stack the red block on the blue block", objects, seen, anomaly="red_block is not resting")
    program = parse_het(extract_program_text(text), SKILLS, objects)
    grasps = [n.args["object"] for n in program.block(program.entry) if isinstance(n, SkillNode) and n.skill == "grasp"]
    assert grasps[:2] == ["red_block", "obstacle_2"]  # topmost first, then the program proper


def test_the_stack_program_checks_its_result() -> None:
    text = extract_program_text(program_for("stack the red block on the blue block", OBJECTS["block_stacking"]))
    assert 'escalate("red_block is not resting on blue_block")' in text


def test_the_usb_program_approaches_the_port_then_inserts() -> None:
    steps = [s for s, _ in skills_of("plug in the usb", OBJECTS["usb_plugging"])]
    assert steps[steps.index("approach") + 1] == "insert"
    text = extract_program_text(program_for("plug in the usb", OBJECTS["usb_plugging"]))
    assert 'escalate("usb_plug is not seated in usb_port")' in text
    with pytest.raises(PlannerRefused, match="no usb_port"):
        program_for("connect the usb", ["usb_plug"])


def test_the_pen_program_stands_the_pen_in_its_holder() -> None:
    for phrase in PHRASINGS["pen_reorienting"]:
        steps = _every_call(phrase, OBJECTS["pen_reorienting"])
        assert steps[-1] == ("place_upright", {"object": "pen", "container": "pen_holder"}), phrase
        assert [s for s, _ in steps[:3]] == ["locate", "locate", "grasp"]
    with pytest.raises(PlannerRefused, match="no pen_holder"):
        program_for("put the pen in the pen holder", ["pen"])
    for other in ("put the pen on the table", "put the pen in the box", "pick up the pen"):
        with pytest.raises(PlannerRefused):
            program_for(other, OBJECTS["pen_reorienting"])


def test_the_tea_program_pours_from_the_held_teapot() -> None:
    for phrase in PHRASINGS["tea_pouring"]:
        steps = _every_call(phrase, OBJECTS["tea_pouring"])
        assert steps[-1] == ("pour", {"object": "teapot", "target": "cup"}), phrase
        assert [s for s, _ in steps[:-1]] == ["locate", "locate", "grasp", "lift"]
        assert steps[2] == ("grasp", {"object": "teapot"})
        # Top-level, only what a replan with the teapot in the gripper still does: locate the cup, pour.
        assert [s for s, _ in skills_of(phrase, OBJECTS["tea_pouring"])] == ["locate", "pour"]
    with pytest.raises(PlannerRefused, match="no cup"):
        program_for("pour the tea into the cup", ["teapot"])
    for other in ("pour the tea on the table", "fill the box", "drink the tea"):
        with pytest.raises(PlannerRefused):
            program_for(other, OBJECTS["tea_pouring"])


def _every_call(instruction: str, objects: list[str]) -> list[tuple[str, dict[str, object]]]:
    """Every skill call of main, branches included, in program order."""
    program = parse_het(extract_program_text(program_for(instruction, objects)), SKILLS, objects)

    def walk(start: str | None, stop: str | None = None) -> list[tuple[str, dict[str, object]]]:
        out: list[tuple[str, dict[str, object]]] = []
        for node in program.block(start, stop):
            if isinstance(node, SkillNode):
                out.append((node.skill, dict(node.args)))
            if isinstance(node, IfNode):  # each branch up to where the two join again
                out += walk(node.then, node.next) + walk(node.orelse, node.next)
        return out

    return walk(program.entry)


@pytest.mark.parametrize("rule", RULES, ids=lambda r: r.name)
def test_each_program_is_written_from_its_tasks_reference_program(rule: Rule) -> None:
    """One home for each task's program (shared.tasks): the offline planner's holds its calls, in order."""
    calls = iter(_every_call(rule.example, OBJECTS[rule.name]))
    reference = reference_program(rule.name, OBJECTS[rule.name])
    missing = [c for c in reference if not any(c == got for got in calls)]
    assert not missing, f"{rule.name}: {missing}"


def _set_aside_spots(text: str) -> list[tuple[float, float]]:
    return [(float(x), float(y)) for x, y in re.findall(r'place_at\("[a-z_0-9]+", (-?[0-9.]+), (-?[0-9.]+)\)', text)]


@pytest.mark.parametrize(
    "workspace",
    [
        Workspace(x=(-0.45, 0.55), y=(0.15, 0.80), z=(0.015, 0.6), max_radius=0.75),
        Workspace(x=(0.2, 0.7), y=(-0.3, 0.3), z=(0.0, 0.5), max_radius=0.8),  # another cell: the spot follows it
    ],
)
def test_a_replan_sets_things_aside_on_free_table_of_the_robots_workspace(workspace: Workspace) -> None:
    """From the perceived scene and the workspace alone: nothing taken from where a scene spawns its objects."""
    base = ((workspace.x[0] + workspace.x[1]) / 2, (workspace.y[0] + workspace.y[1]) / 2 + 0.1, 0.02)
    seen = {
        "blue_block": base,
        "green_block": (base[0], base[1], 0.06),  # on the base: it must be set aside first
        "red_block": (base[0] + 0.12, base[1], 0.02),
    }
    text = program_for("stack the red block on the blue block", OBJECTS["block_stacking"], seen, "blocked", workspace)
    [(x, y)] = _set_aside_spots(text)
    assert workspace.x[0] < x < workspace.x[1] and workspace.y[0] < y < workspace.y[1]
    assert math.hypot(x, y) <= workspace.max_radius
    assert min(math.hypot(x - p[0], y - p[1]) for p in seen.values()) >= 0.09


def _grasped(text: str, objects: list[str]) -> list[str]:
    program = parse_het(extract_program_text(text), SKILLS, objects)
    return [n.args["object"] for n in program.nodes.values() if isinstance(n, SkillNode) and n.skill == "grasp"]


BOX = {"storage_box": (0.19, 0.59, 0.07)}
BOX_SIZE = {"storage_box": (0.15, 0.15, 0.07)}


def test_a_replan_takes_out_of_the_container_what_does_not_belong_there() -> None:
    objects = [*OBJECTS["toy_storing"], "obstacle_2"]
    seen = {**BOX, "toy": (0.01, 0.30, 0.025), "obstacle_2": (0.19, 0.59, 0.046)}
    text = program_for("put the toy in the box", objects, seen, "something is in storage_box", None, BOX_SIZE)
    assert _grasped(text, objects) == ["obstacle_2", "toy"]
    body = extract_program_text(text)
    assert body.index('if holding("toy"):') < body.index('grasp("obstacle_2")')  # the hand is freed first
    # What the replan takes out is no intruder to its own monitor; the spot it goes to is clear of the box's walls.
    assert 'stray_in("storage_box", "toy,obstacle_2")' in body
    spots = _set_aside_spots(body)
    assert len(spots) == 2 and all(abs(x - 0.19) > 0.15 + 0.09 or abs(y - 0.59) > 0.15 + 0.09 for x, y in spots)
    # Without the container's perceived size nothing counts as in it: the program is the plain one.
    assert _grasped(program_for("put the toy in the box", objects, seen, "again"), objects) == ["toy"]
    # The first program watches the box for what does not belong in it.
    assert 'stray_in("storage_box", "toy")' in extract_program_text(program_for("put the toy in the box", objects))


def test_a_trash_replan_sorts_again_what_lies_in_the_wrong_bin_and_leaves_what_is_sorted() -> None:
    objects = OBJECTS["trash_sorting"]
    bins = {"recycling_bin": (0.03, 0.61, 0.07), "paper_bin": (0.22, 0.60, 0.07)}
    size = {b: (0.075, 0.075, 0.07) for b in bins}
    seen = {
        **bins,
        "can_1": (0.01, 0.60, 0.035),  # sorted already
        "paper_1": (0.04, 0.62, 0.024),  # in the recycling bin: another task's object
        "can_2": (0.31, 0.38, 0.035),
        "paper_2": (0.21, 0.31, 0.018),
    }
    text = program_for("sort the trash", objects, seen, "something is in recycling_bin", None, size)
    assert _grasped(text, objects) == ["paper_1", "can_2", "paper_1", "paper_2"]
    assert 'place_in("can_1"' not in extract_program_text(text)
    # can_2 goes into the recycling bin's second slot, beside can_1.
    assert 'place_in("can_2", "recycling_bin", 0.03' in extract_program_text(text)


def test_a_stack_replan_also_sets_aside_a_piece_the_pile_hid() -> None:
    """Green under red on the base is hidden from the overhead camera: once red is off, whatever stands where the
    base was located is set aside too (the condition is checked on the frame of then)."""
    seen = {"red_block": (0.28, 0.44, 0.10), "blue_block": (0.262, 0.436, 0.02)}  # the base: a sliver of its side
    instruction = "stack the red block on the blue block"
    text = extract_program_text(program_for(instruction, OBJECTS["block_stacking"], seen, "red is not on blue"))
    program = parse_het(text, SKILLS, OBJECTS["block_stacking"])
    hidden = [n for n in program.nodes.values() if isinstance(n, IfNode) and "green_block" in str(n.cond)]
    assert hidden, text
    assert text.index('place_at("red_block"') < text.index('if visible("green_block")') < text.index("place_on(")
    # Where the pile stood, in numbers: the replanned program's expected poses are only its own locates'.
    assert 'abs(x(pose("green_block")) - 0.280) < 0.03' in text and "expected_pose" not in str(hidden[0].cond)
