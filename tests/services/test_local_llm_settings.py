"""FB_LOCAL_LLM: what `make up` and Cluster add for it (deploy/local_llm.py env), and the clear errors they give."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from deploy import local_llm
from services.cluster import REPO, Cluster


@pytest.fixture
def built(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(local_llm, "built", lambda: True)


def test_unset_starts_nothing() -> None:
    for value in ("", "0", "off", " OFF "):
        assert local_llm.role_env({"FB_LOCAL_LLM": value}) == {"FB_LOCAL_LLM_AUTOSTART": "false"}
    assert local_llm.role_env({}) == {"FB_LOCAL_LLM_AUTOSTART": "false"}


@pytest.mark.usefixtures("built")
@pytest.mark.parametrize(
    ("mode", "expert", "cortex"),
    [("1", True, False), ("expert", True, False), ("cortex", False, True), ("both", True, True)],
)
def test_each_part_asked_is_pointed_at_the_local_server(mode: str, expert: bool, cortex: bool) -> None:
    env = local_llm.role_env({"FB_LOCAL_LLM": mode, "FB_LOCAL_LLM_PORT": "9123"})
    assert env["FB_LOCAL_LLM_AUTOSTART"] == "true"
    url = "http://127.0.0.1:9123/v1"
    assert (env.get("FB_EXPERT_BASE_URL") == url, env.get("FB_EXPERT_MODEL") == local_llm.ALIAS) == (expert, expert)
    assert (env.get("FB_VLM_BASE_URL") == url, env.get("FB_VLM_MODEL") == local_llm.ALIAS) == (cortex, cortex)
    assert ("FB_VLM_IMAGES" in env) == cortex and env.get("FB_VLM_IMAGES", "off") == "off"  # it is text-only
    # One long attempt, no retries: a retried local generation only starts over on the same cores.
    assert (env.get("FB_EXPERT_TIMEOUT_S"), env.get("FB_EXPERT_RETRIES")) == (("180", "0") if expert else (None, None))
    assert env.get("FB_VLM_RETRIES") == ("0" if cortex else None)


@pytest.mark.usefixtures("built")
def test_the_callers_own_settings_are_kept_or_refused() -> None:
    env = local_llm.role_env({"FB_LOCAL_LLM": "cortex", "FB_VLM_IMAGES": "auto", "FB_VLM_RETRIES": "2"})
    assert (env["FB_VLM_IMAGES"], env["FB_VLM_RETRIES"]) == ("auto", "2")
    env = local_llm.role_env({"FB_LOCAL_LLM": "expert", "FB_EXPERT_TIMEOUT_S": "30", "FB_EXPERT_RETRIES": "1"})
    assert (env["FB_EXPERT_TIMEOUT_S"], env["FB_EXPERT_RETRIES"]) == ("30", "1")
    same = {"FB_LOCAL_LLM": "expert", "FB_EXPERT_BASE_URL": "http://127.0.0.1:8081/v1/"}
    assert local_llm.role_env(same)["FB_EXPERT_BASE_URL"] == "http://127.0.0.1:8081/v1"
    with pytest.raises(ValueError, match=r"but it is set to https://example\.org/v1: unset one"):
        local_llm.role_env({"FB_LOCAL_LLM": "1", "FB_EXPERT_BASE_URL": "https://example.org/v1"})
    with pytest.raises(ValueError, match="FB_VLM is set"):
        local_llm.role_env({"FB_LOCAL_LLM": "both", "FB_VLM": "replay:x.mcap"})


def test_a_bad_value_or_no_model_says_what_to_do(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="must be expert \\(or 1\\), cortex, both, or unset"):
        local_llm.role_env({"FB_LOCAL_LLM": "yes"})
    monkeypatch.setattr(local_llm, "built", lambda: False)
    with pytest.raises(ValueError, match="run `make local-llm` first"):
        local_llm.role_env({"FB_LOCAL_LLM": "expert"})


def test_make_up_s_command_prints_exports_or_exits_with_the_reason() -> None:
    def env_command(value: str) -> subprocess.CompletedProcess[str]:
        env = {**os.environ, "FB_LOCAL_LLM": value}
        cmd = [sys.executable, "deploy/local_llm.py", "env"]
        return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=60, check=False)

    ok = env_command("")
    assert (ok.returncode, ok.stdout) == (0, "export FB_LOCAL_LLM_AUTOSTART=false\n"), ok.stderr
    bad = env_command("sometimes")
    assert bad.returncode == 2 and bad.stdout == ""
    assert "make up: FB_LOCAL_LLM='sometimes': must be expert" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.usefixtures("built")
def test_a_cluster_runs_the_local_model_only_when_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FB_LOCAL_LLM", "both")  # the caller's own is not read
    plain = Cluster(tmp_path)
    assert plain.env["FB_LOCAL_LLM_AUTOSTART"] == "false" and not plain.local_llm_url
    assert "FB_EXPERT_BASE_URL" not in plain.env or plain.env["FB_EXPERT_BASE_URL"] == os.environ["FB_EXPERT_BASE_URL"]
    asked = Cluster(tmp_path, processes=("router", "anomaly-expert"), local_llm="expert")
    assert asked.env["FB_LOCAL_LLM_AUTOSTART"] == "true" and asked.processes[-1] == "local-llm"
    assert (
        asked.env["FB_EXPERT_BASE_URL"]
        == asked.local_llm_url
        == f"http://127.0.0.1:{asked.env['FB_LOCAL_LLM_PORT']}/v1"
    )
    assert "FB_VLM_BASE_URL" not in asked.env or asked.env["FB_VLM_BASE_URL"] == os.environ["FB_VLM_BASE_URL"]
