"""Scene registry: each task registers a Scene subclass under a name (dm_control-suite style)."""

from __future__ import annotations

# Importing the task modules is what registers them.
from sim.scenes import (  # noqa: F401
    block_picking,
    block_stacking,
    button_pressing,
    drawer_closing,
    pen_reorienting,
    shoes_packing,
    tea_pouring,
    toy_storing,
    trash_sorting,
    usb_plugging,
)
from sim.scenes.base import GroundTruth, Scene, SuccessCheck
from sim.scenes.registry import UnknownScene, get_scene, register_scene, scene_names

__all__ = [
    "GroundTruth",
    "Scene",
    "SuccessCheck",
    "UnknownScene",
    "get_scene",
    "register_scene",
    "scene_names",
]
