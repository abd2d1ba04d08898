"""Over every registered scene: the offline planner's program, run by the HET runner, succeeds on all seeds but one.

Five seeds (trash sorting three) keep the suite short: a trash-sorting episode is ~15 s of perception at the
cluster's 20 Hz. The success rates over more seeds are the benchmark's (python -m bench.task_suite)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from sim import SimBrainstem, scene_names
from tests.integration.harness import run_instruction

pytestmark = [pytest.mark.sim, pytest.mark.timeout(240)]

# One phrasing per scene here; test_offline_planner.py checks the others parse to the same programs.
INSTRUCTIONS = {
    "block_picking": "pick up the red block",
    "block_stacking": "stack the red block on the blue block",
    "drawer_closing": "close the drawer",
    "button_pressing": "press the button",
    "toy_storing": "put the toy in the storage box",
    "shoes_packing": "pack the shoes into the shoebox",
    "trash_sorting": "sort the trash",
    "usb_plugging": "plug the usb cable into the socket",
    "pen_reorienting": "put the pen in the pen holder",
    "tea_pouring": "pour the tea into the cup",
}
SEEDS = range(5)
# Trash sorting's episodes are the longest (four items, two bins): three of its seeds here, ten in the bench.
SEEDS_OF = {"trash_sorting": range(3)}


@pytest.fixture(scope="module")
def bs() -> Iterator[SimBrainstem]:
    b = SimBrainstem()
    yield b
    b.close()


def test_every_registered_scene_has_an_instruction() -> None:
    assert set(scene_names()) <= set(INSTRUCTIONS), set(scene_names()) - set(INSTRUCTIONS)


@pytest.mark.parametrize("scene", sorted(INSTRUCTIONS))
async def test_the_offline_program_succeeds_on_most_seeds(bs: SimBrainstem, scene: str) -> None:
    if scene not in scene_names():
        pytest.fail(f"{scene} is not registered")
    seeds = SEEDS_OF.get(scene, SEEDS)
    results = [await run_instruction(bs, scene, seed, INSTRUCTIONS[scene]) for seed in seeds]
    wins = [r.success.get("success") is True for r in results]
    report = [
        (seed, r.end.status, r.success.get("reason"), r.detections) for seed, r in zip(seeds, results, strict=True)
    ]
    print(f"{scene}: {sum(wins)}/{len(seeds)}, monitors fired {sum(r.detections for r in results)} times, no anomaly")
    assert sum(wins) >= len(seeds) - 1, report


async def test_a_block_displaced_and_handled_late_is_located_again_out_of_the_arms_way(bs: SimBrainstem) -> None:
    """The block to stack is moved 5 cm once located; its monitor fires at once, but the motion towards where the
    block was goes on for 0.6 s more before the cancel stops it (a loaded machine, the simulation ahead of the
    brain). From there the arm hides the block from the camera: the handler takes the arm out of the view before
    it locates the block again, and tier 1 resolves it. The program ends without an anomaly (no replan), and the
    referee finds the red block on the blue one."""
    ep = await run_instruction(
        bs,
        "block_stacking",
        1,
        INSTRUCTIONS["block_stacking"],
        inject=[{"type": "object_displacement", "on": "motion_started", "params": {"object": "red_block"}}],
        cancel_lag_s=0.6,
        sim_paced=True,
    )
    [label] = bs.injected
    assert label["details"]["distance"] >= 0.03, label  # far enough for the `moved` monitor
    assert ep.end.status == "done", ep.end
    assert ep.detections >= 1
    # The handler's first skill: home, the block being out of sight under the arm; then it is located again.
    assert ep.skills[:6] == ["locate", "locate", "move_above", "home", "locate", "move_above"], ep.skills
    assert ep.success["success"] is True, ep.success


async def test_a_base_moved_while_the_arm_carries_the_top_block_is_handled_during_the_carry(bs: SimBrainstem) -> None:
    """The paper's own case: the base block is pushed 5 cm right after the grasp. Its monitor fires while the arm
    carries the red block (the block in the gripper rests on nothing, so the monitor's `unless` clause, "red on
    blue", is false, not unknown, while the fingers hide it), the handler locates the base again and the carry
    goes on to where it now is: tier 1, no replan, and the referee finds the red block on the blue one."""
    ep = await run_instruction(
        bs,
        "block_stacking",
        1,
        INSTRUCTIONS["block_stacking"],
        inject=[{"type": "object_displacement", "on": "grasped", "params": {"object": "blue_block"}}],
        sim_paced=True,
    )
    assert ep.end.status == "done", ep.end
    assert ep.detections == 1
    grasp = ep.skills.index("grasp")
    assert "locate" in ep.skills[grasp:] and ep.skills[-2:] == ["place_on", "home"], ep.skills
    assert ep.success["success"] is True, ep.success


async def test_an_object_that_slips_out_while_carried_to_its_container_fails_the_place(bs: SimBrainstem) -> None:
    """The toy slips out of the gripper just after its lift, while the arm carries it to the box: place_in reads the
    gripper's signals after the carry (the fingers closed on nothing) and fails, naming the toy, for the tiers to
    handle. Before, it went on, opened the fingers over the box and reported the toy placed; the referee found it on
    the table."""
    ep = await run_instruction(
        bs,
        "toy_storing",
        1,
        INSTRUCTIONS["toy_storing"],
        inject=[{"type": "gripper_slip", "on": "lifted", "delay_s": 0.21, "params": {"push": 0.5, "window": 0.33}}],
        sim_paced=True,
    )
    [label] = bs.injected
    assert label["object"] == "toy", label
    assert ep.end.status == "anomaly" and ep.end.anomaly is not None, ep.end
    assert ep.end.anomaly.skill == "place_in", ep.end.anomaly
    assert "toy is no longer held after the carry to above storage_box" in ep.end.anomaly.reason, ep.end.anomaly
