"""GET /metrics: Prometheus text, from what the gateway sees on the bus and the task records it keeps.

- `fb_tasks{status}`: tasks by status now (the task records);
- `fb_vlm_calls_total{backend,model,ok}`, `fb_vlm_tokens_total{backend,model,kind}`: each VLM call the cortex
  published (fb/vlm/<task>/response) and its token usage;
- `fb_anomalies_total{tier,resolved}`: what the brain detected, from each task's result;
- `fb_skill_duration_seconds{skill,status}` (wall clock) and `fb_skill_sim_duration_seconds` (the robot's):
  each skill result;
- `fb_bus_malformed_total{service,key}`, `fb_bus_dropped_total{service,key}`: from every service's heartbeat,
  summed over the service's incarnations, so a restart does not reset them;
- `fb_unsealed_total{key}`: verdicts and injection labels the gateway refused, by key, for not being sealed by
  the simulator (shared.bus.seal): a session that is not robot-sim published or answered them;
- `fb_service_restarts_total{service}`: incarnations of a service (a new pid or start time in its heartbeat)
  seen after its first. A service run as several instances at once counts each one after the first.
"""

from __future__ import annotations

from collections import Counter as Tally
from collections.abc import Iterator

from fastapi import APIRouter, Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector

from services.gateway.deps import GatewayState
from shared.bus import Bus, Envelope, keys
from shared.messages import Heartbeat, SkillResult, TaskResult, VLMResponse
from shared.messages.task import TaskStatus

STATUSES: tuple[TaskStatus, ...] = ("queued", "planning", "running", "succeeded", "failed", "cancelled")
SKILL_BUCKETS = (0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0)

Incarnation = tuple[str, int, float]  # instance, pid, started_at


def task_statuses(state: GatewayState) -> Tally[str]:
    """How many tasks are in each status now, from the gateway's task records."""
    return Tally(record.status for record in state.book.all())


class BusMetrics(Collector):
    """Everything /metrics says, fed by its own subscriptions on the gateway's bus."""

    def __init__(self, state: GatewayState, registry: CollectorRegistry) -> None:
        self.state = state
        self.vlm_calls = Counter("fb_vlm_calls", "VLM calls the cortex made", ["backend", "model", "ok"], registry=None)
        self.vlm_tokens = Counter(
            "fb_vlm_tokens", "tokens the VLM calls used, by kind", ["backend", "model", "kind"], registry=None
        )
        self.anomalies = Counter(
            "fb_anomalies",
            "anomalies the brain detected, by the tier that handled them",
            ["tier", "resolved"],
            registry=None,
        )
        self.skill_seconds = Histogram(
            "fb_skill_duration_seconds",
            "skills' wall-clock durations",
            ["skill", "status"],
            buckets=SKILL_BUCKETS,
            registry=None,
        )
        self.skill_sim_seconds = Histogram(
            "fb_skill_sim_duration_seconds",
            "skills' durations in the robot's (simulated) time",
            ["skill", "status"],
            buckets=SKILL_BUCKETS,
            registry=None,
        )
        # Each app has a registry of its own (the tests build several), never prometheus_client's global one.
        for metric in (self.vlm_calls, self.vlm_tokens, self.anomalies, self.skill_seconds, self.skill_sim_seconds):
            registry.register(metric)
        # The last heartbeat of each incarnation of each service.
        self.beats: dict[str, dict[Incarnation, Heartbeat]] = {}
        registry.register(self)

    def subscribe(self, bus: Bus) -> None:
        bus.subscribe(keys.ALL_HEARTBEATS, self.on_heartbeat)
        bus.subscribe(keys.vlm_response(keys.ANY_TASK), self.on_vlm)
        bus.subscribe(keys.task_result(keys.ANY_TASK), self.on_result)
        bus.subscribe(keys.skill_result(keys.ANY), self.on_skill)

    def on_heartbeat(self, env: Envelope) -> None:
        beat = env.decode(Heartbeat)
        self.beats.setdefault(beat.service, {})[(beat.instance, beat.pid, beat.started_at)] = beat

    def on_vlm(self, env: Envelope) -> None:
        msg = env.decode(VLMResponse)
        self.vlm_calls.labels(msg.backend, msg.model, str(msg.ok).lower()).inc()
        for kind, n in msg.usage.items():
            if kind != "total_tokens" and n > 0:  # the total is the sum of the others
                self.vlm_tokens.labels(msg.backend, msg.model, kind.removesuffix("_tokens")).inc(n)

    def on_result(self, env: Envelope) -> None:
        for detection in env.decode(TaskResult).detections:
            tier = str(detection.get("tier", "none"))
            self.anomalies.labels(tier, str(bool(detection.get("resolved"))).lower()).inc()

    def on_skill(self, env: Envelope) -> None:
        res = env.decode(SkillResult)
        self.skill_seconds.labels(res.skill, res.status).observe(max(0.0, res.wall_duration))
        self.skill_sim_seconds.labels(res.skill, res.status).observe(max(0.0, res.sim_duration))

    def collect(self) -> Iterator[Metric]:
        tasks = GaugeMetricFamily("fb_tasks", "tasks by status now", labels=["status"])
        seen = task_statuses(self.state)
        for status in (*STATUSES, *sorted(set(seen) - set(STATUSES))):
            tasks.add_metric([status], seen.get(status, 0))
        yield tasks
        malformed = CounterMetricFamily(
            "fb_bus_malformed", "malformed samples and queries a service dropped, by key", labels=["service", "key"]
        )
        dropped = CounterMetricFamily(
            "fb_bus_dropped", "samples dropped from a service's full inboxes, by key", labels=["service", "key"]
        )
        restarts = CounterMetricFamily(
            "fb_service_restarts", "incarnations of a service seen after its first", labels=["service"]
        )
        for service, incarnations in sorted(self.beats.items()):
            bad, lost = Tally[str](), Tally[str]()
            for beat in incarnations.values():
                bad.update(beat.malformed)
                lost.update(beat.dropped)
            for key, n in sorted(bad.items()):
                malformed.add_metric([service, key], n)
            for key, n in sorted(lost.items()):
                dropped.add_metric([service, key], n)
            restarts.add_metric([service], len(incarnations) - 1)
        yield malformed
        yield dropped
        yield restarts
        unsealed = CounterMetricFamily(
            "fb_unsealed", "verdicts and injection labels refused: not sealed by the simulator", labels=["key"]
        )
        for key, n in sorted(self.state.unsealed.items()):
            unsealed.add_metric([key], n)
        yield unsealed


def routes(state: GatewayState) -> APIRouter:
    """The /metrics route over its own registry, its subscriptions declared on the gateway's bus now."""
    registry = CollectorRegistry(auto_describe=True)
    BusMetrics(state, registry).subscribe(state.bus)
    router = APIRouter()

    @router.get("/metrics", response_class=Response, responses={200: {"content": {CONTENT_TYPE_LATEST: {}}}})
    async def metrics() -> Response:
        """Prometheus text: tasks, VLM calls and tokens, anomalies, skill durations, bus problems, restarts."""
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    return router
