"""Cortex: builds the prompt, calls the VLM once, parses its answer into a validated program."""
