"""Self-supervised data sets from drives: ``hdif dataset BAG... --profile P --out DIR`` (paper §III-D).

ROS-free: :mod:`hdif.ros.bags` turns bags into numpy records; everything here works on arrays.

Pipeline (docs/dataset.md has the reasoning and the numbers):

1. **Plan** (odometry + IMU of every bag, no clouds; cheap). Odometry and IMU streams are put in
   time order (:func:`order_stream`: small reorderings sorted and counted, a backward jump larger
   than ``reorder_tolerance_s`` is an error naming bag and topic). The trajectory is sampled every
   ``every_m`` of travel (:func:`sample_by_travel`; travel accumulates only while the odometry
   speed exceeds ``min_speed``, so jitter at rest adds no samples). Each sample gets the base pose,
   the odometry speed ‖v‖ and the IMU bandpower of the ``window_s`` window *ending* at the sample
   (vertical = the base frame's z, IMU rotated by its static extrinsics).
2. **Split** by trajectory: contiguous stretches of ``segment_m`` travel (or whole bags) go to
   train or val as units, seeded; then every train sample within ``guard_m`` (space) or one IMU
   window (time) of a val sample of the same bag is dropped, so no train patch overlaps a val
   patch and no IMU window is shared (revisits included).
3. **Labels**: the profile's cost statistics, or, when it has none, statistics fitted on the train
   split's bandpowers (recorded in the manifest; training stores them with the model).
4. **Balance** high:low cost to ``balance_ratio`` (paper: 2:1) per split by seeded subsampling;
   high = cost above ``high_cost_threshold`` (default: the train split's median cost).
5. **Crop** (one streaming pass over each bag's clouds): each cloud is registered sensor ->
   base (static tf) -> odom (odometry pose interpolated at the cloud stamp: linear position, slerp
   rotation) and added to the aggregated maps of the trajectory *chunks* whose cloud window it falls
   in. A chunk is ``chunk_m`` of consecutive kept samples; its map holds the clouds taken from
   ``history_m`` of travel before its first sample to ``future_m`` after its last, restricted to
   tiles near its samples. Memory is therefore bounded by a few chunks, not by the bag's length;
   the price is that a revisit long after (more than ``history_m`` of travel) does not add to an old
   patch (odometry drift would blur it anyway). At each kept sample the rotated 2 x 2 m patch
   (64 x 64 x 8) under the robot is cut, heights relative to the base height there; a patch more
   than ``max_unknown_fraction`` unknown is dropped (counted; the achieved ratio is recorded).
6. **Write** shards via :mod:`hdif.learning.shards` (atomic files, manifest after each shard), flushed at
   every bag's end; ``progress.json`` records the bags done and the shard count after each, so an
   interrupted run resumes at the next bag after removing any shard of the bag it was in. A run
   that fails removes the shards of the bag it failed in before re-raising.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
import sys
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from hdif import cost as costmod
from hdif.config import ShareNotFound, config_dir
from hdif.imu_frame import vertical_acceleration  # the imu_cost_node's rule too
from hdif.log_setup import configure_logging
from hdif.strict_keys import reject_unknown_keys, require_mapping
from hdif.yaml_files import YamlFileError, load_yaml_file

logger = logging.getLogger(__name__)

PROGRESS = "progress.json"
PROGRESS_FORMAT = "hdif-dataset-progress"
PROGRESS_VERSION = 1
SPLIT_UNITS = ("segment", "bag")


class DatasetError(ValueError):
    """Input or configuration that cannot make a data set; the message says what and where."""


# ---------------------------------------------------------------------------------------------
# Configuration (the profile's dataset: section, overridden by the command line)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DatasetConfig:
    """How samples are taken, cropped, labelled, split and balanced (the paper's values by default)."""

    every_m: float = 0.20  # travel between samples (the paper's inference stride)
    patch_size_m: float = 2.0
    patch_pixels: int = 64
    resolution: float = 0.02  # map cell (the local map's)
    max_height_above_base: float = 2.0
    history_m: float = 20.0  # clouds from this much travel before a chunk's first sample...
    future_m: float = 2.0  # ...to this much after its last
    chunk_m: float = 20.0
    tile_cells: int = 256  # 5.12 m tiles: fewer, larger bincounts beat tight swaths (measured)
    min_speed: float = 0.1  # m/s; slower odometry intervals add no travel
    max_unknown_fraction: float = 0.5
    val_fraction: float = 0.2
    split_by: str = "segment"
    segment_m: float = 50.0
    guard_m: float = 3.0  # > the patch diagonal (2.83 m): train and val patches never overlap
    balance_ratio: float | None = 2.0  # high:low; None or 0 = keep the natural distribution
    high_cost_threshold: object = "median"  # "median" (of the train split) or a cost in [0, 1]
    stats_method: str = "minmax"
    stats_percentiles: tuple = (1.0, 99.0)
    reorder_tolerance_s: float = 0.5
    max_odom_gap_s: float = 0.5  # no pose is interpolated across a longer odometry gap
    shard_size: int = 1024
    seed: int = 0

    def __post_init__(self):
        def positive(name, allow_zero=False):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float))
                or not math.isfinite(v)
                or v < 0
                or (v == 0 and not allow_zero)
            ):
                raise DatasetError(
                    f"dataset config: {name} must be a finite number {'>= 0' if allow_zero else '> 0'}, got {v!r}"
                )

        for n in (
            "every_m",
            "patch_size_m",
            "resolution",
            "max_height_above_base",
            "chunk_m",
            "segment_m",
            "reorder_tolerance_s",
            "max_odom_gap_s",
        ):
            positive(n)
        for n in ("history_m", "future_m", "min_speed", "guard_m"):
            positive(n, allow_zero=True)
        for n in ("patch_pixels", "tile_cells", "shard_size"):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise DatasetError(f"dataset config: {n} must be an integer >= 1, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise DatasetError(f"dataset config: seed must be an integer >= 0, got {self.seed!r}")
        if not (isinstance(self.val_fraction, (int, float)) and 0.0 <= self.val_fraction < 1.0):
            raise DatasetError(f"dataset config: val_fraction must be in [0, 1), got {self.val_fraction!r}")
        if not (0.0 <= self.max_unknown_fraction <= 1.0):
            raise DatasetError(
                f"dataset config: max_unknown_fraction must be in [0, 1], got {self.max_unknown_fraction!r}"
            )
        if self.split_by not in SPLIT_UNITS:
            raise DatasetError(f"dataset config: split_by must be one of {SPLIT_UNITS}, got {self.split_by!r}")
        r = self.balance_ratio
        if r is not None and (isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r < 0):
            raise DatasetError(f"dataset config: balance_ratio must be a number >= 0 or null, got {r!r}")
        t = self.high_cost_threshold
        if not (t == "median" or (isinstance(t, (int, float)) and not isinstance(t, bool) and 0.0 <= t <= 1.0)):
            raise DatasetError(f"dataset config: high_cost_threshold must be 'median' or a cost in [0, 1], got {t!r}")
        if self.stats_method not in costmod.STATS_METHODS:
            raise DatasetError(
                f"dataset config: stats_method must be one of {costmod.STATS_METHODS}, got {self.stats_method!r}"
            )
        p = tuple(self.stats_percentiles)
        if len(p) != 2 or not (0.0 <= p[0] < p[1] <= 100.0):
            raise DatasetError(
                f"dataset config: stats_percentiles must be [lo, hi] with 0 <= lo < hi <= 100, got {self.stats_percentiles!r}"
            )
        object.__setattr__(self, "stats_percentiles", (float(p[0]), float(p[1])))

    @property
    def balancing(self) -> bool:
        """Whether high-cost samples are balanced against low-cost ones (``balance_ratio`` set)."""
        return bool(self.balance_ratio)

    @classmethod
    def from_dict(cls, d: dict | None) -> DatasetConfig:
        """A config from a mapping of its fields (None: the defaults); DatasetError on unknown keys."""
        if d is None:
            return cls()
        require_mapping(d, "dataset config", DatasetError)
        reject_unknown_keys(d, cls.__dataclass_fields__, "dataset config", DatasetError)
        d = dict(d)
        if "stats_percentiles" in d:
            d["stats_percentiles"] = tuple(d["stats_percentiles"])
        return cls(**d)

    def to_dict(self) -> dict:
        """The config as plain values (JSON ready)."""
        d = asdict(self)
        d["stats_percentiles"] = list(self.stats_percentiles)
        return d


@dataclass(frozen=True)
class DatasetProfile:
    """Everything a profile YAML says about building data sets for one robot."""

    name: str
    imu: costmod.ImuCostProfile
    topics: object  # hdif.ros.bags.TopicConfig (imported lazily: bags needs rosbag)
    dataset: DatasetConfig


def _profile_dirs() -> list:
    dirs = []
    if os.environ.get("HDIF_PROFILE_DIR"):
        dirs.append(Path(os.environ["HDIF_PROFILE_DIR"]))
    try:
        dirs.append(config_dir("profiles"))  # source tree or install share
    except ShareNotFound:
        pass  # only explicit paths and cost's built-in profiles then
    return dirs


def load_dataset_profile(spec) -> DatasetProfile:
    """A profile by YAML path or by name (config/profiles/<name>.yaml, then cost's built-ins)."""
    from hdif.ros.bags import TopicConfig

    s = str(spec)
    path = Path(s)
    if not (path.suffix in (".yaml", ".yml") or path.exists()):
        for d in _profile_dirs():
            if (d / f"{s}.yaml").is_file():
                path = d / f"{s}.yaml"
                break
        else:
            if s in costmod.BUILTIN_PROFILES:
                imu = costmod.load_profile(s)
                return DatasetProfile(s, imu, TopicConfig(), DatasetConfig())
            raise DatasetError(
                f"profile {s!r}: no such file, and not a profile name "
                f"(known: {sorted(costmod.BUILTIN_PROFILES)}; or give a .yaml path)"
            )
    if not path.is_file():
        raise DatasetError(f"profile {s!r}: no such file")
    try:
        data = load_yaml_file(path)
    except YamlFileError as e:
        raise DatasetError(f"profile: {e}") from None
    if not isinstance(data, dict):
        raise DatasetError(f"profile {str(path)!r}: expected a mapping with imu_cost/topics/dataset sections")
    if "imu_cost" not in data:
        raise DatasetError(f"profile {str(path)!r}: no imu_cost section")
    try:
        imu = costmod.ImuCostProfile.from_dict(data, name=path.stem)
        topics = TopicConfig.from_dict(data.get("topics"))
        dataset = DatasetConfig.from_dict(data.get("dataset"))
    except ValueError as e:
        raise DatasetError(f"profile {str(path)!r}: {e}") from e
    return DatasetProfile(str(data.get("name", path.stem)), imu, topics, dataset)


# ---------------------------------------------------------------------------------------------
# Streams, frames, trajectory
# ---------------------------------------------------------------------------------------------


@dataclass
class StreamOrder:
    """How to put a message stream in stamp order, and what that took."""

    index: np.ndarray  # indices that put the stream in strictly increasing stamp order
    n_reordered: int  # messages that arrived after a later stamp (sorted)
    n_duplicates: int  # repeated stamps dropped (first kept)


def order_stream(stamps, what: str, tolerance_s: float) -> StreamOrder:
    """Order a stream by stamp. Reordering within ``tolerance_s`` (transport jitter) is sorted and
    counted; a step back by more than that means time went backwards (a restarted clock, two
    recordings in one bag) and raises, naming ``what`` and the first offending message."""
    t = np.asarray(stamps, dtype=np.float64)
    if t.size == 0:
        raise DatasetError(f"{what}: no messages")
    bad = ~np.isfinite(t)
    if bad.any():
        raise DatasetError(
            f"{what}: {int(bad.sum())} non-finite stamps (first at message {int(np.flatnonzero(bad)[0])})"
        )
    if np.all(t == 0):
        raise DatasetError(f"{what}: every header stamp is zero (the publisher did not stamp its messages)")
    running = np.maximum.accumulate(t)
    back = running - t
    if back.max(initial=0.0) > tolerance_s:
        i = int(np.flatnonzero(back > tolerance_s)[0])
        raise DatasetError(
            f"{what}: time goes backwards at message {i}: stamp {t[i]:.6f} s after {running[i]:.6f} s "
            f"({back[i]:.3f} s back, more than the {tolerance_s} s reorder tolerance); split the bag "
            "there (rosbag filter) or re-stamp it"
        )
    n_reordered = int(np.count_nonzero(back > 0))
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.concatenate([[True], np.diff(ts) > 0])
    return StreamOrder(order[keep], n_reordered, int(np.count_nonzero(~keep)))


def _quat_to_matrix(q) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, np.float64)).as_matrix()


class FrameTree:
    """Static transforms (parent -> child) and lookups between any two connected frames."""

    def __init__(self, transforms: Iterable, where: str = ""):
        self.where = where
        self.parent: dict = {}  # child -> (parent, R, t): p_parent = R p_child + t
        for tf in transforms:
            q = np.asarray(tf.rotation, np.float64)
            n = np.linalg.norm(q)
            if not np.all(np.isfinite(q)) or n < 1e-9 or not np.all(np.isfinite(tf.translation)):
                raise DatasetError(
                    f"{where}: transform {tf.parent} -> {tf.child} is not finite / has a zero quaternion"
                )
            if tf.child in self.parent:
                continue  # latched tf_static may be recorded more than once: first wins
            self.parent[tf.child] = (tf.parent, _quat_to_matrix(q / n), np.asarray(tf.translation, np.float64))

    def _to_root(self, frame: str):
        R, t = np.eye(3), np.zeros(3)
        seen = {frame}
        while frame in self.parent:
            p, Rp, tp = self.parent[frame]
            R, t = Rp @ R, Rp @ t + tp
            frame = p
            if frame in seen:
                raise DatasetError(f"{self.where}: transform cycle through frame {frame!r}")
            seen.add(frame)
        return frame, R, t

    def lookup(self, target: str, source: str) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) with p_target = R p_source + t."""
        if target == source:
            return np.eye(3), np.zeros(3)
        rs, Rs, ts = self._to_root(source)
        rt, Rt, tt = self._to_root(target)
        if rs != rt:
            have = ", ".join(f"{p} -> {c}" for c, (p, _, _) in sorted(self.parent.items())) or "none"
            raise DatasetError(
                f"{self.where}: missing tf: no transform between {target!r} and {source!r} (static transforms: {have})"
            )
        return Rt.T @ Rs, Rt.T @ (ts - tt)


def travel_increments(stamps, position, speed, min_speed: float, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per odometry interval: (the travel it adds, whether it is a gap). An interval adds its xy
    step only while the mean of its end speeds exceeds ``min_speed`` (jitter at rest adds nothing)
    and it is no longer than ``max_gap_s``. Shared by :class:`Trajectory` and the online sampler
    (:mod:`hdif.online.samples`), which sums the same increments one interval at a time."""
    t = np.asarray(stamps, np.float64)
    p = np.asarray(position, np.float64)
    v = np.asarray(speed, np.float64)
    gap = np.diff(t) > max_gap_s
    step = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    moving = 0.5 * (v[1:] + v[:-1]) > min_speed
    return np.where(moving & ~gap, step, 0.0), gap


def first_time_at_travel(stamps, travel, s) -> np.ndarray:
    """Earliest time a travel curve (``travel`` at ``stamps``, non-decreasing) reaches each ``s``,
    linear within an interval and clamped to the curve's ends."""
    t = np.asarray(stamps, np.float64)
    travel = np.asarray(travel, np.float64)
    s = np.atleast_1d(np.asarray(s, np.float64))
    i = np.clip(np.searchsorted(travel, s, side="left"), 1, len(t) - 1)
    s0, s1 = travel[i - 1], travel[i]
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(s1 > s0, (s - s0) / (s1 - s0), 1.0)
    out = t[i - 1] + np.clip(a, 0.0, 1.0) * (t[i] - t[i - 1])
    return np.where(s <= travel[0], t[0], out)


class Trajectory:
    """Odometry as a continuous pose: linear position, slerp rotation, speed; travel along it."""

    def __init__(
        self,
        stamps,
        position,
        orientation,
        linear_velocity,
        min_speed: float = 0.1,
        max_gap_s: float = 0.5,
        what: str = "odometry",
    ):
        from scipy.spatial.transform import Rotation, Slerp

        t = np.asarray(stamps, np.float64)
        p = np.asarray(position, np.float64)
        q = np.asarray(orientation, np.float64)
        v = np.asarray(linear_velocity, np.float64)
        if t.size < 2:
            raise DatasetError(f"{what}: need >= 2 odometry messages, got {t.size}")
        if np.any(np.diff(t) <= 0):
            raise DatasetError(f"{what}: stamps must be strictly increasing (use order_stream first)")
        finite = np.isfinite(p).all(1) & np.isfinite(q).all(1) & np.isfinite(v).all(1)
        norms = np.linalg.norm(q, axis=1)
        finite &= norms > 1e-9
        if not finite.all():
            # A pose with NaNs is a dropped measurement: leave it out (the gap rule then decides).
            t, p, q, v, norms = t[finite], p[finite], q[finite], v[finite], norms[finite]
            if t.size < 2:
                raise DatasetError(f"{what}: fewer than 2 finite odometry poses")
        self.n_nonfinite = int((~finite).sum())
        self.what = what
        self.t, self.p = t, p
        self.rot = Rotation.from_quat(q / norms[:, None])
        self._slerp = Slerp(t, self.rot)
        self.speed = np.linalg.norm(v, axis=1)
        self.max_gap_s = float(max_gap_s)
        step, self.gap = travel_increments(t, p, self.speed, min_speed, self.max_gap_s)  # per interval
        self.travel = np.concatenate([[0.0], np.cumsum(step)])

    @property
    def start(self) -> float:
        """First odometry stamp (s)."""
        return float(self.t[0])

    @property
    def end(self) -> float:
        """Last odometry stamp (s)."""
        return float(self.t[-1])

    @property
    def length(self) -> float:
        """Distance travelled over the whole stream (m)."""
        return float(self.travel[-1])

    def covers(self, times) -> np.ndarray:
        """True where a pose can be interpolated: inside the stream and not inside a gap."""
        q = np.atleast_1d(np.asarray(times, np.float64))
        inside = (q >= self.t[0]) & (q <= self.t[-1])
        i = np.clip(np.searchsorted(self.t, q, side="right") - 1, 0, len(self.t) - 2)
        return inside & ~self.gap[i]

    def _interp(self, q, values):
        return np.stack([np.interp(q, self.t, values[:, k]) for k in range(values.shape[1])], axis=1)

    def pose(self, times):
        """(R (K, 3, 3), p (K, 3)) of the base in odom at each time (must be covered)."""
        q = np.atleast_1d(np.asarray(times, np.float64))
        return self._slerp(q).as_matrix(), self._interp(q, self.p)

    def yaw(self, times) -> np.ndarray:
        """Heading (rad) at each time, from the interpolated rotation."""
        R, _ = self.pose(times)
        return np.arctan2(R[:, 1, 0], R[:, 0, 0])

    def speed_at(self, times) -> np.ndarray:
        """Speed (m/s) at each time, linear between odometry messages."""
        return np.interp(np.asarray(times, np.float64), self.t, self.speed)

    def travel_at(self, times) -> np.ndarray:
        """Distance travelled (m) at each time, linear between odometry messages."""
        return np.interp(np.asarray(times, np.float64), self.t, self.travel)

    def first_time_at_travel(self, s) -> np.ndarray:
        """Earliest time the travel reaches ``s`` (clamped to the stream)."""
        return first_time_at_travel(self.t, self.travel, s)

    def last_time_at_travel(self, s) -> np.ndarray:
        """Latest time the travel is still <= ``s`` (clamped to the stream)."""
        s = np.atleast_1d(np.asarray(s, np.float64))
        i = np.searchsorted(self.travel, s, side="right")  # first index with travel > s
        out = np.where(i >= len(self.t), self.t[-1], 0.0)
        j = np.clip(i, 1, len(self.t) - 1)
        s0, s1 = self.travel[j - 1], self.travel[j]
        with np.errstate(invalid="ignore", divide="ignore"):
            a = np.where(s1 > s0, (s - s0) / (s1 - s0), 0.0)
        inner = self.t[j - 1] + np.clip(a, 0.0, 1.0) * (self.t[j] - self.t[j - 1])
        return np.where(i >= len(self.t), out, inner)


def sample_by_travel(traj: Trajectory, every_m: float) -> np.ndarray:
    """Times at which the travel reaches every multiple of ``every_m`` (poses inside gaps dropped)."""
    if not every_m > 0:
        raise DatasetError(f"sample_by_travel: every_m must be > 0, got {every_m}")
    n = int(math.floor(traj.length / every_m + 1e-9))
    s = every_m * np.arange(1, n + 1)
    times = traj.first_time_at_travel(s)
    return times[traj.covers(times)]


def register_points(xyz, R_base_sensor, t_base_sensor, R_odom_base, p_odom_base) -> np.ndarray:
    """Sensor-frame points -> odom: p_odom = R_ob (R_bs p + t_bs) + p_ob (float64 (N, 3))."""
    R = R_odom_base @ R_base_sensor
    t = R_odom_base @ t_base_sensor + p_odom_base
    return np.asarray(xyz, np.float64) @ R.T + t


# ---------------------------------------------------------------------------------------------
# Plan: samples, labels, split, balance
# ---------------------------------------------------------------------------------------------


@dataclass
class BagPlan:
    """One bag's candidate samples (time order) and what the plan decided for each."""

    index: int
    path: str
    identity: dict
    duration_s: float
    n_clouds: int
    trajectory: Trajectory
    R_base_cloud: np.ndarray
    t_base_cloud: np.ndarray
    cloud_frame: str
    odom_frame: str
    base_frame: str
    time: np.ndarray
    position: np.ndarray  # (K, 3) base in odom
    yaw: np.ndarray
    speed: np.ndarray
    travel: np.ndarray
    bandpower: np.ndarray
    report: dict = field(default_factory=dict)
    unit: np.ndarray = None  # global split-unit id
    split: np.ndarray = None  # "train"/"val"
    cost: np.ndarray = None
    keep: np.ndarray = None  # chosen by the plan (guard + balance)


def imu_native_rate(stamps) -> float | None:
    """The IMU's own rate, from its stamps (1 / median interval; hdif.cost reads it the same way)."""
    t = np.sort(np.asarray(stamps, np.float64))
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else None


def log_imu_rate(where: str, topic: str, native_hz: float, used_hz: float) -> None:
    """Say at which rate a bag's IMU is read, and when it is resampled (docs/dataset.md: low-pass
    then linear interpolation at the stamps, so stamp jitter low-passes the vibration too)."""
    if native_hz > 1.1 * used_hz:  # hdif.cost.imu_windows low-passes before it downsamples
        logger.info(
            "%s: IMU %r at %.1f Hz resampled to the profile's %.1f Hz (low-pass at %.1f Hz, then linear "
            "interpolation at the stamps)",
            where,
            topic,
            native_hz,
            used_hz,
            0.45 * used_hz,
        )
    elif abs(native_hz - used_hz) > 1e-3 * used_hz:
        logger.info(
            "%s: IMU %r at %.1f Hz resampled to the profile's %.1f Hz (linear interpolation at the stamps)",
            where,
            topic,
            native_hz,
            used_hz,
        )
    else:
        logger.info("%s: IMU %r at %.1f Hz, read at its own rate", where, topic, native_hz)


def known_enough(patches: np.ndarray, max_unknown_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(unknown fraction per patch, whether it is at most ``max_unknown_fraction``): the guard that
    drops patches the map barely saw."""
    unknown = patches[:, 7].mean(axis=(1, 2))
    return unknown, unknown <= max_unknown_fraction


def plan_bag(index: int, motion, summary, profile: DatasetProfile, cfg: DatasetConfig) -> BagPlan:
    """Candidate samples of one bag from its odometry + IMU records (hdif.ros.bags.MotionRecords)."""
    where = f"bag {motion.bag!r}"
    topics = profile.topics
    report = {}
    o = order_stream(motion.odom_stamps, f"{where}: topic {topics.odom!r}", cfg.reorder_tolerance_s)
    i = order_stream(motion.imu_stamps, f"{where}: topic {topics.imu!r}", cfg.reorder_tolerance_s)
    report.update(
        odom_reordered=o.n_reordered,
        odom_duplicates=o.n_duplicates,
        imu_reordered=i.n_reordered,
        imu_duplicates=i.n_duplicates,
    )
    traj = Trajectory(
        motion.odom_stamps[o.index],
        motion.odom_position[o.index],
        motion.odom_orientation[o.index],
        motion.odom_linear_velocity[o.index],
        cfg.min_speed,
        cfg.max_odom_gap_s,
        f"{where}: {topics.odom!r}",
    )
    report["odom_nonfinite"] = traj.n_nonfinite
    tree = FrameTree(list(motion.static_transforms) + list(motion.tf_transforms), where)
    base = motion.base_frame
    if not motion.cloud_frame:
        raise DatasetError(f"{where}: the clouds on {topics.points!r} have no frame_id")
    if motion.cloud_frame == motion.odom_frame:
        R_bc, t_bc = None, None  # clouds already in odom
    else:
        R_bc, t_bc = tree.lookup(base, motion.cloud_frame)
    R_bi, _ = tree.lookup(base, motion.imu_frame) if motion.imu_frame else (np.eye(3), None)
    az = vertical_acceleration(motion.imu_linear_acceleration[i.index], R_bi)
    times = sample_by_travel(traj, cfg.every_m)
    try:
        wc = (
            costmod.imu_window_costs(motion.imu_stamps[i.index], az, times, profile.imu, stats=None)
            if times.size
            else None
        )
    except ValueError as e:
        raise DatasetError(f"{where}: IMU {topics.imu!r}: {e}") from e
    valid = wc.valid if wc is not None else np.zeros(0, bool)
    native = imu_native_rate(motion.imu_stamps[i.index])
    report.update(
        candidates=int(times.size),
        imu_window_invalid=int((~valid).sum()),
        imu_rate_hz=float(wc.rate_hz) if wc is not None else None,
        imu_native_rate_hz=native,
        travel_m=traj.length,
    )
    if wc is not None and native is not None:
        log_imu_rate(where, topics.imu, native, float(wc.rate_hz))
    times = times[valid]
    bp = wc.bandpower[valid] if wc is not None else np.zeros(0)
    R, p = traj.pose(times) if times.size else (np.zeros((0, 3, 3)), np.zeros((0, 3)))
    return BagPlan(
        index=index,
        path=motion.bag,
        identity=summary.identity(),
        duration_s=summary.duration,
        n_clouds=motion.n_clouds,
        trajectory=traj,
        R_base_cloud=R_bc,
        t_base_cloud=t_bc,
        cloud_frame=motion.cloud_frame,
        odom_frame=motion.odom_frame,
        base_frame=base,
        time=times,
        position=p,
        yaw=np.arctan2(R[:, 1, 0], R[:, 0, 0]),
        speed=traj.speed_at(times),
        travel=traj.travel_at(times),
        bandpower=bp,
        report=report,
    )


def assign_split_units(plans: list, cfg: DatasetConfig) -> None:
    """Give every sample a split unit: a contiguous ``segment_m`` stretch of travel, or its bag."""
    offset = 0
    for bp in plans:
        if cfg.split_by == "bag":
            local = np.zeros(bp.time.size, np.int64)
        else:
            local = np.floor(bp.travel / cfg.segment_m).astype(np.int64)
        bp.unit = offset + local
        offset += int(local.max(initial=-1)) + 1 if bp.time.size else 1


def choose_val_units(unit_ids: np.ndarray, counts: np.ndarray, val_fraction: float, seed: int) -> set:
    """Seeded choice of whole units for val until they hold >= val_fraction of the samples."""
    if val_fraction <= 0:
        return set()
    total = int(counts.sum())
    if len(unit_ids) < 2:
        raise DatasetError(
            f"cannot split by trajectory: all {total} samples are in one split unit; lower segment_m, "
            "split by segment instead of bag, add bags, or use --val-fraction 0"
        )
    rng = np.random.default_rng([seed, 1])
    target = val_fraction * total
    val, n = set(), 0
    for k in rng.permutation(len(unit_ids)):
        if n >= target:
            break
        val.add(int(unit_ids[k]))
        n += int(counts[k])
    if len(val) == len(unit_ids):
        raise DatasetError(
            f"cannot split by trajectory: val_fraction {val_fraction} takes every split unit "
            f"({len(unit_ids)} units); lower it or add data"
        )
    return val


def guard_mask(
    position: np.ndarray, time: np.ndarray, is_val: np.ndarray, guard_m: float, guard_s: float
) -> np.ndarray:
    """True for train samples within guard_m (xy) or guard_s of any val sample (to drop)."""
    from scipy.spatial import cKDTree

    drop = np.zeros(is_val.shape, bool)
    if not is_val.any() or is_val.all():
        return drop
    tr = np.flatnonzero(~is_val)
    if guard_m > 0:
        d, _ = cKDTree(position[is_val, :2]).query(position[tr, :2], k=1)
        drop[tr[d < guard_m]] = True
    if guard_s > 0:
        tv = np.sort(time[is_val])
        j = np.searchsorted(tv, time[tr])
        before = np.abs(time[tr] - tv[np.clip(j - 1, 0, len(tv) - 1)])
        after = np.abs(tv[np.clip(j, 0, len(tv) - 1)] - time[tr])
        drop[tr[np.minimum(before, after) < guard_s]] = True
    return drop


def balance_indices(
    cost: np.ndarray, threshold: float, ratio: float, rng: np.random.Generator, what: str = ""
) -> np.ndarray:
    """Sorted indices that enforce high:low = ratio by subsampling the over-represented side."""
    cost = np.asarray(cost, np.float64)
    high = np.flatnonzero(cost > threshold)
    low = np.flatnonzero(cost <= threshold)
    if high.size == 0 or low.size == 0:
        raise DatasetError(
            f"cannot balance {what}: {high.size} high-cost and {low.size} low-cost samples "
            f"(threshold {threshold:.4g}); set another high_cost_threshold or --balance 0"
        )
    if high.size > ratio * low.size:
        high = rng.choice(high, size=max(1, int(round(ratio * low.size))), replace=False)
    else:
        low = rng.choice(low, size=max(1, int(round(high.size / ratio))), replace=False)
    return np.sort(np.concatenate([high, low]))


@dataclass
class Plan:
    """The plan over all bags: per-bag plans, the cost statistics and their source, the balancing threshold."""

    bags: list
    stats: costmod.CostStats
    stats_source: str
    threshold: float | None
    summary: dict


def make_plan(plans: list, profile: DatasetProfile, cfg: DatasetConfig) -> Plan:
    """Split, label and balance the candidate samples of every bag (mutates the BagPlans)."""
    assign_split_units(plans, cfg)
    units = np.concatenate([bp.unit for bp in plans]) if plans else np.zeros(0, np.int64)
    if units.size == 0:
        raise DatasetError(
            "no samples: the bags hold no stretch of travel with IMU coverage "
            f"(every_m={cfg.every_m}, IMU window {profile.imu.window_s} s)"
        )
    ids, counts = np.unique(units, return_counts=True)
    val_units = choose_val_units(ids, counts, cfg.val_fraction, cfg.seed)
    guard_s = profile.imu.window_s
    n_guard = 0
    for bp in plans:
        is_val = np.isin(bp.unit, list(val_units)) if val_units else np.zeros(bp.time.size, bool)
        bp.split = np.where(is_val, "val", "train")
        drop = guard_mask(bp.position, bp.time, is_val, cfg.guard_m, guard_s)
        bp.keep = ~drop
        bp.report["guard_dropped"] = int(drop.sum())
        n_guard += int(drop.sum())
    train_bp = np.concatenate([bp.bandpower[(bp.split == "train") & bp.keep] for bp in plans])
    if train_bp.size == 0:
        raise DatasetError("no train samples left after the split guard; lower guard_m or val_fraction")
    if profile.imu.stats is not None:
        stats, source = profile.imu.stats, f"profile {profile.name}"
    else:
        try:
            stats = costmod.fit_stats(train_bp, cfg.stats_method, *cfg.stats_percentiles)
        except ValueError as e:
            raise DatasetError(f"cannot fit cost statistics on the train split: {e}") from e
        source = f"fitted ({cfg.stats_method}) on {train_bp.size} train samples"
    for bp in plans:
        bp.cost = stats.normalise(bp.bandpower)
    train_cost = stats.normalise(train_bp)
    threshold = None
    summary = {
        "candidates": int(units.size),
        "guard_dropped": n_guard,
        "val_units": len(val_units),
        "units": int(len(ids)),
    }
    for split in ("train", "val"):
        sel = [(bp, np.flatnonzero((bp.split == split) & bp.keep)) for bp in plans]
        summary[f"{split}_before_balance"] = int(sum(len(s) for _, s in sel))
    if cfg.balancing:
        threshold = (
            float(np.median(train_cost)) if cfg.high_cost_threshold == "median" else float(cfg.high_cost_threshold)
        )
        for k, split in enumerate(("train", "val")):
            sel = [(bp, np.flatnonzero((bp.split == split) & bp.keep)) for bp in plans]
            n = sum(len(s) for _, s in sel)
            if n == 0:
                continue
            flat_cost = np.concatenate([bp.cost[s] for bp, s in sel])
            chosen = balance_indices(
                flat_cost,
                threshold,
                float(cfg.balance_ratio),
                np.random.default_rng([cfg.seed, 2, k]),
                f"the {split} split",
            )
            mask = np.zeros(n, bool)
            mask[chosen] = True
            start = 0
            for bp, s in sel:
                bp.keep[s] = mask[start : start + len(s)]
                start += len(s)
    for split in ("train", "val"):
        c = np.concatenate([bp.cost[(bp.split == split) & bp.keep] for bp in plans])
        summary[f"{split}_planned"] = int(c.size)
        if threshold is not None:
            summary[f"{split}_planned_high"] = int((c > threshold).sum())
    return Plan(plans, stats, source, threshold, summary)


def plan_digest(plan: Plan, profile: DatasetProfile, cfg: DatasetConfig) -> str:
    """What a resume must match: inputs, settings and every planned sample."""
    h = hashlib.sha256()
    h.update(
        json.dumps(
            {
                "profile": profile.imu.to_dict(),
                "topics": profile.topics.to_dict(),
                "config": cfg.to_dict(),
                "bags": [bp.identity for bp in plan.bags],
                "stats": plan.stats.to_dict(),
                "threshold": plan.threshold,
            },
            sort_keys=True,
        ).encode()
    )
    for bp in plan.bags:
        for a in (bp.time, bp.keep, bp.unit):
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(np.asarray(bp.split == "val").tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------
# Crop: stream clouds into per-chunk aggregated maps, cut patches
# ---------------------------------------------------------------------------------------------


@dataclass
class _Chunk:
    idx: np.ndarray  # sample indices (into the bag plan)
    t_open: float
    t_close: float
    bbox: np.ndarray  # x_min, x_max, y_min, y_max (points outside never reach this chunk's patches)
    amap: object = None
    pending: list = field(default_factory=list)  # (xyz, rgb, base_z) not yet inserted
    n_pending: int = 0


def make_chunks(bp: BagPlan, cfg: DatasetConfig) -> list:
    """Group a bag's kept samples into chunks of ``chunk_m`` travel, each with the cloud time window and bounding box its patches need."""
    idx = np.flatnonzero(bp.keep)
    chunks = []
    radius = 0.5 * cfg.patch_size_m * math.sqrt(2.0) + 2 * cfg.resolution
    start = 0
    while start < idx.size:
        s0 = bp.travel[idx[start]]
        end = int(np.searchsorted(bp.travel[idx], s0 + cfg.chunk_m, side="right"))
        end = max(end, start + 1)
        sel = idx[start:end]
        traj = bp.trajectory
        # Clouds from history_m of travel before the chunk until future_m after it; never later
        # than the chunk's last sample plus the window of time that future_m takes at rest.
        t_open = float(traj.first_time_at_travel(bp.travel[sel[0]] - cfg.history_m)[0])
        t_close = float(traj.last_time_at_travel(bp.travel[sel[-1]] + cfg.future_m)[0])
        t_close = max(t_close, float(bp.time[sel[-1]]))
        xy = bp.position[sel, :2]
        bbox = np.array(
            [xy[:, 0].min() - radius, xy[:, 0].max() + radius, xy[:, 1].min() - radius, xy[:, 1].max() + radius]
        )
        chunks.append(_Chunk(sel, t_open, t_close, bbox))
        start = end
    return chunks


# Clouds go into a chunk's map in batches of about this many points: the map's cost is per insert
# and per tile touched (a bincount over each tile), so a few clouds at once cost little more than one.
_CROP_BATCH_POINTS = 100_000


class _BagCropper:
    """The state of :func:`crop_bag` over one bag: the chunks, which are open, and the counts."""

    def __init__(self, bp: BagPlan, cfg: DatasetConfig):
        self.bp, self.cfg = bp, cfg
        self.chunks = make_chunks(bp, cfg)
        self.where = f"bag {bp.path!r}"
        self.rep = {
            "clouds": 0,
            "clouds_empty": 0,
            "clouds_without_odometry": 0,
            "clouds_late": 0,
            "clouds_reordered": 0,
            "points": 0,
            "points_nonfinite": 0,
            "points_too_high": 0,
            "chunks": len(self.chunks),
            "peak_map_mib": 0.0,
        }
        self.radius = 0.5 * cfg.patch_size_m * math.sqrt(2.0) + 2 * cfg.resolution
        self.lo = 0  # first chunk not yet closed
        self.latest = -math.inf

    def flush(self, ch: _Chunk) -> None:
        """Insert the chunk's pending clouds into its map. Each point was already height-filtered
        against its own cloud's base height, so the batch's highest base height makes the map's own
        filter a no-op."""
        from hdif.mapping import AggregatedMap

        if not ch.pending:
            return
        cfg = self.cfg
        if ch.amap is None:
            ch.amap = AggregatedMap(cfg.resolution, cfg.tile_cells, cfg.max_height_above_base)
            ch.amap.restrict_to(self.bp.position[ch.idx, :2], self.radius)
        xyz = np.concatenate([p[0] for p in ch.pending])
        rgb = np.concatenate([p[1] for p in ch.pending])
        ch.amap.insert(xyz, rgb, max(p[2] for p in ch.pending))
        ch.pending, ch.n_pending = [], 0
        live_bytes = sum(c.amap.memory_bytes for c in self.chunks[self.lo :] if c.amap is not None)
        self.rep["peak_map_mib"] = max(self.rep["peak_map_mib"], live_bytes / 2**20)

    def finish(self, ch: _Chunk):
        """(sample indices, patches) of a chunk whose window has closed; its map is freed."""
        from hdif.patches import extract_patches_from_aggregated

        self.flush(ch)
        bp, cfg = self.bp, self.cfg
        if ch.amap is None or not ch.amap.tiles:
            patches = np.full((len(ch.idx), 8, cfg.patch_pixels, cfg.patch_pixels), np.nan, np.float32)
            patches[:, 7] = 1.0
        else:
            poses = np.stack([bp.position[ch.idx, 0], bp.position[ch.idx, 1], bp.yaw[ch.idx]], axis=1)
            patches = extract_patches_from_aggregated(
                ch.amap, poses, cfg.patch_size_m, cfg.patch_pixels, height_reference=bp.position[ch.idx, 2]
            )
        ch.amap = None
        return ch.idx, patches

    def check_order(self, tc: float) -> None:
        """Count a cloud stamped before the latest one; :class:`DatasetError` beyond the tolerance."""
        if tc < self.latest:
            if self.latest - tc > self.cfg.reorder_tolerance_s:
                raise DatasetError(
                    f"{self.where}: point clouds: time goes backwards at cloud {self.rep['clouds'] - 1}: stamp "
                    f"{tc:.6f} s after {self.latest:.6f} s ({self.latest - tc:.3f} s back, more than the "
                    f"{self.cfg.reorder_tolerance_s} s reorder tolerance); split the bag there or re-stamp it"
                )
            self.rep["clouds_reordered"] += 1
        self.latest = max(self.latest, tc)

    def close_before(self, tc: float):
        """Yield the finished chunks whose window ended (a reordered cloud may still come within the tolerance)."""
        while self.lo < len(self.chunks) and self.chunks[self.lo].t_close < tc - self.cfg.reorder_tolerance_s:
            yield self.finish(self.chunks[self.lo])
            self.lo += 1

    def close_all(self):
        """Yield every chunk still open, at the end of the bag."""
        while self.lo < len(self.chunks):
            yield self.finish(self.chunks[self.lo])
            self.lo += 1

    def live_chunks(self, tc: float) -> list:
        """The open chunks whose window holds ``tc``."""
        live, j = [], self.lo
        while j < len(self.chunks) and self.chunks[j].t_open <= tc:
            if self.chunks[j].t_close >= tc:
                live.append(self.chunks[j])
            j += 1
        return live

    def accepts(self, cloud, tc: float) -> list:
        """The chunks a cloud goes into (counting why when none); :class:`DatasetError` on another frame."""
        bp, rep = self.bp, self.rep
        if cloud.frame_id != bp.cloud_frame:
            raise DatasetError(
                f"{self.where}: cloud {rep['clouds'] - 1} is in frame {cloud.frame_id!r}, earlier clouds in "
                f"{bp.cloud_frame!r}; one sensor frame per points topic is supported"
            )
        if len(cloud.xyz) == 0:
            rep["clouds_empty"] += 1
            return []
        if not bp.trajectory.covers([tc])[0]:
            rep["clouds_without_odometry"] += 1
            return []
        live = self.live_chunks(tc)
        # None: between windows, or (out of order) inside the window of a chunk already cut.
        if not live and self.lo > 0 and tc <= self.chunks[self.lo - 1].t_close:
            rep["clouds_late"] += 1
        return live

    def add(self, cloud, tc: float, live: list) -> None:
        """Register the cloud in the odometry frame and queue its usable points for each live chunk."""
        bp, cfg, rep = self.bp, self.cfg, self.rep
        R_ob, p_ob = bp.trajectory.pose([tc])
        if bp.R_base_cloud is None:
            xyz = np.asarray(cloud.xyz, np.float64)
        else:
            xyz = register_points(cloud.xyz, bp.R_base_cloud, bp.t_base_cloud, R_ob[0], p_ob[0])
        base_z = float(p_ob[0, 2])
        n = len(xyz)
        rep["points"] += n
        finite = np.isfinite(xyz).all(axis=1)
        rep["points_nonfinite"] += int(n - finite.sum())
        too_high = finite & (xyz[:, 2] > base_z + cfg.max_height_above_base)
        rep["points_too_high"] += int(too_high.sum())
        x, y = xyz[:, 0], xyz[:, 1]
        for ch in live:
            b = ch.bbox
            inside = finite & ~too_high & (x >= b[0]) & (x <= b[1]) & (y >= b[2]) & (y <= b[3])
            k = int(np.count_nonzero(inside))
            if k == 0:
                continue
            ch.pending.append((xyz[inside], cloud.rgb[inside], base_z))
            ch.n_pending += k
            if ch.n_pending >= _CROP_BATCH_POINTS:
                self.flush(ch)


def crop_bag(bp: BagPlan, clouds: Iterable, cfg: DatasetConfig, progress=None):
    """Yield (sample indices, patches (K, 8, P, P) float32) chunk by chunk, consuming the clouds
    (objects with stamp, frame_id, xyz, rgb). Counts go into ``bp.report``."""
    crop = _BagCropper(bp, cfg)
    for cloud in clouds:
        if progress is not None:
            progress.update(1)
        crop.rep["clouds"] += 1
        tc = float(cloud.stamp)
        crop.check_order(tc)
        yield from crop.close_before(tc)
        if crop.lo >= len(crop.chunks):
            continue  # keep reading: the progress bar and the time check cover the whole bag
        live = crop.accepts(cloud, tc)
        if live:
            crop.add(cloud, tc, live)
    yield from crop.close_all()
    bp.report.update(crop.rep)


# ---------------------------------------------------------------------------------------------
# Output: progress, truncation, writing
# ---------------------------------------------------------------------------------------------


def _read_progress(out: Path) -> dict | None:
    path = out / PROGRESS
    if not path.exists():
        return None
    try:
        prog = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"{path}: corrupt progress file ({e}); rerun with --overwrite") from e
    if not isinstance(prog, dict) or prog.get("format") != PROGRESS_FORMAT or prog.get("version") != PROGRESS_VERSION:
        raise DatasetError(f"{path}: not an hdif dataset progress file; rerun with --overwrite")
    return prog


def _truncate_output(out: Path, n_shards: int) -> int:
    """Remove every shard past the first ``n_shards`` (from the manifest and the disk), and stray
    temporary files; returns how many shards were removed. Used to undo a bag that did not finish."""
    from hdif.learning import shards
    from hdif.learning.checkpoint import atomic_write_json

    for tmp in out.glob(".*.tmp"):
        tmp.unlink()
    if not (out / shards.MANIFEST).exists():
        return 0
    man = shards.read_manifest(out)
    extra = man["shards"][n_shards:]
    for e in extra:
        try:
            (out / e["file"]).unlink()
        except FileNotFoundError:
            pass
    if extra:
        man["shards"] = man["shards"][:n_shards]
        counts = {}
        for e in man["shards"]:
            counts[e["split"]] = counts.get(e["split"], 0) + e["count"]
        man["counts"] = counts
        man["complete"] = False
        atomic_write_json(out / shards.MANIFEST, man)
    listed = {e["file"] for e in man["shards"]}
    for f in out.glob("*.safetensors"):
        if f.name not in listed:
            f.unlink()
    return len(extra)


def _prepare_out(out: Path, digest: str, overwrite: bool) -> dict:
    from hdif.learning import shards

    out.mkdir(parents=True, exist_ok=True)
    prog = _read_progress(out)
    if overwrite:
        for f in list(out.glob("*.safetensors")) + [out / shards.MANIFEST, out / PROGRESS] + list(out.glob(".*.tmp")):
            if f.exists():
                f.unlink()
        prog = None
    elif prog is None and ((out / shards.MANIFEST).exists() or any(out.glob("*.safetensors"))):
        raise DatasetError(
            f"{out}: holds shards but no {PROGRESS} (not written by hdif dataset, or by an older "
            "version); use another --out or --overwrite"
        )
    elif prog is not None and prog["digest"] != digest:
        raise DatasetError(
            f"{out}: holds a dataset built from other bags or settings (plan digest differs); "
            "use another --out, the same arguments as before, or --overwrite"
        )
    if prog is None:
        prog = {
            "format": PROGRESS_FORMAT,
            "version": PROGRESS_VERSION,
            "digest": digest,
            "bags_done": [],
            "complete": False,
        }
    return prog


def _write_progress(out: Path, prog: dict) -> None:
    from hdif.learning.checkpoint import atomic_write_json

    atomic_write_json(out / PROGRESS, prog)


def _bag_counts(bp: BagPlan, written: dict) -> dict:
    return {"index": bp.index, "path": bp.path, "duration_s": bp.duration_s, "written": written, "report": bp.report}


def crop_bag_batches(bp: BagPlan, clouds: Iterable, cfg: DatasetConfig, threshold, emit, progress=None) -> dict:
    """Crop one bag and hand its samples to ``emit(split, arrays)`` (arrays: ShardWriter.add's
    keyword arguments) in a fixed order; returns counts."""
    written = {"train": 0, "val": 0, "train_high": 0, "val_high": 0, "unknown_dropped": 0}
    for idx, patches in crop_bag(bp, clouds, cfg, progress):
        unknown, ok = known_enough(patches, cfg.max_unknown_fraction)
        written["unknown_dropped"] += int((~ok).sum())
        for split in ("train", "val"):
            m = ok & (bp.split[idx] == split)
            if not m.any():
                continue
            sel = idx[m]
            pose = np.stack([bp.position[sel, 0], bp.position[sel, 1], bp.position[sel, 2], bp.yaw[sel]], axis=1)
            emit(
                split,
                dict(
                    patches=patches[m],
                    cost=bp.cost[sel].astype(np.float32),
                    speed=bp.speed[sel].astype(np.float32),
                    trajectory=bp.unit[sel].astype(np.int64),
                    bag=np.full(sel.size, bp.index, np.int32),
                    time=bp.time[sel].astype(np.float64),
                    pose=pose.astype(np.float64),
                    bandpower=bp.bandpower[sel].astype(np.float32),
                    unknown_fraction=unknown[m].astype(np.float32),
                ),
            )
            written[split] += int(sel.size)
            if threshold is not None:
                written[f"{split}_high"] += int((bp.cost[sel] > threshold).sum())
    return written


def write_bag(bp: BagPlan, clouds: Iterable, cfg: DatasetConfig, writer, threshold, progress=None) -> dict:
    """Crop one bag and add its samples to ``writer`` (flushed at the end); returns counts."""
    written = crop_bag_batches(bp, clouds, cfg, threshold, lambda split, a: writer.add(split, **a), progress)
    writer.flush()
    return written


# ---------------------------------------------------------------------------------------------
# Bags in parallel (--jobs): worker processes plan and crop whole bags; the parent writes the
# shards in bag order, so the output is the same as with one process.
# ---------------------------------------------------------------------------------------------


def _worker_init(package_path):
    # The parent's hdif package may span several directories (the catkin devel space adds the
    # generated messages to it): give the worker the same, whatever its sys.path finds first.
    import hdif

    hdif.__path__.extend(p for p in package_path if p not in hdif.__path__)
    # One process per bag: each keeps to one thread so N jobs use N cores (set before torch or
    # BLAS is first imported in this fresh process, which they read at start-up).
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def _plan_one(k: int, path: str, profile: DatasetProfile, cfg: DatasetConfig) -> BagPlan:
    from hdif.ros import bags as bagio

    return plan_bag(k, bagio.read_motion(path, profile.topics), bagio.summarize(path, profile.topics), profile, cfg)


def _crop_to_spool(bp: BagPlan, topics, cfg: DatasetConfig, threshold, spool: str):
    """Crop one bag in a worker: its batches go to .npz files in ``spool`` (patches are too large
    to pass back in memory); returns (files in order, counts, the bag's report)."""
    from hdif.ros import bags as bagio

    files = []

    def emit(split, arrays):
        f = Path(spool) / f"bag{bp.index:05d}-{len(files):06d}.npz"
        np.savez(f, split=np.array(split), **arrays)
        files.append(str(f))

    written = crop_bag_batches(bp, bagio.iter_clouds(bp.path, topics), cfg, threshold, emit)
    return files, written, bp.report


def _add_spooled(writer, files) -> None:
    for f in files:
        with np.load(f) as z:
            writer.add(str(z["split"]), **{k: z[k] for k in z.files if k != "split"})
        os.remove(f)
    writer.flush()


def _pool(jobs: int):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import hdif

    # spawn, not fork: the parent may hold torch/BLAS thread pools that a forked child would inherit broken.
    return ProcessPoolExecutor(
        jobs, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init, initargs=(list(hdif.__path__),)
    )


# ---------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------


def build_dataset(
    bags: list,
    profile: DatasetProfile,
    out,
    cfg: DatasetConfig | None = None,
    overwrite: bool = False,
    show_progress: bool = True,
    log=logger.info,
    jobs: int = 1,
) -> dict:
    """Build (or resume) a shard data set from bags; returns the final manifest. ``jobs`` > 1 plans
    and crops that many bags at once in worker processes (same output as ``jobs=1``)."""
    cfg = cfg or profile.dataset
    out = Path(out)
    if not bags:
        raise DatasetError("no bags given")
    paths = [str(Path(b)) for b in bags]
    dup = {p for p in paths if paths.count(p) > 1}
    if dup:
        raise DatasetError(f"bags given more than once: {sorted(dup)}")
    if not isinstance(jobs, int) or jobs < 1:
        raise DatasetError(f"jobs must be an integer >= 1, got {jobs!r}")
    jobs = min(jobs, len(paths))
    tqdm = _tqdm(show_progress)
    t_start = time.perf_counter()

    pool = _pool(jobs) if jobs > 1 else None
    try:
        return _build(paths, profile, out, cfg, overwrite, show_progress, log, pool, jobs, tqdm, t_start)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _plan_bags(paths, profile, cfg, pool, jobs, tqdm) -> list:
    """One :class:`BagPlan` per bag (odometry, IMU costs, splits), in the pool's workers when there is one."""
    from hdif.ros import bags as bagio

    if pool is None:
        plans = []
        for k, path in enumerate(tqdm(paths, desc="plan (odometry + IMU)", unit="bag")):
            summary = bagio.summarize(path, profile.topics)
            motion = bagio.read_motion(path, profile.topics)
            plans.append(plan_bag(k, motion, summary, profile, cfg))
        return plans
    futures = [pool.submit(_plan_one, k, path, profile, cfg) for k, path in enumerate(paths)]
    return [f.result() for f in tqdm(futures, desc=f"plan (odometry + IMU, {jobs} jobs)", unit="bag")]


def _dataset_metadata(plan, profile, cfg, digest: str) -> dict:
    """The manifest's ``metadata``: what labelled the samples, how they were split, the units."""
    return {
        "builder": "hdif dataset",
        "cost_statistics": plan.stats.to_dict(),
        "cost_statistics_source": plan.stats_source,
        "imu_cost_profile": profile.imu.with_stats(plan.stats).to_dict(),
        "profile": profile.name,
        "topics": profile.topics.to_dict(),
        "config": cfg.to_dict(),
        "high_cost_threshold": plan.threshold,
        "plan": plan.summary,
        "plan_digest": digest,
        "splits_by": f"{cfg.split_by} (segment_m={cfg.segment_m}); guard {cfg.guard_m} m / {profile.imu.window_s} s",
        "speed_units": "m/s",
        "extra_arrays": {
            "trajectory": "split unit id",
            "bag": "index into metadata.bags",
            "time": "s",
            "pose": "x, y, z, yaw of base in odom",
            "bandpower": "IMU bandpower",
            "unknown_fraction": "fraction of unknown patch pixels",
        },
        "version": _version(),
    }


class _SpooledCrops:
    """Bags cropped by the pool's workers into a spool folder, at most ``jobs`` in flight (so the
    spool holds a few bags at most), collected in the plan's order."""

    def __init__(self, pool, jobs, todo, profile, cfg, threshold, out: Path):
        import tempfile

        self.pool, self.jobs, self.todo = pool, jobs, todo
        self.args = (profile.topics, cfg, threshold)
        self.spool = tempfile.mkdtemp(prefix=f".{out.name}.spool-", dir=out.parent)
        self.futures = {}
        for i in range(jobs):
            self.submit(i)

    def submit(self, i: int) -> None:
        """Start cropping bag ``i`` in a worker (nothing past the last bag)."""
        if i < len(self.todo):
            self.futures[i] = self.pool.submit(_crop_to_spool, self.todo[i], *self.args, self.spool)

    def collect(self, i: int, writer) -> dict:
        """Bag ``i``'s shards moved into ``writer`` (its report set on the plan); the next bag submitted."""
        files, written, self.todo[i].report = self.futures.pop(i).result()
        self.submit(i + self.jobs)
        _add_spooled(writer, files)
        return written

    def remove(self) -> None:
        """Delete the spool folder and whatever is left in it."""
        import shutil

        shutil.rmtree(self.spool, ignore_errors=True)


def _crop_bags(todo, plan, profile, cfg, writer, out, prog, pool, jobs, tqdm, show_progress) -> tuple[float, int]:
    """Crop the bags not yet done into ``writer``, recording each finished bag in the progress file.

    Returns (bag seconds, samples written). A failure leaves the output at the last finished bag."""
    from hdif.ros import bags as bagio

    n_shards_done = prog["bags_done"][-1]["shards_after"] if prog["bags_done"] else 0
    bag_seconds, n_new = 0.0, 0
    spooled = _SpooledCrops(pool, jobs, todo, profile, cfg, plan.threshold, out) if pool is not None else None
    bags_bar = tqdm(total=len(todo), desc=f"crop ({jobs} jobs)", unit="bag") if spooled and show_progress else None
    try:
        for i, bp in enumerate(todo):
            bar = None
            if spooled is None and show_progress:
                bar = tqdm(total=bp.n_clouds, desc=f"crop {Path(bp.path).name}", unit="cloud", leave=False)
            try:
                if spooled is None:
                    clouds = bagio.iter_clouds(bp.path, profile.topics)
                    written = write_bag(bp, clouds, cfg, writer, plan.threshold, bar)
                else:
                    written = spooled.collect(i, writer)
            except BaseException:
                # Leave the output at the last finished bag: no shard of a half-read bag survives.
                _truncate_output(out, n_shards_done)
                raise
            finally:
                if bar is not None:
                    bar.close()
            if bags_bar is not None:
                bags_bar.update(1)
            n_shards_done = len(writer.manifest["shards"])
            prog["bags_done"].append(dict(_bag_counts(bp, written), shards_after=n_shards_done))
            _write_progress(out, prog)
            bag_seconds += bp.duration_s
            n_new += written["train"] + written["val"]
    finally:
        if bags_bar is not None:
            bags_bar.close()
        if spooled is not None:
            spooled.remove()
    return bag_seconds, n_new


def _written_totals(prog: dict, threshold) -> dict:
    """Samples written over all bags (train, val, their high-cost parts, dropped as unknown) and,
    with a high-cost threshold, the high:low ratio achieved per split."""
    final = {"train": 0, "val": 0, "train_high": 0, "val_high": 0, "unknown_dropped": 0}
    for b in prog["bags_done"]:
        for k in final:
            final[k] += b["written"][k]
    if threshold is not None:
        final["achieved_ratio"] = {
            s: (final[f"{s}_high"] / (final[s] - final[f"{s}_high"]) if final[s] - final[f"{s}_high"] > 0 else None)
            for s in ("train", "val")
        }
    return final


def _check_written(final: dict, plan, cfg, out, log) -> None:
    """:class:`DatasetError` when no train sample was written; a warning when many were dropped as unknown."""
    planned = plan.summary["train_planned"] + plan.summary["val_planned"]
    if final["train"] == 0:
        raise DatasetError(
            f"no train samples written to {out}: {final['unknown_dropped']} of {planned} planned patches were more than "
            f"{cfg.max_unknown_fraction:.0%} unknown (clouds too sparse for {cfg.resolution} m cells, no clouds "
            "near the path, or a wrong sensor extrinsic?); the manifest is left incomplete"
        )
    if final["unknown_dropped"] > 0.25 * planned:
        log(
            f"hdif dataset: warning: {final['unknown_dropped']} of {planned} planned patches were dropped as more than "
            f"{cfg.max_unknown_fraction:.0%} unknown; check the clouds' coverage near the path (metadata.bags[].report)"
        )


def _build(paths, profile, out, cfg, overwrite, show_progress, log, pool, jobs, tqdm, t_start) -> dict:
    from hdif.learning import shards

    plans = _plan_bags(paths, profile, cfg, pool, jobs, tqdm)
    plan = make_plan(plans, profile, cfg)
    digest = plan_digest(plan, profile, cfg)
    t_plan = time.perf_counter() - t_start

    prog = _prepare_out(out, digest, overwrite)
    if prog["complete"]:
        log(f"hdif dataset: {out} is already complete (same bags and settings); nothing to do")
        return shards.read_manifest(out)
    _write_progress(out, prog)  # the digest is on disk before any shard is
    done = {b["index"] for b in prog["bags_done"]}
    removed = _truncate_output(out, prog["bags_done"][-1]["shards_after"] if prog["bags_done"] else 0)
    if done or removed:
        log(
            f"hdif dataset: resuming in {out}: {len(done)} of {len(plans)} bag(s) done"
            + (f", removed {removed} shard(s) of an unfinished bag" if removed else "")
        )
    writer = shards.ShardWriter(out, cfg.shard_size, _dataset_metadata(plan, profile, cfg, digest))
    t_crop = time.perf_counter()
    todo = [bp for bp in plans if bp.index not in done]
    bag_seconds, n_new = _crop_bags(todo, plan, profile, cfg, writer, out, prog, pool, jobs, tqdm, show_progress)
    elapsed_crop = time.perf_counter() - t_crop
    writer.manifest["metadata"]["bags"] = [
        {k: b[k] for k in ("index", "path", "duration_s", "written", "report")} for b in prog["bags_done"]
    ]
    final = _written_totals(prog, plan.threshold)
    writer.manifest["metadata"]["written"] = final
    _check_written(final, plan, cfg, out, log)
    manifest = writer.close()
    prog["complete"] = True
    _write_progress(out, prog)
    total = time.perf_counter() - t_start
    rate = {
        "plan_s": t_plan,
        "crop_s": elapsed_crop,
        "total_s": total,
        "samples_per_s": n_new / elapsed_crop if elapsed_crop > 0 else None,
        "bag_seconds_per_s": bag_seconds / total if total > 0 else None,
    }
    log(
        f"hdif dataset: wrote {final['train']} train / {final['val']} val samples to {out} "
        f"({manifest['counts']}); {n_new} new in {total:.1f} s ({rate['samples_per_s'] or 0:.1f} samples/s cropping, "
        f"{rate['bag_seconds_per_s'] or 0:.2f} bag-s/s overall)"
    )
    manifest["_timing"] = rate  # for callers (benchmarks); not written to disk
    return manifest


def _version() -> str:
    try:
        import hdif

        return hdif.__version__
    except Exception:  # pragma: no cover
        return "unknown"


def _tqdm(enabled: bool):
    if enabled:
        try:
            from tqdm import tqdm

            return tqdm
        except ImportError:  # pragma: no cover - tqdm is a dependency, but progress is optional
            pass

    def passthrough(it=None, **_):
        return it

    return passthrough


def build_parser() -> argparse.ArgumentParser:
    """The ``hdif dataset`` argument parser."""
    p = argparse.ArgumentParser(
        prog="hdif dataset",
        description=(
            "Build a self-supervised training set from bags (paper §III-D): register the colourised clouds "
            "with odometry into aggregated maps, sample the driven trajectory every N cm, and at each sample "
            "cut the rotated 2 x 2 m patch under the robot (64 x 64 x 8) with the IMU cost of the 1 s window "
            "ending there and the speed. Splits by trajectory (no leakage), balances high:low cost, writes "
            "shards + manifest atomically, resumes an interrupted run (same arguments) at the next bag."
        ),
        epilog=(
            "Topics, IMU-cost settings and defaults for every option come from the profile "
            "(config/profiles/NAME.yaml: imu_cost:, topics:, dataset:); options given here override it. "
            "Without statistics in the profile, cost statistics are fitted on the train split and stored in "
            "the manifest. Example: hdif dataset drive1.bag drive2.bag --profile sim_atv --out data/sim "
            "(interrupted? run the same command again). See docs/dataset.md."
        ),
    )
    p.add_argument("bags", nargs="+", metavar="BAG", help="ROS 1 bag files (one drive each, or pieces of one)")
    p.add_argument("--profile", required=True, help="profile name (config/profiles/NAME.yaml) or a YAML path")
    p.add_argument("--out", required=True, help="output directory (shards, manifest.json, progress.json)")
    p.add_argument("--every-cm", type=float, default=None, help="travel between samples in cm (profile default: 20)")
    p.add_argument(
        "--val-fraction", type=float, default=None, help="fraction of samples for validation (profile default: 0.2)"
    )
    p.add_argument(
        "--split-by",
        choices=SPLIT_UNITS,
        default=None,
        help="split unit: contiguous segments of --segment-m travel (default), or whole bags",
    )
    p.add_argument("--segment-m", type=float, default=None, help="length of a split segment in metres (default 50)")
    p.add_argument(
        "--balance",
        type=float,
        default=None,
        help="high:low cost ratio enforced by subsampling (paper: 2.0); 0 keeps the natural distribution",
    )
    p.add_argument(
        "--threshold",
        default=None,
        help="high/low cost threshold: 'median' of the train split (default) or a cost in [0, 1]",
    )
    p.add_argument("--seed", type=int, default=None, help="seed of the split and the balancing subsample (default 0)")
    p.add_argument("--shard-size", type=int, default=None, help="samples per shard (default 1024)")
    p.add_argument("--overwrite", action="store_true", help="delete an existing dataset in --out and start over")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="plan and crop N bags at once in worker processes (default 1); the output is the same",
    )
    return p


def config_from_args(base: DatasetConfig, args) -> DatasetConfig:
    """``base`` with the values given on the command line replacing its own."""
    over = {}
    if args.every_cm is not None:
        over["every_m"] = args.every_cm / 100.0
    if args.val_fraction is not None:
        over["val_fraction"] = args.val_fraction
    if args.split_by is not None:
        over["split_by"] = args.split_by
    if args.segment_m is not None:
        over["segment_m"] = args.segment_m
    if args.balance is not None:
        over["balance_ratio"] = args.balance if args.balance > 0 else None
        if args.balance < 0:
            raise DatasetError(f"--balance must be >= 0, got {args.balance}")
    if args.threshold is not None:
        if args.threshold == "median":
            over["high_cost_threshold"] = "median"
        else:
            try:
                over["high_cost_threshold"] = float(args.threshold)
            except ValueError:
                raise DatasetError(f"--threshold must be 'median' or a number, got {args.threshold!r}") from None
    if args.seed is not None:
        over["seed"] = args.seed
    if args.shard_size is not None:
        over["shard_size"] = args.shard_size
    return replace(base, **over)


def main(argv=None) -> int:
    """``hdif dataset``: build (or resume) a shard data set from bags; 1 with a one-line error."""
    args = build_parser().parse_args(argv)
    configure_logging()
    from hdif.learning.shards import ShardError
    from hdif.ros.bags import BagError

    try:
        profile = load_dataset_profile(args.profile)
        cfg = config_from_args(profile.dataset, args)
        build_dataset(
            args.bags,
            profile,
            args.out,
            cfg,
            overwrite=args.overwrite,
            show_progress=not args.quiet,
            log=logger.info,
            jobs=args.jobs,
        )
    except (DatasetError, BagError, ShardError) as e:
        logger.error("hdif dataset: error: %s", e)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
