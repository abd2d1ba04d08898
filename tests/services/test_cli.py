"""The `frankenbot` command line: info on a recording (finished or cut), recover, and clear errors for a missing or
broken file."""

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


@pytest.mark.parametrize("command", ["info", "replay", "recover"])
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


def cut_file(tmp_path: Path) -> Path:
    path = tmp_path / "live.mcap"
    rec = record(path, finish=False)
    rec.flush()
    cut = tmp_path / "cut.mcap"
    shutil.copy(path, cut)  # what a crash of the recorder leaves
    rec.finish()
    return cut


def test_info_on_a_file_that_is_not_mcap_is_a_message(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("not an mcap file\n")
    assert main(["info", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("frankenbot:") and str(path) in err and "not an MCAP recording" in err


def test_info_reads_a_cut_file_and_says_it_is_cut(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = cut_file(tmp_path)
    assert main(["info", str(path)]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["finished"] is False and "no footer" in out["cut"]["reason"]
    assert out["messages"] == 3 and out["channels"] == 1 and out["topics"] == {"fb/task/t1/event": 3}
    assert out["start"] == "1970-01-01T00:00:02.000+00:00" and out["end"] is not None
    assert "cut short" in captured.err and f"frankenbot recover {path}" in captured.err


def test_recover_writes_a_finished_copy(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = cut_file(tmp_path)
    assert main(["recover", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    copy = tmp_path / "cut.recovered.mcap"
    assert out["file"] == str(copy) and out["finished"] is True and out["messages"] == 3
    assert out["source_cut"] is not None
    assert main(["info", str(copy)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["finished"] is True and info["messages"] == 3
    assert main(["recover", str(path)]) == 1  # it will not overwrite
    assert "exists already" in capsys.readouterr().err
    assert main(["recover", str(path), "-o", str(tmp_path / "named.mcap")]) == 0
    assert json.loads(capsys.readouterr().out)["messages"] == 3


def test_recover_refuses_bad_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = cut_file(tmp_path)
    assert main(["recover", str(path), "-o", str(path)]) == 2
    assert "another file" in capsys.readouterr().err
    assert main(["recover", str(path), "-o", str(tmp_path / "no" / "such" / "dir.mcap")]) == 1
    assert capsys.readouterr().err.startswith("frankenbot:")
    notes = tmp_path / "notes.mcap"
    notes.write_text("hello\n")
    assert main(["recover", str(notes), "-o", str(tmp_path / "out.mcap")]) == 1
    assert "not an MCAP recording" in capsys.readouterr().err
    assert not (tmp_path / "out.mcap").exists() and not (tmp_path / "out.mcap.part").exists()


def test_replay_refuses_a_negative_speed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = cut_file(tmp_path)
    assert main(["replay", str(path), "--speed", "-1"]) == 2
    assert "--speed" in capsys.readouterr().err
