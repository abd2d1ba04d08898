"""The recorder, the robot's flight recorder: every sample on fb/** into MCAP, and replay onto the bus.

core.py writes bus samples into MCAP (with each message's JSON Schema) and rolls over to a new file by
size and age; replay.py republishes recordings at recorded speed or as fast as possible (used by the
`frankenbot replay` command); __main__.py subscribes to fb/**, writes under FB_RECORD_DIR and flushes the
open chunk every FB_RECORD_FLUSH_S. Reading recordings back, cut ones included, and recovering them is
shared.recording.
"""
