"""The pieces the adapt node wires together, ROS-free: a received local map as the sample stream
reads it (:class:`MapView`) and the learner on its own thread (:class:`LearnerWorker`).

The node's callbacks feed a :class:`~hdif.online.samples.SampleStream` and hand the finished
batches to :meth:`LearnerWorker.submit` (a bounded queue: when the learner falls behind, batches
are dropped and counted, never queued without bound). The worker thread adds them to the
:class:`~hdif.online.learner.OnlineLearner` in arrival order and runs a round whenever one is due;
the batches that arrive during a round wait in the queue, so the rounds and their results depend
only on the samples, not on how long a round took.
"""

from __future__ import annotations

import logging
import queue
import threading

import numpy as np

logger = logging.getLogger(__name__)

HEIGHT_LAYERS = ("height_min", "height_max", "height_mean")


class MapView:
    """A received local map (layers with heights relative to ``center_z``, the way costmap_node
    publishes ``hdif/local_map``) presented as :meth:`SampleStream.cut` reads a
    :class:`~hdif.mapping.LocalMap`: ``geometry`` and ``layers(reference_z)``."""

    def __init__(self, layers: dict, geometry, center_z: float):
        missing = [k for k in ("r", "g", "b", *HEIGHT_LAYERS, "height_std", "unknown") if k not in layers]
        if missing:
            raise ValueError(f"local map: layers {missing} missing (has {sorted(layers)})")
        if not np.isfinite(center_z):
            raise ValueError(f"local map: centre height {center_z!r} is not finite")
        self.geometry = geometry
        self._layers = layers
        self.center_z = float(center_z)

    def layers(self, reference_z: float = 0.0) -> dict:
        """The layers, heights relative to ``reference_z`` (0: absolute, in the map frame)."""
        shift = np.float32(self.center_z - float(reference_z))
        return {k: (v + shift if k in HEIGHT_LAYERS else v) for k, v in self._layers.items()}


class LearnerWorker:
    """Runs an :class:`~hdif.online.learner.OnlineLearner` on a daemon thread (module doc).

    ``on_accept(result)`` is called on the worker thread with every accepted
    :class:`~hdif.online.learner.RoundResult`. A round that raises is logged in one line and
    counted; the worker goes on with the next batches. :meth:`report` is safe from any thread."""

    def __init__(self, learner, on_accept, queue_size: int = 64):
        self.learner = learner
        self.on_accept = on_accept
        self.queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self.counts = {"batches": 0, "batches dropped (learner busy)": 0, "round errors": 0}
        self._report = dict(learner.report(), busy=False)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None

    def submit(self, batch) -> bool:
        """Queue a batch for the learner; False (counted) when the queue is full."""
        if len(batch) == 0:
            return True
        try:
            self.queue.put_nowait(batch)
        except queue.Full:
            with self._lock:
                self.counts["batches dropped (learner busy)"] += 1
            return False
        return True

    def start(self) -> None:
        """Start the worker thread."""
        self._thread = threading.Thread(target=self._run, name="online-learner", daemon=True)
        self._thread.start()

    def stop(self, save: bool = True) -> None:
        """End the thread after its current round; ``save``: persist the learner's state."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=120.0)
        if save:
            try:
                self.learner.save()
            except OSError as e:
                logger.error("online learner: saving at shutdown failed: %s", e)

    def process(self, batch) -> list:
        """Add one batch and run the rounds it makes due (the worker's step; tests call it directly)."""
        results = []
        self.learner.add(batch)
        with self._lock:
            self.counts["batches"] += 1
        while self.learner.due and not self._stop.is_set():
            self._publish_report(busy=True)
            try:
                result = self.learner.run_round()
            except (RuntimeError, ValueError, OSError) as e:
                with self._lock:
                    self.counts["round errors"] += 1
                logger.error("online learner: round failed: %s", str(e).splitlines()[0] if str(e) else e)
                self.learner.counters.since_round = 0  # wait for new samples before trying again
                break
            results.append(result)
            if result.accepted:
                self.on_accept(result)
        self._publish_report(busy=False)
        return results

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                batch = self.queue.get(timeout=0.5)
            except queue.Empty:
                continue
            self.process(batch)

    def _publish_report(self, busy: bool) -> None:
        snapshot = dict(self.learner.report(), busy=busy)
        with self._lock:
            self._report = snapshot

    def report(self) -> dict:
        """The learner's counters as of its last batch or round, plus the worker's own."""
        with self._lock:
            return {**self._report, **self.counts, "queued": self.queue.qsize()}
