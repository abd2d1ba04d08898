"""End to end: garbage on every key each service listens to and serves, then a task that still succeeds, and
/metrics read back with prometheus_client's parser.

The keys come from the services' own heartbeats (`subscribed`, `served`), so a key added later is covered too.
The garbage is put by a raw Zenoh session, as a foreign tool would: no FrankenBot attachment, a broken one,
another message type, and a payload over the cluster's FB_BUS_MAX_PAYLOAD_BYTES.
"""

from __future__ import annotations

import json
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh
from prometheus_client.parser import text_string_to_metric_families

from services.cluster import SERVICES, Cluster
from shared.bus import Role, keys
from shared.messages import ErrorReply, Heartbeat, QueryLog
from tests.e2e.conftest import TASK
from tests.sessions import raw_session

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(420)]

MAX_PAYLOAD = 1 << 20
OTHER = QueryLog(key="x", request_schema="x", request={}, reply_schema="x", reply={}, latency_s=0.0)
OURS = json.dumps({"src": "junk/1", "seq": 0, "ts": 0, "schema": QueryLog.schema_id()}).encode()
JUNK: list[tuple[bytes, bytes | None]] = [
    (b"{not json", None),
    (b"[1, 2, 3]", None),
    (b'{"junk": true}', None),  # no message has a field "junk", and none takes unknown fields
    (OTHER.to_bytes(), OURS),  # a valid message, of a type nobody but the recorder listens to
    (b"{}", b"\x00not an attachment"),
    (b'{"junk": "' + b"x" * (MAX_PAYLOAD + 1000) + b'"}', None),
]
TAKES_ANY_PAYLOAD = {"recorder"}  # it writes what it gets: only the attachment and the size can be wrong for it


def concrete(key_expr: str) -> str:
    """A key that `key_expr` matches: each wildcard chunk becomes 'junk'."""
    return "/".join("junk" if c in ("*", "**") else c for c in key_expr.split("/"))


class Heartbeats:
    """The latest heartbeat of each service, from a raw subscriber."""

    def __init__(self, session: Any) -> None:
        self.latest: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keys.ALL_HEARTBEATS, self._on)

    def _on(self, sample: Any) -> None:
        try:  # the garbage lands here too
            beat = Heartbeat.model_validate_json(sample.payload.to_bytes()).model_dump()
        except ValueError:
            return
        with self._lock:
            self.latest[beat["service"]] = beat

    def wait(self, ok: Any, what: str, timeout_s: float = 60.0) -> dict[str, dict[str, Any]]:
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                now = dict(self.latest)
            if ok(now):
                return now
            assert time.monotonic() < deadline, f"timed out waiting for {what}: {now}"
            time.sleep(0.2)


def put_junk(session: Any, targets: list[str]) -> None:
    for key in targets:
        for payload, attachment in JUNK:
            session.put(key, payload, attachment=attachment, congestion_control=zenoh.CongestionControl.BLOCK)


def ask_junk(session: Any, key: str) -> list[dict[str, Any]]:
    """Every answer to each kind of garbage asked of `key`; each must be an ErrorReply, and come at once."""
    answers = []
    for payload, attachment in JUNK:
        replies = list(session.get(key, payload=payload, attachment=attachment, timeout=10.0))
        assert len(replies) == 1 and replies[0].ok is not None, f"{key}: no reply to garbage {payload[:40]!r}"
        meta = json.loads(replies[0].ok.attachment.to_bytes())
        assert meta["schema"] == ErrorReply.schema_id(), (key, meta)
        answers.append(json.loads(replies[0].ok.payload.to_bytes()))
    return answers


def metric_samples(text: str) -> dict[str, list[tuple[dict[str, str], float]]]:
    out: dict[str, list[tuple[dict[str, str], float]]] = defaultdict(list)
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out[s.name].append((s.labels, s.value))
    return out


def test_garbage_on_every_key_is_counted_and_the_next_task_succeeds(tmp_path: Path) -> None:
    cluster = Cluster(tmp_path, env={"FB_BUS_MAX_PAYLOAD_BYTES": str(MAX_PAYLOAD)}).start()
    session = None
    try:
        cluster.wait_healthy()
        session = raw_session(cluster.endpoint, Role.OBSERVER, cluster.credentials)  # fb/sim/** too
        beats = Heartbeats(session)
        first = beats.wait(lambda b: set(SERVICES) <= set(b), "a heartbeat of every service")
        listened = {s: first[s]["subscribed"] for s in SERVICES}
        served = {s: first[s]["served"] for s in SERVICES}
        targets = sorted({concrete(k) for ks in listened.values() for k in ks})
        assert len(targets) >= 15, targets

        put_junk(session, targets)
        for service, ks in served.items():
            for key in ks:
                for answer in ask_junk(session, key):
                    assert answer["code"] == "bad_request" and key in answer["message"], (service, answer)

        def counted(b: dict[str, dict[str, Any]]) -> bool:
            return all(
                b[s]["malformed"].get(k, 0) >= (2 if s in TAKES_ANY_PAYLOAD else len(JUNK))
                for s in SERVICES
                for k in [*listened[s], *served[s]]
            )

        after = beats.wait(counted, "every service to count the garbage on every key it listens to")
        for s in SERVICES:
            assert after[s]["pid"] == first[s]["pid"], f"{s} restarted"

        accepted = httpx.post(f"{cluster.url}/tasks", json=TASK, timeout=10)
        assert accepted.status_code == 202, accepted.text
        put_junk(session, targets)  # more of it while the task runs
        record = cluster.wait_task(accepted.json()["id"], timeout_s=180)
        assert record["status"] == "succeeded", (record["reason"], cluster.log())

        # Logged at most once per key within the period (a minute by default): far fewer lines than garbage.
        log = cluster.log_path.read_text(errors="replace")
        for s in SERVICES:
            lines = [ln for ln in log.splitlines() if f" {s} WARNING fb.bus: " in ln]
            assert 0 < len(lines) <= 2 * (len(listened[s]) + len(served[s])), (s, lines[:20])  # malformed, dropped

        beats.wait(lambda b: all(b[s]["uptime_s"] > after[s]["uptime_s"] for s in SERVICES), "newer heartbeats")
        text = httpx.get(f"{cluster.url}/metrics", timeout=10).text
        got = metric_samples(text)
        tasks = {labels["status"]: v for labels, v in got["fb_tasks"]}
        assert tasks["succeeded"] == 1 and sum(tasks.values()) == 1, tasks
        assert sum(v for _, v in got["fb_vlm_calls_total"]) == record["vlm_calls"] == 1
        skills = sum(v for _, v in got["fb_skill_duration_seconds_count"])
        assert skills >= 3, text
        by_tier: dict[str, float] = defaultdict(float)
        for anomaly in record["anomalies"]:
            by_tier[str(anomaly.get("tier", "none"))] += 1
        seen_by_tier: dict[str, float] = defaultdict(float)
        for labels, v in got["fb_anomalies_total"]:
            seen_by_tier[labels["tier"]] += v
        assert seen_by_tier == by_tier
        malformed = {(labels["service"], labels["key"]): v for labels, v in got["fb_bus_malformed_total"]}
        for s in SERVICES:
            for k in [*listened[s], *served[s]]:
                assert malformed[(s, k)] >= after[s]["malformed"][k], (s, k, malformed.get((s, k)))
        restarts = {labels["service"]: v for labels, v in got["fb_service_restarts_total"]}
        assert restarts == {s: 0 for s in restarts} and set(SERVICES) <= set(restarts)
        assert "fb_bus_dropped_total" in text
    finally:
        if session is not None:
            session.close()
        cluster.stop()
