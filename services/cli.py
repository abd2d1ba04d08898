"""The `frankenbot` command: replay a recording, or summarize one."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path

from services.recorder.replay import replay
from shared.bus import ZenohBus
from shared.errors import FrankenBotError
from shared.recording import summarize
from shared.settings import load_settings


async def _replay(args: argparse.Namespace) -> int:
    settings = load_settings()
    bus = await ZenohBus.connect("replay", settings.endpoints("connect"), settings.zenoh_open_timeout_s)
    try:
        await asyncio.sleep(args.wait)  # let subscribers' interests reach the router before the first sample
        n = await replay(bus, args.file, args.topic or None, args.speed)
    finally:
        await bus.close()
    print(f"replayed {n} messages from {args.file}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="frankenbot", description="FrankenBot tools")
    sub = parser.add_subparsers(dest="command", required=True)
    rp = sub.add_parser("replay", help="republish a recording on the bus")
    rp.add_argument("file", type=Path)
    rp.add_argument("--topic", action="append", help="key expression to replay (repeatable; default all)")
    rp.add_argument("--speed", type=float, default=1.0, help="1 = recorded timing, 0 = as fast as possible")
    rp.add_argument("--wait", type=float, default=0.5, help="seconds to wait after connecting")
    info = sub.add_parser("info", help="messages, channels and topics of a recording")
    info.add_argument("file", type=Path)
    args = parser.parse_args(argv)
    if not args.file.is_file():
        print(f"frankenbot: no such recording: {args.file}", file=sys.stderr)
        return 2
    try:
        if args.command == "replay":
            return asyncio.run(_replay(args))
        print(json.dumps(summarize(args.file), indent=2))
        return 0
    except (FrankenBotError, ValueError) as exc:
        print(f"frankenbot: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
