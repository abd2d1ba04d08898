"""The brain never reads the simulator's answer key: every brain service, built as its process builds it, runs a
task (a plan, a failed grasp that goes to the expert, a result memory keeps) and reads nothing under fb/sim/**.

The buses record every key expression each service subscribed to, queried and served; the same lists travel in
every heartbeat, so the cluster test checks the real processes too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import zenoh

from services.anomaly_expert.__main__ import AnomalyExpertService
from services.executor.__main__ import make as make_executor
from services.executor.core import Executor
from services.memory.__main__ import MemoryService
from services.perception.__main__ import make as make_perception
from services.perception.service import PerceptionService
from services.planner.__main__ import PlannerService
from shared.bus import MemoryBus, MemoryHub, Role, keys
from shared.bus.roles import role_of
from shared.messages import TaskRequest, TaskResult
from shared.settings import Settings
from tests.services.test_executor import FakeRobot
from tests.services.util import ROBOT, Probe, eventually

FACTORIES: dict[str, Any] = {
    "planner": PlannerService,
    "executor": make_executor,
    "anomaly-expert": AnomalyExpertService,
    "memory": MemoryService,
    "perception": make_perception,
}
CLASSES: dict[str, Any] = {
    **FACTORIES,
    "executor": Executor,
    "perception": PerceptionService,
}  # what declares each one's role
SIM = zenoh.KeyExpr(keys.SIM_ALL)


async def test_no_brain_service_reads_anything_under_fb_sim(hub: MemoryHub, probe: Probe, tmp_path: Path) -> None:
    assert set(FACTORIES) == keys.BRAIN_SERVICES
    settings = Settings(robot_id=ROBOT, data_dir=tmp_path, query_timeout_s=0.5)
    # Each bus with its class's role, as the service shell opens it: the role the rule applies to.
    buses = {name: MemoryBus(hub, name, role=role_of(CLASSES[name])) for name in FACTORIES}
    assert all(bus.role is Role.BRAIN for bus in buses.values())
    cores = [FACTORIES[name](bus, settings) for name, bus in buses.items()]
    robot = FakeRobot(hub)
    executor = cores[list(FACTORIES).index("executor")]
    executor.skills = robot.skills  # scripted skills: what is checked is every key the services touch
    for core in cores:
        await core.start()
    await robot.start()
    robot.script["grasp"] = [("failed", "nothing between the fingers")]  # tier 2: the expert is asked
    gateway = MemoryBus(hub, "gateway", role=Role.OBSERVER)
    try:
        await gateway.publish(
            keys.task_request("t1"), TaskRequest(task_id="t1", instruction="pick up the red block", robot=ROBOT)
        )
        await eventually(lambda: probe.of(TaskResult, keys.task_result("t1")), 10.0, "the task's result")
        [result] = probe.of(TaskResult, keys.task_result("t1"))
        assert result.outcome == "completed", result.reason
        assert [d["tier"] for d in result.detections] == [2]
        await eventually(lambda: cores[3].memory.count() == 1, 2.0, "memory keeping the result")
    finally:
        for core in cores:
            await core.stop()
        for bus in (*buses.values(), robot.bus, gateway):
            await bus.close()

    read = {name: [*bus.subscribed, *bus.queried, *bus.served] for name, bus in buses.items()}
    assert all(read.values()), read  # each did read the bus: the check below is not vacuous
    assert keys.robot_begin(ROBOT) in buses["executor"].queried and keys.expert_diagnose() in buses["executor"].queried
    assert keys.memory_context() in buses["planner"].queried
    leaks = {name: [k for k in ks if zenoh.KeyExpr(k).intersects(SIM)] for name, ks in read.items()}  # Zenoh's say
    assert not any(leaks.values()), leaks
