"""The HTTP gateway, the robot's front door: accepts tasks, tracks their lifecycle from bus events, reports health.

app.py wires the FastAPI app; routes/ holds one module per resource (tasks.py: POST /tasks, the task records
and their Server-Sent Events; health.py: GET /health from Zenoh liveliness; memory.py: /memory/lessons, the
lessons a person decides on; metrics.py: GET /metrics, from subscriptions of its own); book.py builds each
task's record from the bus events of its task; deps.py hands the routes the bus, the book and what the robots
announced; __main__.py serves the app with uvicorn inside the service shell.
"""
