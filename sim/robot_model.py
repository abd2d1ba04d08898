"""MJCF for the table, a UR5e-kinematics arm and a 1-DoF parallel gripper, built from primitive geoms."""

from __future__ import annotations

import math
from dataclasses import dataclass

# The table top is the world's z = 0 plane; every height in the package is measured from it.
TABLE_Z = 0.0

ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
FINGER_JOINTS = ("left_finger_joint", "right_finger_joint")
HOME_Q = (-math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)

# Universal Robots' published DH table for the UR5e (metres, radians); the body offsets below match
# it to ~1.5 mm (checked in tests/sim/test_model.py).
UR5E_DH = {
    "d": (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    "a": (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    "alpha": (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
}
# Tool centre point: on the flange axis, between the fingertip pads.
TCP_OFFSET = 0.145

# Finger slide travel: q is the half-opening, so the pad-to-pad distance is 2q.
FINGER_OPEN = 0.045
FINGER_CLOSED = 0.0

GRIPPER_BODY = "gripper"
TCP_SITE = "tcp"
CAMERA = "overhead"
LEFT_PAD = "left_pad"
RIGHT_PAD = "right_pad"

# Overhead camera straight down over the block area (the default camera frame looks along -z, image
# up = world +y). It sits on the +x side of the home pose so the parked arm does not hide the blocks.
CAMERA_POS = (0.18, 0.45, 1.0)
CAMERA_FOVY = 50.0
# The robot's own geoms (arm, gripper, fingers) are drawn in this geom group, the rest in group 0; both are
# visible by default. Perception's colour pass leaves the robot out (sim.perception: its pixels are masked).
ROBOT_GEOM_GROUP = 1

# Collision bits: arm links touch objects and the table top, never each other (no self contact,
# which keeps the cheap capsule approximations from jamming the joints); gripper, table and
# objects touch each other. An arm link touching the table is a safety stop (sim.safety), so
# that contact exists only to be detected: a normal motion never makes it.
_ARM_COLLIDE = 'contype="2" conaffinity="0"'
_STD_COLLIDE = 'contype="1" conaffinity="1"'
_OBJ_COLLIDE = 'contype="1" conaffinity="3"'
_TABLE_COLLIDE = 'contype="1" conaffinity="3"'
# A parked prop floats (gravcomp) and collides with nothing, so it costs the solver nothing;
# World.add_prop gives it gravity and OBJ_COLLISION_BITS when it is brought in.
_PARKED = 'contype="0" conaffinity="0"'
OBJ_COLLISION_BITS = (1, 3)
TABLE_GEOM = "table_top"

# Finger pads per the field notes: condim 4 (torsional friction), high friction, stiff soft contact.
_JOINT_RGBA = "0.55 0.7 0.85 1"
_DARK_RGBA = "0.3 0.3 0.32 1"
_WELD = 'solref="0.005 1" solimp="0.99 0.999 0.001"'
_PAD = 'condim="4" friction="1.8 0.02 0.001" solref="0.01 1" solimp="0.95 0.99 0.001"'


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
OCCLUDER = "occluder"
FLOOR_Z = -0.75


def prop_park(i: int) -> tuple[float, float, float]:
    """Parking spot of PROPS[i]: just above the floor, well outside the camera's view."""
    return (1.8, -1.6 + 0.3 * i, FLOOR_Z + PROPS[i].half_size[2])


OCCLUDER_PARK = (3.0, 3.0, FLOOR_Z - 1.0)


def _occluder_xml() -> str:
    x, y, z = OCCLUDER_PARK
    return f"""
    <body name="{OCCLUDER}" mocap="true" pos="{x:g} {y:g} {z:g}">
      <geom name="{OCCLUDER}_geom" type="box" size="0.08 0.08 0.002" rgba="0.5 0.5 0.52 1" contype="0" conaffinity="0"/>
    </body>"""


def _arm_xml() -> str:
    # Body offsets follow Menagerie's UR5e (matches the UR DH table d1 .1625, a2 -.425, a3 -.3922,
    # d4 .1333, d5 .0997, d6 .0996 to ~1 mm). gravcomp stands in for the controller's gravity
    # compensation that a real UR runs, so the position servos need no steady-state error budget.
    # The links' XML has one shape on purpose: each link is spelled out with its own UR5e numbers.
    return f"""
    <body name="base" childclass="robot" pos="0 0 {TABLE_Z}" quat="0 0 0 -1" gravcomp="1">
      <inertial mass="4.0" pos="0 0 0" diaginertia="0.00443 0.00443 0.0072"/>
      <geom type="cylinder" size="0.075 0.045" pos="0 0 0.045" rgba="0.3 0.3 0.32 1" {_ARM_COLLIDE}/>
      <body name="shoulder_link" pos="0 0 0.163" gravcomp="1">
        <inertial mass="3.7" pos="0 0 0" diaginertia="0.0102675 0.0102675 0.00666"/>
        <joint name="shoulder_pan_joint" class="big" axis="0 0 1"/>
        <geom type="cylinder" size="0.06 0.06" pos="0 0 -0.02" rgba="{_JOINT_RGBA}" {_ARM_COLLIDE}/>
        <geom type="cylinder" size="0.06 0.07" pos="0 0.07 0" quat="1 -1 0 0" rgba="{_JOINT_RGBA}" {_ARM_COLLIDE}/>
        <body name="upper_arm_link" pos="0 0.138 0" quat="1 0 1 0" gravcomp="1">
          <inertial mass="8.393" pos="0 0 0.2125" diaginertia="0.133886 0.133886 0.0151074"/>
          <joint name="shoulder_lift_joint" class="big"/>
          <geom type="capsule" fromto="0 0 0.06 0 0 0.37" size="0.05" rgba="0.8 0.8 0.82 1" {_ARM_COLLIDE}/>
          <geom type="cylinder" size="0.06 0.06" pos="0 -0.06 0.425" quat="1 -1 0 0"
                rgba="{_JOINT_RGBA}" {_ARM_COLLIDE}/>
          <body name="forearm_link" pos="0 -0.131 0.425" gravcomp="1">
            <inertial mass="2.275" pos="0 0 0.196" diaginertia="0.0311796 0.0311796 0.004095"/>
            <joint name="elbow_joint" class="big" range="-3.1415 3.1415"/>
            <geom type="capsule" fromto="0 0 0.05 0 0 0.36" size="0.04" rgba="0.8 0.8 0.82 1" {_ARM_COLLIDE}/>
            <body name="wrist_1_link" pos="0 0 0.392" quat="1 0 1 0" gravcomp="1">
              <inertial mass="1.219" pos="0 0.127 0" diaginertia="0.0025599 0.0025599 0.0021942"/>
              <joint name="wrist_1_joint" class="small"/>
              <geom type="cylinder" size="0.045 0.05" pos="0 0.07 0" quat="1 -1 0 0"
                    rgba="{_JOINT_RGBA}" {_ARM_COLLIDE}/>
              <body name="wrist_2_link" pos="0 0.127 0" gravcomp="1">
                <inertial mass="1.219" pos="0 0 0.1" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <joint name="wrist_2_joint" class="small" axis="0 0 1"/>
                <geom type="cylinder" size="0.045 0.05" pos="0 0 0.06" rgba="{_JOINT_RGBA}" {_ARM_COLLIDE}/>
                <body name="wrist_3_link" pos="0 0 0.1" gravcomp="1">
                  <inertial mass="0.1889" pos="0 0.0771683 0" quat="1 0 0 1"
                            diaginertia="0.000132134 9.90863e-05 9.90863e-05"/>
                  <joint name="wrist_3_joint" class="small"/>
                  <geom type="cylinder" size="0.04 0.04" pos="0 0.06 0" quat="1 -1 0 0"
                        rgba="{_DARK_RGBA}" {_ARM_COLLIDE}/>
                  <body name="{GRIPPER_BODY}" pos="0 0.1 0" quat="-1 1 0 0" gravcomp="1">
                    {_gripper_xml()}
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>"""


def _gripper_xml() -> str:
    # Gripper frame: z out of the flange, fingers slide along ±x. Pads span 1.5 cm below to 2 cm
    # above the tcp, so a 4 cm cube grasped at its centre is held over its whole side face.
    finger = """
      <body name="{side}_finger" pos="0 0 0.06" gravcomp="1">
        <inertial mass="0.05" pos="{sx} 0 0.05" diaginertia="2e-5 2e-5 5e-6"/>
        <joint name="{side}_finger_joint" type="slide" axis="{ax} 0 0" range="0 {open}"
               damping="10" armature="0.01" limited="true"/>
        <geom type="box" size="0.005 0.012 0.0325" pos="{px} 0 0.0325" rgba="0.2 0.2 0.22 1" {std}/>
        <geom name="{side}_pad" type="box" size="0.004 0.011 0.0175" pos="{qx} 0 0.0825"
              rgba="0.1 0.1 0.1 1" contype="1" conaffinity="1" {pad}/>
      </body>"""
    parts = []
    for side, ax in (("left", 1), ("right", -1)):
        parts.append(
            finger.format(
                side=side,
                ax=ax,
                open=FINGER_OPEN,
                sx=ax * 0.005,
                px=ax * 0.007,
                qx=ax * 0.004,
                std=_STD_COLLIDE,
                pad=_PAD,
            )
        )
    return f"""
                    <inertial mass="0.4" pos="0 0 0.04" diaginertia="5e-4 5e-4 3e-4"/>
                    <geom type="cylinder" size="0.035 0.02" pos="0 0 0.02" rgba="0.3 0.3 0.32 1" {_ARM_COLLIDE}/>
                    <geom type="box" size="0.065 0.02 0.01" pos="0 0 0.05" rgba="0.25 0.25 0.27 1" {_STD_COLLIDE}/>
                    <site name="{TCP_SITE}" pos="0 0 {TCP_OFFSET}" size="0.006" rgba="1 0.5 0 0.6" group="3"/>
                    {"".join(parts)}"""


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
    props adds the spare bodies anomaly injection brings in (PROPS, OCCLUDER; see sim.props).
    """
    fixtures = [o for o in objects if not isinstance(o, ObjectSpec)]
    objects = tuple(o for o in objects if isinstance(o, ObjectSpec))
    prop_xml = ""
    if props:
        prop_xml = "".join(_object_xml(p, prop_park(i), parked=True) for i, p in enumerate(PROPS)) + _occluder_xml()
        objects = objects + PROPS
    # One inactive weld per object: switched on at grasp with the measured relative pose written
    # into eq_data. The field notes measured ~3 mm of creep in a 5 s transport with friction alone;
    # the weld removes it, and switching it off releases cleanly (also the lever for drop injection).
    # It must be stiffer than the default: a soft weld loses to the pads' static friction and let
    # the cube sit 4.5 mm off its grasp pose after five transports (0.0 mm with _WELD).
    welds = "".join(
        f'\n    <weld name="{weld_name(o.name)}" body1="{GRIPPER_BODY}" body2="{o.name}" active="false" {_WELD}/>'
        for o in objects
    )
    objs = "".join(_object_xml(o) for o in objects if o not in PROPS) + "".join(f.xml() for f in fixtures) + prop_xml
    excludes = "".join(f.contact_xml() for f in fixtures)
    big = 'kp="3500" forcerange="-150 150"'
    small = 'kp="3000" forcerange="-28 28"'
    return f"""<mujoco model="frankenbot_ur5e">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <default>
    <joint armature="0.1" range="-6.28319 6.28319"/>
    <default class="big"><joint axis="0 1 0" damping="80"/></default>
    <default class="small"><joint axis="0 1 0" damping="10"/></default>
    <default class="robot"><geom group="{ROBOT_GEOM_GROUP}"/></default>
  </default>
  <worldbody>
    <light pos="0.1 0.4 2.5" dir="0 0 -1" directional="true" castshadow="false"
           diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <light pos="1 1 2" dir="-0.4 -0.4 -1" castshadow="false" diffuse="0.2 0.2 0.2" specular="0 0 0"/>
    <geom name="floor" type="plane" size="2 2 0.05" pos="0 0 -0.75" rgba="0.35 0.35 0.38 1" {_STD_COLLIDE}/>
    <body name="table">
      <geom name="{TABLE_GEOM}" type="box" size="0.6 0.525 0.02" pos="0.05 0.375 {TABLE_Z - 0.02}"
            rgba="0.72 0.62 0.5 1" {_TABLE_COLLIDE}/>
    </body>
    <camera name="{CAMERA}" pos="{CAMERA_POS[0]} {CAMERA_POS[1]} {CAMERA_POS[2]}" fovy="{CAMERA_FOVY}"/>
    {_arm_xml()}
    {objs}
  </worldbody>
  <contact>
    <exclude body1="left_finger" body2="right_finger"/>
    <exclude body1="table" body2="base"/>{excludes}
  </contact>
  <equality>
    <!-- One actuator drives both fingers: the right finger mirrors the left. -->
    <joint joint1="right_finger_joint" joint2="left_finger_joint" polycoef="0 1 0 0 0"/>{welds}
  </equality>
  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan_joint" {big} ctrlrange="-6.2831 6.2831"/>
    <position name="shoulder_lift" joint="shoulder_lift_joint" {big} ctrlrange="-6.2831 6.2831"/>
    <position name="elbow" joint="elbow_joint" {big} ctrlrange="-3.1415 3.1415"/>
    <position name="wrist_1" joint="wrist_1_joint" {small} ctrlrange="-6.2831 6.2831"/>
    <position name="wrist_2" joint="wrist_2_joint" {small} ctrlrange="-6.2831 6.2831"/>
    <position name="wrist_3" joint="wrist_3_joint" {small} ctrlrange="-6.2831 6.2831"/>
    <position name="gripper" joint="left_finger_joint" kp="400" forcerange="-20 20" ctrlrange="0 {FINGER_OPEN}"/>
  </actuator>
</mujoco>
"""
