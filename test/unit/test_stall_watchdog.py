"""hdif.stall_watchdog: fires once after the timeout (a fake clock), never while beats come, stops
cleanly, is off at 0; the stall's report and partial result are what the harness counts as a
stalled attempt. No test asserts on wall time (waits are only bounded, so a failure cannot hang)."""

from __future__ import annotations

import json
import math
import re
import threading
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif import stall_watchdog
from hdif.experiments import trials
from hdif.stall_watchdog import STALL_EXIT_CODE, STALL_MARK, StallWatchdog, end_stalled_process, stall_fields

ROOT = Path(__file__).resolve().parents[2]


class FakeClock:
    def __init__(self, now: float = 0.0):
        self.now = now

    def __call__(self) -> float:
        return self.now


def test_fires_once_after_the_timeout():
    clock, calls = FakeClock(), []
    wd = StallWatchdog(10.0, calls.append, clock=clock)
    clock.now = 9.999
    assert not wd.check() and calls == []
    clock.now = 10.0
    assert wd.check() and calls == [10.0] and wd.fired
    for clock.now in (10.5, 30.0, 1e6):  # later looks, stalled or not, never call it again
        assert not wd.check()
    wd.beat()
    clock.now += 100.0
    assert not wd.check() and calls == [10.0]


def test_never_fires_while_beats_arrive():
    clock, calls = FakeClock(), []
    wd = StallWatchdog(5.0, calls.append, clock=clock)
    for _ in range(1000):
        clock.now += 4.9
        assert not wd.check()
        wd.beat()
    assert calls == []


@settings(max_examples=200, deadline=None)
@given(
    timeout=st.floats(0.01, 1e4),
    steps=st.lists(
        st.tuples(
            st.floats(0.0, 1.0, exclude_max=True),  # the gap to the next beat, as a fraction of the timeout
            st.lists(st.floats(0.0, 1.0), max_size=4),  # where in the gap the watchdog looks
        ),
        max_size=60,
    ),
)
def test_any_beats_with_gaps_below_the_timeout_never_fire_and_a_gap_of_it_fires_once(timeout, steps):
    clock, calls = FakeClock(1000.0), []
    wd = StallWatchdog(timeout, calls.append, clock=clock)
    for gap_fraction, looks in steps:
        start = clock.now
        end = start + gap_fraction * timeout
        while end - start >= timeout:  # float rounding: the gap as the clock reads it stays below
            end = math.nextafter(end, -math.inf)
        for look in sorted(looks):
            clock.now = min(start + look * (end - start), end)
            wd.check()
        clock.now = end
        wd.beat()
    assert calls == []
    last = clock.now
    clock.now = last + timeout
    while clock.now - last < timeout:  # float rounding: the first clock reading a whole timeout on
        clock.now = math.nextafter(clock.now, math.inf)
    assert wd.check() and len(calls) == 1 and calls[0] >= timeout
    clock.now += timeout
    assert not wd.check() and len(calls) == 1


@pytest.mark.parametrize("timeout", [0.0, -1.0, float("nan")])
def test_timeout_zero_negative_or_nan_disables_it(timeout):
    clock, calls = FakeClock(), []
    wd = StallWatchdog(timeout, calls.append, clock=clock).start()
    assert not wd.enabled and not wd.running
    clock.now = 1e9
    assert not wd.check() and calls == []
    wd.stop()


def test_the_thread_fires_on_a_stalled_clock_and_then_ends():
    clock, fired = FakeClock(), threading.Event()
    idle = []
    wd = StallWatchdog(60.0, lambda s: (idle.append(s), fired.set()), clock=clock, poll=0.001).start()
    assert wd.running
    clock.now = 61.0  # the owner stopped beating at 0: the next look fires
    assert fired.wait(30.0), "the watchdog thread did not fire"
    wd._thread.join(30.0)
    assert not wd.running and idle == [61.0]
    wd.stop()  # after firing: still fine


def test_stop_ends_the_thread_without_firing():
    clock, calls = FakeClock(), []
    wd = StallWatchdog(60.0, calls.append, clock=clock, poll=0.001).start()
    assert wd.running
    wd.stop(join_timeout=30.0)
    assert not wd.running
    clock.now = 1e6
    wd.stop()  # idempotent
    assert calls == [] and not wd.fired


def test_a_failing_on_stall_is_printed_and_ends_the_thread(capfd):
    clock = FakeClock()

    def broken(idle):
        raise RuntimeError("on_stall broke")

    wd = StallWatchdog(1.0, broken, clock=clock, poll=0.001).start()
    clock.now = 2.0
    wd._thread.join(30.0)
    assert not wd.running and wd.fired
    assert "on_stall broke" in capfd.readouterr().err


class Exited(Exception):
    pass


def _fake_exit(code):
    raise Exited(code)


def _report(tmp_path, monkeypatch, write_partial, write_within=20.0) -> tuple[int, str]:
    monkeypatch.setattr(stall_watchdog, "_exit", _fake_exit)
    out = tmp_path / "stderr.txt"
    with open(out, "w") as f:
        with pytest.raises(Exited) as e:
            end_stalled_process(
                "sim_node: stalled: no simulation step for 300 wall s",
                write_partial,
                fd=f.fileno(),
                write_within=write_within,
            )
    return e.value.args[0], out.read_text()


def test_a_stall_report_dumps_every_thread_writes_the_partial_result_and_exits(tmp_path, monkeypatch):
    written = []
    code, text = _report(tmp_path, monkeypatch, lambda: written.append(True))
    assert code == STALL_EXIT_CODE != 0 and written == [True]
    assert text.startswith(f"{STALL_MARK} sim_node: stalled: no simulation step for 300 wall s")
    assert "most recent call first" in text and "test_stall_watchdog.py" in text  # faulthandler's stacks
    assert f"{STALL_MARK} partial result: done" in text and f"exiting with status {STALL_EXIT_CODE}" in text


def test_a_stall_report_ends_the_process_even_when_the_result_needs_the_stuck_lock(tmp_path, monkeypatch):
    stuck = threading.Lock()
    stuck.acquire()  # held by the "stuck" thread
    try:
        code, text = _report(tmp_path, monkeypatch, lambda: stuck.acquire(), write_within=0.05)
    finally:
        stuck.release()  # lets the abandoned writer thread finish
    assert code == STALL_EXIT_CODE and f"{STALL_MARK} partial result: timed out" in text


def test_a_failing_partial_result_is_named_and_the_process_still_ends(tmp_path, monkeypatch):
    def fail():
        raise OSError("disk full")

    code, text = _report(tmp_path, monkeypatch, fail)
    assert code == STALL_EXIT_CODE and "partial result: failed: OSError: disk full" in text


def _stalled_partial_result(sim_time_s: float = 5.0) -> dict:
    """A partial result as sim_node's stall writes it: the interrupted record plus stall_fields."""
    res = {
        "score": {"completed": False, "distance_m": 12.0, "time_s": sim_time_s},
        "trajectory": [[0.0, 0.0], [12.0, 0.0]],
        "interventions": [],
        "pace_timeouts": 0,
        "clouds_sent": 50,
        "command_timeouts": 1,
        "tick_misses": 0,
        "interrupted": True,
        "sim_time_s": sim_time_s,
    }
    res.update(stall_fields(312.4, 300.0))
    return res


def test_the_harness_reads_a_stalled_partial_result_as_a_stalled_attempt(tmp_path):
    t = trials.Trial("grass_patch", "hdif", 1)
    raw, log = tmp_path / f"{t.name}.raw.json", tmp_path / f"{t.name}.log"
    raw.write_text(json.dumps(_stalled_partial_result()))
    log.write_text(f"{STALL_MARK} sim_node: stalled ...\nThread 0x1 (most recent call first):\n")
    with pytest.raises(trials.TrialStalled) as e:
        trials.read_raw_result(t, raw, log, wall=340.0)
    assert isinstance(e.value, trials.TrialError)  # run_trial retries it as any failed attempt
    first = str(e.value).splitlines()[0]
    kept = tmp_path / f"{t.name}.stalled.log"
    assert "stalled" in first and "312 wall s" in first and "at 5 sim s" in first and str(kept) in first
    assert kept.read_text().startswith(STALL_MARK) and not log.exists()  # the retry cannot overwrite it
    partial = json.loads((tmp_path / f"{t.name}.partial.json").read_text())
    assert partial["interrupted"] is True and partial["stalled"] is True and not raw.exists()
    # A second stall of the same trial keeps its own log too.
    raw.write_text(json.dumps(_stalled_partial_result()))
    log.write_text("second\n")
    with pytest.raises(trials.TrialStalled, match=re.escape(str(tmp_path / f"{t.name}.stalled.2.log"))):
        trials.read_raw_result(t, raw, log, wall=340.0)


def test_a_stall_without_a_partial_result_is_still_a_stall_and_a_plain_interruption_is_not(tmp_path):
    t = trials.Trial("grass_patch", "hdif", 1)
    raw, log = tmp_path / f"{t.name}.raw.json", tmp_path / f"{t.name}.log"
    log.write_text(f"starting\n{STALL_MARK} sim_node: stalled ...\n{STALL_MARK} partial result: timed out\n")
    with pytest.raises(trials.TrialStalled, match="without a partial result"):
        trials.read_raw_result(t, raw, log, wall=340.0)
    assert (tmp_path / f"{t.name}.stalled.log").exists()
    interrupted = {
        k: v for k, v in _stalled_partial_result().items() if k not in stall_fields(0, 0) or k == "interrupted"
    }
    raw.write_text(json.dumps(interrupted))
    log.write_text("roslaunch stopped\n")
    with pytest.raises(trials.TrialError) as e:
        trials.read_raw_result(t, raw, log, wall=10.0)
    assert not isinstance(e.value, trials.TrialStalled) and "stopped at 5 sim s" in str(e.value) and log.exists()


def test_the_harness_bound_leaves_the_watchdog_time_to_fire_first():
    # sim_node's default ~stall_timeout, in the code and the launch file, is one value, and the
    # harness's start-up allowance covers the start-up wait plus a whole stall_timeout.
    sim = (ROOT / "src" / "hdif" / "ros" / "sim_node.py").read_text()
    code_default = float(re.search(r'p\("stall_timeout", ([0-9.]+)\)', sim).group(1))
    startup = float(re.search(r'p\("pace_startup_timeout", ([0-9.]+)\)', sim).group(1))
    launch = (ROOT / "launch" / "sim.launch").read_text()
    launch_default = float(re.search(r'<arg name="stall_timeout" default="([0-9.]+)"', launch).group(1))
    demo = (ROOT / "launch" / "demo.launch").read_text()
    demo_default = float(re.search(r'<arg name="sim_stall_timeout" default="([0-9.]+)"', demo).group(1))
    assert code_default == launch_default == demo_default > 0
    assert trials.LAUNCH_ALLOWANCE_S >= startup + code_default
    t = trials.Trial("blue", "hdif", 1)
    bound = trials.trial_wall_bound(t, 1859.0)
    assert bound == pytest.approx(1859.0 / trials.LOCKSTEP_SLOWEST_RATE + trials.LAUNCH_ALLOWANCE_S)
    assert bound > 1859.0 / 0.25 + trials.LAUNCH_ALLOWANCE_S  # the slowest lock-step rate seen, with room
    wall = trials.Trial("blue", "hdif", 1, lockstep=False, real_time_factor=0.5)
    assert trials.trial_wall_bound(wall, 100.0) == pytest.approx(100.0 / 0.45 + trials.LAUNCH_ALLOWANCE_S)


def test_sim_node_on_stall_writes_the_partial_result_the_harness_reads_as_stalled(tmp_path, monkeypatch, capfd):
    sim_node = pytest.importorskip("hdif.ros.sim_node", reason="needs ROS and the catkin devel space (hdif.msg)")
    from hdif.sim.course import load_course
    from hdif.sim.robot import RobotProfile
    from hdif.sim.scorer import Scorer
    from hdif.wait_give_ups import WaitGiveUps

    t = trials.Trial("grass_patch", "hdif", 1)
    raw, log = tmp_path / f"{t.name}.raw.json", tmp_path / f"{t.name}.log"
    # The node's state a stall report reads, without a ROS master (no __init__: no topics).
    node = object.__new__(sim_node.SimNode)
    node.sim = type("Sim", (), {"t": 5.0})()
    node.scorer = Scorer(load_course("grass_patch"), RobotProfile.load("atv"), controller="hdif", seed=1)
    node.safety = None
    node.pace, node.pace_timeouts, node.clouds_sent, node.command_timeouts, node.tick_misses = True, 0, 25, 1, 0
    node.wait_give_ups = WaitGiveUps()
    node.result_file = str(raw)
    node.pace_startup_timeout, node.command_timeout, node.pace_timeout = 120.0, 10.0, 5.0
    node._configure_stall(lambda name, default: 0.0 if name == "stall_timeout" else default)
    assert not node.watchdog.enabled  # 0: off
    node._configure_stall(lambda name, default: 30.0 if name == "stall_timeout" else default)
    assert node.stall_timeout == 135.0  # raised to a live run's longest gap between two steps
    node._configure_stall(lambda name, default: default)
    assert node.stall_timeout == 300.0 and node.watchdog.enabled
    monkeypatch.setattr(stall_watchdog, "_exit", _fake_exit)
    with pytest.raises(Exited) as e:
        node._on_stall(301.5)
    assert e.value.args[0] == STALL_EXIT_CODE
    log.write_text(capfd.readouterr().err)
    assert "most recent call first" in log.read_text()
    res = json.loads(raw.read_text())
    assert res["interrupted"] and res["stalled"] and res["stall_wall_s"] == 301.5 and res["sim_time_s"] == 5.0
    with pytest.raises(trials.TrialStalled, match="302 wall s at 5 sim s"):
        trials.read_raw_result(t, raw, log, wall=330.0)


HUNG_PROCESS = """
import json, sys, threading, time
from hdif.stall_watchdog import StallWatchdog, end_stalled_process, stall_fields

lock = threading.Lock()
changed = threading.Condition(lock)
holder_has_it = threading.Event()

def holder():  # takes the loop's lock and never gives it back
    lock.acquire()
    holder_has_it.set()
    threading.Event().wait()

def write():
    with open(sys.argv[1], "w") as f:
        json.dump(dict(stall_fields(0.5, 0.5), sim_time_s=1.0), f)

wd = StallWatchdog(0.5, lambda idle: end_stalled_process("loop: stalled", write), poll=0.05).start()
for step in range(20):
    wd.beat()
    time.sleep(0.01)
threading.Thread(target=holder, name="holder", daemon=True).start()
holder_has_it.wait()
with changed:  # blocks for good, as sim_node's main thread did
    changed.wait(0.1)
print("not reached")
"""


def test_a_really_hung_process_dumps_its_threads_writes_the_result_and_exits(tmp_path):
    import subprocess
    import sys

    result = tmp_path / "result.json"
    p = subprocess.run(
        [sys.executable, "-c", HUNG_PROCESS, str(result)],
        capture_output=True,
        text=True,
        timeout=120,  # only so that a broken watchdog cannot hang the suite
        env={"PYTHONPATH": str(ROOT / "src"), "PATH": "/usr/bin:/bin"},
        check=False,
    )
    assert p.returncode == STALL_EXIT_CODE, p.stderr
    assert "not reached" not in p.stdout
    assert p.stderr.startswith(f"{STALL_MARK} loop: stalled")
    # faulthandler names both threads: the main one stuck in the lock and the holder
    assert "Current thread" in p.stderr or "Thread 0x" in p.stderr
    assert "holder" in p.stderr and "<module>" in p.stderr
    assert re.search(r"threads: .*MainThread.*holder", p.stderr)  # the names faulthandler leaves out
    assert f"{STALL_MARK} partial result: done" in p.stderr
    assert json.loads(result.read_text())["stalled"] is True
