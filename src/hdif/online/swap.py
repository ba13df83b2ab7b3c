"""Swapping a newly learned model into the running costmap, with rollback (ROS-free).

:class:`ModelSwap` holds the running predictor and the one before it. An announced version
(:class:`Announcement`) is loaded by a ``loader`` on a worker thread, beside the running predictor,
which keeps computing costmaps meanwhile. The swap itself is one reference assignment at the start
of a costmap (:meth:`ModelSwap.begin_cycle`, called under the node's lock where the map is
snapshotted), so a costmap is computed wholly with one model and no cycle is skipped. For the
first ``probation`` costmaps after a swap :meth:`ModelSwap.end_cycle` checks each: a non-finite
cost, or a mean cost over the known cells more than ``max_mean_shift`` away from the mean of the
previous model's last costmaps, rolls back to the previous predictor (the caller recomputes that
costmap with it, so nothing the new model got wrong is published) and refuses that version for
good. A version that fails to load is refused the same way; the running model never stops.

:func:`load_announced` is the loader's checking part: the checkpoint must load (its own checksum
and schema), carry the announced tensor checksum, have the running model's architecture and the
map's cell size.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from hdif.learning import checkpoint as ckpt

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Announcement:
    """An accepted version: where its checkpoint is and the SHA-256 of its tensor file."""

    version: int
    path: str
    sha256: str


@dataclass(frozen=True)
class Cycle:
    """The predictor one costmap is computed with, and its version."""

    predictor: object
    version: int


@dataclass(frozen=True)
class Verdict:
    """After a costmap: None when it stands; else the predictor to recompute it with (rolled back)."""

    recompute_with: object = None
    reason: str = ""


def load_announced(ann: Announcement, expect: dict, map_resolution: float | None):
    """(model, metadata) of an announced checkpoint, checked against the running model's config
    ``expect`` and the local map's cell size; :class:`~hdif.learning.checkpoint.CheckpointError`
    (one line) when it does not fit."""
    import warnings

    from hdif.infer import check_map_resolution

    model, meta, _ = ckpt.load_checkpoint(ann.path, expect=expect)
    if meta["tensors_sha256"] != ann.sha256:
        raise ckpt.CheckpointError(
            f"checkpoint {ann.path}: tensor checksum {meta['tensors_sha256'][:12]}... is not the announced "
            f"{ann.sha256[:12]}..."
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an unrecorded resolution: the check below says so
        trained = ckpt.map_resolution(meta, ann.path)
    if trained is None:
        raise ckpt.CheckpointError(f"checkpoint {ann.path}: no map_resolution_m recorded; a swap needs it")
    try:
        check_map_resolution(map_resolution if map_resolution is not None else trained, trained)
    except ValueError as e:
        raise ckpt.CheckpointError(f"checkpoint {ann.path}: {e}") from None
    return model, meta


def mean_known_cost(layers: dict, unknown_threshold: float = 0.5) -> float:
    """The mean ``cost`` over the cells not flagged unknown (NaN when there are none)."""
    known = np.asarray(layers["unknown"]) < unknown_threshold
    if not known.any():
        return float("nan")
    return float(np.mean(np.asarray(layers["cost"], np.float64)[known]))


def costs_finite(layers: dict) -> bool:
    """Whether the cost layers (``cost`` and every ``cost_v<speed>``) are finite everywhere."""
    return all(np.isfinite(v).all() for k, v in layers.items() if k == "cost" or k.startswith("cost_v"))


class ModelSwap:
    """The running predictor, the swap and the rollback (module doc). Thread-safe.

    ``loader(announcement) -> predictor`` raises (any exception; its message is the refusal's
    reason) when the version cannot be used. ``log(level, line)`` reports swaps, rollbacks and
    refusals (default: this module's logger; a ROS node passes its own). Call :meth:`start` for the
    worker thread, or :meth:`load_pending` from the caller's own thread (tests)."""

    def __init__(
        self, predictor, loader, *, version: int = 0, probation: int = 5, max_mean_shift: float = 0.15, log=None
    ):
        if isinstance(probation, bool) or not isinstance(probation, int) or probation < 0:
            raise ValueError(f"ModelSwap: probation must be an integer >= 0, got {probation!r}")
        if not (math.isfinite(max_mean_shift) and max_mean_shift > 0):
            raise ValueError(f"ModelSwap: max_mean_shift must be a finite number > 0, got {max_mean_shift!r}")
        self.loader = loader
        self.log = log or (lambda level, line: logger.log(level, "model swap: %s", line))
        self.probation, self.max_mean_shift = probation, float(max_mean_shift)
        self._lock = threading.Condition()
        self.current, self.version = predictor, int(version)
        self.previous, self.previous_version = None, None
        self._pending: Announcement | None = None  # the newest announced, not yet loading
        self._loading: Announcement | None = None
        self._ready: tuple | None = None  # (predictor, announcement) built, not yet swapped in
        self._probation_left = 0
        self._baseline = float("nan")
        self._recent = collections.deque(maxlen=max(1, probation))  # mean known costs of the running model
        self.refused: dict[int, str] = {}  # version -> why
        self.counts = collections.Counter()
        self.last_event = ""
        self.last_event_time = None  # monotonic time of the last rollback or refusal
        self._thread = None
        self._stop = False

    # ---- announcements and loading ------------------------------------------------------------

    def announce(self, ann: Announcement) -> str:
        """Queue a version to load (a newer one replaces a queued older one); returns what was done."""
        with self._lock:
            newest = max(
                [self.version]
                + [a.version for a in (self._pending, self._loading) if a is not None]
                + ([self._ready[1].version] if self._ready else [])
            )
            if ann.version in self.refused:
                return f"version {ann.version} ignored: refused before ({self.refused[ann.version]})"
            if ann.version <= newest:
                return f"version {ann.version} ignored: not newer than {newest}"
            self._pending = ann
            self.counts["announced"] += 1
            self._lock.notify_all()
            return f"version {ann.version} queued"

    def load_pending(self) -> bool:
        """Load the queued version, if any (the loader runs outside the lock); whether one was taken."""
        with self._lock:
            ann, self._pending = self._pending, None
            if ann is None:
                return False
            self._loading = ann
        try:
            predictor, error = self.loader(ann), None
        except Exception as e:  # noqa: BLE001 (any failure refuses the version; the model keeps running)
            predictor, error = None, str(e).splitlines()[0] if str(e) else type(e).__name__
        with self._lock:
            self._loading = None
            if error is not None:
                self._refuse(ann.version, f"did not load: {error}")
            elif self._pending is None or self._pending.version <= ann.version:
                self._ready = (predictor, ann)
            # else a newer version came while this one loaded: it supersedes this one
        return True

    def start(self) -> None:
        """Run :meth:`load_pending` on a daemon worker thread whenever a version is queued."""
        self._thread = threading.Thread(target=self._work, name="model-swap-loader", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """End the worker thread (after the load it is in, if any)."""
        with self._lock:
            self._stop = True
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _work(self) -> None:
        while True:
            with self._lock:
                while self._pending is None and not self._stop:
                    self._lock.wait()
                if self._stop:
                    return
            self.load_pending()

    # ---- costmap cycles -----------------------------------------------------------------------

    def begin_cycle(self) -> Cycle:
        """The predictor this costmap uses: a loaded version is swapped in here, between costmaps."""
        with self._lock:
            if self._ready is not None:
                predictor, ann = self._ready
                self._ready = None
                self.previous, self.previous_version = self.current, self.version
                self.current, self.version = predictor, ann.version
                recent = np.array(self._recent, np.float64)  # finite means only (end_cycle)
                self._baseline = float(recent.mean()) if recent.size else float("nan")
                self._probation_left = self.probation
                self._recent.clear()
                self.counts["swaps"] += 1
                self.last_event = f"swapped to version {ann.version} (from {self.previous_version})"
                self.log(logging.INFO, self.last_event)
            return Cycle(self.current, self.version)

    def end_cycle(self, cycle: Cycle, layers: dict | None, error: Exception | None = None) -> Verdict:
        """Check a costmap made with ``cycle`` (``layers`` None: its prediction raised ``error``):
        during probation a failed or non-finite one, or one whose mean known cost moved more than
        the bound, rolls back (the verdict names the predictor to recompute it with)."""
        finite = layers is not None and costs_finite(layers)
        mean = mean_known_cost(layers) if finite else float("nan")
        with self._lock:
            if cycle.version != self.version or cycle.predictor is not self.current:
                return Verdict()  # rolled back or swapped meanwhile: nothing to judge
            if self._probation_left > 0 and self.previous is not None:
                self._probation_left -= 1
                reason = None
                if layers is None:
                    reason = f"a failed prediction ({error})"
                elif not finite:
                    reason = "a non-finite costmap"
                elif math.isfinite(mean) and math.isfinite(self._baseline):
                    shift = abs(mean - self._baseline)
                    if shift > self.max_mean_shift:
                        reason = (
                            f"the mean known cost moved {shift:.3f} ({self._baseline:.3f} -> {mean:.3f}), "
                            f"more than {self.max_mean_shift:g}"
                        )
                if reason is not None:
                    return self._roll_back(reason)
            if finite and math.isfinite(mean):
                self._recent.append(mean)
            return Verdict()

    def _roll_back(self, reason: str) -> Verdict:
        bad = self.version
        self.current, self.version = self.previous, self.previous_version
        self.previous, self.previous_version = None, None
        self._probation_left = 0
        self._recent.clear()
        self.counts["rollbacks"] += 1
        self._refuse(bad, f"rolled back to version {self.version} after {reason}")
        return Verdict(self.current, self.last_event)

    def _refuse(self, version: int, why: str) -> None:
        self.refused[version] = why
        self.counts["refused"] += 1
        self.last_event = f"version {version} {why}"
        self.last_event_time = time.monotonic()
        self.log(logging.ERROR, self.last_event)

    # ---- reporting ----------------------------------------------------------------------------

    def status(self) -> dict:
        """Version, state and counters, for /diagnostics."""
        with self._lock:
            if self._loading is not None:
                state = f"loading version {self._loading.version}"
            elif self._ready is not None:
                state = f"version {self._ready[1].version} loaded, swapping at the next costmap"
            elif self._probation_left > 0:
                state = f"probation ({self._probation_left} costmaps left)"
            else:
                state = "running"
            return {
                "version": self.version,
                "state": state,
                "swaps": self.counts["swaps"],
                "rollbacks": self.counts["rollbacks"],
                "refused": self.counts["refused"],
                "last event": self.last_event,
            }
