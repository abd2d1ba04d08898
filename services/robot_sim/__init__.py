"""Brainstem: the MuJoCo robot on the bus (state, camera, scene metadata, preemptible skills, injections).

core.py is the service's logic on the asyncio loop (RobotSim: the robot's and the simulator's keys, the scenes
set up for tasks, the announcements); engine.py is the simulation side (SimEngine: physics paced against the
wall clock, skill goals with feedback and results, scene resets, anomaly injection and labels, the referee, the
emergency stop), which worker.py runs on the one thread that touches MuJoCo; convert.py turns the simulator's
plain dicts into bus messages; __main__.py reads the settings and runs the core. The simulator itself is sim/.
"""
