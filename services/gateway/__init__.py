"""The HTTP gateway, the robot's front door: accepts tasks, tracks their lifecycle from bus events, reports health.

app.py wires the FastAPI app (the OpenAPI document, OPTIONS, the API key); routes/ holds one module per resource
(tasks.py: POST /tasks, the task records, their Server-Sent Events and DELETE; robots.py: GET /robots and the
e-stop; health.py: GET /health from Zenoh liveliness; memory.py: /memory/lessons, the lessons a person decides on;
metrics.py: GET /metrics, from subscriptions of its own); book.py builds each task's record from the bus events of
its task, and store.py keeps the records in SQLite; feed.py feeds the book from the bus; lifelines.py acts on the
services' liveliness (a task whose service died ends failed, queued tasks go to an executor that appears); deps.py
hands the routes the bus, the book and what the robots announced; __main__.py serves the app with uvicorn inside
the service shell.
"""
