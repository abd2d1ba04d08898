"""The Zenoh router every service connects to, the cluster's nervous system.

__main__.py runs a router inside a Python process (there is no zenohd on PyPI), listening on FB_ZENOH_LISTEN.
"""
