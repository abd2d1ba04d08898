"""Where the tool may go: the box and the reach every commanded tool target must lie in (world frame, metres).

The controller refuses a target outside it, whatever asked for it; the brain's skills check their targets against
it first, so a refusal names the skill's own target.
"""

from __future__ import annotations

import math

import numpy as np

from shared.arm.model import TABLE_Z

# Tool-tip box every commanded target must lie in; z keeps the fingertips (1.5 cm below the tcp) off the table.
WORKSPACE = {"x": (-0.45, 0.55), "y": (0.15, 0.80), "z": (TABLE_Z + 0.015, 0.60)}
MAX_RADIUS = 0.75  # horizontal distance from the base axis the top-down tool can reach


def workspace_violation(p: np.ndarray) -> str | None:
    """None if p is a permitted tcp target, else a readable reason."""
    for axis, v in zip("xyz", p, strict=True):
        lo, hi = WORKSPACE[axis]
        if not lo <= v <= hi:
            return f"target {axis}={v:.3f} m is outside the workspace ({axis} must be in [{lo:.3f}, {hi:.3f}] m)"
    r = math.hypot(p[0], p[1])
    if r > MAX_RADIUS:
        return f"target is out of reach: {r:.3f} m from the base axis (max {MAX_RADIUS:.2f} m)"
    return None
