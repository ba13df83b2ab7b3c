"""Self-supervised samples formed while driving: the (window, speed, cost) samples ``hdif dataset``
forms offline from bags (:mod:`hdif.learning.dataset`), formed from live streams instead.

:class:`SampleStream` is fed odometry, IMU and (optionally) clouds in arrival order and hands
out finished samples batch by batch. It uses the offline pipeline's own pieces, so on the same
drive it gives the same samples (``test_online_samples`` checks it against ``plan_bag`` +
``crop_bag_batches``):

- **where**: every ``every_m`` of travel, travel summed from the same per-interval increments
  (:func:`~hdif.learning.dataset.travel_increments`: nothing while slower than ``min_speed`` or
  across an odometry gap), the time each multiple is reached by
  :func:`~hdif.learning.dataset.first_time_at_travel`, pose (linear position, slerp rotation) and
  speed from :class:`~hdif.learning.dataset.Trajectory` over the odometry around it;
- **label**: the IMU bandpower of the ``window_s`` window ending at the sample, computed by
  :meth:`hdif.cost.StreamingImuCost.window_costs` (the imu_cost_node's computation) on the vertical
  acceleration in the base frame (:func:`~hdif.imu_frame.vertical_acceleration`), normalised
  by the model's cost statistics; a window over an IMU gap is skipped;
- **window**: the rotated 2 x 2 m patch (64 x 64 x 8) cut from a :class:`hdif.mapping.LocalMap`
  (the costmap node's map) with :func:`hdif.patches.extract_patches`, heights relative to the base
  height at the sample, dropped when more than ``max_unknown_fraction`` unknown
  (:func:`~hdif.learning.dataset.known_enough`). :meth:`SampleStream.insert_cloud` registers a cloud
  into such a map with :func:`~hdif.learning.dataset.register_points` at the odometry pose of its stamp.

Online differences, by necessity:

- Offline a patch sees the clouds up to ``future_m`` (2 m) of travel after its sample. The local
  map keeps only a few metres behind the robot, so a sample waits ``delay_m`` of travel (default
  0.5 m) before its patch is cut; :func:`max_delay_m` is the most a map can afford before the
  patch leaves it behind the robot. With a forward sensor the ground under the robot was seen
  before the robot got there, so the clouds after the sample add little.
- Offline, odometry and IMU messages a little out of order are sorted; online a message not newer
  than the last one is dropped and counted.
- The IMU buffer holds the last ``imu_buffer_s`` (default 3 windows): a sample whose window has
  left it before the IMU reached the sample's time is counted invalid.
- There is no train/val split or high:low balancing here: each sample carries its split unit
  (``trajectory`` = ``floor(travel / segment_m)``, the offline segment) and the replay buffer
  (:mod:`hdif.online.buffer`) decides what to keep.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from hdif import cost as costmod
from hdif.imu_frame import vertical_acceleration
from hdif.learning.dataset import (
    DatasetConfig,
    Trajectory,
    first_time_at_travel,
    known_enough,
    register_points,
    travel_increments,
)
from hdif.mapping import LocalMap, LocalMapConfig
from hdif.patches import extract_patches

logger = logging.getLogger(__name__)

# The per-sample arrays a batch holds: those ``hdif dataset`` writes to its shards, minus ``bag``.
SAMPLE_ARRAYS = ("patches", "cost", "speed", "trajectory", "time", "pose", "bandpower", "unknown_fraction")
# A batch holds the travel at each sample too (the online learner's split guard needs it).
_BATCH_ARRAYS = (*SAMPLE_ARRAYS, "travel")


def max_delay_m(map_config: LocalMapConfig, patch_size_m: float = 2.0, n_headings: int = 3600) -> float:
    """The most travel (m) a sample can wait before the local map no longer holds its whole patch,
    whatever the heading: the map is axis-aligned and centred ``lookahead`` ahead of the robot,
    and a patch a distance d behind the robot reaches ``half (|cos| + |sin|)`` further along
    each axis. Checked over ``n_headings`` headings (the worst is a little off an axis: for a
    square map of half side A, half patch h and look-ahead l it is sqrt(A^2 - h^2) - h - l)."""
    yaw = np.linspace(0.0, 2.0 * math.pi, n_headings, endpoint=False)
    c, s = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
    reach = 0.5 * patch_size_m * (c + s)  # the patch's half extent along x (and along y)
    la = map_config.lookahead
    with np.errstate(divide="ignore"):
        # Along x: (la + d) |cos| + reach <= Lx / 2, so d <= (Lx / 2 - reach) / |cos| - la.
        dx = np.where(c > 1e-12, (0.5 * map_config.length_x - reach) / np.maximum(c, 1e-12) - la, np.inf)
        dy = np.where(s > 1e-12, (0.5 * map_config.length_y - reach) / np.maximum(s, 1e-12) - la, np.inf)
    return float(min(dx.min(), dy.min()))


@dataclass
class SampleBatch:
    """Finished samples, arrays named as in the offline shards (first dimension: samples)."""

    patches: np.ndarray  # (K, 8, P, P) float32 raw patches (NaN where unknown)
    cost: np.ndarray  # (K,) float32
    speed: np.ndarray  # (K,) float32, m/s
    trajectory: np.ndarray  # (K,) int64: split unit (segment of segment_m travel)
    time: np.ndarray  # (K,) float64, s
    pose: np.ndarray  # (K, 4) float64: x, y, z, yaw of the base in odom
    bandpower: np.ndarray  # (K,) float32
    unknown_fraction: np.ndarray  # (K,) float32
    travel: np.ndarray  # (K,) float64: distance travelled at the sample (m), as ``trajectory`` counts it

    def __len__(self) -> int:
        return int(self.cost.shape[0])

    def arrays(self) -> dict:
        """The arrays by name (``ShardWriter.add``'s keyword arguments)."""
        return {k: getattr(self, k) for k in SAMPLE_ARRAYS}

    @classmethod
    def empty(cls, pixels: int) -> SampleBatch:
        """A batch of no samples."""
        return cls(
            np.zeros((0, 8, pixels, pixels), np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.int64),
            np.zeros(0, np.float64),
            np.zeros((0, 4), np.float64),
            np.zeros(0, np.float32),
            np.zeros(0, np.float32),
            np.zeros(0, np.float64),
        )

    @classmethod
    def concatenate(cls, batches, pixels: int) -> SampleBatch:
        """One batch holding the samples of ``batches`` in order."""
        batches = [b for b in batches if len(b)]
        if not batches:
            return cls.empty(pixels)
        return cls(**{k: np.concatenate([getattr(b, k) for b in batches]) for k in _BATCH_ARRAYS})

    def select(self, mask) -> SampleBatch:
        """The samples where ``mask`` (bool (K,)) is true, in order."""
        return SampleBatch(**{k: getattr(self, k)[mask] for k in _BATCH_ARRAYS})


@dataclass
class _Odom:
    t: float
    p: np.ndarray  # (3,)
    q: np.ndarray  # (4,) x, y, z, w
    v: np.ndarray  # (3,) linear velocity
    travel: float  # travel at this message (m)

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.v))


class SampleStream:
    """Forms samples from odometry, IMU and a local map as they arrive (module doc).

    Call :meth:`add_odometry` and :meth:`add_imu` with every message (each stream in stamp
    order), keep a :class:`LocalMap` filled (the costmap node's, or one filled through
    :meth:`insert_cloud`), and call :meth:`cut` with it from time to time: it returns the samples
    whose patch is due. ``report`` counts what was dropped and why. Not thread-safe: one caller
    (or the caller's lock).
    """

    def __init__(
        self,
        imu_profile: costmod.ImuCostProfile,
        stats: costmod.CostStats | None = None,
        config: DatasetConfig | None = None,
        delay_m: float = 0.5,
        map_config: LocalMapConfig | None = None,
        R_base_imu=None,
        imu_buffer_s: float | None = None,
        odometry_buffer_s: float = 10.0,
    ):
        self.cfg = config or DatasetConfig()
        self.profile = imu_profile
        stats = stats if stats is not None else imu_profile.stats
        if stats is None:
            raise ValueError(
                f"SampleStream: profile {imu_profile.name!r} has no cost statistics; pass the model's "
                "(checkpoint cost_statistics) so that online labels are on the model's scale"
            )
        self.stats = stats
        if not (math.isfinite(delay_m) and delay_m >= 0):
            raise ValueError(f"SampleStream: delay_m must be finite and >= 0, got {delay_m!r}")
        mc = map_config or LocalMapConfig()
        if abs(mc.resolution - self.cfg.resolution) > 1e-9 * self.cfg.resolution:
            raise ValueError(
                f"SampleStream: the local map's resolution {mc.resolution} m differs from the samples' "
                f"{self.cfg.resolution} m (DatasetConfig.resolution)"
            )
        limit = max_delay_m(mc, self.cfg.patch_size_m)
        if delay_m > limit:
            raise ValueError(
                f"SampleStream: delay_m {delay_m} m is more than the {limit:.2f} m the local map "
                f"({mc.length_x} x {mc.length_y} m, lookahead {mc.lookahead} m) keeps behind the robot for a "
                f"{self.cfg.patch_size_m} m patch"
            )
        if not (math.isfinite(odometry_buffer_s) and odometry_buffer_s > 0):
            raise ValueError(f"SampleStream: odometry_buffer_s must be finite and > 0, got {odometry_buffer_s!r}")
        self.delay_m = float(delay_m)
        self.map_config = mc
        self.R_base_imu = np.eye(3) if R_base_imu is None else np.asarray(R_base_imu, np.float64)
        if self.R_base_imu.shape != (3, 3) or not np.all(np.isfinite(self.R_base_imu)):
            raise ValueError(f"SampleStream: R_base_imu must be a finite 3 x 3 rotation, got {self.R_base_imu!r}")
        self.imu = costmod.StreamingImuCost(imu_profile, stats, imu_buffer_s)
        self.odometry_buffer_s = float(odometry_buffer_s)
        self._odom: deque = deque()
        self._next_k = 1  # the next multiple of every_m to reach
        self._crossed: list = []  # (time, travel) reached in the newest interval, awaiting the next message
        self._awaiting_imu: list = []  # dicts: time, pose, speed, travel
        self._awaiting_map: list = []  # the same plus bandpower, cost
        self.last_error: str | None = None  # the last IMU error (logged once per distinct message)
        self.report = {
            "odometry": 0,
            "odometry_late": 0,
            "odometry_nonfinite": 0,
            "imu_late": 0,
            "imu_nonfinite": 0,
            "candidates": 0,
            "imu_window_invalid": 0,
            "unknown_dropped": 0,
            "samples": 0,
            "clouds": 0,
            "clouds_without_odometry": 0,
        }

    # ---- inputs ---------------------------------------------------------------------------------

    @property
    def travel(self) -> float:
        """Distance travelled so far (m), as the offline trajectory counts it."""
        return self._odom[-1].travel if self._odom else 0.0

    def add_odometry(self, stamp: float, position, orientation, linear_velocity) -> None:
        """One odometry message: base position (3,) and orientation (x, y, z, w) in odom, linear
        velocity (3,) (its norm is the speed). Non-finite or not newer than the last: counted, dropped."""
        t = float(stamp)
        p = np.asarray(position, np.float64).reshape(3)
        q = np.asarray(orientation, np.float64).reshape(4)
        v = np.asarray(linear_velocity, np.float64).reshape(3)
        if not (math.isfinite(t) and np.isfinite(p).all() and np.isfinite(q).all() and np.isfinite(v).all()):
            self.report["odometry_nonfinite"] += 1
            return
        if np.linalg.norm(q) <= 1e-9:
            self.report["odometry_nonfinite"] += 1
            return
        if self._odom and t <= self._odom[-1].t:
            self.report["odometry_late"] += 1
            return
        self.report["odometry"] += 1
        if not self._odom:
            self._odom.append(_Odom(t, p, q, v, 0.0))
            return
        prev = self._odom[-1]
        step, _ = travel_increments(
            [prev.t, t], np.stack([prev.p, p]), [prev.speed, float(np.linalg.norm(v))], *self._travel_args()
        )
        new = _Odom(t, p, q, v, prev.travel + float(step[0]))
        self._odom.append(new)
        # Samples reached in the interval before: their pose needs the message after (a sample on
        # a message's stamp is dropped offline when the interval after it is a gap).
        self._finish_crossed(final=False)
        self._cross(prev, new)
        while len(self._odom) > 3 and self._odom[1].t < t - self.odometry_buffer_s:
            self._odom.popleft()
        self._evaluate_imu()

    def add_imu(self, stamp: float, linear_acceleration) -> None:
        """One IMU message: specific force (3,) in the IMU frame (rotated to the base by ``R_base_imu``)."""
        acc = np.asarray(linear_acceleration, np.float64).reshape(1, 3)
        if not np.isfinite(acc).all():
            self.report["imu_nonfinite"] += 1  # a dropped sample; the gap rule judges the hole
            return
        late, bad = self.imu.dropped_late, self.imu.dropped_nonfinite
        self.imu.push(float(stamp), float(vertical_acceleration(acc, self.R_base_imu)[0]))
        self.report["imu_late"] += self.imu.dropped_late - late
        self.report["imu_nonfinite"] += self.imu.dropped_nonfinite - bad
        self._evaluate_imu()

    def pose_at(self, stamp: float):
        """(x, y, z, yaw) of the base at ``stamp`` from the buffered odometry, or None when it does
        not cover the stamp (not yet, too old, or inside an odometry gap)."""
        traj = self._trajectory(list(self._odom))
        if traj is None or not traj.covers([stamp])[0]:
            return None
        R, p = traj.pose([stamp])
        return float(p[0, 0]), float(p[0, 1]), float(p[0, 2]), float(np.arctan2(R[0, 1, 0], R[0, 0, 0]))

    def insert_cloud(self, local_map: LocalMap, xyz, rgb, stamp: float, R_base_sensor=None, t_base_sensor=None) -> bool:
        """Register a cloud (sensor frame; ``R_base_sensor`` None: already in odom) at the odometry
        pose of its stamp and insert it into ``local_map``. False (counted) when the odometry does
        not cover the stamp yet: insert it again after more odometry, or drop it."""
        self.report["clouds"] += 1
        traj = self._trajectory(list(self._odom))
        if traj is None or not traj.covers([stamp])[0]:
            self.report["clouds_without_odometry"] += 1
            return False
        R_ob, p_ob = traj.pose([stamp])
        if R_base_sensor is None:
            pts = np.asarray(xyz, np.float64)
        else:
            pts = register_points(xyz, np.asarray(R_base_sensor), np.asarray(t_base_sensor), R_ob[0], p_ob[0])
        yaw = float(np.arctan2(R_ob[0, 1, 0], R_ob[0, 0, 0]))
        local_map.insert(pts, np.asarray(rgb), pose=(float(p_ob[0, 0]), float(p_ob[0, 1]), yaw, float(p_ob[0, 2])))
        return True

    # ---- outputs --------------------------------------------------------------------------------

    @property
    def pending(self) -> int:
        """Samples reached but not yet handed out (waiting for odometry, IMU or travel)."""
        return len(self._crossed) + len(self._awaiting_imu) + len(self._awaiting_map)

    def due(self) -> int:
        """Samples whose patch :meth:`cut` would cut now (``delay_m`` travelled since): a caller
        that must decode a map message first can skip it when there are none."""
        return sum(1 for c in self._awaiting_map if c["travel"] + self.delay_m <= self.travel)

    def cut(self, local_map: LocalMap, flush: bool = False) -> SampleBatch:
        """The samples whose patch is due (``delay_m`` travelled since; all of them with ``flush``,
        at the end of a drive), cut from ``local_map``; patches too unknown are dropped (counted)."""
        if flush:
            self._finish_crossed(final=True)
            self._evaluate_imu()
        due = [c for c in self._awaiting_map if flush or c["travel"] + self.delay_m <= self.travel]
        if not due:
            return SampleBatch.empty(self.cfg.patch_pixels)
        self._awaiting_map = [c for c in self._awaiting_map if not (flush or c["travel"] + self.delay_m <= self.travel)]
        cfg = self.cfg
        geometry = local_map.geometry
        if abs(geometry.resolution - cfg.resolution) > 1e-9 * cfg.resolution:
            raise ValueError(
                f"SampleStream.cut: the local map's resolution {geometry.resolution} m differs from the "
                f"samples' {cfg.resolution} m"
            )
        layers = local_map.layers(reference_z=0.0)  # absolute heights, made relative per sample below
        pose = np.array([c["pose"] for c in due], np.float64)
        patches = extract_patches(
            layers, geometry, pose[:, [0, 1, 3]], cfg.patch_size_m, cfg.patch_pixels, height_reference=pose[:, 2]
        )
        unknown, ok = known_enough(patches, cfg.max_unknown_fraction)
        self.report["unknown_dropped"] += int((~ok).sum())
        self.report["samples"] += int(ok.sum())
        travel = np.array([c["travel"] for c in due], np.float64)
        return SampleBatch(
            patches=patches[ok],
            cost=np.array([c["cost"] for c in due], np.float64)[ok].astype(np.float32),
            speed=np.array([c["speed"] for c in due], np.float64)[ok].astype(np.float32),
            trajectory=np.floor(travel / cfg.segment_m).astype(np.int64)[ok],
            time=np.array([c["time"] for c in due], np.float64)[ok],
            pose=pose[ok],
            bandpower=np.array([c["bandpower"] for c in due], np.float64)[ok].astype(np.float32),
            unknown_fraction=unknown[ok].astype(np.float32),
            travel=travel[ok],
        )

    # ---- internals ------------------------------------------------------------------------------

    def _travel_args(self) -> tuple:
        return (self.cfg.min_speed, self.cfg.max_odom_gap_s)

    def _trajectory(self, odom: list) -> Trajectory | None:
        if len(odom) < 2:
            return None
        return Trajectory(
            [o.t for o in odom],
            np.stack([o.p for o in odom]),
            np.stack([o.q for o in odom]),
            np.stack([o.v for o in odom]),
            self.cfg.min_speed,
            self.cfg.max_odom_gap_s,
            "online odometry",
        )

    def _cross(self, prev: _Odom, new: _Odom) -> None:
        """Record the multiples of ``every_m`` the travel reached between two messages."""
        every = self.cfg.every_m
        if new.travel <= prev.travel:
            return
        k_last = self._next_k
        while every * k_last <= new.travel:
            k_last += 1
        if k_last == self._next_k:
            return
        s = every * np.arange(self._next_k, k_last)
        times = first_time_at_travel([prev.t, new.t], [prev.travel, new.travel], s)
        self._crossed.extend(zip(times.tolist(), s.tolist()))
        self.report["candidates"] += len(s)
        self._next_k = k_last

    def _finish_crossed(self, final: bool) -> None:
        """Pose and speed of the samples reached in the interval before the newest message, from
        the odometry around them (the newest message decides whether one on a stamp is covered)."""
        if not self._crossed:
            return
        odom = list(self._odom)
        # The crossed samples lie in the interval ending at odom[-2] (odom[-1] with final).
        k = len(odom) - (1 if final else 2)
        window = odom[max(0, k - 1) : k + 1] if final else odom[max(0, k - 1) : k + 2]
        traj = self._trajectory(window)
        times = np.array([c[0] for c in self._crossed])
        self._crossed = []
        covered = traj.covers(times)
        times = times[covered]
        if times.size == 0:
            return
        R, p = traj.pose(times)
        yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        speed = traj.speed_at(times)
        travel = np.interp(times, [o.t for o in window], [o.travel for o in window])
        for i in range(times.size):
            self._awaiting_imu.append(
                {
                    "time": float(times[i]),
                    "pose": (float(p[i, 0]), float(p[i, 1]), float(p[i, 2]), float(yaw[i])),
                    "speed": float(speed[i]),
                    "travel": float(travel[i]),
                }
            )

    def _evaluate_imu(self) -> None:
        """Label the samples whose IMU window the buffer now reaches; invalid windows are dropped."""
        newest = self.imu.newest_stamp
        if newest is None or not self._awaiting_imu:
            return
        ready = [c for c in self._awaiting_imu if c["time"] <= newest]
        if not ready:
            return
        self._awaiting_imu = [c for c in self._awaiting_imu if c["time"] > newest]
        try:
            wc = self.imu.window_costs([c["time"] for c in ready])
        except ValueError as e:  # e.g. an IMU too slow for the band: a diagnostic, not a crash
            self.report["imu_window_invalid"] += len(ready)
            if str(e) != self.last_error:
                logger.warning("SampleStream: IMU windows skipped: %s", e)
            self.last_error = str(e)
            return
        for c, ok, bp, cost in zip(ready, wc.valid, wc.bandpower, wc.cost):
            if not ok:
                self.report["imu_window_invalid"] += 1
                continue
            c["bandpower"], c["cost"] = float(bp), float(cost)
            self._awaiting_map.append(c)
