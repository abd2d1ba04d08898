"""Service settings, read from FB_* environment variables; invalid values stop the service at start-up."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from shared.bus.access import HUB_ID
from shared.bus.keys import chunk
from shared.errors import ConfigError
from shared.latency import Latency


class Settings(BaseSettings):
    """Settings every service reads. Defaults work on one machine."""

    model_config = SettingsConfigDict(env_prefix="FB_", extra="ignore", frozen=True)

    zenoh_connect: str = Field("tcp/127.0.0.1:7447", description="router endpoint(s), comma-separated")
    zenoh_listen: str = Field("tcp/127.0.0.1:7447", description="where the router listens")
    zenoh_open_timeout_s: float = Field(20.0, gt=0, description="how long a service waits for the router")
    zenoh_credentials: Path | None = Field(
        None,
        description="the bus's credentials: a user:password line per role (brain, simulator, observer), the router's "
        "user dictionary and where each session reads its role's password; unset: FB_DATA_DIR/zenoh-credentials, "
        "which the router writes at its first start (shared.bus.access)",
    )
    zenoh_uplink: str = Field(
        "",
        description="the router this host's router joins, as endpoints (a robot host's: the brain host's router, e.g. "
        "tcp/10.0.0.1:7447); empty: this host's router is the hub the others join",
    )
    zenoh_hub_id: str = Field(
        HUB_ID,
        description="the hub router's Zenoh id (hex): the hub takes it, and a router that joins the hub takes the "
        "link from it for the hub's (shared.bus.access)",
    )
    zenoh_retry_max_s: float = Field(
        1.0, gt=0, le=60, description="longest wait between a client's tries to reach its router again once it is lost"
    )
    robot_id: str = "ur5e-1"
    instance: str = Field("", description="instance name; default: the process id")
    data_dir: Path = Path("data")
    record_dir: Path = Path("recordings")
    record_flush_s: float = Field(
        1.0, gt=0, le=60, description="how often the recorder writes its open chunk: about the most a crash loses"
    )
    record_chunk_kb: int = Field(
        1024, ge=1, le=65536, description="MCAP chunk size (uncompressed KiB); a full chunk is written at once"
    )
    record_frames_hz: float = Field(
        1.0,
        ge=0.0,
        description="camera frames (CameraFrames, perception's input: 0.5 MB each, 20 a simulated second) kept in the "
        "recording per wall second, the rest counted and left out; 0: none",
    )
    record_roll_mb: float = Field(
        512.0, ge=0, description="a new recording file once the open one holds this; 0: never"
    )
    record_roll_s: float = Field(
        3600.0, ge=0, description="a new recording file once the open one is this old; 0: never"
    )
    sim_realtime: bool = Field(
        True,
        description="the simulation on the wall clock; false: the fast mode, in lock-step with the brain as it works",
    )
    sim_state_hz: float = Field(50.0, ge=20.0, le=500.0)
    sim_camera_hz: float = Field(
        5.0,
        ge=0.0,
        le=30.0,
        description="JPEG and depth images for people (the dashboard, Foxglove) per simulated second; 0: none",
    )
    sim_scene_hz: float = Field(
        20.0,
        ge=1.0,
        le=50.0,
        description="camera frames for perception (and so scene metadata, the monitors' input) per simulated second",
    )
    sim_rest_scene_hz: float = Field(
        2.0,
        ge=0.5,
        le=50.0,
        description="scene metadata per simulated second while no task's run is going on and no skill moves "
        "(between tasks, while the referee judges one): no monitor watches then, and perception is most of the cost",
    )
    sim_lockstep: bool = Field(
        True,
        description="with FB_SIM_REALTIME=0: the simulation waits for the brain at each frame and result (false: it "
        "runs free, as fast as it can, and the brain sees what it keeps up with)",
    )
    sim_lockstep_ahead: bool = Field(
        True,
        description="in lock-step: the simulation steps on to the next frame while the brain works on the last one, "
        "holding what it sends until that frame is acknowledged, and applies what the brain sent about a frame at the "
        "next one's tick (false: it waits at each frame, and applies it at that frame's tick)",
    )
    sim_lockstep_timeout_s: float = Field(
        10.0,
        gt=0,
        description="with FB_SIM_REALTIME=0: wall seconds a lock-step member (perception, the executor) may take to "
        "acknowledge a frame or a result before the simulation goes on without it",
    )
    sim_width: int = Field(320, ge=64, le=1280)
    sim_height: int = Field(240, ge=48, le=960)
    known_objects: Path | None = Field(
        None, description="the file of objects perception can name (shared/known_objects.json's form); unset: that one"
    )
    http_host: str = "127.0.0.1"
    http_port: int = Field(8000, ge=1, le=65535)
    api_key: str | None = Field(
        None,
        min_length=16,
        description="the bearer key every gateway request that changes something needs; unset: loopback only",
    )
    referee_key: str | None = Field(
        None,
        min_length=16,
        description="the key robot-sim seals verdicts and injection labels with, and the gateway checks them with; "
        "unset: FB_DATA_DIR/referee.key (shared.bus.seal)",
    )
    sse_max_s: float = Field(
        300.0, gt=0, description="how long one event stream lasts at most (EventSource reconnects with Last-Event-ID)"
    )
    camera_sse_hz: float = Field(
        4.0, gt=0, le=30.0, description="the most camera frames per second GET /robots/{id}/camera pushes to a viewer"
    )
    task_result_grace_s: float = Field(
        60.0, gt=0, description="past FB_TASK_TIMEOUT_S, how long the gateway waits for a running task's result"
    )
    vlm_base_url: str | None = Field(None, description="OpenAI-compatible endpoint; unset: the offline planner")
    vlm_model: str = "gpt-4o"
    vlm_api_key: str | None = None
    expert_base_url: str | None = Field(None, description="the anomaly expert's LLM endpoint; unset: rules only")
    expert_model: str = "qwen2.5:1.5b"
    expert_api_key: str | None = None
    expert_timeout_s: float = Field(60.0, gt=0, description="the expert's model: its answer's time limit per attempt")
    expert_retries: int = Field(2, ge=0, le=10, description="the expert's model: retries after 429 / 5xx / timeouts")
    expert_max_tokens: int = Field(
        192, ge=16, description="the expert's model: its answer's length limit (a diagnosis of up to 6 steps: ~120)"
    )
    expert_response_format: Literal["auto", "json_schema", "json_object", "text"] = Field(
        "auto", description="the expert's model: auto asks for a diagnosis that fits its schema, falling back to text"
    )
    vlm: str | None = Field(None, description="replay:FILE answers from the VLM responses recorded in an MCAP")
    # The models' latency in simulated time (shared/latency.py): in lock-step the world goes on for it after each
    # answer. The cortex's defaults are GPT-4.1's published figures, the expert's the local model's measured speed.
    model_latency: Literal["modelled", "none"] = Field(
        "modelled",
        description="with FB_SIM_REALTIME=0: modelled, the simulated world goes on for each answer's modelled latency "
        "while the brain waits for it; none: it does not (an answer takes no simulated time)",
    )
    vlm_latency_fixed_s: float = Field(0.52, ge=0, description="the cortex's time to its first token (s)")
    vlm_latency_prompt_tok_per_s: float = Field(
        0.0, ge=0, description="the cortex's prompt tokens read a second; 0: within the fixed part"
    )
    vlm_latency_completion_tok_per_s: float = Field(89.0, ge=0, description="the cortex's tokens written a second")
    expert_latency_fixed_s: float = Field(0.0, ge=0, description="the expert's model: its fixed latency (s)")
    expert_latency_prompt_tok_per_s: float = Field(160.0, ge=0, description="the expert's model: tokens read a second")
    expert_latency_completion_tok_per_s: float = Field(
        40.0, ge=0, description="the expert's model: tokens written a second"
    )
    vlm_timeout_s: float = Field(60.0, gt=0)
    vlm_retries: int = Field(2, ge=0, le=10, description="retries after 429 / 5xx / timeouts")
    vlm_backoff_s: float = Field(0.5, ge=0, description="first retry's delay; doubles each time")
    vlm_max_tokens: int = Field(1024, ge=16)
    vlm_response_format: Literal["auto", "json_schema", "json_object", "text"] = Field(
        "auto", description="structured output: auto tries json_schema, falling back to text if refused"
    )
    vlm_images: Literal["auto", "on", "off"] = Field(
        "auto", description="the camera image in prompts: auto sends it until the endpoint refuses it (text-only)"
    )
    memory: Literal["on", "off"] = Field(
        "on", description="the hippocampus: context in prompts and reuse of stored programs (off: the ablation)"
    )
    skill_pool: Literal["on", "off"] = Field("on", description="promoted skills in prompts and programs")
    memory_prompt_tokens: int = Field(1500, ge=0, description="hard cap on the memory part of a prompt (tokens)")
    memory_summarize_s: float = Field(600.0, gt=0, description="how often memory merges near-identical templates")
    skill_promote_uses: int = Field(6, ge=1, description="runs a template needs before it becomes a skill")
    skill_promote_rate: float = Field(0.9, gt=0, le=1, description="share of those runs that must have passed")
    memory_lessons: int = Field(5, ge=0, le=50, description="approved lessons in a prompt, newest decision first")
    query_timeout_s: float = Field(10.0, gt=0)
    task_timeout_s: float = Field(300.0, gt=0, description="a task's time limit, planning and replans included")
    skill_timeout_s: float = Field(60.0, gt=0, description="one skill's time limit (wall time) before it is cancelled")
    heartbeat_s: float = Field(1.0, gt=0)
    bus_inbox: int = Field(100_000, ge=1, description="samples a subscription holds; past it the oldest is dropped")
    bus_inbox_bytes: int = Field(256 << 20, ge=1 << 20, description="payload bytes a subscription holds, likewise")
    bus_outbox: int = Field(10_000, ge=1, description="samples waiting to leave a service; past it publishing waits")
    bus_max_payload_bytes: int = Field(
        16 << 20, ge=64 << 10, description="a larger sample or query is malformed: counted and dropped"
    )
    bus_problem_log_s: float = Field(60.0, gt=0, description="each key's malformed samples are logged once per period")
    health_restarting_s: float = Field(
        60.0, gt=0, description="how long /health calls a service that was up and is gone `restarting`, then `down`"
    )
    log_level: str = "INFO"
    log_bus_rate: float = Field(
        20.0, ge=0, le=10_000, description="log lines per second a service publishes on fb/log/<service>; 0: none"
    )

    @field_validator("robot_id")
    @classmethod
    def _robot_id_is_key_chunk(cls, v: str) -> str:
        return chunk(v)

    @field_validator("instance")
    @classmethod
    def _instance_is_key_chunk(cls, v: str) -> str:
        return chunk(v) if v else v

    @field_validator("api_key", "zenoh_credentials", mode="before")
    @classmethod
    def _unset_if_blank(cls, v: object) -> object:
        return None if isinstance(v, str) and not v.strip() else v

    @field_validator("vlm_base_url", "expert_base_url")
    @classmethod
    def _url(cls, v: str | None) -> str | None:
        if v is None or not v.strip():
            return None
        if not v.startswith(("http://", "https://")):
            raise ValueError("must start with http:// or https://")
        return v.rstrip("/")

    @field_validator("log_level")
    @classmethod
    def _log_level(cls, v: str) -> str:
        # Checked here, not by logging.basicConfig later, so a typo stops the service with a clear message.
        if v.upper() not in ("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"):
            raise ValueError("must be one of DEBUG, INFO, WARNING, ERROR, CRITICAL")
        return v.upper()

    @field_validator("vlm")
    @classmethod
    def _vlm_backend(cls, v: str | None) -> str | None:
        if v is None or not v.strip():
            return None
        if not v.startswith("replay:") or not v.removeprefix("replay:").strip():
            raise ValueError("must be replay:FILE (a recording whose VLM answers to replay), or unset")
        return v

    @field_validator("zenoh_hub_id")
    @classmethod
    def _zid(cls, v: str) -> str:
        if not re.fullmatch(r"[0-9a-f]{1,32}", v) or not v.strip("0"):
            raise ValueError(f"{v!r} is not a Zenoh id: 1 to 32 lowercase hex digits, not all zeros")
        return v

    @field_validator("zenoh_connect", "zenoh_listen", "zenoh_uplink")
    @classmethod
    def _endpoints(cls, v: str, info: ValidationInfo) -> str:
        if info.field_name == "zenoh_uplink" and not v.strip():
            return v  # no uplink: this router is the hub
        for ep in v.split(","):
            if "/" not in ep.strip():
                raise ValueError(f"{ep!r} is not a Zenoh endpoint like tcp/127.0.0.1:7447")
        return v

    def endpoints(self, which: str = "connect") -> list[str]:
        raw = {"connect": self.zenoh_connect, "listen": self.zenoh_listen, "uplink": self.zenoh_uplink}[which]
        return [e.strip() for e in raw.split(",") if e.strip()]


def load_settings() -> Settings:
    """Read settings from the environment, or raise ConfigError naming each bad variable."""
    try:
        return Settings()
    except ValidationError as exc:
        problems = "; ".join(f"FB_{'_'.join(str(p) for p in err['loc']).upper()}: {err['msg']}" for err in exc.errors())
        raise ConfigError(f"invalid settings: {problems}") from None


def cortex_latency(settings: Settings) -> Latency:
    """The cortex's latency model (shared.latency) from the FB_VLM_LATENCY_* settings."""
    return Latency(
        settings.vlm_latency_fixed_s, settings.vlm_latency_prompt_tok_per_s, settings.vlm_latency_completion_tok_per_s
    )


def expert_latency(settings: Settings) -> Latency:
    """The anomaly expert's model's latency (shared.latency) from the FB_EXPERT_LATENCY_* settings."""
    return Latency(
        settings.expert_latency_fixed_s,
        settings.expert_latency_prompt_tok_per_s,
        settings.expert_latency_completion_tok_per_s,
    )
