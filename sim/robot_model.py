"""MJCF for the table, a UR5e-kinematics arm and a 1-DoF parallel gripper, built from primitive geoms."""

from __future__ import annotations

import math
from dataclasses import dataclass

from shared.arm import model as arm
from shared.arm.model import (  # noqa: F401 - the robot's model, re-exported for the simulator's modules
    ARM_COLLIDE,
    ARM_JOINTS,
    CAMERA,
    FINGER_CLOSED,
    FINGER_JOINTS,
    FINGER_OPEN,
    GRIPPER_BODY,
    HOME_Q,
    LEFT_PAD,
    RIGHT_PAD,
    ROBOT_GEOM_GROUP,
    STD_COLLIDE,
    TABLE_Z,
    TCP_OFFSET,
    TCP_SITE,
    UR5E_DH,
    arm_xml,
)

# Overhead camera straight down over the block area (the default camera frame looks along -z, image
# up = world +y). It sits on the +x side of the home pose so the parked arm does not hide the blocks.
CAMERA_POS = (0.18, 0.45, 1.0)
CAMERA_FOVY = 50.0

# Collision bits (the arm's are shared.arm.model's): objects and the table touch the gripper, each other and the
# arm links. An arm link touching the table is a safety stop (sim.safety), so that contact exists only to be
# detected: a normal motion never makes it.
_OBJ_COLLIDE = 'contype="1" conaffinity="3"'
_TABLE_COLLIDE = 'contype="1" conaffinity="3"'
# A parked prop floats (gravcomp) and collides with nothing, so it costs the solver nothing;
# World.add_prop gives it gravity and OBJ_COLLISION_BITS when it is brought in.
_PARKED = 'contype="0" conaffinity="0"'
OBJ_COLLISION_BITS = (1, 3)
TABLE_GEOM = "table_top"

_WELD = 'solref="0.005 1" solimp="0.99 0.999 0.001"'


@dataclass(frozen=True)
class ObjectSpec:
    """A graspable free body: a box, a cylinder (upright, axis z) or a composite of box parts.

    half_size is the half extent of the body's bounding box, whose centre is the body origin;
    perception and the place skills rely on it. parts, if given, lists (type, size, pos) geoms
    (MJCF sizes, positions relative to the body origin) instead of the single box/cylinder.
    """

    name: str
    colour: str
    rgba: tuple[float, float, float, float]
    half_size: tuple[float, float, float] = (0.02, 0.02, 0.02)
    mass: float = 0.05
    shape: str = "box"  # "box" | "cylinder" | "composite"
    kind: str = "block"
    parts: tuple[tuple[str, tuple[float, ...], tuple[float, float, float]], ...] = ()
    locate: str = "centre"  # perception reports the body centre (top face minus half height)
    graspable: bool = True

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "colour": self.colour,
            "kind": self.kind,
            "shape": self.shape,
            "size": [2 * h for h in self.half_size],
            "mass": self.mass,
            "graspable": True,
        }

    def geoms(self) -> list[tuple[str, tuple[float, ...], tuple[float, float, float]]]:
        if self.parts:
            return list(self.parts)
        if self.shape == "cylinder":
            return [("cylinder", (self.half_size[0], self.half_size[2]), (0.0, 0.0, 0.0))]
        return [("box", self.half_size, (0.0, 0.0, 0.0))]


# Spare bodies that anomaly injection (sim.anomalies) brings onto the table without recompiling:
# two free boxes (graspable, with welds like any object) and a mocap occluder plate that collides
# with nothing. Parked far outside the camera's view (the boxes floating without contacts, the
# plate under the floor); they are not scene objects until injected (World.add_prop), and then
# appear under these names.
PROPS = (
    ObjectSpec("obstacle_1", "orange", (1.0, 0.5, 0.05, 1.0), half_size=(0.02, 0.02, 0.03), mass=0.1, kind="obstacle"),
    ObjectSpec(
        "obstacle_2", "purple", (0.55, 0.2, 0.7, 1.0), half_size=(0.025, 0.025, 0.04), mass=0.15, kind="obstacle"
    ),
)
# Objects no task names, parked as the props are, that a perturbation (Perturb.distractors, sim.perturb) puts on the
# table: two of kinds the workcell's catalogue knows (a yellow toy cube and a grey can, as toy_storing's toy and
# trash_sorting's can_1; a scene with such an object is given none of its twin) and two it does not (perception
# reports them as unknown objects).
DISTRACTORS = (
    ObjectSpec(
        "distractor_1", "yellow", (0.95, 0.8, 0.1, 1.0), half_size=(0.025, 0.025, 0.025), mass=0.05, kind="distractor"
    ),
    ObjectSpec(
        "distractor_2",
        "silver",
        (0.75, 0.75, 0.78, 1.0),
        half_size=(0.022, 0.022, 0.035),
        mass=0.08,
        shape="cylinder",
        kind="distractor",
    ),
    ObjectSpec(
        "distractor_3", "pink", (0.95, 0.45, 0.7, 1.0), half_size=(0.018, 0.018, 0.018), mass=0.03, kind="distractor"
    ),
    ObjectSpec(
        "distractor_4",
        "olive",
        (0.45, 0.45, 0.1, 1.0),
        half_size=(0.02, 0.02, 0.025),
        mass=0.04,
        shape="cylinder",
        kind="distractor",
    ),
)
DISTRACTOR_TWINS = {"distractor_1": "toy", "distractor_2": "can_1"}  # the known object each looks like
SPARES = PROPS + DISTRACTORS  # every parked body a scene may be given
OCCLUDER = "occluder"
FLOOR_Z = -0.75


def prop_park(i: int) -> tuple[float, float, float]:
    """Parking spot of SPARES[i]: just above the floor, well outside the camera's view."""
    return (1.8, -1.6 + 0.3 * i, FLOOR_Z + SPARES[i].half_size[2])


OCCLUDER_PARK = (3.0, 3.0, FLOOR_Z - 1.0)


def _occluder_xml() -> str:
    x, y, z = OCCLUDER_PARK
    return f"""
    <body name="{OCCLUDER}" mocap="true" pos="{x:g} {y:g} {z:g}">
      <geom name="{OCCLUDER}_geom" type="box" size="0.08 0.08 0.002" rgba="0.5 0.5 0.52 1" contype="0" conaffinity="0"/>
    </body>"""


def _object_xml(obj: ObjectSpec, pos: tuple[float, float, float] | None = None, parked: bool = False) -> str:
    r, g, b, a = obj.rgba
    # The first geom is "<name>_geom", further parts "<name>_geom<i>"; mass is split by volume.
    geoms = []
    parts = obj.geoms()
    for i, (typ, size, gpos) in enumerate(parts):
        gname = f"{obj.name}_geom" + (str(i) if i else "")
        sz = " ".join(f"{v:g}" for v in size)
        ps = " ".join(f"{v:g}" for v in gpos)
        geoms.append(
            f'<geom name="{gname}" type="{typ}" size="{sz}" pos="{ps}" rgba="{r} {g} {b} {a}" '
            f'friction="1.0 0.01 0.001" density="{_density(obj)}" {_PARKED if parked else _OBJ_COLLIDE}/>'
        )
    # Free joints must sit on top-level bodies (field notes), so every object is a worldbody child.
    x, y, z = pos if pos is not None else (0.0, 0.0, TABLE_Z + obj.half_size[2])
    return f"""
    <body name="{obj.name}" pos="{x:g} {y:g} {z:g}"{' gravcomp="1"' if parked else ""}>
      <freejoint name="{obj.name}_joint"/>
      {"".join(geoms)}
    </body>"""


def _volume(typ: str, size: tuple[float, ...]) -> float:
    if typ == "box":
        return 8 * size[0] * size[1] * size[2]
    if typ == "cylinder":
        return math.pi * size[0] ** 2 * 2 * size[1]
    if typ == "sphere":
        return 4 / 3 * math.pi * size[0] ** 3
    if typ == "capsule":
        return math.pi * size[0] ** 2 * (2 * size[1] + 4 / 3 * size[0])
    raise ValueError(typ)


def _density(obj: ObjectSpec) -> float:
    return obj.mass / sum(_volume(t, s) for t, s, _ in obj.geoms())


def weld_name(obj_name: str) -> str:
    return f"weld_{obj_name}"


def build_mjcf(objects: tuple = (), width: int = 320, height: int = 240, props: bool = False) -> str:
    """Whole-world MJCF: table, arm, gripper, camera and the given objects and fixtures.

    objects may mix ObjectSpec (free, graspable, welded at grasp) and fixtures (sim.fixtures:
    bodies fixed to the table, possibly with a sliding part), which bring their own XML.
    props adds the spare bodies anomaly injection and perturbations bring in (PROPS, DISTRACTORS, OCCLUDER).
    """
    fixtures = [o for o in objects if not isinstance(o, ObjectSpec)]
    objects = tuple(o for o in objects if isinstance(o, ObjectSpec))
    prop_xml = ""
    if props:
        prop_xml = "".join(_object_xml(p, prop_park(i), parked=True) for i, p in enumerate(SPARES)) + _occluder_xml()
        objects = objects + SPARES
    # One inactive weld per object: switched on at grasp with the measured relative pose written
    # into eq_data. The field notes measured ~3 mm of creep in a 5 s transport with friction alone;
    # the weld removes it, and switching it off releases cleanly (also the lever for drop injection).
    # It must be stiffer than the default: a soft weld loses to the pads' static friction and let
    # the cube sit 4.5 mm off its grasp pose after five transports (0.0 mm with _WELD).
    welds = "".join(
        f'\n    <weld name="{weld_name(o.name)}" body1="{GRIPPER_BODY}" body2="{o.name}" active="false" {_WELD}/>'
        for o in objects
    )
    objs = "".join(_object_xml(o) for o in objects if o not in SPARES) + "".join(f.xml() for f in fixtures) + prop_xml
    excludes = "".join(f.contact_xml() for f in fixtures)
    return f"""<mujoco model="frankenbot_ur5e">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <default>{arm.DEFAULTS_XML}
  </default>
  <worldbody>
    <light pos="0.1 0.4 2.5" dir="0 0 -1" directional="true" castshadow="false"
           diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <light pos="1 1 2" dir="-0.4 -0.4 -1" castshadow="false" diffuse="0.2 0.2 0.2" specular="0 0 0"/>
    <geom name="floor" type="plane" size="2 2 0.05" pos="0 0 -0.75" rgba="0.35 0.35 0.38 1" {STD_COLLIDE}/>
    <body name="table">
      <geom name="{TABLE_GEOM}" type="box" size="0.6 0.525 0.02" pos="0.05 0.375 {TABLE_Z - 0.02}"
            rgba="0.72 0.62 0.5 1" {_TABLE_COLLIDE}/>
    </body>
    <camera name="{CAMERA}" pos="{CAMERA_POS[0]} {CAMERA_POS[1]} {CAMERA_POS[2]}" fovy="{CAMERA_FOVY}"/>
    {arm_xml()}
    {objs}
  </worldbody>
  <contact>{arm.FINGER_EXCLUDE_XML}
    <exclude body1="table" body2="base"/>{excludes}
  </contact>
  <equality>{arm.FINGER_COUPLING_XML}{welds}
  </equality>
  <actuator>{arm.ACTUATORS_XML}
  </actuator>
</mujoco>
"""
