"""The Zenoh router every service connects to."""
