"""SCRIPTS[scene]: the skill program a planner would write for each scene, as (skill, params) steps.

One place for every scene's program: the scene tests run these (tests/sim/scripts.py re-exports
them), sim.bench times them, and the offline planner is taught the same programs.
"""

from __future__ import annotations

SCRIPTS: dict[str, list[tuple[str, dict]]] = {
    "block_picking": [
        ("locate", {"object": "red_block"}),
        ("move_above", {"object": "red_block"}),
        ("grasp", {"object": "red_block"}),
        ("lift", {}),
        ("evaluate", {}),
    ],
    "block_stacking": [
        ("locate", {"object": "red_block"}),
        ("locate", {"object": "blue_block"}),
        ("move_above", {"object": "red_block"}),
        ("grasp", {"object": "red_block"}),
        ("lift", {}),
        ("place_on", {"object": "red_block", "target": "blue_block"}),
        ("evaluate", {}),
    ],
    "drawer_closing": [
        ("locate", {"object": "drawer"}),
        # Further than any opening: the push stops when the shut drawer blocks it.
        ("push", {"object": "drawer", "dx": 0.0, "dy": 0.2}),
        ("evaluate", {}),
    ],
    "button_pressing": [
        ("locate", {"object": "button"}),
        ("press", {"object": "button", "depth": 0.015}),
        ("evaluate", {}),
    ],
    "toy_storing": [
        ("locate", {"object": "toy"}),
        ("locate", {"object": "storage_box"}),
        ("grasp", {"object": "toy"}),
        ("lift", {}),
        ("place_in", {"object": "toy", "container": "storage_box"}),
        ("evaluate", {}),
    ],
    # Everything is located first, while the parked arm hides nothing; the items stay put.
    "shoes_packing": [
        ("locate", {"object": "shoebox"}),
        ("locate", {"object": "left_shoe"}),
        ("locate", {"object": "right_shoe"}),
        ("grasp", {"object": "left_shoe"}),
        ("lift", {}),
        ("place_in", {"object": "left_shoe", "container": "shoebox", "dx": 0.0, "dy": 0.032}),
        ("grasp", {"object": "right_shoe"}),
        ("lift", {}),
        ("place_in", {"object": "right_shoe", "container": "shoebox", "dx": 0.0, "dy": -0.032}),
        ("evaluate", {}),
    ],
    "trash_sorting": [
        ("locate", {"object": "recycling_bin"}),
        ("locate", {"object": "paper_bin"}),
        ("locate", {"object": "can_1"}),
        ("locate", {"object": "can_2"}),
        ("locate", {"object": "paper_1"}),
        ("locate", {"object": "paper_2"}),
        ("grasp", {"object": "can_1"}),
        ("lift", {}),
        ("place_in", {"object": "can_1", "container": "recycling_bin", "dx": -0.03, "dy": 0.0}),
        ("grasp", {"object": "can_2"}),
        ("lift", {}),
        ("place_in", {"object": "can_2", "container": "recycling_bin", "dx": 0.03, "dy": 0.0}),
        ("grasp", {"object": "paper_1"}),
        ("lift", {}),
        ("place_in", {"object": "paper_1", "container": "paper_bin", "dx": -0.03, "dy": 0.0}),
        ("grasp", {"object": "paper_2"}),
        ("lift", {}),
        ("place_in", {"object": "paper_2", "container": "paper_bin", "dx": 0.03, "dy": 0.0}),
        ("evaluate", {}),
    ],
}
