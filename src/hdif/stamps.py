"""Telling a lone bad stamp from time really jumping back (a looping bag, a restarted simulator).

A node that keeps history (the local map, the odometry buffer) must start over when time goes
back for good, but a single message stamped 0 among good ones is a broken publisher, not a loop:
resetting on it wipes the map for nothing. :class:`StampFilter` holds a jump back as a *candidate*
until ``confirm`` messages in a row agree with it (each within ``window_s`` after the previous one,
none more than ``tolerance_s`` before it); only then is it a reset. A message back on the old
timeline drops the candidates as outliers. ``confirm=1`` resets on the first jump (the behaviour
before this filter). Forward jumps larger than ``forward_jump_s`` (off by default) are held the same
way, so one far-future stamp cannot make every good message after it look like a jump back.
"""

from __future__ import annotations

import enum
import math


class Stamp(enum.Enum):
    ACCEPT = "accept"  # newer than (or within tolerance of) the newest accepted stamp
    OLD = "old"  # a little older than the newest (within tolerance): duplicate or reordered
    HELD = "held"  # a jump, held as a candidate until confirmed or refuted: drop the message
    RESET = "reset"  # a jump back confirmed: the caller starts over; this message begins the new timeline
    JUMP = "jump"  # a forward jump confirmed: accepted, no reset


class StampFilter:
    def __init__(
        self, tolerance_s: float = 0.5, confirm: int = 3, window_s: float = 2.0, forward_jump_s: float = math.inf
    ):
        if not (tolerance_s >= 0 and math.isfinite(tolerance_s)):
            raise ValueError(f"stamp filter: tolerance must be finite and >= 0, got {tolerance_s}")
        if int(confirm) != confirm or confirm < 1:
            raise ValueError(f"stamp filter: confirm must be an integer >= 1, got {confirm}")
        if not (window_s > 0):
            raise ValueError(f"stamp filter: window must be > 0, got {window_s}")
        if not (forward_jump_s > 0):
            raise ValueError(f"stamp filter: forward jump must be > 0, got {forward_jump_s}")
        self.tolerance, self.confirm, self.window = float(tolerance_s), int(confirm), float(window_s)
        self.forward_jump = float(forward_jump_s)
        self.newest = None
        self.candidates: list[float] = []
        self.outliers = 0  # messages held and then refuted

    def reset(self):
        self.newest, self.candidates = None, []

    def _is_jump(self, t: float) -> bool:
        return t < self.newest - self.tolerance or t > self.newest + self.forward_jump

    def feed(self, t: float) -> Stamp:
        """Classify stamp ``t`` [s]. Refuted candidates are counted in :attr:`outliers`."""
        if not math.isfinite(t):
            self.outliers += 1
            return Stamp.HELD
        if self.newest is None:
            self.newest = t
            return Stamp.ACCEPT
        if not self._is_jump(t):
            if self.candidates:  # back on the old timeline: the held jump was noise
                self.outliers += len(self.candidates)
                self.candidates = []
            if t > self.newest:
                self.newest = t
                return Stamp.ACCEPT
            return Stamp.OLD
        if self.candidates:
            prev = self.candidates[-1]
            if not (prev - self.tolerance <= t <= prev + self.window):
                self.outliers += len(self.candidates)  # not one timeline: the older candidates were noise
                self.candidates = []
        self.candidates.append(t)
        if len(self.candidates) < self.confirm:
            return Stamp.HELD
        backwards = t < self.newest
        self.newest, self.candidates = max(self.candidates), []
        return Stamp.RESET if backwards else Stamp.JUMP
