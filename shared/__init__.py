"""Code every FrankenBot service shares: messages, keys, the bus, settings, the program language."""
