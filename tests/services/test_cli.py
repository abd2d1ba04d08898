"""The `frankenbot` command line: info on a recording, and clear errors for a missing or broken file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from services.cli import main
from services.recorder.core import McapRecorder
from shared.bus import Envelope, Meta
from shared.messages import TaskEvent


def record(path: Path, n: int = 3, finish: bool = True) -> McapRecorder:
    rec = McapRecorder(path)
    for i in range(n):
        ev = TaskEvent(task_id="t1", kind="info", message=str(i))
        meta = Meta("executor/1", i, 1_000 + i, ev.schema_id())
        rec.write(Envelope(key="fb/task/t1/event", payload=ev.to_bytes(), meta=meta, received_ns=2_000_000_000 + i))
    if finish:
        rec.finish()
    return rec


def test_info_prints_the_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    record(path)
    assert main(["info", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["messages"] == 3 and out["channels"] == 1 and out["topics"] == {"fb/task/t1/event": 3}


@pytest.mark.parametrize("command", ["info", "replay"])
def test_missing_file_is_exit_code_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str) -> None:
    missing = tmp_path / "nope.mcap"
    assert main([command, str(missing)]) == 2
    err = capsys.readouterr().err
    assert "no such recording" in err and str(missing) in err


def test_a_directory_is_not_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(tmp_path)]) == 2
    assert "no such recording" in capsys.readouterr().err


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([])
    assert info.value.code == 2
    assert "usage" in capsys.readouterr().err


def broken_file(tmp_path: Path, kind: str) -> Path:
    if kind == "not mcap":
        path = tmp_path / "notes.mcap"
        path.write_text("not an mcap file\n")
        return path
    path = tmp_path / "live.mcap"
    rec = record(path, finish=False)
    rec.flush()
    cut = tmp_path / "cut.mcap"
    shutil.copy(path, cut)  # what a crash of the recorder leaves
    rec.finish()
    return cut


@pytest.mark.parametrize("kind", ["not mcap", "cut short"])
def test_info_on_a_broken_file_is_a_message(tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str) -> None:
    path = broken_file(tmp_path, kind)
    assert main(["info", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("frankenbot:") and str(path) in err
