"""`frankenbot run/tasks/watch/cancel/estop` against a small real HTTP server that answers as the gateway does (its
event stream cut short once, to be resumed): the requests they send, the progress they print, their exit codes,
and clear errors for a gateway that refuses or is not there. tests/e2e runs `frankenbot run` on the real cluster."""

from __future__ import annotations

import io
import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest

from services.cli import main
from services.cluster import free_port
from services.console import Display, Event, Progress, parse_sse

TASK = "9cfa04353fc2"


def sse(event: str, data: Any, ident: int) -> str:
    return f"event: {event}\nid: {ident}\ndata: {json.dumps(data)}\n\n"


def events(status: str) -> list[tuple[str, dict[str, Any]]]:
    """A task's events as the gateway streams them, ending `status`."""
    ev: list[tuple[str, dict[str, Any]]] = [
        ("status", {"kind": "status", "status": "queued", "message": "accepted"}),
        ("status", {"kind": "status", "status": "planning", "message": "asking the cortex for a program"}),
        ("program", {"kind": "program", "message": "attempt 1: 5 nodes", "data": {"vlm_calls": 1, "attempt": 1}}),
        ("status", {"kind": "status", "status": "running", "message": "running the program"}),
        (
            "node",
            {
                "kind": "node",
                "message": 'locate("red_block") started',
                "data": {"node": 'locate("red_block")', "state": "started"},
            },
        ),
        ("node", {"kind": "node", "message": "monitor red_block_moved fired", "data": {"state": "handler"}}),
        (
            "node",
            {
                "kind": "node",
                "message": 'grasp("red_block") started',
                "data": {"node": 'grasp("red_block")', "state": "started"},
            },
        ),
        ("info", {"kind": "info", "message": "tier 2: grasp again", "data": {"tier": 2}}),
        ("status", {"kind": "status", "status": status, "message": status}),
    ]
    return ev


class FakeGateway:
    """The gateway's HTTP answers for one task: what each request was (method, path, headers, body) is kept."""

    def __init__(self, status: str = "succeeded", cut_after: int = 3) -> None:
        self.status = status
        self.cut_after = cut_after  # the first event stream ends after this many events (as FB_SSE_MAX_S does)
        self.requests: list[tuple[str, str, dict[str, str], Any]] = []
        self.refuse: tuple[int, str] | None = None
        self.streams = 0
        gateway = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def _answer(self, status: int, body: Any, ctype: str = "application/json") -> None:
                raw = body.encode() if isinstance(body, str) else json.dumps(body).encode()
                self.send_response(status)
                self.send_header("content-type", ctype)
                self.send_header("content-length", str(len(raw)))
                self.end_headers()
                self.wfile.write(raw)

            def _handle(self, method: str) -> None:
                length = int(self.headers.get("content-length", 0))
                body = json.loads(self.rfile.read(length)) if length else None
                gateway.requests.append((method, self.path, dict(self.headers), body))
                if gateway.refuse is not None:
                    self._answer(gateway.refuse[0], {"error": gateway.refuse[1]})
                    return
                status, answer = gateway.route(method, self.path, self.headers.get("Last-Event-ID"))
                if isinstance(answer, str):
                    self._answer(status, answer, "text/event-stream")
                else:
                    self._answer(status, answer)

            def do_GET(self) -> None:
                self._handle("GET")

            def do_POST(self) -> None:
                self._handle("POST")

            def do_DELETE(self) -> None:
                self._handle("DELETE")

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def record(self) -> dict[str, Any]:
        return {
            "id": TASK,
            "status": self.status,
            "instruction": "pick up the red block",
            "reason": "" if self.status == "succeeded" else f"it {self.status}",
            "vlm_calls": 1,
            "anomalies": [{"tier": 1}, {"tier": 2}],
            "timings": {"total_s": 12.5},
        }

    def route(self, method: str, path: str, last_event_id: str | None) -> tuple[int, Any]:
        if method == "POST" and path == "/tasks":
            return 202, {"id": TASK, "status": "queued"}
        if method == "GET" and path == "/tasks":
            return 200, [{"id": TASK, "status": self.status, "instruction": "pick up the red block"}]
        if method == "GET" and path == f"/tasks/{TASK}/events":
            self.streams += 1
            after = int(last_event_id or 0)
            evs = events(self.status)
            text = ": keepalive\n\n"
            end = len(evs) if self.streams > 1 else min(self.cut_after, len(evs))
            for i in range(after, end):
                text += sse(evs[i][0], evs[i][1], i + 1)
            if end == len(evs):
                text += sse("result", {"status": self.status, "reason": ""}, len(evs) + 1)
            return 200, text
        if method == "GET" and path == f"/tasks/{TASK}":
            return 200, self.record()
        if method == "DELETE" and path == f"/tasks/{TASK}":
            return 200, {**self.record(), "status": "cancelled", "reason": "cancelled by an operator"}
        if method == "GET" and path == "/robots":
            return 200, [
                {"id": "ur5e-1", "status": "busy", "task": TASK, "queue": ["t2", "t3"], "scene": "block_picking"},
                {"id": "ur5e-2", "status": "idle", "task": None, "queue": [], "scene": None},
            ]
        if method == "POST" and path.startswith("/robots/") and path.endswith(("/estop", "/release")):
            return 200, {"id": path.split("/")[2], "estop": {"engaged": path.endswith("/estop")}}
        return 404, {"error": f"no {path}"}

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def gateway() -> Iterator[FakeGateway]:
    gw = FakeGateway()
    yield gw
    gw.close()


@pytest.fixture(autouse=True)
def no_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FB_API_KEY", raising=False)


def test_run_submits_follows_and_exits_0_on_success(gateway: FakeGateway, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", "pick up the red block", "--scene", "block_picking", "--seed", "1", "--url", gateway.url])
    out = capsys.readouterr().out
    assert code == 0, out
    method, path, headers, body = gateway.requests[0]
    assert (method, path) == ("POST", "/tasks")
    assert body == {"instruction": "pick up the red block", "scene": {"name": "block_picking", "seed": 1}}
    assert "authorization" not in {k.lower() for k in headers}
    lines = out.splitlines()
    assert lines[0] == f"task {TASK} queued: pick up the red block"
    assert "program: attempt 1: 5 nodes" in lines
    assert "anomaly (tier 1): monitor red_block_moved fired" in lines
    assert "anomaly (tier 2): tier 2: grasp again" in lines
    live = [line for line in lines if line.startswith("[")]
    assert any(
        line.startswith('[running] | grasp("red_block") | anomalies 2 (tier 1: 1, tier 2: 1) | VLM calls 1')
        for line in live
    )
    assert lines[-1] == f"task {TASK} succeeded | VLM calls 1 | anomalies 2 (tier 1: 1, tier 2: 1) | 12.5 s"
    # The first stream ended after 3 events; the second asked for what came after them.
    streams = [h for m, p, h, _ in gateway.requests if p.endswith("/events")]
    assert len(streams) == 2 and "Last-Event-ID" not in streams[0] and streams[1]["Last-Event-ID"] == "3"
    assert sum(line.startswith("program:") for line in lines) == 1  # no event seen twice


@pytest.mark.parametrize(("status", "code"), [("failed", 1), ("cancelled", 3)])
def test_run_exits_non_zero_unless_the_task_succeeded(
    status: str, code: int, capsys: pytest.CaptureFixture[str]
) -> None:
    gw = FakeGateway(status)
    try:
        assert main(["run", "pick up the red block", "--url", gw.url, "--quiet"]) == code
    finally:
        gw.close()
    out = capsys.readouterr().out.splitlines()
    assert out == [
        f"task {TASK} queued: pick up the red block",
        f"task {TASK} {status}: it {status} | VLM calls 1 | anomalies 2 (tier 1: 1, tier 2: 1) | 12.5 s",
    ]
    assert gw.requests[0][3] == {"instruction": "pick up the red block"}  # no scene asked for, none sent


def test_the_api_key_goes_as_a_bearer_token(
    gateway: FakeGateway, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("FB_API_KEY", "k" * 24)
    assert main(["estop", "--robot", "ur5e-1", "--reason", "someone in the cell", "--url", gateway.url]) == 0
    [(method, path, headers, body)] = gateway.requests
    assert (method, path, body) == ("POST", "/robots/ur5e-1/estop", {"reason": "someone in the cell"})
    assert headers["Authorization"] == "Bearer " + "k" * 24
    assert capsys.readouterr().out == "ur5e-1: e-stop engaged (someone in the cell)\n"


def test_estop_stops_every_robot_and_release_releases(gateway: FakeGateway, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["estop", "--url", gateway.url]) == 0
    assert [p for _, p, _, _ in gateway.requests] == ["/robots", "/robots/ur5e-1/estop", "/robots/ur5e-2/estop"]
    assert main(["estop", "--release", "--robot", "ur5e-2", "--url", gateway.url]) == 0
    assert gateway.requests[-1][1] == "/robots/ur5e-2/release"
    assert capsys.readouterr().out.splitlines() == [
        "ur5e-1: e-stop engaged",
        "ur5e-2: e-stop engaged",
        "ur5e-2: e-stop released",
    ]


def test_robots_lists_every_robot(gateway: FakeGateway, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robots", "--url", gateway.url]) == 0
    assert capsys.readouterr().out.splitlines() == [
        f"ur5e-1  busy      task {TASK}, 2 queued, scene block_picking",
        "ur5e-2  idle      no task, nothing queued",
    ]
    assert main(["robots", "--json", "--url", gateway.url]) == 0
    assert [r["id"] for r in json.loads(capsys.readouterr().out)] == ["ur5e-1", "ur5e-2"]


def test_tasks_lists_and_cancel_cancels(gateway: FakeGateway, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tasks", "--url", gateway.url]) == 0
    assert capsys.readouterr().out == f"{TASK}  succeeded  pick up the red block\n"
    assert main(["tasks", "--json", "--url", gateway.url]) == 0
    assert json.loads(capsys.readouterr().out)[0]["id"] == TASK
    assert main(["cancel", TASK, "--url", gateway.url]) == 0
    assert gateway.requests[-1][:2] == ("DELETE", f"/tasks/{TASK}")
    assert capsys.readouterr().out.startswith(f"task {TASK} cancelled: cancelled by an operator")


def test_watch_follows_a_task_it_did_not_submit(gateway: FakeGateway, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["watch", TASK, "--url", gateway.url]) == 0
    assert not any(m == "POST" for m, _, _, _ in gateway.requests)
    assert capsys.readouterr().out.splitlines()[-1].startswith(f"task {TASK} succeeded")


def test_a_refusal_is_exit_5_with_the_gateways_reason(gateway: FakeGateway, capsys: pytest.CaptureFixture[str]) -> None:
    gateway.refuse = (422, "unknown scene 'kitchen' (scenes: block_picking, ...)")
    assert main(["run", "cook", "--scene", "kitchen", "--url", gateway.url]) == 5
    err = capsys.readouterr().err
    assert err == "frankenbot: the gateway answered 422: unknown scene 'kitchen' (scenes: block_picking, ...)\n"


def test_watching_an_unknown_task_is_exit_5(gateway: FakeGateway, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["watch", "nope", "--url", gateway.url]) == 5
    assert "404" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["run", "pick up the red block"], ["tasks"], ["watch", TASK], ["estop"]])
def test_no_gateway_is_exit_4_with_what_to_check(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    url = f"http://127.0.0.1:{free_port()}"
    assert main([*argv, "--url", url]) == 4
    err = capsys.readouterr().err
    assert err.startswith(f"frankenbot: no gateway answers at {url}") and "make up" in err and "--url" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "x", "--seed", "1"],
        ["run", "x", "--target", "red_block"],
        ["run", "x", "--inject", '{"type": "gripper_slip", "on": "lifted"}'],
    ],
)
def test_scene_options_without_a_scene_are_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert "need --scene" in capsys.readouterr().err


def test_an_injection_that_is_not_json_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["run", "x", "--scene", "block_picking", "--inject", "slip"])
    assert info.value.code == 2
    assert "not JSON" in capsys.readouterr().err


def test_injections_are_sent_with_the_scene(gateway: FakeGateway) -> None:
    spec = {"type": "gripper_slip", "on": "lifted"}
    argv = ["run", "x", "--scene", "block_picking", "--target", "red_block", "--inject", json.dumps(spec)]
    assert main([*argv, "--url", gateway.url, "-q"]) == 0
    body = gateway.requests[0][3]
    assert body["scene"] == {"name": "block_picking", "seed": 0, "target": "red_block"}
    assert body["inject"] == [spec]


def test_the_event_stream_parser_skips_comments_and_joins_data_lines() -> None:
    text = ': keepalive\n\nevent: node\nid: 4\ndata: {"a":\ndata: 1}\n\nid: 5\ndata: 2\n\n'
    assert list(parse_sse(text.split("\n"))) == [Event("node", 4, {"a": 1}), Event("message", 5, 2)]


def test_a_replan_counts_as_a_tier_3_anomaly() -> None:
    p = Progress(TASK)
    note = p.update(Event("program", 9, {"message": "attempt 2: 4 nodes", "data": {"vlm_calls": 2, "attempt": 2}}))
    assert note == "anomaly (tier 3): the cortex wrote a new program (attempt 2: 4 nodes)"
    assert p.anomalies == {3: 1} and p.calls == 2


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_live_line_is_redrawn_in_place_and_notes_go_above_it() -> None:
    out = Terminal()
    display = Display(out)
    display.live("[running] | a | anomalies 0 | VLM calls 1 | 1.0 s")
    display.live("[running] | b | anomalies 0 | VLM calls 1 | 1.5 s")
    display.note("anomaly (tier 1): monitor fired")
    display.live("[running] | b | anomalies 1 (tier 1: 1) | VLM calls 1 | 2.0 s")
    display.end()
    assert out.getvalue() == (
        "\r\x1b[2K[running] | a | anomalies 0 | VLM calls 1 | 1.0 s"
        "\r\x1b[2K[running] | b | anomalies 0 | VLM calls 1 | 1.5 s"
        "\r\x1b[2Kanomaly (tier 1): monitor fired\n"
        "\r\x1b[2K[running] | b | anomalies 1 (tier 1: 1) | VLM calls 1 | 2.0 s\n"
    )


def test_in_a_pipe_a_live_line_is_written_only_when_it_says_something_new() -> None:
    out = io.StringIO()
    display = Display(out)
    display.live("[running] | a | anomalies 0 | VLM calls 1 | 1.0 s")
    display.note("a note")
    display.live("[running] | a | anomalies 0 | VLM calls 1 | 1.2 s")  # the clock alone: not again
    display.live("[running] | b | anomalies 0 | VLM calls 1 | 1.5 s")
    display.end()
    assert out.getvalue().splitlines() == [
        "[running] | a | anomalies 0 | VLM calls 1 | 1.0 s",
        "a note",
        "[running] | b | anomalies 0 | VLM calls 1 | 1.5 s",
    ]
