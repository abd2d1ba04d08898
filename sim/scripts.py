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
    # Hover 2 cm over the socket, then lower up to 4 cm: the force stop ends it on the socket floor (~3.4 cm).
    "usb_plugging": [
        ("locate", {"object": "usb_plug"}),
        ("locate", {"object": "usb_port"}),
        ("grasp", {"object": "usb_plug"}),
        ("lift", {}),
        ("approach", {"target": "usb_port", "height": 0.02}),
        ("insert", {"object": "usb_plug", "depth": 0.04, "force": 8.0}),
        ("release", {}),
        ("lift", {"height": 0.1}),
        ("home", {}),
        ("evaluate", {}),
    ],
    # Grasped across its middle, lifted, then turned on end over the holder and lowered into it.
    "pen_reorienting": [
        ("locate", {"object": "pen"}),
        ("locate", {"object": "pen_holder"}),
        ("grasp", {"object": "pen"}),
        ("lift", {}),
        ("place_upright", {"object": "pen", "container": "pen_holder"}),
        ("evaluate", {}),
    ],
    # The teapot stays in the gripper: pour tilts it over the cup and levels it again.
    "tea_pouring": [
        ("locate", {"object": "teapot"}),
        ("locate", {"object": "cup"}),
        ("grasp", {"object": "teapot"}),
        ("lift", {}),
        ("pour", {"object": "teapot", "target": "cup"}),
        ("evaluate", {}),
    ],
}
