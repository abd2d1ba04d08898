"""Hippocampus: the memory of finished tasks, persisted in SQLite, answering the cortex's context queries.

core.py holds the task memory (every TaskResult stored, the most relevant ones recalled for a prompt);
lessons.py the lessons (proposed from failures and replans, decided by a person, the approved ones for prompts);
__main__.py stores the results it hears on the bus, proposes lessons from them, and serves `fb/memory/context`
and `fb/memory/lessons/*`.
"""
