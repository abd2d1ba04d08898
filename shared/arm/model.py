"""The UR5e with its parallel gripper in MJCF, from primitive geoms: the robot's model both sides of the brainstem use.

The simulator puts it in its world (sim.robot_model); the controller's inverse kinematics and the brain's planning
and self-mask load it alone (`arm_mjcf`). Body offsets follow the UR5e's published DH table; the gripper is a
1-DoF parallel gripper whose fingers mirror each other, about as wide open as a Robotiq 2F-85.
"""

from __future__ import annotations

import math

# The table top is the world's z = 0 plane and the arm's base stands on it: every height is measured from it.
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

# Finger slide travel: q is the half-opening, so the pad-to-pad distance is 2q (0 to 9 cm).
FINGER_OPEN = 0.045
FINGER_CLOSED = 0.0

GRIPPER_BODY = "gripper"
TCP_SITE = "tcp"
LEFT_PAD = "left_pad"
RIGHT_PAD = "right_pad"
CAMERA = "overhead"

# The robot's own geoms (arm, gripper, fingers) are drawn in this geom group, the rest of a world in group 0.
ROBOT_GEOM_GROUP = 1

# Collision bits: arm links touch objects and the table top, never each other (no self contact,
# which keeps the cheap capsule approximations from jamming the joints); gripper, table and
# objects touch each other.
ARM_COLLIDE = 'contype="2" conaffinity="0"'
STD_COLLIDE = 'contype="1" conaffinity="1"'

# Finger pads: condim 4 (torsional friction), high friction, stiff soft contact.
JOINT_RGBA = "0.55 0.7 0.85 1"
DARK_RGBA = "0.3 0.3 0.32 1"
PAD = 'condim="4" friction="1.8 0.02 0.001" solref="0.01 1" solimp="0.95 0.99 0.001"'

# The defaults the arm's XML relies on (its joint classes, its geom group), for the <default> of any model holding it.
DEFAULTS_XML = f"""
    <joint armature="0.1" range="-6.28319 6.28319"/>
    <default class="big"><joint axis="0 1 0" damping="80"/></default>
    <default class="small"><joint axis="0 1 0" damping="10"/></default>
    <default class="robot"><geom group="{ROBOT_GEOM_GROUP}"/></default>"""

_BIG = 'kp="3500" forcerange="-150 150"'
_SMALL = 'kp="3000" forcerange="-28 28"'
# Position servos on every joint; one actuator drives both fingers (the right one mirrors the left).
ACTUATORS_XML = f"""
    <position name="shoulder_pan" joint="shoulder_pan_joint" {_BIG} ctrlrange="-6.2831 6.2831"/>
    <position name="shoulder_lift" joint="shoulder_lift_joint" {_BIG} ctrlrange="-6.2831 6.2831"/>
    <position name="elbow" joint="elbow_joint" {_BIG} ctrlrange="-3.1415 3.1415"/>
    <position name="wrist_1" joint="wrist_1_joint" {_SMALL} ctrlrange="-6.2831 6.2831"/>
    <position name="wrist_2" joint="wrist_2_joint" {_SMALL} ctrlrange="-6.2831 6.2831"/>
    <position name="wrist_3" joint="wrist_3_joint" {_SMALL} ctrlrange="-6.2831 6.2831"/>
    <position name="gripper" joint="left_finger_joint" kp="400" forcerange="-20 20" ctrlrange="0 {FINGER_OPEN}"/>"""
FINGER_COUPLING_XML = '\n    <joint joint1="right_finger_joint" joint2="left_finger_joint" polycoef="0 1 0 0 0"/>'
FINGER_EXCLUDE_XML = '\n    <exclude body1="left_finger" body2="right_finger"/>'


def arm_xml() -> str:
    # Body offsets follow Menagerie's UR5e (matches the UR DH table d1 .1625, a2 -.425, a3 -.3922,
    # d4 .1333, d5 .0997, d6 .0996 to ~1 mm). gravcomp stands in for the controller's gravity
    # compensation that a real UR runs, so the position servos need no steady-state error budget.
    # The links' XML has one shape on purpose: each link is spelled out with its own UR5e numbers.
    return f"""
    <body name="base" childclass="robot" pos="0 0 {TABLE_Z}" quat="0 0 0 -1" gravcomp="1">
      <inertial mass="4.0" pos="0 0 0" diaginertia="0.00443 0.00443 0.0072"/>
      <geom type="cylinder" size="0.075 0.045" pos="0 0 0.045" rgba="0.3 0.3 0.32 1" {ARM_COLLIDE}/>
      <body name="shoulder_link" pos="0 0 0.163" gravcomp="1">
        <inertial mass="3.7" pos="0 0 0" diaginertia="0.0102675 0.0102675 0.00666"/>
        <joint name="shoulder_pan_joint" class="big" axis="0 0 1"/>
        <geom type="cylinder" size="0.06 0.06" pos="0 0 -0.02" rgba="{JOINT_RGBA}" {ARM_COLLIDE}/>
        <geom type="cylinder" size="0.06 0.07" pos="0 0.07 0" quat="1 -1 0 0" rgba="{JOINT_RGBA}" {ARM_COLLIDE}/>
        <body name="upper_arm_link" pos="0 0.138 0" quat="1 0 1 0" gravcomp="1">
          <inertial mass="8.393" pos="0 0 0.2125" diaginertia="0.133886 0.133886 0.0151074"/>
          <joint name="shoulder_lift_joint" class="big"/>
          <geom type="capsule" fromto="0 0 0.06 0 0 0.37" size="0.05" rgba="0.8 0.8 0.82 1" {ARM_COLLIDE}/>
          <geom type="cylinder" size="0.06 0.06" pos="0 -0.06 0.425" quat="1 -1 0 0"
                rgba="{JOINT_RGBA}" {ARM_COLLIDE}/>
          <body name="forearm_link" pos="0 -0.131 0.425" gravcomp="1">
            <inertial mass="2.275" pos="0 0 0.196" diaginertia="0.0311796 0.0311796 0.004095"/>
            <joint name="elbow_joint" class="big" range="-3.1415 3.1415"/>
            <geom type="capsule" fromto="0 0 0.05 0 0 0.36" size="0.04" rgba="0.8 0.8 0.82 1" {ARM_COLLIDE}/>
            <body name="wrist_1_link" pos="0 0 0.392" quat="1 0 1 0" gravcomp="1">
              <inertial mass="1.219" pos="0 0.127 0" diaginertia="0.0025599 0.0025599 0.0021942"/>
              <joint name="wrist_1_joint" class="small"/>
              <geom type="cylinder" size="0.045 0.05" pos="0 0.07 0" quat="1 -1 0 0"
                    rgba="{JOINT_RGBA}" {ARM_COLLIDE}/>
              <body name="wrist_2_link" pos="0 0.127 0" gravcomp="1">
                <inertial mass="1.219" pos="0 0 0.1" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <joint name="wrist_2_joint" class="small" axis="0 0 1"/>
                <geom type="cylinder" size="0.045 0.05" pos="0 0 0.06" rgba="{JOINT_RGBA}" {ARM_COLLIDE}/>
                <body name="wrist_3_link" pos="0 0 0.1" gravcomp="1">
                  <inertial mass="0.1889" pos="0 0.0771683 0" quat="1 0 0 1"
                            diaginertia="0.000132134 9.90863e-05 9.90863e-05"/>
                  <joint name="wrist_3_joint" class="small"/>
                  <geom type="cylinder" size="0.04 0.04" pos="0 0.06 0" quat="1 -1 0 0"
                        rgba="{DARK_RGBA}" {ARM_COLLIDE}/>
                  <body name="{GRIPPER_BODY}" pos="0 0.1 0" quat="-1 1 0 0" gravcomp="1">
                    {gripper_xml()}
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>"""


def gripper_xml() -> str:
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
                std=STD_COLLIDE,
                pad=PAD,
            )
        )
    return f"""
                    <inertial mass="0.4" pos="0 0 0.04" diaginertia="5e-4 5e-4 3e-4"/>
                    <geom type="cylinder" size="0.035 0.02" pos="0 0 0.02" rgba="0.3 0.3 0.32 1" {ARM_COLLIDE}/>
                    <geom type="box" size="0.065 0.02 0.01" pos="0 0 0.05" rgba="0.25 0.25 0.27 1" {STD_COLLIDE}/>
                    <site name="{TCP_SITE}" pos="0 0 {TCP_OFFSET}" size="0.006" rgba="1 0.5 0 0.6" group="3"/>
                    {"".join(parts)}"""


def arm_mjcf(width: int = 320, height: int = 240, camera: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> str:
    """The arm and its gripper alone, on its base at the world origin, with one camera (its pose is the model's
    `cam_pos`/`cam_quat`, which a caller sets from a calibration): for kinematics, and for rendering the robot by
    itself (the brain's self-mask)."""
    x, y, z = camera
    return f"""<mujoco model="ur5e_gripper">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <visual>
    <global offwidth="{max(width, 640)}" offheight="{max(height, 480)}"/>
    <quality shadowsize="0" offsamples="0"/>
  </visual>
  <default>{DEFAULTS_XML}
  </default>
  <worldbody>
    <camera name="{CAMERA}" pos="{x:g} {y:g} {z:g}" fovy="45"/>
    {arm_xml()}
  </worldbody>
  <contact>{FINGER_EXCLUDE_XML}
  </contact>
  <equality>{FINGER_COUPLING_XML}
  </equality>
  <actuator>{ACTUATORS_XML}
  </actuator>
</mujoco>
"""
