"""deploy/foxglove-layout.json: every panel it places is defined, every topic it names is one FrankenBot publishes,
and `frankenbot layout` fits it to a recording (its robot, its tasks' event topics)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from services import foxglove_layout
from services.cli import main
from services.cluster import SERVICES
from services.recorder.core import McapRecorder
from shared.bus import Envelope, Meta, keys
from shared.messages import TaskEvent

ROBOT = foxglove_layout.ROBOT


def leaves(node: Any) -> list[str]:
    """The panel ids of a mosaic tree (a panel id, or a split of two trees)."""
    if isinstance(node, str):
        return [node]
    return [*leaves(node["first"]), *leaves(node["second"])]


def placed(layout: dict[str, Any]) -> list[str]:
    """Every panel the layout shows: those of its tree and, within each tab panel, those of its tabs."""
    out, todo = [], leaves(layout["layout"])
    while todo:
        pid = todo.pop(0)
        out.append(pid)
        if pid.startswith("Tab!"):
            for tab in layout["configById"][pid]["tabs"]:
                todo.extend(leaves(tab["layout"]))
    return out


def test_every_panel_placed_is_defined_and_every_defined_one_is_placed() -> None:
    layout = foxglove_layout.load()
    panels = placed(layout)
    assert sorted(panels) == sorted(layout["configById"])
    kinds = {p.split("!")[0] for p in panels}
    assert kinds == {"3D", "Image", "RawMessages", "Tab", "RosOut"}


def test_the_topics_it_names_are_published() -> None:
    config = foxglove_layout.load()["configById"]
    three_d = config["3D!scene"]
    assert three_d["followTf"] == "world"
    assert set(three_d["topics"]) == {
        keys.perception_scene_3d(ROBOT),
        keys.sim_truth_3d(ROBOT),
        keys.camera_rgb(ROBOT),
    }
    image = config["Image!camera"]["imageMode"]
    assert (image["imageTopic"], image["calibrationTopic"]) == (keys.camera_rgb(ROBOT), keys.camera_calibration(ROBOT))
    logs = [config[tab["layout"]]["topicToRender"] for tab in config["Tab!logs"]["tabs"]]
    assert sorted(logs) == sorted(keys.service_log(s) for s in SERVICES)
    assert config[foxglove_layout.EVENTS_PANEL]["topicPath"] == ""  # a task's id: `frankenbot layout` fills it in


def test_fitted_to_one_task_the_events_panel_shows_its_events() -> None:
    topics = [keys.robot_transforms("ur5e-2"), keys.task_event("abc123"), keys.task_request("abc123")]
    layout = foxglove_layout.fitted(foxglove_layout.load(), topics)
    config = layout["configById"]
    assert config[foxglove_layout.EVENTS_PANEL]["topicPath"] == "fb/task/abc123/event"
    assert config["Image!camera"]["imageMode"]["imageTopic"] == keys.camera_rgb("ur5e-2")
    assert "ur5e-1" not in json.dumps(layout)


def test_fitted_to_several_tasks_each_gets_a_tab_the_last_first() -> None:
    topics = [keys.task_event(t) for t in ("t1", "t2", "t3")]
    layout = foxglove_layout.fitted(foxglove_layout.load(), topics)
    config = layout["configById"]
    assert foxglove_layout.EVENTS_PANEL not in config
    tabs = config["Tab!events"]["tabs"]
    assert [t["title"] for t in tabs] == ["t3", "t2", "t1"]
    assert [config[t["layout"]]["topicPath"] for t in tabs] == [f"fb/task/{t}/event" for t in ("t3", "t2", "t1")]
    assert sorted(placed(layout)) == sorted(config)


def test_frankenbot_layout_writes_the_layout_for_a_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path)
    ev = TaskEvent(task_id="t9", kind="info", message="hello")
    rec.write(Envelope(key=keys.task_event("t9"), payload=ev.to_bytes(), meta=Meta("executor/1", 0, 1, ev.schema_id())))
    rec.finish()
    out = tmp_path / "layout.json"
    assert main(["layout", str(path), "-o", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out}: 1 task(s) in {path}, the last t9\n"
    assert json.loads(out.read_text())["configById"][foxglove_layout.EVENTS_PANEL]["topicPath"] == "fb/task/t9/event"
    assert main(["layout", str(path)]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(out.read_text())
    assert main(["layout", str(tmp_path / "missing.mcap")]) == 2
