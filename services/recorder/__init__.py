"""The recorder: every sample on fb/** into MCAP, and replay of a recording onto the bus."""
