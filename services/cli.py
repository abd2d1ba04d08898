"""The `frankenbot` command: run a task and follow it, list, watch and cancel tasks, list the robots, the e-stop (over
the gateway's HTTP API); summarize a recording, replay recordings on the bus, recover a cut recording."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path
from typing import Any

from services import foxglove_layout
from services.console import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    STATUS_EXIT,
    Display,
    Gateway,
    GatewayError,
    Progress,
    Refused,
    gateway_url,
)
from services.recorder.replay import replay
from shared.bus import Role, ZenohBus
from shared.errors import FrankenBotError
from shared.recording import recording_files, recover, recovered_path, summarize
from shared.settings import load_settings


async def _replay(args: argparse.Namespace) -> int:
    files = recording_files(args.paths)  # a missing file fails here, before the bus is opened
    settings = load_settings()
    # A brain's bus: what a replay sends is what the brain may read (services/recorder/replay.py).
    bus = await ZenohBus.connect(
        "replay", settings.endpoints("connect"), settings.zenoh_open_timeout_s, role=Role.BRAIN
    )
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


def _layout(args: argparse.Namespace) -> int:
    """deploy/foxglove-layout.json fitted to the recording: its robot, its tasks' event topics."""
    topics = list(summarize(args.file)["topics"])
    text = json.dumps(foxglove_layout.fitted(foxglove_layout.load(), topics), indent=2) + "\n"
    if args.output is None:
        sys.stdout.write(text)
        return 0
    args.output.write_text(text)
    tasks = foxglove_layout.task_ids(topics)
    print(f"wrote {args.output}: {len(tasks)} task(s) in {args.file}" + (f", the last {tasks[-1]}" if tasks else ""))
    return 0


def _recover(args: argparse.Namespace) -> int:
    out = args.output if args.output is not None else recovered_path(args.file)
    if out.resolve() == args.file.resolve():
        print("frankenbot: the output must be another file than the recording", file=sys.stderr)
        return 2
    _print(recover(args.file, out))
    return 0


# --- tasks, over the gateway -------------------------------------------------------------------------------------
def _follow(gw: Gateway, task_id: str, quiet: bool) -> int:
    """Follow a task's events to its end with a live progress line; the exit code its status gives."""
    progress, display = Progress(task_id), Display(sys.stdout)
    try:
        for ev in gw.follow(task_id):
            note = progress.update(ev)
            if quiet:
                continue
            if note:
                display.note(note)
            display.live(progress.line())
    except KeyboardInterrupt:
        display.end()
        print(
            f"frankenbot: stopped following task {task_id}; it goes on (frankenbot watch {task_id}, "
            f"frankenbot cancel {task_id})",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    display.end()
    record = gw.request("GET", f"/tasks/{task_id}")
    status = str(record.get("status", progress.status))
    print(_summary(record))
    return STATUS_EXIT.get(status, EXIT_FAILED)


def _summary(rec: dict[str, Any]) -> str:
    """The task's last word: its status and reason, calls, anomalies by tier, time."""
    anomalies = rec.get("anomalies") or []
    tiers: dict[str, int] = {}
    for a in anomalies:
        tiers[str(a.get("tier", "?"))] = tiers.get(str(a.get("tier", "?")), 0) + 1
    by_tier = ", ".join(f"tier {t}: {n}" for t, n in sorted(tiers.items()))
    total = (rec.get("timings") or {}).get("total_s")
    parts = [
        f"task {rec.get('id')} {rec.get('status')}" + (f": {rec['reason']}" if rec.get("reason") else ""),
        f"VLM calls {rec.get('vlm_calls', 0)}",
        f"anomalies {len(anomalies)}" + (f" ({by_tier})" if by_tier else ""),
    ]
    if total is not None:
        parts.append(f"{float(total):.1f} s")
    return " | ".join(parts)


def _inject(text: str) -> dict[str, Any]:
    try:
        spec = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not JSON ({exc}): {text!r}") from None
    if not isinstance(spec, dict):
        raise argparse.ArgumentTypeError(f'an injection is a JSON object like {{"type": ..., "on": ...}}: {text!r}')
    return spec


def _run(gw: Gateway, args: argparse.Namespace) -> int:
    body: dict[str, Any] = {"instruction": args.instruction}
    if args.robot:
        body["robot"] = args.robot
    if args.scene:
        body["scene"] = {"name": args.scene, "seed": args.seed}
        if args.target:
            body["scene"]["target"] = args.target
    if args.inject:
        body["inject"] = args.inject
    accepted = gw.request("POST", "/tasks", body)
    task_id = str(accepted["id"])
    print(f"task {task_id} {accepted.get('status', 'queued')}: {args.instruction}", flush=True)
    return _follow(gw, task_id, args.quiet)


def _tasks(gw: Gateway, args: argparse.Namespace) -> int:
    tasks = gw.request("GET", "/tasks")
    if args.json:
        _print(tasks)
        return 0
    for t in tasks:
        print(f"{t['id']}  {t['status']:<9}  {t['instruction']}")
    if not tasks:
        print("no tasks yet (frankenbot run INSTRUCTION submits one)")
    return 0


def _robots(gw: Gateway, args: argparse.Namespace) -> int:
    robots = gw.request("GET", "/robots")
    if args.json:
        _print(robots)
        return 0
    for r in robots:
        queue = r.get("queue") or []
        parts = [f"{r['id']}  {r.get('status', '?'):<8}", f"task {r['task']}" if r.get("task") else "no task"]
        parts.append(f"{len(queue)} queued" if queue else "nothing queued")
        if r.get("scene"):
            parts.append(f"scene {r['scene']}")
        print("  ".join(parts[:1]) + "  " + ", ".join(parts[1:]))
    if not robots:
        print("no robot has announced itself yet")
    return 0


def _cancel(gw: Gateway, args: argparse.Namespace) -> int:
    rec = gw.request("DELETE", f"/tasks/{args.task}")
    print(_summary(rec))
    return 0


def _estop(gw: Gateway, args: argparse.Namespace) -> int:
    robots = [args.robot] if args.robot else [str(r["id"]) for r in gw.request("GET", "/robots")]
    if not robots:
        print("frankenbot: the gateway knows no robot yet: nothing to stop", file=sys.stderr)
        return EXIT_FAILED
    action = "release" if args.release else "estop"
    for robot in robots:
        reply = gw.request("POST", f"/robots/{robot}/{action}", {"reason": args.reason} if args.reason else None)
        engaged = bool((reply.get("estop") or {}).get("engaged"))
        print(f"{robot}: e-stop {'engaged' if engaged else 'released'}" + (f" ({args.reason})" if args.reason else ""))
    return 0


GATEWAY_COMMANDS = {
    "run": _run,
    "tasks": _tasks,
    "robots": _robots,
    "watch": lambda gw, args: _follow(gw, args.task, args.quiet),
    "cancel": _cancel,
    "estop": _estop,
}


def _gateway_command(args: argparse.Namespace) -> int:
    if args.command == "run" and args.seed is not None and not args.scene:
        print("frankenbot: --seed (and --target, --inject) need --scene", file=sys.stderr)
        return EXIT_USAGE
    if args.command == "run" and (args.target or args.inject) and not args.scene:
        print("frankenbot: --target and --inject need --scene", file=sys.stderr)
        return EXIT_USAGE
    if args.command == "run" and args.seed is None:
        args.seed = 0
    try:
        settings = load_settings()
    except FrankenBotError as exc:
        print(f"frankenbot: {exc}", file=sys.stderr)
        return EXIT_USAGE
    gw = Gateway(args.url or gateway_url(settings), settings.api_key)
    try:
        return int(GATEWAY_COMMANDS[args.command](gw, args))
    except Refused as exc:
        print(f"frankenbot: {exc}", file=sys.stderr)
        return exc.exit_code
    except GatewayError as exc:
        print(f"frankenbot: {exc}", file=sys.stderr)
        return exc.exit_code
    finally:
        gw.close()


def _add_gateway_commands(sub: Any) -> None:
    url = argparse.ArgumentParser(add_help=False)
    url.add_argument("--url", help="the gateway (default: http://FB_HTTP_HOST:FB_HTTP_PORT); FB_API_KEY is sent")
    follow = argparse.ArgumentParser(add_help=False)
    follow.add_argument("-q", "--quiet", action="store_true", help="no progress, only the last line")
    run = sub.add_parser(
        "run",
        parents=[url, follow],
        help="submit a task and follow it to its end",
        description="Submit a task and follow it with a live progress line (status, node, anomalies, VLM calls). "
        "Exit code: 0 succeeded, 1 failed, 3 cancelled, 4 no gateway, 5 refused by the gateway, 130 interrupted "
        "(the task goes on).",
    )
    run.add_argument("instruction", help='what the robot should do, e.g. "pick up the red block"')
    run.add_argument("--scene", help="the simulator's scene to load first, e.g. block_picking")
    run.add_argument("--seed", type=int, help="the scene's seed (default 0)")
    run.add_argument("--target", help="the object the scene's success predicate is about")
    run.add_argument("--robot", help="the robot's id (default: the one the gateway allocates)")
    run.add_argument(
        "--inject",
        type=_inject,
        action="append",
        metavar="JSON",
        help='an anomaly to inject (repeatable), e.g. {"type": "gripper_slip", "on": "lifted"}',
    )
    tasks = sub.add_parser("tasks", parents=[url], help="every task: id, status, instruction")
    tasks.add_argument("--json", action="store_true", help="as the gateway's JSON")
    robots = sub.add_parser("robots", parents=[url], help="every robot: its status, task, queue and scene")
    robots.add_argument("--json", action="store_true", help="as the gateway's JSON")
    watch = sub.add_parser("watch", parents=[url, follow], help="follow a task to its end (exit code as for run)")
    watch.add_argument("task", metavar="ID")
    cancel = sub.add_parser("cancel", parents=[url], help="cancel a queued or running task")
    cancel.add_argument("task", metavar="ID")
    estop = sub.add_parser("estop", parents=[url], help="the emergency stop: every robot, or --robot")
    estop.add_argument("--robot", help="only this robot")
    estop.add_argument("--reason", default="", help="why, for the log and the recording")
    estop.add_argument("--release", action="store_true", help="release it instead")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="frankenbot", description="FrankenBot tools")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_gateway_commands(sub)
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
    lay = sub.add_parser(
        "layout", help="the Foxglove layout of deploy/ for a recording (its robot, its tasks' event topics)"
    )
    lay.add_argument("file", type=Path)
    lay.add_argument("-o", "--output", type=Path, help="write it here (default: print it)")
    args = parser.parse_args(argv)
    if args.command in GATEWAY_COMMANDS:
        return _gateway_command(args)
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
        if args.command == "layout":
            return _layout(args)
        return _info(args)
    except (FrankenBotError, OSError) as exc:  # OSError: an output folder that does not exist, a full disk
        print(f"frankenbot: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
