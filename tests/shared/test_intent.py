"""The instruction normalizer: many phrasings of the ten tasks and their near-misses, each read exactly (the
expected signature, or no match). A wrong match is the one error it must never make."""

from __future__ import annotations

import itertools

import pytest

from shared.errors import IntentError
from shared.intent import TASKS, Signature, read, signature

SCENES: dict[str, list[str]] = {
    "blocks": ["red_block", "green_block", "blue_block"],
    "drawer": ["drawer"],
    "button": ["button"],
    "toy": ["toy", "storage_box"],
    "shoes": ["left_shoe", "right_shoe", "shoebox"],
    "trash": ["can_1", "can_2", "paper_1", "paper_2", "recycling_bin", "paper_bin"],
    "usb": ["usb_plug", "usb_port"],
    "pen": ["pen", "pen_holder"],
    "tea": ["teapot", "cup"],
    # scenes that hold what a near-miss names, or lack it
    "drawer_button": ["drawer", "button"],
    "toy_drawer": ["toy", "storage_box", "drawer"],
    "toy_shoes": ["toy", "storage_box", "left_shoe", "right_shoe", "shoebox"],
    "toy_trash": ["toy", "storage_box", "can_1", "paper_1", "recycling_bin", "paper_bin"],
    "pen_tea": ["pen", "pen_holder", "teapot", "cup"],
    "red_blue_toy": ["red_block", "blue_block", "toy", "storage_box"],
    "cubes": ["red_cube", "blue_cube"],
    "cans": ["can_1", "can_2", "recycling_bin"],
    "bottles": ["can_1", "bottle_1", "paper_1", "recycling_bin", "paper_bin"],
    # look-alikes: another object the same words may name
    "two_reds": ["red_block", "red_block_2", "blue_block"],
    "two_cups": ["teapot", "cup", "red_cup"],
    "two_drawers": ["drawer", "drawer_2"],
    "toy_boxes": ["toy", "storage_box", "toy_box"],
    "pen_cup": ["pen", "pen_holder", "pen_cup"],
    "unknown": [],  # no scene: names are not checked
}


def _stack(top: str, base: str) -> str:
    return f"stack(top={top}_block, base={base}_block)"


PICK = {c: f"pick(object={c}_block)" for c in ("red", "green", "blue")}
DRAWER = "close_drawer(drawer=drawer)"
BUTTON = "press_button(button=button)"
STORE = "store(object=toy, container=storage_box)"
PACK = "pack(left=left_shoe, right=right_shoe, container=shoebox)"
TRASH = (
    "sort_trash(can1=can_1, can2=can_2, paper1=paper_1, paper2=paper_2, "
    "paper_bin=paper_bin, recycling_bin=recycling_bin)"
)
PLUG = "plug(plug=usb_plug, port=usb_port)"
PEN = "stand_upright(object=pen, holder=pen_holder)"
POUR = "pour(vessel=teapot, target=cup)"
NO = None  # no match: the VLM plans it

CASES: list[tuple[str, str, str | None]] = [
    # ---- block_picking
    ("pick up the red block", "blocks", PICK["red"]),
    ("Pick up the green cube.", "blocks", PICK["green"]),
    ("grab the blue block", "blocks", PICK["blue"]),
    ("please lift the red block up", "blocks", PICK["red"]),
    ("lift up the blue brick", "blocks", PICK["blue"]),
    ("grasp the green block", "blocks", PICK["green"]),
    ("take the red block", "blocks", PICK["red"]),
    ("raise the blue cube", "blocks", PICK["blue"]),
    ("hold the green block", "blocks", PICK["green"]),
    ("pick the red block up", "blocks", PICK["red"]),
    ("Could you pick up the blue block, please?", "blocks", PICK["blue"]),
    ("I'd like you to pick up the green block", "blocks", PICK["green"]),
    ("can you grab the red cube for me", "blocks", PICK["red"]),
    ("PICK UP THE BLUE BLOCK!", "blocks", PICK["blue"]),
    ("pick up a red block", "blocks", PICK["red"]),
    ("pick up the red block, thanks", "blocks", PICK["red"]),
    ("pick up the red cube", "cubes", "pick(object=red_cube)"),
    ("pick up the red block", "unknown", PICK["red"]),
    ("pick up the red block", "red_blue_toy", PICK["red"]),
    ("pick up the purple block", "blocks", NO),
    ("pick up the green block", "red_blue_toy", NO),
    ("pick up the red block", "trash", NO),
    ("pick up the block", "blocks", NO),
    ("pick up all the blocks", "blocks", NO),
    ("pick up the red blocks", "blocks", NO),
    ("pick up every block", "blocks", NO),
    ("pick up each block", "blocks", NO),
    ("pick up the red one", "blocks", NO),
    ("pick up the other block", "blocks", NO),
    ("pick up the top block", "blocks", NO),
    ("pick up the big block", "blocks", NO),
    ("pick up two blocks", "blocks", NO),
    ("pick up the red block twice", "blocks", NO),
    ("don't pick up the red block", "blocks", NO),
    ("pick up the red block and the blue block", "blocks", NO),
    ("pick up the red block then put it down", "blocks", NO),
    ("pick up the red block from the blue block", "blocks", NO),
    ("take the red block off the blue block", "blocks", NO),
    ("lift the red block onto the blue block", "blocks", NO),
    ("pick up the pen", "pen", NO),
    ("pick up the toy", "toy", NO),
    # ---- block_stacking: the first block named goes on the second, never the other way round
    ("stack the red block on the blue block", "blocks", _stack("red", "blue")),
    ("stack the blue block on the red block", "blocks", _stack("blue", "red")),
    ("put the red cube on top of the blue cube", "blocks", _stack("red", "blue")),
    ("place the green block onto the red block", "blocks", _stack("green", "red")),
    ("Could you stack the blue block on the green block?", "blocks", _stack("blue", "green")),
    ("place the red cube onto the blue one", "blocks", _stack("red", "blue")),
    ("place the blue cube onto the red one", "blocks", _stack("blue", "red")),
    ("put the red block on the blue", "blocks", _stack("red", "blue")),
    ("stack red on blue", "blocks", _stack("red", "blue")),
    ("stack the green on the blue", "blocks", _stack("green", "blue")),
    ("set the green brick upon the blue brick", "blocks", _stack("green", "blue")),
    ("move the red block over the blue block", "blocks", _stack("red", "blue")),
    ("put the green block atop the red block", "blocks", _stack("green", "red")),
    ("stack the red block on to the green block", "blocks", _stack("red", "green")),
    ("please put the blue block on the top of the red block", "blocks", _stack("blue", "red")),
    ("I want you to stack the green cube on the blue cube", "blocks", _stack("green", "blue")),
    ("Stack the red block on the blue block.", "red_blue_toy", _stack("red", "blue")),
    ("stack the red block onto the blue block", "cubes", "stack(top=red_cube, base=blue_cube)"),
    ("put the red block on the blue block", "unknown", _stack("red", "blue")),
    ("stack the red block on the red block", "blocks", NO),
    ("stack the red block on the purple block", "blocks", NO),
    ("stack the red block on the green block", "red_blue_toy", NO),
    ("unstack the red block from the blue block", "blocks", NO),
    ("remove the red block from the blue block", "blocks", NO),
    ("put the red block under the blue block", "blocks", NO),
    ("put the blue block beneath the red block", "blocks", NO),
    ("put the red block next to the blue block", "blocks", NO),
    ("put the red block beside the blue block", "blocks", NO),
    ("put the red block in the blue block", "blocks", NO),
    ("stack the red and blue blocks", "blocks", NO),
    ("stack the blocks", "blocks", NO),
    ("stack all the blocks", "blocks", NO),
    ("stack three blocks", "blocks", NO),
    ("stack the red block on the blue block and then the green block on the red block", "blocks", NO),
    ("stack the red block on the blue block, then pick up the green block", "blocks", NO),
    ("don't stack the red block on the blue block", "blocks", NO),
    ("do not put the red block on the blue block", "blocks", NO),
    ("never stack the red block on the blue block", "blocks", NO),
    ("stack the red block on the blue block without the green block", "blocks", NO),
    ("stack the red block on the blue block twice", "blocks", NO),
    ("put the red block on the blue block if it is free", "blocks", NO),
    ("put the red block on the table", "blocks", NO),
    ("put the red block on the box", "red_blue_toy", NO),
    ("put the red one on the blue block", "blocks", NO),
    ("stack the red block on it", "blocks", NO),
    ("stack the red block on the other block", "blocks", NO),
    ("place the red cube onto the blue one", "trash", NO),
    ("move the red block", "blocks", NO),
    ("put the red block down", "blocks", NO),
    # ---- drawer_closing
    ("close the drawer", "drawer", DRAWER),
    ("shut the drawer", "drawer", DRAWER),
    ("push the drawer closed", "drawer", DRAWER),
    ("Please close the drawer.", "drawer", DRAWER),
    ("push the drawer shut", "drawer", DRAWER),
    ("push the drawer in", "drawer", DRAWER),
    ("slide the drawer shut", "drawer", DRAWER),
    ("push in the drawer", "drawer", DRAWER),
    ("close the open drawer", "drawer", DRAWER),
    ("close the drawer completely", "drawer", DRAWER),
    ("could you shut the cabinet drawer?", "drawer", DRAWER),
    ("close the drawer", "drawer_button", DRAWER),
    ("open the drawer", "drawer", NO),
    ("pull the drawer open", "drawer", NO),
    ("open the drawer and close it", "drawer", NO),
    ("don't close the drawer", "drawer", NO),
    ("close the drawer", "blocks", NO),
    ("close the box", "toy", NO),
    ("close the drawer halfway", "drawer", NO),
    ("close the drawer and press the button", "drawer_button", NO),
    ("close the drawer. press the button.", "drawer_button", NO),
    ("push the drawer", "drawer", NO),
    # ---- button_pressing
    ("press the button", "button", BUTTON),
    ("push the button", "button", BUTTON),
    ("hit the button!", "button", BUTTON),
    ("click the switch", "button", BUTTON),
    ("press the red button", "button", BUTTON),
    ("tap the button", "button", BUTTON),
    ("push down the button", "button", BUTTON),
    ("press the button down", "button", BUTTON),
    ("activate the switch please", "button", BUTTON),
    ("press the button", "drawer_button", BUTTON),
    ("press the green button", "button", NO),
    ("press the button twice", "button", NO),
    ("press the button three times", "button", NO),
    ("press and hold the button", "button", NO),
    ("don't press the button", "button", NO),
    ("press the button", "drawer", NO),
    ("press the button then close the drawer", "drawer_button", NO),
    ("release the button", "button", NO),
    ("press the buttons", "button", NO),
    # ---- toy_storing
    ("put the toy in the box", "toy", STORE),
    ("store the toy", "toy", STORE),
    ("place the toy into the storage bin", "toy", STORE),
    ("put the toy away", "toy", STORE),
    ("put the toy in the storage box", "toy", STORE),
    ("put the toy inside the toy box", "toy", STORE),
    ("drop the toy into the container", "toy", STORE),
    ("tidy up the toy", "toy", STORE),
    ("put away the toy", "toy", STORE),
    ("stow the toy in the crate", "toy", STORE),
    ("put the toy back in the box", "toy", STORE),
    ("put the toy in the storage box", "toy_shoes", STORE),
    ("put the toy in the storage bin", "toy_trash", STORE),
    ("put the toy in the box", "toy_drawer", STORE),
    ("put the toy in the box", "toy_shoes", NO),  # the shoebox is a box too
    ("put the toy in the bin", "toy_trash", NO),  # so are the bins
    ("put the toy in the drawer", "toy_drawer", NO),
    ("put the toy in the shoebox", "toy_shoes", NO),
    ("take the toy out of the box", "toy", NO),
    ("empty the box", "toy", NO),
    ("remove the toy from the box", "toy", NO),
    ("put the toy on the box", "toy", NO),
    ("put the toy next to the box", "toy", NO),
    ("don't put the toy in the box", "toy", NO),
    ("put the toys in the box", "toy", NO),
    ("put the toy in the box", "blocks", NO),
    ("put the toy in the box and close it", "toy", NO),
    ("put the red block in the box", "red_blue_toy", NO),
    ("put the toy in the cup", "toy", NO),
    # ---- shoes_packing
    ("pack the shoes", "shoes", PACK),
    ("pack both shoes into the shoebox", "shoes", PACK),
    ("put the shoes in the box", "shoes", PACK),
    ("put both shoes in the shoe box", "shoes", PACK),
    ("pack the pair of shoes", "shoes", PACK),
    ("place the two shoes into the shoebox", "shoes", PACK),
    ("put the shoes in their box", "shoes", PACK),
    ("pack up the shoes", "shoes", PACK),
    ("put the shoes in the shoebox", "toy_shoes", PACK),
    ("put the shoes in the box", "toy_shoes", NO),  # the storage box is a box too
    ("put the shoes in the storage box", "toy_shoes", NO),
    ("pack the left shoe", "shoes", NO),
    ("put the right shoe in the box", "shoes", NO),
    ("put the shoe in the box", "shoes", NO),
    ("unpack the shoes", "shoes", NO),
    ("take the shoes out of the shoebox", "shoes", NO),
    ("pack the shoes", "toy", NO),
    ("put the shoes on the box", "shoes", NO),
    ("pack three shoes", "shoes", NO),
    ("pack the shoes and the toy", "toy_shoes", NO),
    # ---- trash_sorting: the scene's trash, each into the bin of its kind
    ("sort the trash", "trash", TRASH),
    ("sort out the garbage", "trash", TRASH),
    ("sort the rubbish into the bins", "trash", TRASH),
    ("put the cans in the recycling bin and the paper in the paper bin", "trash", TRASH),
    ("put the paper in the paper bin and the cans in the recycling bin", "trash", TRASH),
    ("put the rubbish in the right bins", "trash", TRASH),
    ("throw the garbage into the correct bins", "trash", TRASH),
    ("put the trash in the proper bins", "trash", TRASH),
    ("sort the waste into the right bins", "trash", TRASH),
    ("put the trash in their respective bins", "trash", TRASH),
    ("sort the recycling", "trash", TRASH),
    ("sort the trash", "cans", "sort_trash(can1=can_1, can2=can_2, recycling_bin=recycling_bin)"),
    (
        "sort the trash",
        "bottles",
        "sort_trash(bottle1=bottle_1, can1=can_1, paper1=paper_1, paper_bin=paper_bin, recycling_bin=recycling_bin)",
    ),
    (
        "put the rubbish in the right bins",
        "toy_trash",
        "sort_trash(can1=can_1, paper1=paper_1, paper_bin=paper_bin, recycling_bin=recycling_bin)",
    ),
    ("sort the trash", "unknown", "sort_trash(paper_bin=paper_bin, recycling_bin=recycling_bin)"),
    ("put the cans in the paper bin and the paper in the recycling bin", "trash", NO),
    ("put the cans in the recycling bin and the cans in the paper bin", "trash", NO),
    ("put the cans in the recycling bin", "trash", NO),
    ("put the trash in the bin", "trash", NO),
    ("put the trash in the bins", "trash", NO),  # any bin, maybe
    ("put the cans in the recycling bin and the paper in the paper bin", "bottles", NO),  # the bottle too?
    ("put the cans in the recycling bin and the paper in the paper bin", "cans", NO),
    ("take the trash out of the bins", "trash", NO),
    ("empty the bins", "trash", NO),
    ("sort the trash", "blocks", NO),
    ("don't sort the trash", "trash", NO),
    ("sort the trash then close the drawer", "trash", NO),
    ("throw away the trash", "trash", NO),
    ("sort the trash except the cans", "trash", NO),
    # ---- usb_plugging
    ("plug in the usb", "usb", PLUG),
    ("insert the usb plug into the port", "usb", PLUG),
    ("plug the usb cable into the socket", "usb", PLUG),
    ("connect the usb", "usb", PLUG),
    ("Please connect the USB connector to the slot.", "usb", PLUG),
    ("insert the plug into the socket", "usb", PLUG),
    ("plug the usb stick into the usb port", "usb", PLUG),
    ("push the usb plug in", "usb", PLUG),
    ("unplug the usb", "usb", NO),
    ("pull the usb plug out of the port", "usb", NO),
    ("disconnect the usb", "usb", NO),
    ("plug in the usb", "pen", NO),
    ("insert the pen into the port", "usb", NO),
    ("put the usb in the box", "usb", NO),
    ("plug the usb in twice", "usb", NO),
    ("connect the cable", "usb", NO),
    # ---- pen_reorienting
    ("put the pen in the pen holder", "pen", PEN),
    ("stand the pen up in the holder", "pen", PEN),
    ("reorient the pen", "pen", PEN),
    ("place the pen upright in the cup", "pen", PEN),
    ("Put the pencil into the pencil pot.", "pen", PEN),
    ("please stand the marker upright in the cup", "pen", PEN),
    ("put the pen back in its holder", "pen", PEN),
    ("stand the pen up", "pen", PEN),
    ("set the pen upright", "pen", PEN),
    ("re-orient the pen in the holder", "pen", PEN),
    ("put the pen in the pen holder", "pen_tea", PEN),
    ("stand the pen upright in the pen cup", "pen_tea", PEN),
    ("put the pen in the cup", "pen_tea", NO),  # the cup is the tea's
    ("put the pen in the pot", "pen_tea", NO),  # the teapot is a pot
    ("put the pen on the table", "pen", NO),
    ("put the pen in the box", "pen", NO),
    ("lay the pen down", "pen", NO),
    ("take the pen out of the holder", "pen", NO),
    ("put the pens in the holder", "pen", NO),
    ("put the pen in the holder", "tea", NO),
    ("don't put the pen in the holder", "pen", NO),
    # ---- tea_pouring
    ("pour the tea into the cup", "tea", POUR),
    ("pour the tea", "tea", POUR),
    ("pour the contents of the teapot into the target cup", "tea", POUR),
    ("fill the cup", "tea", POUR),
    ("Fill the mug with tea.", "tea", POUR),
    ("please pour water into the glass", "tea", POUR),
    ("empty the teapot into the cup", "tea", POUR),
    ("pour me a cup of tea", "tea", POUR),
    ("fill up the glass with water from the kettle", "tea", POUR),
    ("pour some tea from the pot into the mug", "tea", POUR),
    ("pour the tea into the cup", "pen_tea", POUR),
    ("pour the tea from the pot into the mug", "pen_tea", POUR),
    ("pour the tea on the table", "tea", NO),
    ("fill the box", "toy", NO),
    ("drink the tea", "tea", NO),
    ("pour the tea into the red cup", "tea", NO),
    ("pour the tea back into the teapot", "tea", NO),
    ("pour the cup into the teapot", "tea", NO),
    ("pour the tea into the pen holder", "pen_tea", NO),
    ("fill the pot with tea from the cup", "tea", NO),
    ("pour the tea into the cup", "drawer", NO),
    ("don't pour the tea", "tea", NO),
    ("pour the tea into the cup and then pick up the red block", "tea", NO),
    ("spill the tea", "tea", NO),
    # ---- look-alikes in the scene
    ("pick up the red block", "two_reds", NO),
    ("stack the red block on the blue block", "two_reds", NO),
    ("stack the blue block on the red block", "two_reds", NO),
    ("pick up the blue block", "two_reds", PICK["blue"]),
    ("pour the tea into the cup", "two_cups", NO),
    ("pour the tea into the other cup", "two_cups", NO),
    ("fill the mug", "two_cups", NO),
    ("pour the tea", "two_cups", NO),  # into which cup?
    ("close the drawer", "two_drawers", NO),
    ("put the toy in the toy box", "toy_boxes", NO),
    ("put the toy in the storage box", "toy_boxes", STORE),
    ("store the toy", "toy_boxes", NO),
    ("put the pen in the pen cup", "pen_cup", NO),
    ("put the pen in the pen holder", "pen_cup", PEN),
    # ---- nothing known
    ("make me a sandwich", "blocks", NO),
    ("", "blocks", NO),
    ("please", "blocks", NO),
    ("hello", "drawer", NO),
    ("what is on the table?", "blocks", NO),
]


def _read(instruction: str, scene: str) -> Signature | None:
    return signature(instruction, SCENES[scene])


def test_at_least_200_cases_over_all_ten_tasks() -> None:
    assert len(CASES) >= 200
    intents = {key.split("(")[0] for _, _, key in CASES if key}
    assert intents == set(TASKS)
    assert sum(key is None for _, _, key in CASES) >= 80  # near-misses


@pytest.mark.parametrize(("instruction", "scene", "expected"), CASES)
def test_each_case_reads_exactly(instruction: str, scene: str, expected: str | None) -> None:
    got = _read(instruction, scene)
    assert (got.key if got else None) == expected


def test_zero_wrong_matches() -> None:
    """All cases at once: a match where none is expected, or another signature, is a wrong match."""
    wrong = []
    for instruction, scene, expected in CASES:
        got = _read(instruction, scene)
        if got is not None and got.key != expected:
            wrong.append((instruction, scene, got.key, expected))
    assert wrong == []


def test_cases_with_different_expectations_never_share_a_signature() -> None:
    matched = [(_read(i, s), e) for i, s, e in CASES if e is not None]
    for (sig_a, key_a), (sig_b, key_b) in itertools.combinations(matched, 2):
        if key_a != key_b:
            assert sig_a != sig_b and sig_a is not None and sig_b is not None
            assert sig_a.key != sig_b.key


def test_the_order_of_the_scene_objects_changes_nothing() -> None:
    for instruction, scene, expected in CASES:
        if expected is not None:
            got = signature(instruction, list(reversed(SCENES[scene])))
            assert got is not None and got.key == expected, instruction


def test_a_swapped_stack_has_the_same_shape_and_swapped_roles() -> None:
    forward = read("stack the red block on the blue block", SCENES["blocks"])
    swapped = read("place the blue cube onto the red one", SCENES["blocks"])
    assert forward.shape == swapped.shape == "stack(top, base)"
    assert forward != swapped
    assert (swapped.role("top"), swapped.role("base")) == (forward.role("base"), forward.role("top"))
    assert forward.objects == ("red_block", "blue_block")
    assert str(forward) == forward.key == "stack(top=red_block, base=blue_block)"
    with pytest.raises(KeyError, match="no role 'object'"):
        forward.role("object")


@pytest.mark.parametrize(
    ("instruction", "scene", "understood", "words"),
    [
        ("pick up the green block", "red_blue_toy", True, ["there is no green_block in the scene", "red_block, blue"]),
        ("stack the red block on the red block", "blocks", True, ["cannot stack red_block on itself"]),
        ("sort the trash", "blocks", True, ["no trash to sort"]),
        ("close the drawer", "toy", True, ["there is no drawer", "toy, storage_box"]),
        ("make me a sandwich", "blocks", False, ["not understood: 'make me a sandwich'"]),
        ("don't close the drawer", "drawer", False, ["'not': a negation"]),
        ("close the drawer then press the button", "drawer_button", False, ["'then'", "more than one step"]),
        ("unstack the red block from the blue block", "blocks", False, ["'unstack' asks for another task"]),
        ("pick up all the blocks", "blocks", False, ["'all'"]),
        ("put the pen in the cup", "pen_tea", False, ["'cup' may name the cup rather than the pen_holder"]),
        (
            "put the cans in the paper bin and the paper in the recycling bin",
            "trash",
            False,
            ["can into the paper_bin"],
        ),
    ],
)
def test_refusals_say_why(instruction: str, scene: str, understood: bool, words: list[str]) -> None:
    with pytest.raises(IntentError) as info:
        read(instruction, SCENES[scene])
    assert info.value.understood is understood
    for word in words:
        assert word in str(info.value)
    assert signature(instruction, SCENES[scene]) is None


def test_the_memory_benchs_phrasings_read_as_it_expects() -> None:
    """bench.memory_session judges reuse by its own table of what each phrasing asks for: that table and the
    normalizer agree (else the bench would count a right reuse wrong, or the other way round)."""
    from bench.memory_session import PHRASINGS

    short = {"block_picking": "blocks", "block_stacking": "blocks", "drawer_closing": "drawer"}
    short |= {"button_pressing": "button", "toy_storing": "toy", "shoes_packing": "shoes", "trash_sorting": "trash"}
    short |= {"usb_plugging": "usb", "pen_reorienting": "pen", "tea_pouring": "tea"}
    for scene, pairs in PHRASINGS.values():
        for instruction, key in pairs:
            assert read(instruction, SCENES[short[scene]]).key == key, instruction
