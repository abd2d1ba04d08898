"""The robot's own description, as both sides of the brainstem need it: the UR5e with its parallel gripper.

- `model`: the arm's and the gripper's MJCF from primitive geoms (the UR5e's published kinematics), joint names,
  the home pose, the gripper's travel, the tool centre point;
- `kinematics`: inverse and forward kinematics over that model (mink), and the joints' speed limits;
- `poses`: rotations the skills and the controller share (the tool pointing down at a yaw, rotation vectors);
- `workspace`: the box and reach every commanded tool target must lie in;
- `frames`: each link's frame from joint readings, as a driver publishes them for 3-D views.

A real arm's driver computes its kinematics from the same numbers; the brain plans with them and masks the arm
out of the camera's frames with them. Nothing here knows anything of a scene.
"""
