"""The brain's perception: objects from the camera's colour and depth frames, its calibration and the robot's own
mask alone, as a real robot finds them (no simulator here: a test says so).

calibration (the camera's intrinsics and pose), plane (the table from depth), colour (classes per pixel),
catalogue (what the workcell knows of each object), geometry (the per-object measurements, shared with the
segmentation oracle in sim.perception), pipeline (the whole frame to objects, with tracking), self_mask (the
robot's own pixels from its model), service (the process: frames from the bus, scene metadata onto it).
Nothing is imported here: a module that needs one piece (robot-sim's calibration) does not pull scipy in.
"""
