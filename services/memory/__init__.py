"""Hippocampus: the memory of finished tasks, persisted in SQLite, answering the cortex's context queries.

core.py holds the task memory (every TaskResult stored, the most relevant ones recalled for a prompt);
__main__.py stores the results it hears on the bus and serves `fb/memory/context`.
"""
