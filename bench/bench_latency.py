#!/usr/bin/env python3
"""End-to-end latency of the closed loop: cloud stamp -> costmap -> the command that used it.

Runs ``roslaunch hdif demo.launch`` on the proving ground against the wall clock (lockstep:=false,
real_time_factor 1 by default: the simulator does not wait for the stack) with the shipped learned
model, once per thread setting, MPPI rollout threads (``mppi_controller/threads``) and torch's
intra-op threads (OMP_NUM_THREADS for the whole launch) both at N. A probe node records, per
message, the wall time at which it arrived:

- ``points``: each cloud (header stamp S, sim time);
- ``hdif/costmap``: each costmap; its header stamp is its newest cloud's, so it names S;
- ``cmd_vel``: every command.

Per cloud that a costmap was made from: cloud -> costmap = arrival of the costmap stamped S minus
arrival of cloud S; costmap -> command = first command arriving after that costmap; end to end is
their sum. Arrival at the probe stands in for arrival at the controller (same host, same
transport). Clouds the costmap node skipped (it maps every cloud but publishes at its own rate)
are counted, not timed. Load averages are printed beside the figures: the machine may be shared.

    source tools/env.sh && python3 bench/bench_latency.py [--seconds 40] [--threads 1,2]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
_STAMP = struct.Struct("<III")  # std_msgs/Header's seq, stamp.secs, stamp.nsecs: first on the wire


def _stamp(buff: bytes) -> float:
    _, s, ns = _STAMP.unpack_from(buff, 0)
    return s + 1e-9 * ns


def probe(out: str, seconds: float) -> int:
    """The recording node (run in its own process: one rospy node per master)."""
    import rospy

    rec = {"points": [], "costmap": [], "cmd": []}
    clock = time.monotonic
    last = [math.inf]  # arrival of the newest cloud

    def on_points(m):
        rec["points"].append((_stamp(m._buff), clock()))
        last[0] = clock()

    def on_costmap(m):
        rec["costmap"].append((_stamp(m._buff), clock()))

    def on_cmd(m):
        rec["cmd"].append(clock())

    rospy.init_node("latency_probe", anonymous=True, disable_signals=True)
    # AnyMsg: no deserialisation, the header stamp is read from the raw bytes.
    rospy.Subscriber("points", rospy.AnyMsg, on_points, queue_size=50, tcp_nodelay=True)
    rospy.Subscriber("hdif/costmap", rospy.AnyMsg, on_costmap, queue_size=50, tcp_nodelay=True)
    rospy.Subscriber("cmd_vel", rospy.AnyMsg, on_cmd, queue_size=200, tcp_nodelay=True)
    t_end = clock() + seconds
    # Until the simulator stops publishing (the drive's end) or the time budget is spent.
    while clock() < t_end and not rospy.is_shutdown() and clock() - last[0] < 5.0:
        time.sleep(0.2)
    Path(out).write_text(json.dumps(rec))
    rospy.signal_shutdown("done")
    return 0


def latencies(rec: dict) -> dict:
    """Per costmap'd cloud: (cloud -> costmap, costmap -> command, end to end) in seconds."""
    clouds = {round(s, 6): w for s, w in rec["points"]}
    cmds = np.sort(np.asarray(rec["cmd"], dtype=float))
    a, b = [], []
    for s, w_map in rec["costmap"]:
        w_cloud = clouds.get(round(s, 6))
        if w_cloud is None:  # stamped with a cloud the probe missed (before it subscribed)
            continue
        i = int(np.searchsorted(cmds, w_map, side="right"))
        if i == len(cmds):
            continue
        a.append(w_map - w_cloud)
        b.append(cmds[i] - w_map)
    a, b = np.asarray(a), np.asarray(b)
    return {
        "cloud_to_costmap": a,
        "costmap_to_cmd": b,
        "end_to_end": a + b,
        "clouds": len(rec["points"]),
        "costmaps": len(rec["costmap"]),
        "cmds": len(cmds),
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def run_config(threads: int, seconds: float, rtf: float, course: str, model: str, work: Path) -> dict:
    port = _free_port()
    overrides = work / f"threads{threads}.yaml"
    overrides.write_text(f"mppi_controller: {{threads: {threads}}}\n")
    env = dict(
        os.environ,
        ROS_MASTER_URI=f"http://localhost:{port}",
        PYTHONUNBUFFERED="1",
        OMP_NUM_THREADS=str(threads),
        MKL_NUM_THREADS=str(threads),
    )
    cmd = [
        "roslaunch",
        "-p",
        str(port),
        "hdif",
        "demo.launch",
        f"course:={course}",
        f"model:={model}",
        "lockstep:=false",
        f"real_time_factor:={rtf}",
        f"max_time:={seconds:.0f}",
        "exit_when_done:=true",
        f"result_file:={work / f'threads{threads}.result.json'}",
        f"overrides:={overrides}",
    ]
    log = work / f"threads{threads}.log"
    rec_file = work / f"threads{threads}.probe.json"
    with open(log, "w") as f:
        launch = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        try:
            time.sleep(3.0)  # the master first: the probe's init_node waits for it anyway
            budget = seconds / rtf + 90.0  # start-up (model load) + the drive at rtf
            p = subprocess.run(
                [sys.executable, __file__, "--probe", str(rec_file), "--probe-seconds", str(budget)],
                env=env,
                timeout=budget + 60,
                stdout=f,
                stderr=subprocess.STDOUT,
            )
            launch.wait(timeout=60)
        finally:
            if launch.poll() is None:
                os.killpg(launch.pid, signal.SIGINT)
                try:
                    launch.wait(30)
                except subprocess.TimeoutExpired:
                    os.killpg(launch.pid, signal.SIGKILL)
    if p.returncode != 0 or not rec_file.exists():
        raise RuntimeError(f"bench_latency: threads={threads}: probe failed; log {log}")
    res = latencies(json.loads(rec_file.read_text()))
    res["load"] = os.getloadavg()
    return res


def _ms(a, q):
    return f"{1e3 * np.percentile(a, q):7.1f}" if len(a) else "    n/a"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per run")
    ap.add_argument("--threads", default="1,2", help="comma list of thread counts (MPPI and torch together)")
    ap.add_argument("--real-time-factor", type=float, default=1.0)
    ap.add_argument("--course", default="proving_ground")
    ap.add_argument("--model", default=str(ROOT / "models" / "dense_sim_atv"))
    ap.add_argument("--keep", default=None, help="folder for logs and raw records (default: a temporary one)")
    ap.add_argument("--probe", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--probe-seconds", type=float, default=0.0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.probe:
        return probe(a.probe, a.probe_seconds)
    try:
        threads = [int(t) for t in a.threads.split(",") if t.strip()]
    except ValueError:
        print(f"bench_latency: --threads must be a comma list of integers, got {a.threads!r}", file=sys.stderr)
        return 2
    if not threads or min(threads) < 1 or a.seconds <= 0 or a.real_time_factor <= 0:
        print("bench_latency: --threads >= 1, --seconds > 0 and --real-time-factor > 0", file=sys.stderr)
        return 2
    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bench_latency-"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in threads:
        load0 = os.getloadavg()
        r = run_config(n, a.seconds, a.real_time_factor, a.course, a.model, work)
        rows.append((n, load0, r))
    print(
        f"bench_latency: {a.course}, {a.seconds:g} simulated s per run at real_time_factor {a.real_time_factor:g} "
        f"(not lock-step), model {Path(a.model).name}; {os.cpu_count()} CPUs; ms of wall time"
    )
    print(
        "  threads  clouds costmaps  cloud->costmap p50/p99   costmap->cmd p50/p99   end-to-end p50/p99   "
        "load 1-min before/after"
    )
    for n, load0, r in rows:
        print(
            f"  {n:7d}  {r['clouds']:6d} {len(r['end_to_end']):8d}  {_ms(r['cloud_to_costmap'], 50)} "
            f"{_ms(r['cloud_to_costmap'], 99)}      {_ms(r['costmap_to_cmd'], 50)} {_ms(r['costmap_to_cmd'], 99)}"
            f"     {_ms(r['end_to_end'], 50)} {_ms(r['end_to_end'], 99)}   {load0[0]:5.2f} / {r['load'][0]:5.2f}"
        )
    print(f"  logs and raw records: {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
