"""The executor's world view: what the program's predicates see, built from the robot's messages and the
executor's own memory of each locate (the expected poses u_t of the paper).

Pure, with no bus: the executor feeds it robot-sim's scene metadata and robot state, the integration harness
the same messages built in-process from SimBrainstem's perception.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from shared.messages import RobotState, SceneMetadata, SkillResult
from shared.program import SceneView

Vec3 = tuple[float, float, float]

MIN_VISIBLE_FRACTION = 0.6  # of the pixels seen at locate, for a perceived position to count


@dataclass(frozen=True)
class Located:
    """What one locate learnt of an object."""

    position: Vec3  # where it was found: its expected pose from then on
    pixels: int  # how much of it the camera saw
    at: float  # simulated time of the locate
    scene: dict[str, Vec3] = field(default_factory=dict)  # where everything the world view trusted was then
    extent: Vec3 | None = None  # its half-sizes as perceived then


@dataclass
class Beliefs:
    """What the locates of one task learnt, the last locate of each object."""

    located: dict[str, Located] = field(default_factory=dict)

    def expected(self) -> dict[str, Vec3]:
        return {name: found.position for name, found in self.located.items()}

    def located_scene(self) -> dict[str, dict[str, Vec3]]:
        return {name: found.scene for name, found in self.located.items()}

    def pixels(self, name: str) -> int:
        """How much of `name` its last locate saw (0: never located)."""
        found = self.located.get(name)
        return found.pixels if found is not None else 0

    def learn(self, skill: str, args: Mapping[str, Any], result: SkillResult, at: float, scene: SceneMetadata) -> None:
        """Take in a skill's result: a successful locate is the freshest word on where its object is.

        `at` is the simulated time of the result; `scene` the latest scene metadata, from which the positions of
        everything else are kept as the world view trusts them right after this locate.
        """
        position = result.data.get("position")
        if skill != "locate" or result.status != "succeeded" or not isinstance(position, list) or len(position) != 3:
            return
        name = str(args.get("object"))
        found = Located(
            position=(float(position[0]), float(position[1]), float(position[2])),
            pixels=int(result.data.get("pixels", 0)),
            at=at,
            extent=_vec3(result.data.get("half_extents")),
        )
        self.located[name] = found
        self.located[name] = replace(found, scene=believed_positions(scene, self))


def _vec3(v: Any) -> Vec3 | None:
    if isinstance(v, list | tuple) and len(v) == 3 and all(isinstance(x, int | float) for x in v):
        return (float(v[0]), float(v[1]), float(v[2]))
    return None


def believed_extents(scene: SceneMetadata, beliefs: Beliefs) -> dict[str, Vec3]:
    """Each object's perceived half-sizes: as seen now, else as its last locate saw them."""
    sizes = {name: found.extent for name, found in beliefs.located.items() if found.extent is not None}
    sizes.update({o.name: o.extent for o in scene.objects if o.extent is not None})
    return sizes


def believed_positions(scene: SceneMetadata, beliefs: Beliefs) -> dict[str, Vec3]:
    """Perceived positions as far as they are trusted, and a locate's where it is newer than the perception."""
    located = beliefs.located
    # An object seen with far fewer pixels than when it was located is partly hidden (by the arm, most often):
    # its position estimate is not trusted, so predicates over it are unknown rather than wrong.
    trusted = [o for o in scene.objects if o.pixels >= MIN_VISIBLE_FRACTION * beliefs.pixels(o.name)]
    # A locate newer than the scene metadata is the freshest word on where that object is.
    fresher = {name for name, found in located.items() if found.at > scene.sim_time}
    positions: dict[str, Vec3] = {o.name: tuple(o.position) for o in trusted if o.name not in fresher}  # type: ignore[misc]
    for name in fresher:
        positions[name] = located[name].position
    return positions


def world_view(
    scene: SceneMetadata, state: RobotState | None, beliefs: Beliefs, holding: str | None = None
) -> SceneView:
    """What predicates see: trusted positions, the gripper's state, the poses recorded at each locate.

    `holding`: what the gripper holds, as the executor knows it (postconditions.Grip.holding).
    """
    view = scene_view(
        scene,
        state,
        holding,
        expected=beliefs.expected(),
        extents=believed_extents(scene, beliefs),
        located_scene=beliefs.located_scene(),
    )
    return replace(view, positions=believed_positions(scene, beliefs))


def scene_view(
    scene: SceneMetadata,
    state: RobotState | None = None,
    holding: str | None = None,
    expected: Mapping[str, Vec3] | None = None,
    extents: Mapping[str, Vec3] | None = None,
    located_scene: Mapping[str, Mapping[str, Vec3]] | None = None,
) -> SceneView:
    """Positions from perception (`SceneMetadata`) as they are, the gripper's opening from `RobotState`."""
    return SceneView(
        positions={o.name: tuple(o.position) for o in scene.objects},  # type: ignore[misc]
        holding=holding,
        gripper=state.gripper if state is not None else None,
        expected=dict(expected or {}),
        extents=dict(extents or {}),
        located_scene=dict(located_scene or {}),
        depth_noise=scene.depth_noise,
        tcp=tuple(state.tcp) if state is not None else None,  # type: ignore[arg-type]
    )
