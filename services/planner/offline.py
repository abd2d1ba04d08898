"""The embedded offline planner: rules that write FrankenBot programs for the tasks it knows, with no network.

It reads each instruction as shared.intent reads it (the task, and the scene object in each of its roles), so
every phrasing the normalizer understands, it understands too. It answers in the same program language as a VLM
(a fenced code block), so its answer goes through the same parser and validation. For each task it writes the
tree and the monitors that guard it against the predictable anomalies of that task (MAH tier 1). Object names
come from the scene, so it writes only names that exist. Anything else is refused with a reason that says how to
use a real VLM.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from shared import intent, tasks
from shared.errors import IntentError, PlannerRefused
from shared.intent import Signature
from shared.messages import MemoryFunction, Workspace
from shared.program.predicates import NOISY_FRAME

NOT_UNDERSTOOD = (
    "the offline planner does not understand {instruction!r}{why} (it knows: {known}); set FB_VLM_BASE_URL to use a VLM"
)


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class PlannerView:
    """What the offline planner knows of the scene: its object names, what the camera sees, why it replans."""

    objects: list[str]
    seen: dict[str, Vec3] = field(default_factory=dict)
    anomaly: str = ""  # set on a replan (MAH tier 3)
    workspace: Workspace | None = None  # where the robot's tool may go
    extents: dict[str, Vec3] = field(default_factory=dict)  # perceived half-sizes (a container's: its depth)


@dataclass(frozen=True)
class Rule:
    """One task the offline planner knows: the intent shared.intent reads its instructions as, and the program
    writer for a signature of it."""

    name: str
    example: str
    intent: str
    write: Callable[[Signature, PlannerView], str]


def _need(objects: list[str], *names: str) -> None:
    missing = [n for n in names if objects and n not in objects]
    if missing:
        raise PlannerRefused(f"there is no {', '.join(missing)} in the scene (objects: {', '.join(objects) or 'none'})")


Monitor = tuple[str, str, list[str]]  # name, condition, handler body


def program_text(body: list[str], monitors: list[Monitor] | None = None) -> str:
    """The program text: monitors and their handlers first (the first listed is looked at first), then main."""
    out = ["```python"]
    for name, cond, handler in monitors or []:
        out += ["@monitor(every=0.05)", f"def {name}():", f"    return {cond}", ""]
        out += [f"@handler({name}, max_runs=3)", f"def recover_{name}():", *(f"    {line}" for line in handler), ""]
    out += ["def main():", *(f"    {line}" for line in body), "```", ""]
    return "\n".join(out)


def _displaced(obj: str, unless: str = "", approach: bool = False) -> Monitor:
    """A monitor for an object displaced (or its pose misjudged) while it is not in the gripper.

    The handler locates it again (the located pose is what the later skills use); `approach` also brings the
    gripper back above it, for the object about to be grasped. Then the interrupted step runs again.
    """
    cond = f'not holding("{obj}") and moved("{obj}", 0.03)'
    if unless:
        cond = f"{cond} and not {unless}"
    handler = [*_relocate(obj), *([f'move_above("{obj}")'] if approach else []), "retry()"]
    return (f"{obj}_moved", cond, handler)


def _relocate(obj: str) -> list[str]:
    """Locate the object again, taking the arm out of the camera's view first where the object is out of sight or
    the arm is over it.

    A handler starts where the preempted motion stopped, which can be above where the object was located: seen
    from the camera, the arm then hides an object moved a few centimetres from there (a late monitor, a displaced
    block), and a locate without a pixel of it fails; one that sees only the part the arm leaves in view (a
    teapot's body without its handle) locates it off its centre, and the grasp that follows closes on the wrong
    place.
    """
    return [f'if not visible("{obj}") or arm_over("{obj}", 0.1):', "    home()", f'locate("{obj}")']


NOISY = NOISY_FRAME  # a clean frame's table lies within ~0.4 mm of its plane; a noisy sensor's does not
SHIFTED = 0.007  # a located object this far from its located pose has been nudged (perception: <= 1.3 mm)


def _unless(cond: str, unless: str) -> str:
    return f"{cond} and not {unless}" if unless else cond


def _noisy(objects: list[str]) -> Monitor:
    """Sensor noise: wait for clean frames (bounded), then locate again what is not held and in view, and go on."""
    handler = [f"while bounded(depth_noise() > {NOISY}, 40):", "    wait(0.25)"]
    for obj in objects:
        handler += [f'if visible("{obj}") and not holding("{obj}"):', f'    locate("{obj}")']
    return ("sensor_noisy", f"depth_noise() > {NOISY}", [*handler, "retry()"])


def _nudged(obj: str, unless: str = "") -> Monitor:
    """Pose deviation: the object turned or shifted by about a centimetre; its located pose is out of date.

    Not while the gripper is at it: closing fingers centre an object between them, which shifts it as much.
    """
    cond = f'not holding("{obj}") and moved("{obj}", {SHIFTED}) and depth_noise() < {NOISY}'
    cond = _unless(f'{cond} and not arm_over("{obj}", 0.1)', unless)
    return (f"{obj}_nudged", cond, [*_relocate(obj), "retry()"])


def _hidden(obj: str, unless: str = "") -> Monitor:
    """Temporary occlusion: the object is out of sight while the arm is nowhere near it. Wait until it is back."""
    cond = _unless(f'not holding("{obj}") and not visible("{obj}") and not arm_over("{obj}", 0.2)', unless)
    handler = [f'while bounded(not visible("{obj}"), 40):', "    wait(0.25)", f'locate("{obj}")', "retry()"]
    return (f"{obj}_hidden", cond, handler)


def _guarded(target: str) -> Monitor:
    """What the plan still depends on (the container, the socket, the cup): moved away from where it was located,
    with the arm clear of it (an arm above a rim hides part of it and shifts what the camera makes of it), it is
    located again, also while the arm carries something to it, before the interrupted step goes on."""
    cond = f'moved("{target}", 0.03) and not arm_over("{target}", 0.2) and depth_noise() < {NOISY}'
    return (f"{target}_moved", cond, [*_relocate(target), "retry()"])


def _intruded(container: str, belongs: list[str]) -> Monitor:
    """Something the plan does not put in the container came to lie in it (an obstacle, another task's object,
    an item of the other bin): more than the tree can handle here, so the cortex rewrites the plan for the scene
    now. Checked with the arm clear of the container and on a clean frame."""
    allowed = ",".join(belongs)
    cond = f'stray_in("{container}", "{allowed}") and not arm_over("{container}", 0.2) and depth_noise() < {NOISY}'
    return (f"{container}_intruded", cond, [f'escalate("something that does not belong is in {container}")'])


def _reversed(top: str, base: str) -> Monitor:
    """Topology change: the base now stands where the block to stack was located, higher than it (on top of it).
    Watched for the whole program, not only checked once the base is located: the structure may change any time
    before the grasp, and the grasp would then close on the base. More than the tree can handle: the cortex
    rewrites the plan for the scene now."""
    cond = (
        f'not holding("{top}") and not holding("{base}") and near(pose("{base}"), expected_pose("{top}"), 0.05) '
        f'and z(pose("{base}")) > z(expected_pose("{top}")) + 0.02'
    )
    return (f"{base}_on_{top}", cond, [f'escalate("{base} is on top of {top}: the scene is not as planned")'])


def _crowded(obj: str, unless: str = "") -> Monitor:
    """Expected collision: something came to stand beside the object to grasp since it was located. Locating
    it again lets the grasp see the neighbour and come down across the side that is clear."""
    cond = _unless(f'not holding("{obj}") and new_neighbour("{obj}", 0.065)', unless)
    return (f"{obj}_crowded", cond, [*_relocate(obj), "retry()"])


# ---------------------------------------------------------------- the tasks
def _lines(calls: list[tasks.Call]) -> list[str]:
    return [tasks.line(c) for c in calls]


def _held_fetch(calls: list[tasks.Call], item: str) -> list[str]:
    """A task that fetches `item` (tasks.fetch: locate it and where it goes, grasp it, lift it) and keeps it in the
    gripper: what takes it is skipped while it is held already (a replan may start with it in the gripper, and a
    grasp of what the fingers hold is refused)."""
    (locate_item, locate_other, grasp, lift), rest = calls[:4], calls[4:]
    assert (locate_item[0], grasp[0], lift[0]) == ("locate", "grasp", "lift"), calls
    guard = f'if not holding("{item}"):'
    return [
        guard,
        f"    {tasks.line(locate_item)}",
        tasks.line(locate_other),
        guard,
        f"    {tasks.line(grasp)}",
        f"    {tasks.line(lift)}",
        *_lines(rest),
    ]


def pick(sig: Signature, world: PlannerView) -> str:
    obj = sig.role("object")
    body = _lines(tasks.pick(obj))
    monitors = [_noisy([obj]), _displaced(obj, approach=True), _nudged(obj), _hidden(obj), _crowded(obj)]
    return program_text(body, monitors)


def stack(sig: Signature, world: PlannerView) -> str:
    top, base = sig.role("top"), sig.role("base")
    if top == base:
        raise PlannerRefused(f"cannot stack {top} on itself")
    body: list[str] = []
    if world.anomaly and _buried(top, base, world):
        # The structure changed: the base block sits on the block to stack. Set it down elsewhere first.
        x, y = _free_spot(world)
        body += [
            f'locate("{base}")',
            f'move_above("{base}")',
            f'grasp("{base}")',
            "lift()",
            f"move_to({x:.3f}, {y:.3f}, 0.06)",
            "release()",
            "home()",
        ]
    elif world.anomaly:
        # Something sits on the base (an obstacle, another task's object, the block itself on top of it):
        # set each piece down elsewhere, topmost first.
        pile = _pile_on(base, world)
        for piece in pile:
            body += _set_aside(piece, world)
        if pile:
            # A piece under the ones the camera saw is hidden until they are gone: whatever stands raised where the
            # pile stood once they are off is set aside too. Where, in numbers from this view: the new program's
            # expected poses are its own locates' (the executor starts it afresh), and the base is not located yet.
            bx, by, _ = world.seen[pile[-1]]
            for other in [o for o in world.objects if o not in (top, base, *pile)]:
                o = f'pose("{other}")'
                body += [
                    f'if visible("{other}") and abs(x({o}) - {bx:.3f}) < 0.03 and abs(y({o}) - {by:.3f}) < 0.03 and '
                    f"z({o}) > {RAISED_Z}:",
                    *(f"    {line}" for line in _set_aside(other, world)),
                ]
    # The reference program, guarded: what picks up the block to stack is skipped while it is held (a replan
    # may start with it in the gripper), and the base is checked once it is located.
    locate_top, locate_base, *take, place = tasks.stack(top, base)
    body += [
        f'if not holding("{top}"):',
        f"    {tasks.line(locate_top)}",
        tasks.line(locate_base),
        # The base block now sitting where the block to stack was located: more than re-locating can fix.
        f'if near(pose("{base}"), expected_pose("{top}"), 0.05) and '
        f'z(pose("{base}")) > z(expected_pose("{top}")) + 0.02:',
        f'    escalate("{base} is on top of {top}: the scene is not as planned")',
        f'if not holding("{top}"):',
        *(f"    {line}" for line in _lines(take)),
        tasks.line(place),
        "home()",  # out of the camera's view, to check the result
        f'if not (near(pose("{top}"), expected_pose("{base}"), 0.06) and '
        f'z(pose("{top}")) < z(expected_pose("{base}")) + 0.06):',
        f'    escalate("{top} is not resting on {base}")',
    ]
    stacked = f'on_top("{top}", "{base}")'
    monitors = [
        _noisy([top, base]),
        _reversed(top, base),
        _displaced(top, unless=stacked, approach=True),
        _displaced(base, unless=stacked),
        _nudged(top, unless=stacked),
        _nudged(base, unless=stacked),
        _hidden(top, unless=stacked),
        _crowded(top, unless=stacked),
    ]
    return program_text(body, monitors)


def _pile_on(base: str, world: PlannerView) -> list[str]:
    """What the camera sees on top of `base`, topmost first (with `base` hidden: whatever stands raised)."""
    if base not in world.seen:
        raised = [(p[2], n) for n, p in world.seen.items() if not n.startswith("_") and p[2] > RAISED_Z]
        return [name for _, name in sorted(raised, reverse=True)]
    bx, by, bz = world.seen[base]
    on = [
        (p[2], name)
        for name, p in world.seen.items()
        if name != base
        and not name.startswith("_")
        and abs(p[0] - bx) < 0.03
        and abs(p[1] - by) < 0.03
        and p[2] > bz + 0.01
    ]
    return [name for _, name in sorted(on, reverse=True)]


def _buried(obj: str, over: str, world: PlannerView) -> bool:
    """`over` is on top of `obj`: the camera sees `over` and not `obj`, or sees `obj` under `over`."""
    if over not in world.seen:
        return False
    if obj not in world.seen:
        return True
    (ox, oy, oz), (bx, by, bz) = world.seen[obj], world.seen[over]
    return abs(ox - bx) < 0.03 and abs(oy - by) < 0.03 and bz > oz + 0.02


def _set_aside(obj: str, world: PlannerView) -> list[str]:
    """Take `obj` to free table (each set-aside spot is taken: the next one goes elsewhere)."""
    x, y = _free_spot(world)
    world.seen[f"_spot_{obj}"] = (x, y, 0.0)
    return [
        f'locate("{obj}")',
        f'move_above("{obj}")',
        f'grasp("{obj}")',
        "lift()",
        f'place_at("{obj}", {x:.3f}, {y:.3f})',
        "home()",
    ]


def _set_down_held(items: list[str], world: PlannerView) -> list[str]:
    """A replan may start with one of the task's items in the gripper: set it down on free table, so the hand is
    free for what the scene needs first (the task locates it again)."""
    x, y = _free_spot(world)
    world.seen["_spot_held"] = (x, y, 0.0)
    out: list[str] = []
    for item in items:
        out += [f'if holding("{item}"):', f'    place_at("{item}", {x:.3f}, {y:.3f})', "    home()"]
    return out


def _in(obj: str, container: str, world: PlannerView) -> bool:
    """The camera sees `obj` within the container's footprint."""
    at, half, p = world.seen.get(container), world.extents.get(container), world.seen.get(obj)
    if at is None or half is None or p is None:
        return False
    return abs(p[0] - at[0]) <= half[0] and abs(p[1] - at[1]) <= half[1]


def _intruders(container: str, belongs: list[str], world: PlannerView) -> list[str]:
    """What the camera sees in the container that the plan does not put there."""
    return [
        n
        for n in world.seen
        if not n.startswith("_") and n != container and n not in belongs and _in(n, container, world)
    ]


def _clear_containers(goals: dict[str, list[str]], world: PlannerView) -> list[str]:
    """On a replan of a container task: set down what is held, then take out of each container, to free table,
    what does not belong in it (one of the task's items in the wrong container is sorted again from there).

    Args:
        goals: each container of the task with the items that go in it; what is taken out of one is added to its
            list (its monitor knew the container without it: what the plan takes out is no intruder).
    """
    body = _set_down_held([i for items in goals.values() for i in items], world)
    for container, belongs in goals.items():
        for obj in _intruders(container, belongs, world):
            body += _set_aside(obj, world)
            world.seen.pop(obj, None)  # on the table now, in no container
            belongs.append(obj)
    return body


RAISED_Z = 0.035  # a centre higher than this (m) is not resting on the table: it stands on something

# Free table for what must be set aside: inside the robot's workspace (its box and its reach, less a margin: the
# far edge of the reach tilts the wrist), clear of everything the camera sees, and near the work.
EDGE_MARGIN = 0.10  # m inside the workspace's box and reach
MIN_REACH = 0.30  # m from the base axis: closer in, the arm folds over its own base
CLEARANCE = 0.09  # m between the spot and the centre of anything seen (a block's footprint and the fingers)
GRID = 15


def _free_spot(world: PlannerView) -> tuple[float, float]:
    """The free table nearest the perceived objects (their centroid), from the perceived scene and the robot's
    workspace alone; with no workspace announced, around what the camera sees. Clearance counts from each object's
    perceived footprint where perception gives its size (a container's walls), else from its centre."""
    seen = [(p[0], p[1], world.extents.get(n, (0.0, 0.0, 0.0))) for n, p in world.seen.items()]
    ws = world.workspace
    if ws is not None:
        (x0, x1), (y0, y1), reach = ws.x, ws.y, ws.max_radius - EDGE_MARGIN
        x0, x1, y0, y1 = x0 + EDGE_MARGIN, x1 - EDGE_MARGIN, y0 + EDGE_MARGIN, y1 - EDGE_MARGIN
    else:
        xs, ys = [q[0] for q in seen] or [0.0], [q[1] for q in seen] or [0.5]
        (x0, x1), (y0, y1), reach = (min(xs) - 0.2, max(xs) + 0.2), (min(ys) - 0.2, max(ys) + 0.2), math.inf
    grid = [
        (x0 + (x1 - x0) * i / (GRID - 1), y0 + (y1 - y0) * j / (GRID - 1)) for i in range(GRID) for j in range(GRID)
    ]
    grid = [g for g in grid if MIN_REACH <= math.hypot(*g) <= reach] or grid
    if not seen:
        return min(grid, key=lambda g: math.hypot(g[0] - (x0 + x1) / 2, g[1] - (y0 + y1) / 2))

    def clearance(g: tuple[float, float]) -> float:
        return min(math.hypot(max(abs(g[0] - x) - h[0], 0.0), max(abs(g[1] - y) - h[1], 0.0)) for x, y, h in seen)

    cx, cy = sum(q[0] for q in seen) / len(seen), sum(q[1] for q in seen) / len(seen)
    clear = [g for g in grid if clearance(g) >= CLEARANCE]
    if not clear:  # a crowded table: the spot farthest from everything
        return max(grid, key=clearance)
    return min(clear, key=lambda g: math.hypot(g[0] - cx, g[1] - cy))


def close_drawer(sig: Signature, world: PlannerView) -> str:
    objects = world.objects
    _need(objects, "drawer")
    return program_text(_lines(tasks.close_drawer("drawer")), [_noisy(["drawer"]), _hidden("drawer")])


def press_button(sig: Signature, world: PlannerView) -> str:
    objects = world.objects
    _need(objects, "button")
    return program_text(
        _lines(tasks.press_button("button")), [_noisy(["button"]), _hidden("button"), _guarded("button")]
    )


def store_toy(sig: Signature, world: PlannerView) -> str:
    objects = world.objects
    _need(objects, "toy", "storage_box")
    body: list[str] = []
    goals = {"storage_box": ["toy"]}
    if world.anomaly:
        body = _clear_containers(goals, world)
    body += _lines(tasks.store("toy", "storage_box"))
    # No displacement monitor: the fingers hide part of the toy on the way down, and the shifted centroid
    # of what stays visible would look like a displacement.
    monitors = [_noisy(["toy", "storage_box"]), _guarded("storage_box"), _intruded("storage_box", goals["storage_box"])]
    return program_text(body, monitors)


def pack_shoes(sig: Signature, world: PlannerView) -> str:
    objects = world.objects
    shoes = ["left_shoe", "right_shoe"]
    _need(objects, *shoes, "shoebox")
    body: list[str] = []
    goals = {"shoebox": list(shoes)}
    if world.anomaly:
        body = _clear_containers(goals, world)
    # On a replan, a shoe already in the box stays there.
    todo = [(s, dy) for s, dy in zip(shoes, (0.032, -0.032), strict=True) if not _in(s, "shoebox", world)]
    body += _lines(tasks.pack(todo, "shoebox")) if todo else []
    monitors = [_noisy(["shoebox", *shoes]), _guarded("shoebox"), _intruded("shoebox", goals["shoebox"])]
    return program_text(body, monitors)


def sort_trash(sig: Signature, world: PlannerView) -> str:
    objects = world.objects
    items = tasks.trash_items(objects)
    if not items:
        raise PlannerRefused(f"there is no trash to sort in the scene (objects: {', '.join(objects) or 'none'})")
    bins = sorted(set(items.values()))
    _need(objects, *bins)
    goals = {b: [i for i, ib in items.items() if ib == b] for b in bins}
    body: list[str] = []
    if world.anomaly:
        # On a replan: what does not belong in a bin comes out first; what is in its own bin stays there.
        body = _clear_containers(goals, world)
        placed = {b: sum(1 for i in goals[b] if _in(i, b, world)) for b in bins}
        items = {i: b for i, b in items.items() if not _in(i, b, world)}
        body += _lines(tasks.sort_trash(items, placed)) if items else []
    else:
        body += _lines(tasks.sort_trash(items))
    monitors = [_noisy([*bins, *items]), *(_guarded(b) for b in bins), *(_intruded(b, goals[b]) for b in bins)]
    return program_text(body, monitors)


def plug_usb(sig: Signature, world: PlannerView) -> str:
    _need(world.objects, "usb_plug", "usb_port")
    plug, port = "usb_plug", "usb_port"
    body = [
        *_held_fetch(tasks.plug(plug, port), plug),  # ends at home, out of the camera's view, to check the result
        # Seated, the plug stands over the socket with its centre ~1.4 cm above the housing top.
        f'if not visible("{plug}") or not (abs(x(pose("{plug}")) - x(expected_pose("{port}"))) < 0.005 and '
        f'abs(y(pose("{plug}")) - y(expected_pose("{port}"))) < 0.005 and '
        f'z(pose("{plug}")) < z(expected_pose("{port}")) + 0.02):',
        f'    escalate("{plug} is not seated in {port}")',
    ]
    placed = f'near(pose("{plug}"), expected_pose("{port}"), 0.04)'  # in the port: moved on purpose
    return program_text(body, [_noisy([plug, port]), _displaced(plug, unless=placed), _guarded(port)])


def stand_pen(sig: Signature, world: PlannerView) -> str:
    _need(world.objects, "pen", "pen_holder")
    # Its displacement monitor stands down once the pen is in the holder (it leaves its located pose on purpose).
    body = _held_fetch(tasks.stand_upright("pen", "pen_holder"), "pen")
    placed = 'near(pose("pen"), expected_pose("pen_holder"), 0.06)'  # stood in the holder: moved on purpose
    return program_text(body, [_noisy(["pen", "pen_holder"]), _displaced("pen", unless=placed), _guarded("pen_holder")])


def pour_tea(sig: Signature, world: PlannerView) -> str:
    _need(world.objects, "teapot", "cup")
    # The tea itself is no object the camera names, so nothing checks it here.
    body = _held_fetch(tasks.pour("teapot", "cup"), "teapot")
    return program_text(body, [_noisy(["teapot", "cup"]), _displaced("teapot"), _guarded("cup")])


RULES: tuple[Rule, ...] = (
    Rule("block_stacking", "stack the red block on the blue block", "stack", stack),
    Rule("block_picking", "pick up the red block", "pick", pick),
    Rule("drawer_closing", "close the drawer", "close_drawer", close_drawer),
    Rule("button_pressing", "press the button", "press_button", press_button),
    Rule("toy_storing", "put the toy in the box", "store", store_toy),
    Rule("shoes_packing", "pack the shoes", "pack", pack_shoes),
    Rule("trash_sorting", "sort the trash", "sort_trash", sort_trash),
    Rule("usb_plugging", "plug in the usb", "plug", plug_usb),
    Rule("pen_reorienting", "put the pen in the pen holder", "stand_upright", stand_pen),
    Rule("tea_pouring", "pour the tea into the cup", "pour", pour_tea),
)
WRITERS = {r.intent: r for r in RULES}


def program_for(
    instruction: str,
    objects: list[str],
    seen: dict[str, Vec3] | None = None,
    anomaly: str = "",
    workspace: Workspace | None = None,
    extents: dict[str, Vec3] | None = None,
    learned: Sequence[MemoryFunction] = (),
) -> str:
    """The program text (in a code fence) for a known instruction; PlannerRefused otherwise.

    Args:
        seen: the objects the camera sees now, with their positions (from the observation).
        anomaly: on a replan, what the local tiers could not handle; the program is written for the scene now.
        workspace: where the robot's tool may go (its info); free table for what must be set aside is found in it.
        extents: the perceived half-sizes of what the camera sees (what lies in a container is found with them).
        learned: the skills the skill pool offers; a first program calls the task's own (its newest version) in
            place of the steps it was learned from, as a VLM shown them may. A replan writes its steps out.
    """
    world = PlannerView(
        objects=objects, seen=dict(seen or {}), anomaly=anomaly, workspace=workspace, extents=dict(extents or {})
    )
    try:
        sig = intent.read(instruction, objects)
    except IntentError as e:
        if e.understood:
            raise PlannerRefused(str(e)) from e
        known = "; ".join(f"'{r.example}'" for r in RULES)
        why = f" ({e.why})" if e.why else ""
        raise PlannerRefused(NOT_UNDERSTOOD.format(instruction=instruction, why=why, known=known)) from e
    text = WRITERS[sig.intent].write(sig, world)
    skill = None if anomaly else _learned_for(sig, learned)
    return _calling(text, skill, sig) if skill is not None else text


def _learned_for(sig: Signature, learned: Sequence[MemoryFunction]) -> MemoryFunction | None:
    """The newest active learned skill of the signature's intent whose parameters are its roles."""
    roles = [role for role, _ in sig.roles]
    fits = [
        f
        for f in learned
        if f.kind == "skill"
        and f.status == "active"
        and f.name.startswith(f"learned_{sig.intent}_v")
        and f.params == roles
    ]
    return max(fits, key=lambda f: f.version or 0, default=None)


def _calling(text: str, skill: MemoryFunction, sig: Signature) -> str:
    """The program with its main body replaced by one call of the learned skill (its monitors kept)."""
    lines = text.splitlines()
    start = lines.index("def main():")
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].startswith("    "))
    args = ", ".join(f'"{name}"' for name in sig.objects)
    return "\n".join([*lines[: start + 1], f"    {skill.name}({args})", *lines[end:]]) + "\n"
