"""FrankenBot's services: each its own process on the Zenoh bus."""
