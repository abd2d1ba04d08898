"""Hippocampus: memory of finished tasks, persisted in SQLite, answering the cortex's context queries."""
