#!/usr/bin/env python3
"""Soak test: the closed loop on a long course for a long simulated time, with faults on a schedule.

    python3 tools/soak.py --sim-minutes 30 --course proving_ground --out /tmp/soak
    (source tools/env.sh first; docs/reliability.md has the figures)

It starts its own ROS master (a free port, so it does not meet other runs), the demo stack against
the wall clock (``demo.launch lockstep:=false``: a killed node must not freeze simulated time), and
then, every ``--fault-every`` simulated seconds after the warm-up (``--warmup`` simulated seconds,
and with ``--warmup-until`` until sim_node's state says its caches are full or a lap is driven),
one fault in turn:

- ``costmap_node``: SIGKILL, restarted ``--down`` s later with the same launch arguments;
- ``manager``: SIGKILL of the nodelet manager (and the controller's loader), restarted likewise;
- ``odom_gap``: sim_node withholds odometry for ``--down`` s (``hdif/sim/odom_gap``).

Recorded: RSS and CPU of every node process (from /proc, every ``--sample`` wall s), the
controller's reported costmap age, gaps between commands, and for each fault the time from the
fault to the first zero command (for the manager, which publishes the commands, sim_node's command
timeout stops the vehicle; the vehicle's speed is reported instead) and from the restart to the
first moving command. Times are ROS (simulated) seconds unless marked wall. The result is a JSON
file and a table; the exit status is 1 if a pass criterion failed (see ``criteria``).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import xmlrpc.client
from pathlib import Path

log = logging.getLogger("soak")
ROOT = Path(__file__).resolve().parents[1]
NODES = ("/costmap_node", "/hdif_manager", "/sim_node")
STOP_WITHIN_S = 0.5  # a fault must be followed by a zero command within this (simulated) time
RSS_GROWTH_MAX = 0.05  # after warm-up


WARMUP_STATES = ("tiles-full", "laps", "distance")


def parse_warmup_until(text: str) -> tuple:
    """``--warmup-until``: comma-separated states that must all hold before the warm-up ends,
    ``tiles-full`` (sim_node's tile cache holds its maximum), ``laps:N`` (N laps of the route
    driven) and ``distance:M`` (M metres driven); returns ((name, value or None), ...). An empty
    text is no state (the warm-up is --warmup alone). ValueError with the offending item."""
    out = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        name, sep, value = item.partition(":")
        if name not in WARMUP_STATES:
            raise ValueError(f"unknown warm-up state {item!r} (one of tiles-full, laps:N, distance:M)")
        if name == "tiles-full":
            if sep:
                raise ValueError(f"tiles-full takes no value: {item!r}")
            out.append((name, None))
            continue
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"{name} needs a number: {item!r}") from None
        if not (v > 0 and v < float("inf")):
            raise ValueError(f"{name} must be > 0 and finite: {item!r}")
        out.append((name, v))
    return tuple(out)


def lap_length_m(route, near: float = 0.25) -> float | None:
    """The length along ``route`` [(x, y)] of one lap of a loop driven again and again: to the
    first point where its distance from the start has a local minimum below ``near`` times the
    farthest it has been (a smoothed route cuts the start's corner, so it need not pass through
    the start itself); None for a route that never comes back."""
    import numpy as np

    r = np.asarray(route, dtype=np.float64).reshape(-1, 2)
    if len(r) < 3:
        return None
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(r, axis=0).T))])
    d = np.hypot(*(r - r[0]).T)
    far = np.maximum.accumulate(d)
    nxt = np.append(d[1:], np.inf)  # the last point is a minimum when the route ends coming back
    back = np.flatnonzero((d[1:] <= d[:-1]) & (d[1:] < nxt[1:]) & (d[1:] < near * far[1:])) + 1
    return float(along[back[0]]) if len(back) else None


def warmup_met(states, sim_state, elapsed_s: float, warmup_s: float, lap_m: float | None) -> bool:
    """Whether the warm-up is over: ``warmup_s`` simulated s since the start and every state of
    ``states`` (:func:`parse_warmup_until`) held by ``sim_state`` (sim_node's latest score: its
    ``distance_m`` and ``world`` caches; None: none yet, so no state holds). ``lap_m``: the
    route's lap (:func:`lap_length_m`), needed for ``laps``."""
    if elapsed_s < warmup_s:
        return False
    for name, v in states:
        if sim_state is None:
            return False
        if name == "tiles-full":
            w = sim_state.get("world") or {}
            if not (w.get("tiles_max") and w.get("tiles_cached", 0) >= w["tiles_max"]):
                return False
        elif name == "distance" and not sim_state.get("distance_m", 0.0) >= v:
            return False
        elif name == "laps" and not (lap_m and sim_state.get("distance_m", 0.0) >= v * lap_m):
            return False
    return True


def warmup_end(samples, states, t_start: float, warmup_s: float, lap_m: float | None):
    """The simulated time of the first sample [{"t", "sim_state"}] at which :func:`warmup_met`
    holds (the warm-up's end), None if none does."""
    for row in samples:
        if warmup_met(states, row.get("sim_state"), row["t"] - t_start, warmup_s, lap_m):
            return row["t"]
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Stack:
    """The processes this run started (and only those): the master, the demo launch, restarts."""

    def __init__(self, args, env, logdir: Path):
        self.args, self.env, self.logdir = args, env, logdir
        self.procs: list[subprocess.Popen] = []
        self.model = str(ROOT / "models" / "dense_sim_atv")
        common = [f"robot:={args.robot}", f"resolution:={args.resolution}", "output:=log"]
        self.demo_args = [
            "hdif",
            "demo.launch",
            "lockstep:=false",
            f"real_time_factor:={args.rtf}",
            f"course:={args.course}",
            f"max_time:={args.sim_minutes * 60 + 30}",
            f"model:={self.model}",
            "exit_when_done:=true",
            f"lethal_height:={args.lethal_height}",
            f"sim_presize_windows:={'true' if args.presize_windows else 'false'}",
            *common,
        ]
        self.costmap_args = [
            "hdif",
            "costmap.launch",
            f"model:={self.model}",
            f"resolution:={args.resolution}",
            "output:=log",
        ]
        self.manager_args = [
            "hdif",
            "hdif.launch",
            "with_costmap:=false",
            f"lethal_height:={args.lethal_height}",
            *common,
        ]

    def spawn(self, cmd, name):
        out = open(self.logdir / f"{name}.log", "ab")
        p = subprocess.Popen(cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append(p)
        return p

    def start(self, port):
        self.spawn(["roscore", "-p", str(port)], "roscore")
        self.spawn(["roslaunch", "--wait", *self.demo_args], "demo")

    def restart(self, which):
        self.spawn(
            ["roslaunch", *(self.costmap_args if which == "costmap_node" else self.manager_args)],
            f"restart_{which}_{len(self.procs)}",
        )

    def stop(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)  # its own session: roslaunch and its children
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 20
        for p in reversed(self.procs):
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def node_pid(name: str):
    import rosgraph

    try:
        uri = rosgraph.Master("/soak").lookupNode(name)
        code, _, pid = xmlrpc.client.ServerProxy(uri).getPid("/soak")
        return int(pid) if code == 1 else None
    except Exception:  # noqa: BLE001 (a node that is down or going down: no pid)
        return None


def proc_sample(pid: int):
    """(RSS MiB, CPU seconds) of a process, None if it is gone."""
    try:
        rss = next(int(line.split()[1]) for line in open(f"/proc/{pid}/status") if line.startswith("VmRSS:"))
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        return rss / 1024.0, cpu
    except (OSError, StopIteration, ValueError, IndexError):
        return None


SMAPS_KINDS = ("heap", "anon", "shmem", "file", "other")


def smaps_kind(path: str) -> str:
    """The kind of a mapping from the path in its /proc/PID/smaps header: ``heap`` (the brk heap:
    glibc's main arena), ``anon`` (private anonymous: thread arenas, mmapped blocks, numpy and
    torch buffers, sim_node's world windows), ``shmem`` (shared anonymous or shared memory: it has
    a path, /dev/zero (deleted), /dev/shm/..., memfd:..., but is no file on disk), ``file``
    (libraries and other mapped files), ``other`` (stacks, vdso)."""
    if path == "[heap]":
        return "heap"
    if not path or path.startswith("[anon:"):
        return "anon"
    if path.startswith(("/dev/zero", "/dev/shm/", "/memfd:", "/SYSV")):
        return "shmem"
    return "other" if path.startswith("[") else "file"


def smaps_split(pid: int):
    """RSS MiB by kind of mapping (:func:`smaps_kind`) from /proc/PID/smaps: tells allocator
    high-water in the heap from buffers that grow; None if the process is gone."""
    out = dict.fromkeys(SMAPS_KINDS, 0)
    kind = "other"
    try:
        with open(f"/proc/{pid}/smaps") as f:
            for line in f:
                head = line.split(None, 5)
                if head and not head[0].endswith(":"):  # a mapping's header: address perms offset dev inode [path]
                    kind = smaps_kind(head[5].strip() if len(head) > 5 else "")
                elif head and head[0] == "Rss:":
                    out[kind] += int(head[1])
    except (OSError, ValueError, IndexError):
        return None
    return {k: v / 1024.0 for k, v in out.items()}


class Recorder:
    def __init__(self):
        import rospy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from std_msgs.msg import String

        from hdif.ros.conversions import GridMapFast

        self.rospy = rospy
        self.lock = threading.Lock()
        self.cmds = []  # (ros t, v)
        self.costmaps = []  # ros t of arrival
        self.odom = []  # (ros t, speed) ground truth
        self.costmap_age = []  # (ros t, age) from the controller's diagnostics
        rospy.Subscriber("cmd_vel", Twist, self.on_cmd, queue_size=100)
        rospy.Subscriber("hdif/costmap", GridMapFast, self.on_costmap, queue_size=2, buff_size=2**26)
        rospy.Subscriber("hdif/ground_truth/odom", Odometry, self.on_truth, queue_size=100)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diag, queue_size=20)
        self.sim_state = None  # sim_node's latest score (distance driven, the world's caches)
        rospy.Subscriber("hdif/sim/score", String, self.on_score, queue_size=2)

    def on_score(self, m):
        try:
            state = json.loads(m.data)
        except ValueError:
            return
        if isinstance(state, dict):
            with self.lock:
                self.sim_state = {"distance_m": state.get("distance_m"), "world": state.get("world")}

    def now(self):
        return self.rospy.get_rostime().to_sec()

    def on_cmd(self, m):
        with self.lock:
            self.cmds.append((self.now(), m.linear.x))

    def on_costmap(self, _m):
        with self.lock:
            self.costmaps.append(self.now())

    def on_truth(self, m):
        with self.lock:
            self.odom.append((self.now(), m.twist.twist.linear.x))

    def on_diag(self, m):
        for st in m.status:
            if "MPPI controller" in st.name:
                for kv in st.values:
                    if kv.key == "costmap age [s]":
                        try:
                            with self.lock:
                                self.costmap_age.append((self.now(), float(kv.value)))
                        except ValueError:
                            pass

    def first_cmd(self, t0, pred, t1=float("inf")):
        with self.lock:
            return next((t for t, v in self.cmds if t0 <= t <= t1 and pred(v)), None)

    def speed_at(self, t):
        with self.lock:
            before = [v for s, v in self.odom if s <= t]
        return before[-1] if before else float("nan")


def sleep_sim(rec, until, stack):
    while rec.now() < until:
        if stack.procs[1].poll() is not None:
            raise RuntimeError("the demo launch ended early (see its log)")
        time.sleep(0.05)


def connect_to_master() -> None:
    """Set /use_sim_time once the master answers (up to 120 s) and start this process's node."""
    import rospy

    deadline = time.monotonic() + 120
    while True:
        try:
            rospy.set_param("/use_sim_time", True)
            break
        except Exception:  # noqa: BLE001 (the master is still starting)
            if time.monotonic() > deadline:
                raise RuntimeError("no ROS master") from None
            time.sleep(0.5)
    rospy.init_node("soak", disable_signals=True)
    log.disabled = False  # rospy's logging setup disables the loggers that existed before it


def wait_for_stack(rec, stack) -> None:
    """Block until the stack has produced a costmap and a command (at most 300 s)."""
    log.info("waiting for the first costmap and command")
    deadline = time.monotonic() + 300
    while not (rec.costmaps and rec.cmds):
        if time.monotonic() > deadline or stack.procs[1].poll() is not None:
            raise RuntimeError("the stack never produced a costmap and a command")
        time.sleep(0.2)


def start_sampler(rec, result, args) -> threading.Event:
    """A thread that appends one row of every node's RSS, CPU and smaps split per ``args.sample``
    wall seconds to ``result["samples"]``; set the returned event to stop it."""
    pids = {}
    stop = threading.Event()

    def sampler():
        while not stop.is_set():
            with rec.lock:
                state = rec.sim_state
            row = {"t": rec.now(), "wall": time.monotonic(), "load1": os.getloadavg()[0], "sim_state": state}
            for n in NODES:
                pid = pids.get(n)
                s = proc_sample(pid) if pid else None
                if s is None:
                    pid = node_pid(n)
                    pids[n] = pid
                    s = proc_sample(pid) if pid else None
                if s is not None:
                    row[n] = {"pid": pid, "rss_mib": s[0], "cpu_s": s[1], "smaps_mib": smaps_split(pid)}
            result["samples"].append(row)
            stop.wait(args.sample)

    threading.Thread(target=sampler, daemon=True).start()
    return stop


def inject_fault(kind, rec, stack, gap_pub, args) -> dict:
    """One fault of ``kind`` now (an odometry gap, or a kill of costmap_node or of the manager),
    the restart after ``args.down`` s, and its figures: time to the first zero command, the speed
    before and 1 s after, and the time from the restart to the first moving command."""
    from std_msgs.msg import Float64

    fault = {"kind": kind, "t": rec.now()}
    speed_before = rec.speed_at(fault["t"])
    if kind == "odom_gap":
        gap_pub.publish(Float64(args.down))
    else:
        victims = ["/costmap_node"] if kind == "costmap_node" else ["/hdif_manager", "/mppi_controller"]
        for v in victims:
            pid = node_pid(v)
            if pid:
                os.kill(pid, signal.SIGKILL)  # a process of the launch this run started
        fault["killed"] = victims
    t_fault = fault["t"]
    sleep_sim(rec, t_fault + args.down, stack)
    if kind != "odom_gap":
        stack.restart(kind)
    fault["restart_t"] = rec.now()
    sleep_sim(rec, fault["restart_t"] + 1.0, stack)
    tz = rec.first_cmd(t_fault, lambda v: v == 0.0)
    fault["stop_after_s"] = None if tz is None else tz - t_fault
    fault["speed_at_fault"] = speed_before
    fault["speed_1s_after"] = rec.speed_at(t_fault + 1.0)
    # Recovery: a moving command after the restart (the node may take its time to load).
    rec_deadline = time.monotonic() + args.recover_timeout
    tm = None
    while tm is None and time.monotonic() < rec_deadline:
        tm = rec.first_cmd(fault["restart_t"], lambda v: v > 0.05)
        time.sleep(0.2)
    fault["recovered_after_s"] = None if tm is None else tm - fault["restart_t"]
    log.info("fault %s", json.dumps(fault))
    return fault


def wait_for_warmup(rec, stack, args, t_start, t_end):
    """Sleep until the warm-up is over (--warmup simulated s and every --warmup-until state,
    :func:`warmup_met`); its simulated time, or None if ``t_end`` came first."""
    if args.warmup_states:
        log.info("warm-up: %g s and %s", args.warmup, args.warmup_until)
    while True:
        t = rec.now()
        with rec.lock:
            state = rec.sim_state
        if warmup_met(args.warmup_states, state, t - t_start, args.warmup, args.lap_m):
            log.info("warm-up over at %.1f s (sim_node: %s)", t - t_start, json.dumps(state))
            return t
        if t >= t_end:
            log.error("the warm-up's states were not reached in the run (sim_node: %s)", json.dumps(state))
            return None
        sleep_sim(rec, min(t + 1.0, t_end), stack)


def run(args) -> dict:
    logdir = Path(args.out)
    logdir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOME=str(logdir / "ros_home"))
    os.environ.update(ROS_MASTER_URI=env["ROS_MASTER_URI"], ROS_HOME=env["ROS_HOME"])
    stack = Stack(args, env, logdir)
    result = {"settings": vars(args), "faults": [], "samples": []}
    try:
        stack.start(port)
        connect_to_master()
        import rospy
        from std_msgs.msg import Float64

        rec = Recorder()
        gap_pub = rospy.Publisher("hdif/sim/odom_gap", Float64, queue_size=1, latch=False)
        wait_for_stack(rec, stack)
        t_start = rec.now()
        t_end = t_start + args.sim_minutes * 60.0
        stop_sampling = start_sampler(rec, result, args)
        kinds = ["costmap_node", "manager", "odom_gap"]
        t_warm = wait_for_warmup(rec, stack, args, t_start, t_end)
        result["warmup_end_t"] = t_warm
        t_next, k = (t_warm if t_warm is not None else t_end), 0
        while t_next + args.down + 15 < t_end:
            sleep_sim(rec, t_next, stack)
            fault = inject_fault(kinds[k % len(kinds)], rec, stack, gap_pub, args)
            k += 1
            result["faults"].append(fault)
            t_next = max(fault["t"] + args.fault_every, rec.now() + 5.0)
        sleep_sim(rec, t_end, stack)
        stop_sampling.set()
        result["summary"] = summarise(result, rec, t_start, t_end, args, t_warm)
    finally:
        stack.stop()
    return result


def life_rss(rows, warmup: float):
    """One process life's RSS figures from its samples ``rows`` [(t, rss MiB, smaps split or
    None)] in time order, with the first ``warmup`` s (from its first sample) as its warm-up.

    The warm-up ends at the first sample at least ``warmup`` after the first; its RSS is the base.
    ``strict_growth``: the peak from there on over the base (the soak's criterion: any rise after
    the warm-up counts, a working set that comes and goes too). ``growth``: how far that peak rose
    above the warm-up's own peak (a leak keeps raising it; a working set that comes and goes does
    not). With the smaps split at the warm-up's end, at the peak after it and at the end, so that
    what rose (heap, anonymous mappings, files) shows. None when fewer than two samples follow the
    warm-up."""
    if not rows:
        return None
    k = next((i for i, r in enumerate(rows) if r[0] >= rows[0][0] + warmup), len(rows))
    if len(rows) - k < 2:
        return None
    base = rows[k][1]
    peak_before = max(r[1] for r in rows[: k + 1])
    i_peak = max(range(k, len(rows)), key=lambda i: rows[i][1])
    peak_after = rows[i_peak][1]
    return {
        "t_warmup_end": rows[k][0],
        "rss_mib_after_warmup": base,
        "rss_mib_peak_warmup": peak_before,
        "rss_mib_peak_after": peak_after,
        "t_peak_after": rows[i_peak][0],
        "rss_mib_end": rows[-1][1],
        "growth": (peak_after - peak_before) / peak_before,
        "strict_growth": (peak_after - base) / base,
        "smaps_mib_after_warmup": rows[k][2],
        "smaps_mib_peak_after": rows[i_peak][2],
        "smaps_mib_end": rows[-1][2],
    }


def node_rss_summary(n, samples, args, warmup_end_t=None) -> dict:
    """One node's RSS and CPU per process life from the sampler's rows: RSS at the start, after the
    warm-up and at the end, the peaks, the growth figures (:func:`life_rss`) and the mean CPU
    (cores). A node's first process (the stack's own) warms up for --warmup, or until
    ``warmup_end_t`` (simulated s, the end of a warm-up by state) when given; a restarted one for
    --life-warmup."""
    import numpy as np

    lives = {}
    for row in samples:
        if n in row:
            v = row[n]
            lives.setdefault(v["pid"], []).append((row["t"], v["rss_mib"], v["cpu_s"], row["wall"], v.get("smaps_mib")))
    growth, strict, cpu, per_life = [], [], [], []
    rows = []
    for i, (pid, rows) in enumerate(lives.items()):
        life = {"pid": pid, "t0": rows[0][0], "t1": rows[-1][0], "rss_mib_start": rows[0][1]}
        if i > 0:
            warmup = args.life_warmup
        else:
            warmup = args.warmup if warmup_end_t is None else warmup_end_t - rows[0][0]
        figures = life_rss([(r[0], r[1], r[4]) for r in rows], warmup)
        if figures is not None:
            life.update(figures)
            growth.append(figures["growth"])
            strict.append(figures["strict_growth"])
        if len(rows) >= 2 and rows[-1][3] > rows[0][3]:
            cpu.append((rows[-1][2] - rows[0][2]) / (rows[-1][3] - rows[0][3]))
        per_life.append(life)
    return {
        "lives": len(lives),
        "rss_mib_last": rows[-1][1] if lives else None,
        "rss_growth_after_warmup_max": max(growth) if growth else None,
        "rss_strict_growth_after_warmup_max": max(strict) if strict else None,
        "cpu_cores_mean": float(np.mean(cpu)) if cpu else None,
        "per_life": per_life,
    }


def _split_text(split) -> str:
    if not split:
        return "-"
    return " ".join(f"{k[0]}{split[k]:.0f}" for k in ("heap", "anon", "shmem", "file") if k in split)


def rss_table(processes: dict) -> list[str]:
    """The per-life RSS lines the soak prints: RSS at the warm-up's end, the peak after it, at the
    end, both growth figures, and the smaps split (h heap, a anonymous, s shared, f files; MiB) at
    those three moments."""
    lines = [
        f"{'process':14s} {'pid':>7s} {'warm-up end':>11s} {'peak after':>10s} {'end':>6s} {'strict':>7s} "
        f"{'high-water':>10s}  smaps at warm-up end | at the peak | at the end"
    ]
    for n, v in processes.items():
        for life in v["per_life"]:
            if "strict_growth" not in life:
                lines.append(
                    f"{n:14s} {life['pid']:>7} (life {life['t1'] - life['t0']:.0f} s: shorter than its warm-up)"
                )
                continue
            lines.append(
                f"{n:14s} {life['pid']:>7} {life['rss_mib_after_warmup']:11.1f} {life['rss_mib_peak_after']:10.1f} "
                f"{life['rss_mib_end']:6.1f} {100 * life['strict_growth']:+6.1f}% {100 * life['growth']:+9.1f}%  "
                f"{_split_text(life['smaps_mib_after_warmup'])} | {_split_text(life['smaps_mib_peak_after'])} | "
                f"{_split_text(life['smaps_mib_end'])}"
            )
    return lines


def summarise(result, rec, t_start, t_end, args, t_warm=None) -> dict:
    """The run's figures and pass criteria. ``t_warm``: when the warm-up ended (simulated s);
    with --warmup-until states it decides the stack's own lives' warm-up, and None then means
    the states were never reached (a criterion of its own)."""
    import numpy as np

    with rec.lock:
        cmds = [t for t, _ in rec.cmds if t_start <= t <= t_end]
        ages = [a for t, a in rec.costmap_age if t_start <= t <= t_end and np.isfinite(a)]
    faults = result["faults"]
    windows = [(f["t"], f["restart_t"] + (f["recovered_after_s"] or 30.0)) for f in faults]
    gaps = np.diff(cmds) if len(cmds) > 1 else np.array([np.inf])
    mids = (np.array(cmds[:-1]) + np.array(cmds[1:])) / 2 if len(cmds) > 1 else np.array([])
    healthy = np.array([not any(a <= m <= b for a, b in windows) for m in mids], bool)
    loads = [row["load1"] for row in result["samples"] if "load1" in row]
    # A warm-up by state that never ended: RSS from the last sample only (no life has two after it).
    states = getattr(args, "warmup_states", ())
    t_rss = t_warm if t_warm is not None else t_end
    rss = {n: node_rss_summary(n, result["samples"], args, t_rss if states else None) for n in NODES}
    stops = {f["kind"]: [] for f in faults}
    for f in faults:
        stops[f["kind"]].append(f["stop_after_s"])
    criteria = {
        "no crash": all(f["recovered_after_s"] is not None for f in faults),
        "stop within 0.5 s of costmap_node kills and odometry gaps": all(
            s is not None and s <= STOP_WITHIN_S for f in faults if f["kind"] != "manager" for s in [f["stop_after_s"]]
        ),
        "vehicle slows after manager kills (sim_node command timeout)": all(
            f["speed_1s_after"] < max(0.2, 0.7 * f["speed_at_fault"]) for f in faults if f["kind"] == "manager"
        ),
        # The strict figure decides: the peak after the warm-up over the RSS when it ended. The
        # high-water figure (how far the peak rose above the warm-up's) is reported beside it.
        "RSS growth <= 5 % after warm-up": all(
            v["rss_strict_growth_after_warmup_max"] is None or v["rss_strict_growth_after_warmup_max"] <= RSS_GROWTH_MAX
            for v in rss.values()
        ),
    }
    if states:
        criteria["warm-up states reached"] = t_warm is not None
    return {
        "simulated_s": t_end - t_start,
        "warmup_end_s": None if t_warm is None else t_warm - t_start,
        "faults": len(faults),
        "stop_after_s": stops,
        "recovered_after_s": [f["recovered_after_s"] for f in faults],
        "command_gap_max_healthy_s": float(gaps[healthy].max()) if healthy.any() else None,
        "command_gap_p99_healthy_s": float(np.percentile(gaps[healthy], 99)) if healthy.any() else None,
        "costmap_age_median_s": float(np.median(ages)) if ages else None,
        "costmap_age_p99_s": float(np.percentile(ages, 99)) if ages else None,
        "load_average_1min": {
            q: float(np.percentile(loads, p)) if loads else None for q, p in (("min", 0), ("median", 50), ("max", 100))
        },
        "processes": rss,
        "criteria": criteria,
    }


def print_saved(args) -> int:
    """The RSS table of a saved run's samples, with the warm-ups given now (a vehicle held back by
    a loaded machine fills sim_node's tile cache later than the warm-up assumed), --warmup-until's
    states read from the samples' sim_node state; 2 with a one-line error when the file is
    unreadable or the states are never reached."""
    try:
        samples = json.loads(Path(args.from_json).read_text())["samples"]
        t_warm = None
        if args.warmup_states:
            t_warm = warmup_end(samples, args.warmup_states, samples[0]["t"], args.warmup, args.lap_m)
            if t_warm is None:
                log.error(
                    "%s: the warm-up's states (%s) are not reached in its samples", args.from_json, args.warmup_until
                )
                return 2
        processes = {n: node_rss_summary(n, samples, args, t_warm) for n in NODES}
    except (OSError, ValueError, KeyError, TypeError, IndexError) as e:
        log.error("%s: not a soak.json: %s", args.from_json, e)
        return 2
    until = f" and {args.warmup_until} (over at {t_warm - samples[0]['t']:.0f} s)" if t_warm is not None else ""
    print(f"warm-up {args.warmup:g} s{until}, restarted lives {args.life_warmup:g} s")
    print("\n".join(rss_table(processes)))
    return 0


def _resolve_warmup(p: argparse.ArgumentParser, args) -> None:
    """--life-warmup's default, the parsed --warmup-until states and, for laps:N, the course's lap
    length (args.lap_m); a bad value ends the command with a usage error."""
    if args.life_warmup is None:
        args.life_warmup = args.warmup
    try:
        args.warmup_states = parse_warmup_until(args.warmup_until)
    except ValueError as e:
        p.error(f"--warmup-until: {e}")
    args.lap_m = None
    if any(name == "laps" for name, _ in args.warmup_states):
        from hdif.sim.course import CourseError, load_course

        try:
            args.lap_m = lap_length_m(load_course(args.course).route)
        except (CourseError, OSError, ValueError) as e:
            p.error(f"--warmup-until laps: course {args.course}: {e}")
        if args.lap_m is None:
            p.error(f"--warmup-until laps: the route of {args.course} never returns to its start (use distance:M)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sim-minutes", type=float, default=30.0)
    p.add_argument("--course", default="proving_ground")
    p.add_argument("--robot", default="atv")
    p.add_argument("--rtf", type=float, default=0.5, help="real-time factor (a 2-core machine keeps up at 0.5)")
    p.add_argument("--resolution", type=float, default=0.05)
    p.add_argument("--lethal-height", type=float, default=0.5)
    p.add_argument(
        "--warmup", type=float, default=60.0, help="simulated s before the first fault and before RSS counts"
    )
    p.add_argument(
        "--warmup-until",
        default="",
        metavar="STATES",
        help="the warm-up also lasts until these hold (comma-separated, all of them): tiles-full "
        "(sim_node's tile cache full), laps:N (N laps of the route driven), distance:M (M m driven); "
        "default: none (--warmup alone)",
    )
    p.add_argument(
        "--presize-windows",
        action="store_true",
        help="sim_node's ~presize_windows: its world window mappings sized for the lidar's largest box at the start",
    )
    p.add_argument(
        "--life-warmup",
        type=float,
        default=None,
        help="simulated s after a restarted process's first sample before its RSS counts (default: --warmup)",
    )
    p.add_argument("--fault-every", type=float, default=60.0, help="simulated s between faults")
    p.add_argument(
        "--down", type=float, default=5.0, help="simulated s a killed node stays down / odometry is withheld"
    )
    p.add_argument("--sample", type=float, default=5.0, help="wall s between RSS/CPU samples")
    p.add_argument("--recover-timeout", type=float, default=120.0, help="wall s to wait for a moving command")
    p.add_argument("--out", default="/tmp/hdif_soak")
    p.add_argument(
        "--from-json",
        metavar="SOAK_JSON",
        help="run nothing: print the RSS table of a saved soak.json with this --warmup and --life-warmup",
    )
    args = p.parse_args(argv)
    _resolve_warmup(p, args)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s soak: %(message)s")
    if args.from_json:
        return print_saved(args)
    try:
        result = run(args)
    except RuntimeError as e:
        log.error("%s", e)
        return 2
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130
    (Path(args.out) / "soak.json").write_text(json.dumps(result, indent=1))
    s = result["summary"]
    print(json.dumps({k: v for k, v in s.items() if k != "processes"}, indent=1))
    for n, v in s["processes"].items():
        print(
            f"{n:16s} lives {v['lives']}  RSS {v['rss_mib_last']} MiB  growth after warm-up "
            f"{v['rss_growth_after_warmup_max']} (strict {v['rss_strict_growth_after_warmup_max']})  "
            f"CPU {v['cpu_cores_mean']} cores"
        )
    print("\n".join(rss_table(s["processes"])))
    return 0 if all(s["criteria"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
