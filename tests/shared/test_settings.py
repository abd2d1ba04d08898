"""FB_* settings: defaults that work on one machine, env overrides, and a ConfigError naming each bad variable."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from shared.errors import ConfigError, FrankenBotError
from shared.settings import Settings, load_settings


@pytest.fixture(autouse=True)
def clean_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    for name in list(os.environ):
        if name.upper().startswith("FB_"):
            monkeypatch.delenv(name)
    return monkeypatch


def test_defaults() -> None:
    s = load_settings()
    assert s.zenoh_connect == "tcp/127.0.0.1:7447"
    assert s.endpoints() == ["tcp/127.0.0.1:7447"]
    assert s.endpoints("listen") == ["tcp/127.0.0.1:7447"]
    assert s.robot_id == "ur5e-1"
    assert s.instance == ""
    assert s.data_dir == Path("data")
    assert s.record_dir == Path("recordings")
    assert s.sim_realtime is True
    assert s.http_host == "127.0.0.1"
    assert s.http_port == 8000
    assert s.vlm_base_url is None
    assert s.vlm_model == "gpt-4o"
    assert s.vlm_api_key is None
    assert s.log_level == "INFO"


def test_settings_are_frozen() -> None:
    s = load_settings()
    with pytest.raises(ValueError):
        s.http_port = 1  # type: ignore[misc]


def test_env_overrides(clean_env: pytest.MonkeyPatch, tmp_path: Path) -> None:
    clean_env.setenv("FB_ZENOH_CONNECT", "tcp/10.0.0.2:7447, tcp/10.0.0.3:7448")
    clean_env.setenv("FB_DATA_DIR", str(tmp_path / "data"))
    clean_env.setenv("FB_RECORD_DIR", str(tmp_path / "rec"))
    clean_env.setenv("FB_SIM_REALTIME", "0")
    clean_env.setenv("FB_VLM_BASE_URL", "http://localhost:11434/v1/")
    clean_env.setenv("FB_VLM_MODEL", "qwen2.5-vl")
    clean_env.setenv("FB_VLM_API_KEY", "sk-test")
    clean_env.setenv("FB_ROBOT_ID", "ur5e-2")
    clean_env.setenv("FB_INSTANCE", "a1")
    clean_env.setenv("FB_HTTP_PORT", "8080")
    clean_env.setenv("FB_LOG_LEVEL", "debug")
    s = load_settings()
    assert s.endpoints("connect") == ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7448"]
    assert s.data_dir == tmp_path / "data"
    assert s.record_dir == tmp_path / "rec"
    assert s.sim_realtime is False
    assert s.vlm_base_url == "http://localhost:11434/v1"
    assert s.vlm_model == "qwen2.5-vl"
    assert s.vlm_api_key == "sk-test"
    assert s.robot_id == "ur5e-2"
    assert s.instance == "a1"
    assert s.http_port == 8080
    assert s.log_level == "DEBUG"


def test_empty_vlm_base_url_means_offline(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setenv("FB_VLM_BASE_URL", "  ")
    assert load_settings().vlm_base_url is None


def test_unrelated_variables_are_ignored(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setenv("FB_NOT_A_SETTING", "x")
    assert isinstance(load_settings(), Settings)


@pytest.mark.parametrize(
    ("var", "value"),
    [
        ("FB_HTTP_PORT", "abc"),
        ("FB_HTTP_PORT", "70000"),
        ("FB_VLM_BASE_URL", "ftp://x"),
        ("FB_ROBOT_ID", "a/b"),
        ("FB_ROBOT_ID", "*"),
        ("FB_ROBOT_ID", ""),
        ("FB_INSTANCE", "x y"),
        ("FB_RECORD_FLUSH_S", "0"),
        ("FB_RECORD_CHUNK_KB", "0"),
        ("FB_RECORD_ROLL_MB", "-1"),
        ("FB_RECORD_ROLL_S", "soon"),
        ("FB_SIM_REALTIME", "maybe"),
        ("FB_SIM_STATE_HZ", "1"),
        ("FB_QUERY_TIMEOUT_S", "0"),
        ("FB_ZENOH_CONNECT", "127.0.0.1"),
        ("FB_ZENOH_LISTEN", "localhost:7447"),
        ("FB_LOG_LEVEL", "LOUD"),
    ],
)
def test_invalid_values_name_the_variable(clean_env: pytest.MonkeyPatch, var: str, value: str) -> None:
    clean_env.setenv(var, value)
    with pytest.raises(ConfigError) as info:
        load_settings()
    assert isinstance(info.value, FrankenBotError)
    assert var in str(info.value)
    assert "Traceback" not in str(info.value)


def test_every_bad_variable_is_named(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setenv("FB_HTTP_PORT", "abc")
    clean_env.setenv("FB_ROBOT_ID", "a/b")
    with pytest.raises(ConfigError) as info:
        load_settings()
    assert "FB_HTTP_PORT" in str(info.value) and "FB_ROBOT_ID" in str(info.value)
