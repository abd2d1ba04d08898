"""Code every FrankenBot service shares, by concern.

- `bus/`: the bus (asyncio interface, Zenoh implementation, in-memory twin), every key, the service shell;
- `messages/`: every bus payload, one module per speaker;
- `program/`: the program language the cortex writes (tree, predicates, parser, printer, edits);
- `llm/`: the OpenAI-compatible chat client;
- `settings.py` (FB_* settings), `errors.py` (the one error root), `tasks.py` (each task's reference program),
  `intent.py` (an instruction read as a task and the objects of its roles), `recording.py` (reading MCAP
  recordings back).
"""
