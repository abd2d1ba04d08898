"""The paper's ten tasks as the cortex knows how to do them: each task's reference program, the skill calls that
do it in a fresh scene.

This is the one home of every task's program. The offline planner writes its programs from these calls and adds
the monitors and checks that guard them. The simulator's scene tests and `sim.bench` drive each scene with them.
What counts as success is not here: each scene's referee in the simulator judges that from its ground truth.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

Arg = str | float
Call = tuple[str, dict[str, Arg]]  # a skill and its arguments, in the order of the skill's parameters

# Which bin each kind of trash goes in (by the first part of its name: can_1 is a can).
SORTING = {"can": "recycling_bin", "bottle": "recycling_bin", "paper": "paper_bin", "cardboard": "paper_bin"}


def pick(obj: str) -> list[Call]:
    return [("locate", {"object": obj}), ("move_above", {"object": obj}), ("grasp", {"object": obj}), ("lift", {})]


def stack(top: str, base: str) -> list[Call]:
    return [
        ("locate", {"object": top}),
        ("locate", {"object": base}),
        ("move_above", {"object": top}),
        ("grasp", {"object": top}),
        ("lift", {}),
        ("place_on", {"object": top, "target": base}),
    ]


def close_drawer(drawer: str = "drawer") -> list[Call]:
    # Further than any opening: the push stops when the closed drawer blocks it.
    return [("locate", {"object": drawer}), ("push", {"object": drawer, "dx": 0.0, "dy": 0.2})]


def press_button(button: str = "button") -> list[Call]:
    return [("locate", {"object": button}), ("press", {"object": button, "depth": 0.015})]


def fetch(item: str, other: str) -> list[Call]:
    """Locate the item and where it goes (while the parked arm hides neither), grasp the item and lift it."""
    return [("locate", {"object": item}), ("locate", {"object": other}), ("grasp", {"object": item}), ("lift", {})]


def store(item: str, container: str) -> list[Call]:
    return [*fetch(item, container), ("place_in", {"object": item, "container": container})]


def pack(items: Sequence[tuple[str, float]], box: str) -> list[Call]:
    """Each (item, dy) side by side in the box. Everything is located first: after a place, the arm hides the
    front of the table from the overhead camera."""
    calls: list[Call] = [("locate", {"object": name}) for name in (box, *(item for item, _ in items))]
    for item, dy in items:
        calls += [
            ("grasp", {"object": item}),
            ("lift", {}),
            ("place_in", {"object": item, "container": box, "dx": 0.0, "dy": dy}),
        ]
    return calls


def trash_items(objects: Sequence[str]) -> dict[str, str]:
    """Each piece of trash among the objects, with the bin it goes in."""
    bins = set(SORTING.values())
    return {o: SORTING[o.split("_")[0]] for o in objects if o.split("_")[0] in SORTING and o not in bins}


def sort_trash(items: dict[str, str], placed: dict[str, int] | None = None) -> list[Call]:
    """Every bin and item located first, then each item into its bin, two side by side in each.

    Args:
        placed: how many items each bin holds already (the next one goes into the next slot).
    """
    bins = sorted(set(items.values()))
    calls: list[Call] = [("locate", {"object": name}) for name in (*bins, *items)]
    placed = dict(placed or {})
    for item, bin_ in items.items():
        k = placed.get(bin_, 0)
        placed[bin_] = k + 1
        dx = -0.03 if k % 2 == 0 else 0.03
        calls += [
            ("grasp", {"object": item}),
            ("lift", {}),
            ("place_in", {"object": item, "container": bin_, "dx": dx, "dy": 0.0}),
        ]
    return calls


def plug(plug: str, port: str) -> list[Call]:
    """Hover 2 cm over the socket, squared to it; lower up to 4 cm: the force stop ends it on the socket floor."""
    return [
        *fetch(plug, port),
        ("approach", {"target": port, "height": 0.02}),
        ("insert", {"object": plug, "depth": 0.04, "force": 8.0}),
        ("release", {}),
        ("lift", {"height": 0.1}),
        ("home", {}),  # out of the camera's view, to see the result
    ]


def stand_upright(item: str, holder: str) -> list[Call]:
    """Grasped across its middle from above, lifted, turned on end over the holder and lowered into it."""
    return [*fetch(item, holder), ("place_upright", {"object": item, "container": holder})]


def pour(vessel: str, target: str) -> list[Call]:
    """The vessel stays in the gripper: pour carries it beside the target, tilts it and levels it again."""
    return [*fetch(vessel, target), ("pour", {"object": vessel, "target": target})]


# Each task's reference program for the objects of its scene, with the objects its example instruction names.
REFERENCE: dict[str, Callable[[Sequence[str]], list[Call]]] = {
    "block_picking": lambda objects: pick("red_block"),
    "block_stacking": lambda objects: stack("red_block", "blue_block"),
    "drawer_closing": lambda objects: close_drawer(),
    "button_pressing": lambda objects: press_button(),
    "toy_storing": lambda objects: store("toy", "storage_box"),
    "shoes_packing": lambda objects: pack((("left_shoe", 0.032), ("right_shoe", -0.032)), "shoebox"),
    "trash_sorting": lambda objects: sort_trash(trash_items(objects)),
    "usb_plugging": lambda objects: plug("usb_plug", "usb_port"),
    "pen_reorienting": lambda objects: stand_upright("pen", "pen_holder"),
    "tea_pouring": lambda objects: pour("teapot", "cup"),
}


def reference_program(task: str, objects: Sequence[str]) -> list[Call]:
    """The skill calls that do `task` in a fresh scene holding `objects`; KeyError for an unknown task."""
    return REFERENCE[task](objects)


def line(call: Call) -> str:
    """One call as a line of program text, its arguments positional: place_in("toy", "storage_box")."""
    skill, args = call
    return f"{skill}({', '.join(_arg(v) for v in args.values())})"


def _arg(v: Arg) -> str:
    return f'"{v}"' if isinstance(v, str) else repr(float(v))
