"""Brainstem: the MuJoCo robot on the bus (state, camera, scene metadata, preemptible skills)."""
