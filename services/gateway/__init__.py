"""The HTTP gateway: accepts tasks, tracks their lifecycle from bus events, reports health."""
