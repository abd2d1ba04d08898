"""deploy/supervisord.conf as supervisord reads it: the one list of the processes, each restarted when it dies, backed
off when it crash-loops, stopped with its process group; and the subset of it that Cluster runs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from supervisor.datatypes import RestartUnconditionally
from supervisor.options import ServerOptions

from deploy import hosts
from services.cluster import CONFIG, OPTIONAL, PROCESSES, config_subset, priorities, programs, with_robots


def realized(path: Path, data_dir: Path, monkeypatch: pytest.MonkeyPatch, local_llm: str = "false") -> ServerOptions:
    """supervisord's own reading of a config file, with FB_DATA_DIR and FB_LOCAL_LLM_AUTOSTART set as the Makefile
    and Cluster set them."""
    monkeypatch.setenv("FB_DATA_DIR", str(data_dir))
    monkeypatch.setenv("FB_LOCAL_LLM_AUTOSTART", local_llm)
    options = ServerOptions()
    options.realize(args=["-c", str(path)])
    return options


def processes(options: ServerOptions) -> dict[str, Any]:
    return {p.name: p for group in options.process_group_configs for p in group.process_configs}


def test_every_process_is_supervised_alike(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    options = realized(CONFIG, tmp_path, monkeypatch)
    procs = processes(options)
    assert set(procs) == {*PROCESSES, *OPTIONAL} and sorted(programs(CONFIG.read_text())) == sorted(procs)
    for name, p in procs.items():
        if name in PROCESSES:
            assert p.command == f".venv/bin/python -m services.{name.replace('-', '_')}"
        assert p.autostart == (name in PROCESSES) and p.autorestart is RestartUnconditionally, name
        assert p.startsecs >= 1 and p.startretries >= 3, name  # a crash loop backs off, then gives up
        assert p.stopasgroup and p.killasgroup and p.stopwaitsecs >= 5, name
        assert p.stdout_logfile == "/dev/stdout" and p.stdout_logfile_maxbytes == 0 and p.redirect_stderr, name
    # The router first and last; the recorder stops after the services, so it records them to the end.
    # The local model before the services that ask it, and after them when stopping.
    order = sorted(procs, key=lambda n: procs[n].priority)
    assert order[0] == "router" and order[1] == "recorder" and order[2] == "local-llm" and order[-1] == "gateway"
    assert options.nodaemon  # in the foreground: Ctrl-C on `make up` reaches it
    assert options.logfile == str(tmp_path / "supervisord.log")
    [server] = options.server_configs
    assert server["file"] == str(tmp_path / "supervisord.sock") and server["chmod"] == 0o700


def test_the_local_model_starts_when_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """FB_LOCAL_LLM_AUTOSTART (`make up` derives it from FB_LOCAL_LLM) starts it; it runs the server of
    deploy/local_llm.py, which refuses to start when no model is built."""
    procs = processes(realized(CONFIG, tmp_path, monkeypatch, local_llm="true"))
    assert procs["local-llm"].autostart and procs["local-llm"].command == ".venv/bin/python deploy/local_llm.py serve"
    assert all(p.autostart for p in procs.values())


def test_the_caller_s_environment_reaches_the_services(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A process inherits supervisord's environment, so every FB_* of the caller reaches it; the config adds only
    unbuffered output (the processes' lines reach the terminal as they are written) and sets no FB_* of its own."""
    procs = processes(realized(CONFIG, tmp_path, monkeypatch))
    assert all(p.environment == {"PYTHONUNBUFFERED": "1"} for p in procs.values())


def test_a_subset_keeps_the_named_programs_and_everything_else(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sub = tmp_path / "supervisord.conf"
    sub.write_text(config_subset(CONFIG.read_text(), ("router", "memory", "gateway")))
    options = realized(sub, tmp_path, monkeypatch)
    assert set(processes(options)) == {"router", "memory", "gateway"}
    full = processes(realized(CONFIG, tmp_path, monkeypatch))
    assert processes(options)["memory"].startretries == full["memory"].startretries
    with pytest.raises(ValueError, match="no program routr"):
        config_subset(CONFIG.read_text(), ("routr",))


def test_a_fleet_adds_a_robot_sim_a_perception_and_an_executor_per_robot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fleet = tmp_path / "supervisord.conf"
    fleet.write_text(with_robots(CONFIG.read_text(), ("ur5e-2", "ur5e-3")))
    got = processes(realized(fleet, tmp_path, monkeypatch))
    assert set(got) == {
        *PROCESSES,
        *OPTIONAL,
        "robot-sim-ur5e-2",
        "perception-ur5e-2",
        "executor-ur5e-2",
        "robot-sim-ur5e-3",
        "perception-ur5e-3",
        "executor-ur5e-3",
    }
    expected = {**(got["executor"].environment or {}), "FB_ROBOT_ID": "ur5e-3", "FB_INSTANCE": "ur5e-3"}
    assert got["executor-ur5e-3"].environment == expected
    assert got["robot-sim-ur5e-2"].command == got["robot-sim"].command and "FB_ROBOT_ID" not in (
        got["robot-sim"].environment or {}
    )
    assert got["executor-ur5e-2"].autorestart == got["executor"].autorestart


def test_make_up_runs_fb_robots_robots(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert hosts.config(1, tmp_path, "ur5e-1") == CONFIG  # one robot: the one list itself
    path = hosts.config(3, tmp_path, "ur5e-1")
    got = processes(realized(path, tmp_path, monkeypatch))
    extra = {f"{p}-{r}" for r in ("ur5e-2", "ur5e-3") for p in ("robot-sim", "perception", "executor")}
    assert set(got) == {*PROCESSES, *OPTIONAL, *extra}
    assert hosts.robot_ids("ur5e-1", 3) == ["ur5e-1", "ur5e-2", "ur5e-3"]
    assert hosts.robot_ids("cell-a", 2) == ["cell-a", "cell-a-2"]
    for bad in ("three", "0", "17"):
        with pytest.raises(SystemExit, match="FB_ROBOTS"):
            hosts.count(bad)
    assert hosts.count(None) == hosts.count("") == 1


def test_the_priorities_a_test_cluster_stops_by_are_supervisords_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Cluster.stop stops each priority's processes together, highest first: read as supervisord reads them."""
    fleet = tmp_path / "supervisord.conf"
    fleet.write_text(with_robots(CONFIG.read_text(), ("ur5e-2",)))
    got = processes(realized(fleet, tmp_path, monkeypatch))
    assert priorities(fleet.read_text()) == {name: p.priority for name, p in got.items()}
    assert priorities("[program:a]\ncommand=true\n") == {"a": 999}  # supervisord's default
