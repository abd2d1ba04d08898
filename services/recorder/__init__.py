"""The recorder, the robot's flight recorder: every sample on fb/** into MCAP, and replay onto the bus.

core.py writes bus samples into MCAP (with each message's JSON Schema); replay.py republishes a recording
at recorded speed or as fast as possible (used by the `frankenbot replay` command); __main__.py subscribes
to fb/** and writes a new file under FB_RECORD_DIR per run. Reading recordings back is shared.recording.
"""
