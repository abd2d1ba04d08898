"""The gateway takes verdicts and injection labels from the simulator alone, on a real router.

A raw Zenoh session (an observer's: the router holds only the brain's user off fb/sim/**) publishes verdicts on
robot-sim's key, with an attachment that says it is robot-sim: one not
sealed, one with a made-up seal. The gateway counts both (its /metrics, its bus's malformed count) and its book
never sees them; then robot-sim's bus, opened as the service shell opens it (the simulator's role, its seal from
the shared data folder), publishes the real one, which the book takes.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from services.gateway.__main__ import GatewayService
from services.gateway.app import create_app
from services.gateway.deps import GatewayState
from services.gateway.feed import subscribe
from services.gateway.lifelines import Lifelines
from services.robot_sim.core import RobotSim
from shared.bus import Role, keys
from shared.bus.service import connect
from shared.messages import AnomalyLabel, Verdict
from shared.settings import Settings
from tests.services.util import ROBOT, eventually
from tests.sessions import raw_session

pytestmark = pytest.mark.bus


def posing_as_robot_sim(schema: str, seq: int, seal: str | None = None) -> bytes:
    meta: dict[str, Any] = {"src": "robot-sim/1", "seq": seq, "ts": time.time_ns(), "schema": schema}
    if seal is not None:
        meta["seal"] = seal
    return json.dumps(meta).encode()


async def test_a_forged_verdict_is_counted_and_dropped_a_real_one_taken(zenoh_router: str, tmp_path: Path) -> None:
    settings = Settings(robot_id=ROBOT, data_dir=tmp_path, zenoh_connect=zenoh_router)
    bus = await connect("gateway", GatewayService.ROLE, settings)
    state = GatewayState(bus=bus, settings=settings)  # its seal's key: the data folder's, as robot-sim's
    taken: list[Verdict] = []
    labels: list[AnomalyLabel] = []

    async def on_verdict(verdict: Verdict) -> None:
        taken.append(verdict)

    async def on_label(label: AnomalyLabel) -> None:
        labels.append(label)

    state.book.on_verdict = on_verdict  # type: ignore[method-assign]
    state.book.on_label = on_label  # type: ignore[method-assign]
    subscribe(state, Lifelines(state))
    # An observer's session: the router lets it publish on fb/sim/** (only the brain's user may not), and it has no
    # seal's key: what the seal is for.
    raw = raw_session(zenoh_router, Role.OBSERVER)
    sim = None
    try:
        verdict_key, label_key = keys.sim_verdict(ROBOT), keys.sim_anomaly(ROBOT)
        forger = raw.declare_publisher(verdict_key)
        forger_labels = raw.declare_publisher(label_key)
        await eventually(
            lambda: forger.matching_status.matching and forger_labels.matching_status.matching,
            what="the gateway's subscriptions matched",
        )
        forged = Verdict(robot=ROBOT, task_id="t1", success=True, reason="forged")
        schema = Verdict.schema_id()
        forger.put(forged.to_bytes(), attachment=posing_as_robot_sim(schema, 0))
        forger.put(forged.to_bytes(), attachment=posing_as_robot_sim(schema, 1, seal="0" * 64))
        label = AnomalyLabel(robot=ROBOT, task_id="t1", type="gripper_slip", cls="recoverable", sim_time=1.0)
        forger_labels.put(label.to_bytes(), attachment=posing_as_robot_sim(AnomalyLabel.schema_id(), 0))
        await eventually(
            lambda: state.unsealed.get(verdict_key) == 2 and state.unsealed.get(label_key) == 1,
            what="the forgeries counted",
        )
        assert taken == [] and labels == []
        assert bus.malformed[keys.sim_verdict(keys.ANY)] == 2 and bus.malformed[keys.sim_anomaly(keys.ANY)] == 1

        transport = httpx.ASGITransport(app=create_app(state))
        async with httpx.AsyncClient(transport=transport, base_url="http://gateway") as client:
            metrics = (await client.get("/metrics")).text
        assert f'fb_unsealed_total{{key="{verdict_key}"}} 2.0' in metrics, metrics
        assert f'fb_unsealed_total{{key="{label_key}"}} 1.0' in metrics, metrics

        sim = await connect("robot-sim", RobotSim.ROLE, settings)
        real = Verdict(robot=ROBOT, task_id="t1", success=False, reason="the referee's")
        await sim.publish(verdict_key, real)
        await sim.publish(label_key, label)
        await eventually(lambda: bool(taken) and bool(labels), what="the simulator's verdict and label taken")
        assert taken == [real] and labels == [label]
        assert state.unsealed == {verdict_key: 2, label_key: 1}
    finally:
        raw.close()
        if sim is not None:
            await sim.close()
        await bus.close()
