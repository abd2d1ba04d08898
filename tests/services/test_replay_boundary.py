"""A replay reads only what the brain may: a recording's messages under fb/sim/** stay in the file.

The recorder keeps everything, the simulator's answer key included (true poses, labels, verdicts). A replay goes
onto the brain's bus (or straight to a brain service: the planner's FB_VLM=replay:FILE), so it must not carry
those, even when asked for them by topic; and they are left on the channel, before any is read into a message.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

import shared.recording
from services.recorder.core import McapRecorder
from services.recorder.replay import replay
from shared.bus import Envelope, MemoryBus, MemoryHub, Meta, keys
from shared.messages import Message, TaskEvent, Verdict
from shared.recording import BrainTopics, read_recordings
from tests.services.util import Probe, eventually

SIM = zenoh.KeyExpr(keys.SIM_ALL)
R = "ur5e-1"


def sample(key: str, msg: Message, i: int) -> Envelope:
    t = 1_700_000_000_000_000_000 + i * 10_000_000
    return Envelope(key=key, payload=msg.to_bytes(), meta=Meta("robot-sim/1", i, t, msg.schema_id()), received_ns=t)


@pytest.fixture
def mixed(tmp_path: Path) -> Path:
    """A recording of the brain's keys and the simulator's, interleaved: 3 brain messages, 3 of the truth."""
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path)
    verdict = Verdict(robot=R, task_id="t1", success=True, reason="lifted")
    for i, key in enumerate([keys.task_event("t1"), keys.sim_verdict(R), keys.task_event("t1")]):
        rec.write(sample(key, TaskEvent(task_id="t1", kind="info", message=str(i)) if "task" in key else verdict, i))
        rec.write(sample(keys.rpc_log(keys.sim_setup(R)) if i % 2 else keys.sim_anomaly(R), verdict, 10 + i))
    rec.write(sample(keys.task_result("t1"), TaskEvent(task_id="t1", kind="info"), 20))
    rec.finish()
    return path


@pytest.mark.parametrize("topics", [None, [keys.ALL], ["**"], [keys.SIM_ALL, keys.task_event("t1")]])
async def test_a_replay_delivers_nothing_under_fb_sim(
    mixed: Path, hub: MemoryHub, topics: list[str] | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    read: list[str] = []
    made = shared.recording._recorded

    def recorded(channel, message):  # type: ignore[no-untyped-def]
        read.append(channel.topic)
        return made(channel, message)

    monkeypatch.setattr(shared.recording, "_recorded", recorded)
    everything = Probe(hub)  # an observer on fb/**: sees all the replay sends
    bus = MemoryBus(hub, "replay")  # a brain's bus, as the replay command opens it
    try:
        n = await replay(bus, mixed, topics)
        assert n == (2 if topics and keys.task_event("t1") in topics else 3)  # the events, and the result
        await eventually(lambda: len(everything.samples) == n, what="the replayed samples")
        got = [e.key for e in everything.samples]
        assert not [k for k in got if zenoh.KeyExpr(k).intersects(SIM)], got
        assert not [k for k in read if zenoh.KeyExpr(k).intersects(SIM)], read  # never read into a message
    finally:
        await bus.close()
        await everything.bus.close()


def test_the_brains_topic_filter_counts_what_it_left(mixed: Path) -> None:
    brain = BrainTopics()
    messages = read_recordings([mixed], brain)
    assert [m.topic for m in messages] == [keys.task_event("t1"), keys.task_event("t1"), keys.task_result("t1")]
    assert brain.left == {keys.sim_verdict(R): 1, keys.sim_anomaly(R): 2, keys.rpc_log(keys.sim_setup(R)): 1}
    assert "left 4 messages on 3 topics under fb/sim/**" in brain.summary()
    assert len(read_recordings([mixed])) == 7  # without the filter, everything is there
