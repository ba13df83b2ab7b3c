"""A watchdog for a loop that can hang where its own timeouts never run (ROS-free).

Why: a lock-step closed-loop trial once stopped advancing simulated time and never finished.
sim_node's main thread sat in a blocking lock acquire (the re-acquire inside
``threading.Condition.wait``, or in rospy's internals), so its own bounded waits
(``pace_give_up_after``, ``command_timeout``) never ran again: they live in the loop that hung. The
harness only bounds a trial by its simulated length, hours for a long course. A check that can
still run must live outside that loop: :class:`StallWatchdog` is a daemon thread that sees the
owner's :meth:`~StallWatchdog.beat` (one per simulation step) and, when none has come for
``timeout`` wall seconds, calls ``on_stall`` once. It takes none of the owner's locks, only its
own, which nothing else takes, so a thread stuck on the owner's lock cannot stop it.

:func:`end_stalled_process` is what sim_node's ``on_stall`` does: a dump of every thread's stack
(the diagnosis of what it was stuck on), its partial result marked ``stalled`` (:func:`stall_fields`;
the harness counts the attempt as failed and retries it), then ``os._exit``: a normal shutdown may
block on the held lock.
"""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
import time
import traceback
from collections.abc import Callable

# sim_node's exit status after a stall (EX_TEMPFAIL: a temporary failure, worth a retry); distinct
# from 1 (an exception), 2 (a bad course or robot) and a signal's negative status in roslaunch's log.
STALL_EXIT_CODE = 75

# Begins the first line end_stalled_process writes: the harness finds a stall in a log by it.
STALL_MARK = "[stall watchdog]"

_exit = os._exit  # the tests replace it


class StallWatchdog:
    """Calls ``on_stall(idle_s)`` once, from its own daemon thread, when :meth:`beat` has not been
    called for ``timeout`` seconds of ``clock`` (monotonic by default; injectable for tests).

    ``timeout`` <= 0 (or NaN) disables it: :meth:`start` starts no thread and nothing fires.
    :meth:`start` counts as a beat. The thread looks every ``poll`` seconds (default a tenth of the
    timeout, at most 1 s); :meth:`check` is one such look, callable directly (the tests do).
    """

    def __init__(
        self,
        timeout: float,
        on_stall: Callable[[float], None],
        clock: Callable[[], float] = time.monotonic,
        poll: float | None = None,
        name: str = "stall-watchdog",
    ):
        self.timeout = float(timeout)
        self.enabled = self.timeout > 0  # False for NaN too
        if poll is None:
            poll = min(1.0, self.timeout / 10.0) if self.enabled else 1.0
        self.poll = float(poll)
        self._on_stall = on_stall
        self._clock = clock
        self._name = name
        self._last_beat = clock()
        self._fired = False
        self._guard = threading.Lock()  # the watchdog's own: makes on_stall fire once
        self._stopped = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def fired(self) -> bool:
        return self._fired

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def beat(self) -> None:
        """The owner made progress (one attribute store: no lock, cheap enough for every step)."""
        self._last_beat = self._clock()

    def start(self) -> StallWatchdog:
        """Start watching (a beat now); no thread when disabled. Returns self."""
        self.beat()
        if self.enabled and self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
            self._thread.start()
        return self

    def check(self) -> bool:
        """One look: True when this call fired ``on_stall`` (at most once over the watchdog's life)."""
        if not self.enabled or self._fired:
            return False
        # The clock first, then the last beat: a beat between the two reads gives a negative idle
        # time, never a stall that was not there.
        now = self._clock()
        idle = now - self._last_beat
        if not idle >= self.timeout:
            return False
        with self._guard:
            if self._fired:
                return False
            self._fired = True
        self._on_stall(idle)
        return True

    def stop(self, join_timeout: float = 5.0) -> None:
        """Stop watching and end the thread (waits up to ``join_timeout`` s); idempotent."""
        self._stopped.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(join_timeout)

    def _run(self) -> None:
        while not self._stopped.wait(self.poll):
            try:
                if self.check():
                    return
            except Exception:  # a failing on_stall must not pass unseen (it fired: nothing more to watch)
                traceback.print_exc()
                return


def stall_fields(idle_s: float, timeout: float) -> dict:
    """What a stalled run's partial result adds: the harness (``read_raw_result``) reads
    ``interrupted`` as a failed attempt and ``stalled`` as the reason."""
    return {"interrupted": True, "stalled": True, "stall_wall_s": round(float(idle_s), 1), "stall_timeout_s": timeout}


def _within(fn: Callable[[], None], seconds: float) -> str:
    """Run ``fn`` on a daemon thread for at most ``seconds``: 'done', 'failed: ...' or 'timed out'
    (it may need a lock the stuck thread holds; the process ends anyway)."""
    outcome = ["timed out"]

    def run():
        try:
            fn()
            outcome[0] = "done"
        except Exception as e:
            outcome[0] = f"failed: {type(e).__name__}: {e}"

    t = threading.Thread(target=run, name="stall-report", daemon=True)
    t.start()
    t.join(seconds)
    return outcome[0]


def _thread_names() -> str:
    names = ", ".join(f"0x{t.ident or 0:016x} {t.name}" for t in threading.enumerate())
    return f"{STALL_MARK} threads: {names}"


def _flush_stdio() -> None:
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()


def end_stalled_process(
    message: str,
    write_partial: Callable[[], None] | None = None,
    fd: int = 2,
    write_within: float = 20.0,
    code: int = STALL_EXIT_CODE,
) -> None:
    """Report a stall and end the process: ``message``, every thread's stack
    (``faulthandler.dump_traceback``), ``write_partial()`` (bounded by ``write_within`` s), the
    standard streams flushed (bounded), then ``os._exit(code)``. Writes to the file descriptor
    ``fd`` directly, past Python's stream objects and their locks."""

    def say(text: str) -> None:
        os.write(fd, (text + "\n").encode("utf-8", "replace"))

    say(f"{STALL_MARK} {message}; the stacks of all threads follow, then exit status {code}")
    faulthandler.dump_traceback(file=fd, all_threads=True)
    # faulthandler names threads by id only: their names, to tell rospy's from the node's own.
    _within(lambda: say(_thread_names()), 2.0)
    if write_partial is not None:
        say(f"{STALL_MARK} partial result: {_within(write_partial, write_within)}")
    _within(_flush_stdio, 2.0)
    say(f"{STALL_MARK} exiting with status {code}")
    _exit(code)
