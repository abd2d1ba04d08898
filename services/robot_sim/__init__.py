"""Brainstem: the MuJoCo robot on the bus (state, camera, scene metadata, preemptible skills, injections).

core.py is the service's logic (RobotSim: physics paced against the wall clock, skill goals with feedback
and results, scene resets, anomaly injection and labels, the emergency stop); convert.py turns the
simulator's plain dicts into bus messages; __main__.py reads the settings and runs the core. The simulator
itself is sim/.
"""
