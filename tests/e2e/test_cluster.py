"""End to end: the real cluster (router, MuJoCo, SQLite, HTTP) lifts the red block, and the MCAP holds it all."""

from __future__ import annotations

import json
import sqlite3
import stat
from pathlib import Path
from typing import Any

import pytest
import zenoh

from services.cluster import SERVICES
from shared.arm.frames import LINKS, TOOL, Frame
from shared.bus import Role, keys
from shared.bus.access import CREDENTIALS_FILE, brain_keys, read_credentials
from shared.recording import Recorded, sequence_gaps, summarize
from tests.foxglove import check_recording
from tests.sim.test_frames import compose

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]


def test_health_lists_every_service_up(episode: dict[str, Any]) -> None:
    health = episode["health"]
    assert health["services"] == {name: "up" for name in SERVICES}
    assert {name: (d["status"], d["restarts"]) for name, d in health["detail"].items()} == {
        name: ("up", 0) for name in SERVICES
    }


def test_frankenbot_run_followed_the_task_to_its_success_and_exited_0(episode: dict[str, Any]) -> None:
    cli, tid = episode["cli"], episode["task_id"]
    assert cli.returncode == 0, (cli.stdout, cli.stderr)
    assert cli.stderr == ""
    lines = cli.stdout.splitlines()
    assert lines[0] == f"task {tid} queued: pick up the red block"
    assert "planning: asking the cortex for a program" in lines and "running: running the program" in lines
    live = [line for line in lines if line.startswith("[")]
    grasping = [line for line in live if line.startswith("[running] | ") and "grasp('red_block')" in line]
    assert grasping and all("| anomalies 0 | VLM calls 1 |" in line for line in grasping), live
    assert lines[-1].startswith(f"task {tid} succeeded | VLM calls 1 | anomalies 0 | ")


def test_the_recording_holds_the_3d_scene_logs_and_camera_as_foxglove_reads_them(episode: dict[str, Any]) -> None:
    """Every message of every Foxglove channel conforms to Foxglove's published schema; the channels a 3-D view,
    an image panel and a log panel need are all there."""
    checked = check_recording(episode["mcap"])
    robot = "ur5e-1"
    topics = {topic: schema for schema, topic in checked}
    expected = {
        keys.robot_transforms(robot): "foxglove.FrameTransform",
        keys.camera_transform(robot): "foxglove.FrameTransform",
        keys.perception_scene_3d(robot): "foxglove.SceneUpdate",
        keys.sim_truth_3d(robot): "foxglove.SceneUpdate",
        keys.camera_rgb(robot): "foxglove.CompressedImage",
        keys.camera_depth(robot): "foxglove.RawImage",
        keys.camera_calibration(robot): "foxglove.CameraCalibration",
        **{keys.service_log(name): "foxglove.Log" for name in SERVICES},
    }
    assert {t: topics.get(t) for t in expected} == expected
    logs = {
        name: [m.json()["message"] for m in episode["messages"] if m.topic == keys.service_log(name)]
        for name in SERVICES
    }
    assert f"task {episode['task_id']} completed the program ran to its end" in logs["executor"]
    for name, lines in logs.items():  # each said it was stopping while the recorder, which stops last, still ran
        said = "recorder up" if name == "recorder" else f"{name} stopping"  # (the recorder: once it records)
        assert any(line.startswith(said) for line in lines), (name, lines)


def test_the_recorded_frames_put_the_tool_where_the_robot_says_it_is(episode: dict[str, Any]) -> None:
    """The last transforms of the arm, chained from the world, end at the tool point of the last robot state (the
    arm holds still once the task is over)."""
    msgs = episode["messages"]
    frames = [m.json() for m in msgs if m.topic == keys.robot_transforms("ur5e-1")]
    last = frames[-(len(LINKS) + 1) :]
    assert [f["child_frame_id"] for f in last] == [*LINKS, TOOL]
    poses = compose([_frame(f["parent_frame_id"], f["child_frame_id"], f["translation"], f["rotation"]) for f in last])
    state = next(m.json() for m in reversed(msgs) if m.topic == keys.robot_state("ur5e-1"))
    assert poses[TOOL][0] == pytest.approx(state["tcp"], abs=1e-3)
    truth = next(m.json() for m in reversed(msgs) if m.topic == keys.sim_truth_3d("ur5e-1"))
    perceived = next(m.json() for m in reversed(msgs) if m.topic == keys.perception_scene_3d("ur5e-1"))
    assert {e["id"] for e in truth["entities"]} == {"red_block", "green_block", "blue_block"}
    assert {e["id"] for e in perceived["entities"]} <= {"red_block", "green_block", "blue_block"}


def _frame(parent: str, child: str, t: dict[str, float], r: dict[str, float]) -> Frame:
    return Frame(parent, child, (t["x"], t["y"], t["z"]), (r["x"], r["y"], r["z"], r["w"]))


def test_bad_input_is_refused_with_a_reason(episode: dict[str, Any]) -> None:
    assert episode["bad"].status_code == 422
    assert "instruction" in episode["bad"].json()["error"]


def test_the_task_succeeds_with_one_vlm_call(episode: dict[str, Any]) -> None:
    rec = episode["record"]
    assert rec["status"] == "succeeded", (rec, episode["log"])
    assert rec["vlm_calls"] == 1
    statuses = [e["status"] for e in rec["events"] if e["kind"] == "status"]
    assert statuses == ["queued", "planning", "running", "succeeded"]
    assert rec["verdict"]["success"] is True and rec["verdict"]["details"]["target"] == "red_block"
    assert rec["outcome"] == {"outcome": "completed", "reason": "the program ran to its end"}
    for key in ("planning_s", "execution_s", "total_s", "generation_s"):
        assert rec["timings"][key] > 0
    assert 'grasp("red_block")' in rec["program"]


def test_the_block_really_rose_in_the_simulator(episode: dict[str, Any]) -> None:
    """Judged from the ground-truth poses robot-sim published on the simulator's key, not from what the executor
    said; the robot's own state says only what a gripper says (its fingers stopped on something)."""
    task_start = next(m.log_time for m in episode["messages"] if m.topic.endswith("/arm/goal"))
    truth = [m.json() for m in episode["messages"] if m.topic.endswith("/truth") and m.log_time >= task_start]
    assert truth and all(m.topic.startswith("fb/sim/") for m in episode["messages"] if m.topic.endswith("/truth"))
    red_z = [next(o["pos"][2] for o in t["objects"] if o["name"] == "red_block") for t in truth]
    assert max(red_z) - red_z[0] >= 0.04
    assert any(t["held"] == "red_block" for t in truth)
    states = [m.json() for m in episode["messages"] if m.topic.endswith("/state")]
    assert any(s["gripper_status"] == "object_detected" for s in states)
    assert not any({"holding", "objects"} & set(s) for s in states)


def test_sse_streams_the_events_and_the_result(episode: dict[str, Any]) -> None:
    text = episode["sse"]
    assert "event: status" in text and "event: node" in text
    assert text.rstrip().splitlines()[-1].startswith("data:")
    assert "event: result" in text


def test_stop_is_clean_and_the_recording_is_finished(episode: dict[str, Any]) -> None:
    summary = summarize(episode["mcap"])
    assert summary["finished"], summary["cut"]  # the recorder wrote its summary and footer on the way out
    assert summary["messages"] == len(episode["messages"])
    assert summary["channels"] >= 20
    assert episode["exit_code"] == 0
    events = episode["supervisor_log"]
    for name in ("router", *SERVICES):  # each stopped by supervisord, none had died before
        assert f"stopped: {name} (exit status 0)" in events, events
        assert f"exited: {name}" not in events, events


def test_every_service_published_without_gaps(episode: dict[str, Any]) -> None:
    msgs: list[Recorded] = episode["messages"]
    sources = {m.source.split("/")[0] for m in msgs}
    assert set(SERVICES) <= sources
    # Camera frames are kept at FB_RECORD_FRAMES_HZ (the recorder counts the rest): their numbers skip; all else's none.
    frames = [m for m in msgs if m.topic == keys.camera_frames("ur5e-1")]
    assert frames and len({m.sequence for m in frames}) == len(frames)
    assert sequence_gaps([m for m in msgs if m.topic != keys.camera_frames("ur5e-1")]) == {}
    first = {}
    for m in msgs:
        first.setdefault((m.source, m.topic), m.sequence)
    # Every publisher that started after the recorder is recorded from its first sample on.
    assert (
        first[(next(m.source for m in msgs if m.topic.endswith("/request")), f"fb/task/{episode['task_id']}/request")]
        == 0
    )


def test_the_vlm_request_and_response_are_recorded(episode: dict[str, Any]) -> None:
    tid = episode["task_id"]
    req = [m.json() for m in episode["messages"] if m.topic == f"fb/vlm/{tid}/request"]
    resp = [m.json() for m in episode["messages"] if m.topic == f"fb/vlm/{tid}/response"]
    assert len(req) == len(resp) == 1
    assert req[0]["call_index"] == resp[0]["call_index"] == 1
    assert resp[0]["ok"] is True and 'locate("red_block")' in resp[0]["text"]
    user = req[0]["messages"][1]["content"]
    assert any(part["type"] == "image_url" for part in user)  # the camera image went with the call


def test_memory_stored_the_task_in_sqlite(episode: dict[str, Any]) -> None:
    db = sqlite3.connect(Path(episode["data_dir"]) / "memory.sqlite3")
    rows = db.execute("SELECT task_id, status, program FROM tasks").fetchall()
    assert [(r[0], r[1]) for r in rows] == [(episode["task_id"], "completed")]  # the brain's outcome
    assert 'grasp("red_block")' in rows[0][2]


def test_schemas_describe_the_messages(episode: dict[str, Any]) -> None:
    from mcap.reader import make_reader

    with episode["mcap"].open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    names = {s.name for s in summary.schemas.values()}
    assert {"fb.RobotState", "fb.VLMRequest", "fb.Program", "foxglove.CompressedImage"} <= names
    for s in summary.schemas.values():
        assert s.encoding == "jsonschema"
        assert json.loads(s.data)["title"] == s.name


def test_no_brain_process_read_the_simulators_answer_key(episode: dict[str, Any]) -> None:
    """Each process's heartbeat lists every key expression it subscribed to, queried and served."""
    beats: dict[str, dict[str, Any]] = {}
    for m in episode["messages"]:
        if m.topic.startswith("fb/heartbeat/"):
            beat = m.json()
            beats[beat["service"]] = beat
    assert set(beats) >= keys.BRAIN_SERVICES, sorted(beats)
    for service in keys.BRAIN_SERVICES:
        read = [*beats[service]["subscribed"], *beats[service]["queried"], *beats[service]["served"]]
        assert read and not [k for k in read if keys.is_sim_key(k)], (service, read)
    assert any(keys.is_sim_key(k) for k in beats["gateway"]["subscribed"])  # the record's side does read it


def test_the_router_kept_the_brain_to_its_own_keys(episode: dict[str, Any]) -> None:
    """The cluster ran with the router's access control on: its credentials in the data folder, written by the
    router (mode 0600, a user per role), and every key expression a brain process used within what the router
    lets the brain's user use (shared.bus.access), or the task could not have gone as it did."""
    path = Path(episode["data_dir"]) / CREDENTIALS_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and sorted(read_credentials(path)) == sorted(Role)
    allowed = [zenoh.KeyExpr(k) for k in brain_keys()]
    for m in episode["messages"]:
        if m.topic.startswith("fb/heartbeat/") and m.json()["service"] in keys.BRAIN_SERVICES:
            beat = m.json()
            for k in [*beat["subscribed"], *beat["queried"], *beat["served"]]:
                assert any(a.includes(zenoh.KeyExpr(k)) for a in allowed), (beat["service"], k)
