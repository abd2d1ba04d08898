"""FrankenBot's services: each its own process on the Zenoh bus, supervised as deploy/supervisord.conf lists them.

One package per process (router, gateway, planner, executor, anomaly_expert, memory, robot_sim, recorder),
each with a short `__main__.py` that reads the settings, builds the service's core and runs it in the
service shell (shared.bus.service). Beside them: cli.py (the `frankenbot` command) and cluster.py, which
launches a router or the whole cluster on this machine for tests and benchmarks.
"""
