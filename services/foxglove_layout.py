"""The Foxglove layout of deploy/ (3-D view, camera, task events, logs), fitted to one recording: its robot's topics,
and its tasks' event topics, which carry each task's id and so cannot be named in a layout written beforehand."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

LAYOUT = Path(__file__).resolve().parent.parent / "deploy" / "foxglove-layout.json"
ROBOT = "ur5e-1"  # the robot the layout's topics name
EVENTS_PANEL = "RawMessages!events"
MAX_TASK_TABS = 12
_TASK_EVENTS = re.compile(r"^fb/task/([A-Za-z0-9_.\-]+)/event$")
_ROBOT_TOPIC = re.compile(r"^fb/robot/([A-Za-z0-9_.\-]+)/tf$")


def load(path: Path = LAYOUT) -> dict[str, Any]:
    return json.loads(path.read_text())  # type: ignore[no-any-return]


def task_ids(topics: list[str]) -> list[str]:
    """The tasks whose events a recording holds, in the order of its topics (the order they first appeared)."""
    return [m.group(1) for t in topics if (m := _TASK_EVENTS.match(t))]


def robot_ids(topics: list[str]) -> list[str]:
    return [m.group(1) for t in topics if (m := _ROBOT_TOPIC.match(t))]


def fitted(layout: dict[str, Any], topics: list[str]) -> dict[str, Any]:
    """The layout for a recording with these topics: the robot it holds in place of ur5e-1, and the events panel on
    its task (one tab per task, the last first, when it holds several)."""
    robots = robot_ids(topics)
    text = json.dumps(layout)
    if robots and robots[0] != ROBOT:
        text = text.replace(f"/{ROBOT}/", f"/{robots[0]}/")
    out: dict[str, Any] = json.loads(text)
    tasks = task_ids(topics)[-MAX_TASK_TABS:][::-1]
    if not tasks:
        return out
    panels = out["configById"]
    events = panels.pop(EVENTS_PANEL)
    if len(tasks) == 1:
        panels[EVENTS_PANEL] = {**events, "topicPath": f"fb/task/{tasks[0]}/event"}
        return out
    tab_id = "Tab!events"
    tabs = []
    for i, task in enumerate(tasks):
        pid = f"RawMessages!events-{i}"
        panels[pid] = {**copy.deepcopy(events), "topicPath": f"fb/task/{task}/event"}
        tabs.append({"title": task, "layout": pid})
    panels[tab_id] = {"activeTabIdx": 0, "tabs": tabs}
    out["layout"] = json.loads(json.dumps(out["layout"]).replace(f'"{EVENTS_PANEL}"', f'"{tab_id}"'))
    return out
