"""The benchmark runs a scene's program and reports its figures."""

from __future__ import annotations

from sim import bench


def test_bench_reports_one_scene(capsys) -> None:
    bench.main(["--scenes", "block_picking"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[1].split()[:2] == ["scene", "sim"]
    row = lines[2].split()
    assert row[0] == "block_picking" and row[-1] == "yes"
    steps_per_s, rtf_bare, rtf_full = float(row[2].replace(",", "")), float(row[3]), float(row[4])
    assert steps_per_s > 1000 and rtf_bare > rtf_full > 0


def test_bench_runs_without_the_camera_stream_as_the_tables_do(capsys) -> None:
    bench.main(["--scenes", "block_picking", "--rgbd-hz", "0"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert "RGB-D 0 Hz" in lines[0]
    row = lines[2].split()
    assert row[0] == "block_picking" and row[-1] == "yes"
    assert float(row[-2]) == 0.0 and float(row[-3]) > 0  # no RGB-D frame; perception's own frames only
