"""Cortex: builds the prompt, calls the VLM once, parses its answer into a validated program.

core.py is the plan step (memory and observation in, the VLM call and one repair, a ProgramMessage out);
prompt.py the messages sent to the VLM; backends.py the VLM backends (an OpenAI-compatible endpoint,
replay from a recording, the offline planner); offline.py the embedded offline planner's rules and the
programs it writes; __main__.py answers each plan request on the bus.
"""
