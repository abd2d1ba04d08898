"""The `frankenbot` command: summarize a recording, replay recordings on the bus, recover a cut recording."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path
from typing import Any

from services.recorder.replay import replay
from shared.bus import ZenohBus
from shared.errors import FrankenBotError
from shared.recording import recording_files, recover, recovered_path, summarize
from shared.settings import load_settings


async def _replay(args: argparse.Namespace) -> int:
    files = recording_files(args.paths)  # a missing file fails here, before the bus is opened
    settings = load_settings()
    bus = await ZenohBus.connect("replay", settings.endpoints("connect"), settings.zenoh_open_timeout_s)
    try:
        await asyncio.sleep(args.wait)  # let subscribers' interests reach the router before the first sample
        n = await replay(bus, files, args.topic or None, args.speed)
    finally:
        await bus.close()
    print(f"replayed {n} messages from {len(files)} file(s): {' '.join(str(f) for f in files)}")
    return 0


def _print(report: dict[str, Any]) -> None:
    print(json.dumps(report, indent=2))


def _info(args: argparse.Namespace) -> int:
    report = summarize(args.file)
    _print(report)
    if report["cut"] is not None:
        print(
            f"frankenbot: {args.file} is cut short ({report['cut']['reason']}); it is read up to its last "
            f"complete chunk, and `frankenbot recover {args.file}` writes a finished copy",
            file=sys.stderr,
        )
    return 0


def _recover(args: argparse.Namespace) -> int:
    out = args.output if args.output is not None else recovered_path(args.file)
    if out.resolve() == args.file.resolve():
        print("frankenbot: the output must be another file than the recording", file=sys.stderr)
        return 2
    _print(recover(args.file, out))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="frankenbot", description="FrankenBot tools")
    sub = parser.add_subparsers(dest="command", required=True)
    rp = sub.add_parser("replay", help="republish recordings on the bus")
    rp.add_argument(
        "paths", nargs="+", type=Path, metavar="PATH", help="recordings, or directories of them (in name order)"
    )
    rp.add_argument("--topic", action="append", help="key expression to replay (repeatable; default all)")
    rp.add_argument("--speed", type=float, default=1.0, help="1 = recorded timing, 0 = as fast as possible")
    rp.add_argument("--wait", type=float, default=0.5, help="seconds to wait after connecting")
    info = sub.add_parser("info", help="messages, channels, topics and time range of a recording; whether it was cut")
    info.add_argument("file", type=Path)
    rc = sub.add_parser("recover", help="write a finished copy of a recording cut short by a crash")
    rc.add_argument("file", type=Path)
    rc.add_argument("-o", "--output", type=Path, help="where to write it (default: FILE's name .recovered.mcap)")
    args = parser.parse_args(argv)
    for path in args.paths if args.command == "replay" else [args.file]:
        if not (path.is_file() or (args.command == "replay" and path.is_dir())):
            print(f"frankenbot: no such recording: {path}", file=sys.stderr)
            return 2
    if args.command == "replay" and args.speed < 0:
        print(f"frankenbot: --speed must be 0 or more, not {args.speed}", file=sys.stderr)
        return 2
    try:
        if args.command == "replay":
            return asyncio.run(_replay(args))
        if args.command == "recover":
            return _recover(args)
        return _info(args)
    except (FrankenBotError, OSError) as exc:  # OSError: an output folder that does not exist, a full disk
        print(f"frankenbot: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
