"""The executor's world view: what the program's predicates see, built from the robot's messages and the
executor's own memory of each locate (the expected poses u_t of the paper)."""

from __future__ import annotations

from collections.abc import Mapping

from shared.messages import RobotState, SceneMetadata
from shared.program import SceneView

Vec3 = tuple[float, float, float]


def scene_view(
    scene: SceneMetadata,
    state: RobotState | None = None,
    expected: Mapping[str, Vec3] | None = None,
    extents: Mapping[str, Vec3] | None = None,
    located_scene: Mapping[str, Mapping[str, Vec3]] | None = None,
) -> SceneView:
    """Positions from perception (`SceneMetadata`), held object and gripper opening from `RobotState`."""
    return SceneView(
        positions={o.name: tuple(o.position) for o in scene.objects},  # type: ignore[misc]
        holding=state.holding if state is not None else None,
        gripper=state.gripper if state is not None else None,
        expected=dict(expected or {}),
        extents=dict(extents or {}),
        located_scene=dict(located_scene or {}),
        depth_noise=scene.depth_noise,
        tcp=tuple(state.tcp) if state is not None else None,  # type: ignore[arg-type]
    )
