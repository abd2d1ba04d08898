"""The fleet, measured: `python -m bench.fleet [--tasks 100] [--robots 3]`.

The same tasks (a mix of picks, stacks and drawers on held-out seeds, none naming a robot) are posted at once to a
cluster of `--robots` robots and then to one of a single robot, in the fast mode (lock-step, the modelled model
latency), on this machine's loopback; each run is followed until every task has ended. Figures:
  throughput   tasks that succeeded per simulated hour of the fleet (its makespan on the robots' clocks: the
               busiest robot's simulated seconds of work, since each robot keeps its own clock) and per wall hour;
  utilisation  each robot's share of the run's wall time during which it held a task (from picked up to result);
  allocation   the gateway's decision (the bids and the choice, `allocation.decided_ms`) p50 / p99, and POST /tasks
               as the client saw it (allocation, the scene's setup on the robot's simulator, the record) p50 / p99;
  lost         tasks posted that did not end (or whose POST was refused);
  run twice    tasks whose run more than one executor ended (task results of two robots in the recording), or that
               one executor ended twice.
  rtf          each robot's real-time factor while it held a task (its clock's seconds over the wall's).
The goals: allocation p99 <= 50 ms, 0 lost, 0 run twice.

`--netns` runs it on hosts of this machine (root: a brain host and a robot host per robot as network namespaces,
deploy/netns.py), and cuts robot host 2's link once half the tasks have ended, for 10 s: how long until its robot is
reported lost, until nothing allocated waits for it, and until it is back after the restore; then kills the brain
host's router, and times from its new start until every robot is connected again.

`--soak SECONDS` instead keeps `--robots` robots busy that long (a task posted whenever fewer than two per robot are
pending) and prints each process's memory at the start, after five minutes and at the end (and each minute), and the
task latency (POST to its end) in the first and the last five minutes.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import httpx

from bench.task_suite import EXAMPLES, HELD_OUT
from deploy.netns import OnHosts, why_not
from services.cluster import Cluster, programs
from shared.recording import read_recordings

MIX = ("block_picking", "block_stacking", "drawer_closing")
KEY = "the-fleet-bench-gateway-key-0123456789"  # the namespaced brain host's gateway listens beyond its loopback
TIMES = ("robot_s", "sim_s", "total_s", "modelled_s")  # of each task's timings, kept in the JSON


def task(i: int) -> dict[str, Any]:
    """The i-th task body: the mix in turn, each on its own held-out seed."""
    return {"instruction": EXAMPLES[MIX[i % len(MIX)]], "scene": {"name": MIX[i % len(MIX)], "seed": HELD_OUT + i}}


def tasks(n: int) -> list[dict[str, Any]]:
    return [task(i) for i in range(n)]


def pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def run(robots: int, bodies: list[dict[str, Any]], timeout_s: float, netns: bool = False) -> dict[str, Any]:
    """One run: on this machine's loopback (one host), or on namespaced hosts (deploy/netns.py: a brain host and a
    robot host per robot), where robot host 2's link is also cut once half the tasks have ended, and restored."""
    extra = tuple(f"ur5e-{i}" for i in range(2, robots + 1))
    cut: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="fb-fleet-") as tmp:
        hosts = OnHosts(Path(tmp), robots, KEY) if netns else None
        if hosts is not None:
            hosts.start()
            assert hosts.brain is not None
            brain = hosts.brain
        else:
            brain = Cluster(Path(tmp), robots=extra).start()
        http = httpx.Client(base_url=brain.url, timeout=30, headers={"Authorization": f"Bearer {KEY}"})
        try:
            brain.wait_healthy(timeout_s=240)
            want = {"ur5e-1", *extra}
            deadline = time.monotonic() + 120
            while {r["id"] for r in http.get("/robots").json() if r["connected"]} != want:
                if time.monotonic() > deadline:
                    raise SystemExit(f"the robots did not all announce themselves:\n{brain.log()}")
                time.sleep(0.2)
            ids, refused, post_ms = [], 0, []
            t0 = time.time()
            for body in bodies:
                s = time.perf_counter()
                resp = http.post("/tasks", json=body)
                post_ms.append(1000 * (time.perf_counter() - s))
                if resp.status_code == 202:
                    ids.append(resp.json()["id"])
                else:
                    refused += 1
                    print(f"  refused: {resp.status_code} {resp.text[:200]}")
            if hosts is not None and robots >= 2:
                cut = cut_and_restore(hosts, http, ids)
            records = []
            for task_id in ids:
                try:
                    records.append(brain.wait_task(task_id, timeout_s=max(1.0, t0 + timeout_s - time.time())))
                except AssertionError:
                    records.append(http.get(f"/tasks/{task_id}").json())
        finally:
            http.close()
            if hosts is not None:
                hosts.stop()
            else:
                brain.stop()
        ended = lambda t: t.startswith("fb/task/") and t.endswith("/result")  # noqa: E731
        results = read_recordings(brain.recordings(), topics=ended)
    ended_by: defaultdict[str, list[str]] = defaultdict(list)
    for m in results:
        r = m.json()
        ended_by[r["task_id"]].append(r["robot"])
    return {
        **summary(robots, records, refused, post_ms, ended_by),
        "hosts": "namespaced" if netns else "loopback",
        **cut,
    }


def cut_and_restore(hosts: OnHosts, http: httpx.Client, ids: list[str], down_s: float = 10.0) -> dict[str, float]:
    """Once half the tasks have ended, robot host 2's link is cut for `down_s`, then restored: how long until the
    gateway reports its robot lost, until no allocated task waits for it any more (allocated again, or taken over),
    and, after the restore, until it is back."""
    robot = "ur5e-2"

    def view() -> dict[str, Any]:
        return {r["id"]: r for r in http.get("/robots").json()}

    def watch(cond: Any, limit_s: float = 120.0) -> float:
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > limit_s:
                return float("nan")
            time.sleep(0.05)
        return round(time.monotonic() - t0, 2)

    ended = lambda: sum(http.get(f"/tasks/{t}").json()["status"] in ("succeeded", "failed") for t in ids)  # noqa: E731
    deadline = time.monotonic() + 1800
    while ended() < len(ids) // 2:
        if time.monotonic() > deadline:
            return {}  # half the tasks never ended: the run's own figures say what went wrong
        time.sleep(2.0)
    t_cut = time.monotonic()
    hosts.net.cut(2)
    lost_s = watch(lambda: view()[robot]["status"] == "lost")
    moved = watch(lambda: not view()[robot]["queue"])
    requeued_s = float("nan") if math.isnan(moved) else round(time.monotonic() - t_cut, 2)
    time.sleep(max(0.0, down_s - (time.monotonic() - t_cut)))
    hosts.net.restore(2)
    back_s = watch(lambda: view()[robot]["status"] != "lost")
    # The hub's router killed (supervisord starts it again): how long from its new start until every robot is
    # connected again, as the gateway sees it.
    assert hosts.brain is not None
    old = hosts.brain.kill("router")
    watch(lambda: hosts.brain is not None and hosts.brain.info("router")["pid"] not in (0, old), 60)
    t_up = time.monotonic()
    while True:  # the robot hosts' routers and every service join the new router (the gateway too)
        try:
            if all(r["connected"] for r in view().values()) and len(view()) == len(hosts.robot_hosts):
                break
        except httpx.HTTPError:
            pass
        if time.monotonic() - t_up > 120:
            break
        time.sleep(0.05)
    rejoined_s = round(time.monotonic() - t_up, 2)
    return {
        "cut_lost_s": lost_s,
        "cut_queue_moved_s": requeued_s,
        "restored_back_s": back_s,
        "hub_restart_all_back_s": rejoined_s,
    }


def summary(
    robots: int, records: list[dict[str, Any]], refused: int, post_ms: list[float], ended_by: dict[str, list[str]]
) -> dict[str, Any]:
    final = [r for r in records if r["status"] in ("succeeded", "failed", "cancelled")]
    ok = [r for r in final if r["status"] == "succeeded"]
    busy_sim: defaultdict[str, float] = defaultdict(float)
    busy_wall: defaultdict[str, float] = defaultdict(float)  # from picked up to result, on the wall clock
    for r in final:
        t = r["timings"]
        busy_sim[r["robot"]] += t.get("robot_s") or t.get("sim_s") or 0.0
        busy_wall[r["robot"]] += t.get("total_s") or 0.0
    starts = [r["timings"]["submitted_at"] for r in records]
    ends = [max(v for k, v in r["timings"].items() if k.endswith("_at")) for r in final]
    wall = (max(ends) - min(starts)) if ends else float("nan")
    sim_makespan = max(busy_sim.values()) if busy_sim else float("nan")
    decided = [r["allocation"]["decided_ms"] for r in records if (r.get("allocation") or {}).get("decided_ms")]
    twice = [t for t, by in ended_by.items() if len(by) > 1]
    return {
        "robots": robots,
        "tasks": len(records) + refused,
        "succeeded": len(ok),
        "failed": len([r for r in final if r["status"] == "failed"]),
        "lost": refused + len(records) - len(final),
        "run_twice": len(twice),
        "run_twice_ids": twice,
        "throughput_per_sim_hour": round(3600 * len(ok) / sim_makespan, 1) if sim_makespan else None,
        "throughput_per_wall_hour": round(3600 * len(ok) / wall, 1) if wall else None,
        "wall_s": round(wall, 1),
        "sim_makespan_s": round(sim_makespan, 1),
        "utilisation": {k: round(v / wall, 3) for k, v in sorted(busy_wall.items())},
        # each robot's real-time factor while it held a task: its clock's seconds over the wall's
        "rtf": {k: round(busy_sim[k] / v, 2) for k, v in sorted(busy_wall.items()) if v},
        "tasks_per_robot": dict(sorted(Counter(r["robot"] for r in records).items())),
        "allocation_ms_p50": round(pct(decided, 0.5), 2),
        "allocation_ms_p99": round(pct(decided, 0.99), 2),
        "post_ms_p50": round(pct(post_ms, 0.5), 1),
        "post_ms_p99": round(pct(post_ms, 0.99), 1),
        "failed_reasons": dict(Counter(r.get("reason", "")[:80] for r in final if r["status"] == "failed")),
        "per_task": [
            {
                "id": r["id"],
                "robot": r["robot"],
                "status": r["status"],
                "vlm_calls": r.get("vlm_calls"),
                **{k: round(v, 3) for k, v in r["timings"].items() if k in TIMES},
            }
            for r in records
        ],
    }


def rss_mb(pid: int) -> float:
    """A process's resident memory (MiB), from /proc (Linux); 0 once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def soak(robots: int, seconds: float) -> dict[str, Any]:
    """The fleet kept busy for `seconds`: a new task whenever fewer than two per robot are pending (the mix,
    held-out seeds in turn); each process's memory at the start and the end; task latency (POST to its end) in the
    first and the last five minutes (a fifth of the run, when shorter)."""
    extra = tuple(f"ur5e-{i}" for i in range(2, robots + 1))
    window = min(300.0, seconds / 5)
    with tempfile.TemporaryDirectory(prefix="fb-soak-") as tmp:
        cluster = Cluster(Path(tmp), robots=extra).start()
        try:
            cluster.wait_healthy(timeout_s=240)
            time.sleep(5)  # the robots' first announcements
            names = programs(cluster.config.read_text())
            memory = {n: [rss_mb(cluster.info(n)["pid"])] for n in names if cluster.info(n)["pid"]}
            http = httpx.Client(base_url=cluster.url, timeout=30)
            pending: dict[str, float] = {}
            ended: list[tuple[float, float, str]] = []  # (posted at, latency s, status)
            t0, i = time.monotonic(), 0
            sampled = t0
            while time.monotonic() - t0 < seconds:
                if time.monotonic() - sampled >= 60:  # each minute: warming up and growing tell apart
                    sampled = time.monotonic()
                    for n in memory:
                        memory[n].append(rss_mb(cluster.info(n)["pid"]))
                for task_id in list(pending):
                    rec = http.get(f"/tasks/{task_id}").json()
                    if rec["status"] in ("succeeded", "failed", "cancelled"):
                        ended.append((pending[task_id] - t0, time.monotonic() - pending[task_id], rec["status"]))
                        del pending[task_id]
                while len(pending) < 2 * robots:  # every robot busy, one more waiting for each
                    resp = http.post("/tasks", json=task(i))
                    i += 1
                    if resp.status_code == 202:
                        pending[resp.json()["id"]] = time.monotonic()
                time.sleep(0.5)
            for n in memory:
                memory[n].append(rss_mb(cluster.info(n)["pid"]))
            http.close()
        finally:
            cluster.stop()
    first = [lat for at, lat, _ in ended if at < window]
    last = [lat for at, lat, _ in ended if at >= seconds - window - 60]  # posted in the last window (and a minute)
    return {
        "robots": robots,
        "seconds": seconds,
        "tasks_ended": len(ended),
        "succeeded": sum(1 for *_, st in ended if st == "succeeded"),
        "memory_mb_start_end": {n: [round(vs[0], 1), round(vs[-1], 1)] for n, vs in sorted(memory.items())},
        # from the fifth minute (tasks have run: the first allocations are made) to the end
        "memory_mb_after_5_min_end": {
            n: [round(vs[min(5, len(vs) - 1)], 1), round(vs[-1], 1)] for n, vs in sorted(memory.items())
        },
        "memory_mb_each_minute": {n: [round(v, 1) for v in vs] for n, vs in sorted(memory.items())},
        "latency_s_first": {"n": len(first), "p50": round(pct(first, 0.5), 1), "p90": round(pct(first, 0.9), 1)},
        "latency_s_last": {"n": len(last), "p50": round(pct(last, 0.5), 1), "p90": round(pct(last, 0.9), 1)},
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", type=int, default=100)
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds for all the tasks of one run to end")
    ap.add_argument("--out", type=Path, help="also write the figures here as JSON")
    ap.add_argument("--only", action="store_true", help="--robots alone, not also one robot")
    ap.add_argument("--soak", type=float, metavar="SECONDS", help="instead: keep --robots busy this long (soak)")
    ap.add_argument(
        "--netns", action="store_true", help="on namespaced hosts (root), robot host 2's link cut halfway and restored"
    )
    args = ap.parse_args(argv)
    if args.soak:
        figures = soak(args.robots, args.soak)
        print(json.dumps(figures, indent=1))
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "soak.json").write_text(json.dumps(figures, indent=1) + "\n")
        return
    bodies = tasks(args.tasks)
    if args.netns and why_not():
        raise SystemExit(f"--netns: {why_not()}")
    rows = []
    for robots in (args.robots,) if args.only else dict.fromkeys((args.robots, 1)):
        print(f"{args.tasks} tasks over {robots} robot(s) {'on namespaced hosts' if args.netns else ''}...", flush=True)
        rows.append(run(robots, bodies, args.timeout, args.netns))
        print(json.dumps({k: v for k, v in rows[-1].items() if k != "per_task"}, indent=1), flush=True)
    print(
        f"\n{'robots':>6} {'ok':>5} {'lost':>4} {'twice':>5} {'/sim h':>8} {'/wall h':>8} {'alloc p50/p99 ms':>17} "
        f"{'POST p50/p99 ms':>16}  utilisation"
    )
    for r in rows:
        util = " ".join(f"{v:.2f}" for v in r["utilisation"].values())
        print(
            f"{r['robots']:>6} {r['succeeded']:>5} {r['lost']:>4} {r['run_twice']:>5} "
            f"{r['throughput_per_sim_hour']:>8} {r['throughput_per_wall_hour']:>8} "
            f"{r['allocation_ms_p50']:>8}/{r['allocation_ms_p99']:<8} "
            f"{r['post_ms_p50']:>7}/{r['post_ms_p99']:<8}  {util}"
        )
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / ("fleet-netns.json" if args.netns else "fleet.json")).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
