"""costmap_node: colourised clouds + odometry -> local map and learned, speed-aware costmap.

in:  ``points`` (sensor_msgs/PointCloud2 with x, y, z, rgb, any frame tf can resolve),
     ``odom`` (nav_msgs/Odometry), tf
out: ``hdif/local_map`` (hdif/GridMap: r, g, b, height_min/max/mean/std, unknown, and
     ``confidence`` when ``~fill_radius`` > 0), ``hdif/costmap`` (hdif/GridMap: ``cost`` at the
     current speed, ``cost_v<speed>`` per configured speed, ``unknown``, ``confidence``), ``hdif/costmap_grid`` (nav_msgs/OccupancyGrid 0-100, -1
     unknown), ``/diagnostics``

All the work is in the cores (:mod:`hdif.mapping`, :mod:`hdif.infer`); this node registers clouds,
keeps the map, runs the predictor on a timer and publishes. Rules it keeps:

- a costmap is only published for a map that received a cloud since the last one: nothing stale
  is republished as new (``hdif/costmap``'s stamp is the newest cloud's stamp);
- bounded work per callback: clouds above ``~max_points`` are randomly subsampled (counted), the
  cloud queue holds one message (older ones are dropped by rospy and counted from sequence gaps);
- bad input never kills it: malformed/empty clouds, NaN points, unresolvable tf, NaN or jumping
  odometry and time going backwards (a looping bag: map reset, logged) become diagnostics;
- a model that fails to load (corrupt, mismatched) is reported and only the local map is published;
- the map's cell size follows the checkpoint unless ``~map/resolution`` is set (an explicit value
  wins, with a WARN when it disagrees); no ``~model``: the shipped ``models/dense_sim_atv``, with a WARN.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time

import numpy as np
import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2

from hdif.frames import FrameIdError, normalize_frame_id
from hdif.geometry import QuaternionError, matrix_of_unit, unit_quaternion_of, yaw_of_unit
from hdif.infer import CostmapPredictor
from hdif.mapping import LAYERS, LocalMap, LocalMapConfig, far_view_config
from hdif.model_settings import SHIPPED_MODEL, find_shipped_model, package_roots, resolve_map_resolution
from hdif.models import DENSE_TYPES
from hdif.odometry import OdometryError, history_covers, odometry_sample, pose_at
from hdif.online.swap import Announcement, Cycle, ModelSwap, load_announced
from hdif.ros.conversions import (
    GridMapFast,
    MessageFormatError,
    gridmap_from_arrays,
    pointcloud2_to_xyzrgb,
    rgb_valid_mask,
    xyzrgb_to_pointcloud2,
)
from hdif.sparse_fill import FillConfig, apply_fill
from hdif.stamps import Stamp, StampFilter


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation of a message quaternion (normalised); :class:`QuaternionError` if it is no rotation."""
    return matrix_of_unit(unit_quaternion_of(q)[0])


def yaw_of(q) -> float:
    """Heading of a message quaternion (normalised first, as the MPPI nodelet does)."""
    return yaw_of_unit(unit_quaternion_of(q)[0])


def occupancy_from_cost(cost: np.ndarray, unknown: np.ndarray) -> np.ndarray:
    """(rows, cols) grid_map-ordered cost -> OccupancyGrid data (row-major from the -x,-y corner).

    OccupancyGrid cell (ix, iy) lies at origin + (ix, iy) * res with x along the width; grid_map's
    (row, col) grow toward -x, -y, so flip both axes and transpose.
    """
    occ = np.clip(np.rint(np.nan_to_num(cost, nan=0.5) * 100.0), 0, 100).astype(np.int8)
    occ[unknown > 0.5] = -1
    return np.ascontiguousarray(occ[::-1, ::-1].T)


def local_map_cloud(layers, geometry, base_z: float, frame_id: str, stamp) -> PointCloud2:
    """The local map's known cells as x, y, z (mean height), rgb points, for rviz."""
    known = layers["unknown"] < 0.5
    rows, cols = np.nonzero(known)
    x, y = geometry.position(rows, cols)
    z = layers["height_mean"][known] + base_z
    rgb = np.stack([layers[c][known] for c in ("r", "g", "b")], axis=1)
    rgb = np.clip(np.nan_to_num(rgb) * 255.0, 0, 255).astype(np.uint8)
    xyz = np.stack([x, y, z], axis=1).astype(np.float32)
    return xyzrgb_to_pointcloud2(xyz, rgb, frame_id, stamp)


class Rate:
    """Messages per second over a sliding window of wall time."""

    def __init__(self, window_s: float = 5.0):
        self.window = window_s
        self.times = collections.deque()

    def tick(self):
        """Count one message now (and forget those older than the window)."""
        now = time.monotonic()
        self.times.append(now)
        while self.times and self.times[0] < now - self.window:
            self.times.popleft()

    def hz(self) -> float:
        """The message rate over the window (0 with fewer than two)."""
        if len(self.times) < 2:
            return 0.0
        return (len(self.times) - 1) / max(1e-6, self.times[-1] - self.times[0])


class CostmapNode:
    """The online costmap: clouds and odometry into the local map, the model's costmap out, with diagnostics."""

    def __init__(self):
        p = lambda name, default: rospy.get_param("~" + name, default)  # noqa: E731
        rate = self._read_input_params(p)
        self.model_status = (DiagnosticStatus.OK, "local map only (by request)")
        loaded = None if self.local_map_only else self._load_model(p)
        self._configure_map(p, loaded)
        self.local_map = LocalMap(self.map_config)
        self.lock = threading.Lock()
        self.rng = np.random.default_rng(0)
        self.odom = collections.deque(maxlen=200)  # (stamp, x, y, z, yaw, speed)
        self.last_cloud_stamp = None
        self.last_cloud_arrival = None  # monotonic wall time: the map's age must not depend on stamps
        self.last_cloud_seq = None
        self.new_data = False
        self.counts = collections.Counter()
        self.cloud_rate, self.odom_rate = Rate(), Rate()
        self.last_latency = float("nan")
        self.last_inference = float("nan")
        self.predictor = None
        self.swap = None  # the online model swap (~adapt_topic), off by default
        if loaded is not None:
            self.predictor = self._build_predictor(p, *loaded)
        self._connect(p, rate)
        self._connect_adapt(p, loaded)

    def _read_input_params(self, p) -> float:
        """Frames, stamp filters, timeouts and limits of the inputs; returns the publish ~rate."""
        self.map_frame = normalize_frame_id(p("map_frame", "odom"))
        self.max_points = int(p("max_points", 400_000))
        self.odom_jump_m = float(p("odom_jump_m", 5.0))
        self.backwards_tolerance_s = float(p("time_backwards_tolerance", 0.5))
        # A jump back in time resets the map only after this many messages in a row agree with it
        # (one stamp-0 message among good ones is an outlier); 1 = reset on the first.
        confirm = int(p("time_jump_confirm", 3))
        self.cloud_stamps = StampFilter(self.backwards_tolerance_s, confirm)
        self.odom_stamps = StampFilter(self.backwards_tolerance_s, confirm)
        # The child frame odometry poses; odometry naming another one is counted (used all the same).
        self.base_frame = normalize_frame_id(p("base_frame", "")) if p("base_frame", "") else ""
        self.child_mismatch = None  # (child frame, monotonic time) of the last odometry naming another
        self.stale_after_s = float(p("stale_after", 1.0))
        self.tf_timeout = float(p("tf_timeout", 0.05))
        self.odom_wait_s = float(p("odom_wait", 0.1))  # wall s to wait for odometry to reach a cloud
        self.local_map_only = bool(p("local_map_only", False))
        rate = float(p("rate", 10.0))
        if not (rate > 0 and math.isfinite(rate)):
            raise ValueError(f"costmap_node: ~rate must be > 0, got {rate}")
        return rate

    def _configure_map(self, p, loaded) -> None:
        """The local map's config (cell size from ~map/resolution or the checkpoint), far view and fill."""
        # The map's cell size follows the checkpoint unless ~map/resolution is set (the launch files
        # leave it unset by default, so only the user's own value counts as explicit).
        map_params = p("map", {})
        self.resolution_source = "parameter"
        if isinstance(map_params, dict):
            map_params = dict(map_params)
            resolved = resolve_map_resolution(
                map_params.get("resolution"), loaded[2] if loaded else None, LocalMapConfig().resolution
            )
            map_params["resolution"] = resolved.value
            self.resolution_source = resolved.source
            if resolved.disagrees:
                rospy.logwarn("costmap_node: map resolution: %s", resolved.reason)
            else:
                rospy.loginfo("costmap_node: map resolution: %s", resolved.reason)
        self.map_config = LocalMapConfig.from_dict(map_params)
        # The far view (off: the paper's map): the map lengthened to the planner's reach, speed x
        # horizon ahead, and sparse cells filled from observed neighbours with a confidence layer.
        self.view_size = None  # the model runs on the whole map
        if bool(p("far_view", False)):
            self.map_config, self.view_size = far_view_config(
                self.map_config, float(p("far_view_speed", 3.5)), float(p("far_view_horizon", 5.0))
            )
        self.fill = FillConfig(
            float(p("fill_radius", 0.0)), float(p("fill_min_confidence", 0.01)), float(p("fill_from", 6.0))
        )
        rospy.loginfo(
            "costmap_node: local map %.1f x %.1f m at %g m, look-ahead %.2f m, fill radius %g m",
            self.map_config.length_x,
            self.map_config.length_y,
            self.map_config.resolution,
            self.map_config.lookahead,
            self.fill.radius,
        )

    def _connect(self, p, rate: float) -> None:
        """tf, publishers, subscribers and timers (the timer only when not in synchronous mode)."""
        self.tf_buffer = tf2_ros.Buffer(cache_time=rospy.Duration(30.0))
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        self.pub_map = rospy.Publisher("hdif/local_map", GridMapFast, queue_size=1)
        self.pub_cost = rospy.Publisher("hdif/costmap", GridMapFast, queue_size=1)
        self.pub_grid = rospy.Publisher("hdif/costmap_grid", OccupancyGrid, queue_size=1)
        # For rviz, which has no grid_map plugin here: the known cells as an RGB cloud at their mean
        # height. Built only while someone subscribes.
        self.pub_cloud = rospy.Publisher("hdif/local_map_cloud", PointCloud2, queue_size=1)
        self.pub_diag = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=2)
        rospy.Subscriber("odom", Odometry, self.on_odom, queue_size=50)
        # Synchronous mode (lock-step simulation, deterministic replays): predict and publish after
        # every N-th cloud, in the cloud callback, instead of on a timer; the queue then holds the
        # N clouds a lock-stepped simulator sends before it waits for the costmap.
        self.sync_every = int(p("sync_every_n_clouds", 0))
        if self.sync_every < 0:
            raise ValueError(f"costmap_node: ~sync_every_n_clouds must be >= 0, got {self.sync_every}")
        self.clouds_since_publish = 0
        # One cloud queued: when inference is slower than the sensor, old clouds are dropped.
        rospy.Subscriber("points", PointCloud2, self.on_cloud, queue_size=max(1, 2 * self.sync_every), buff_size=2**26)
        # reset=True: a bag loop moves ROS time backwards, which otherwise kills the timer thread.
        self.timer = None
        if self.sync_every == 0:
            self.timer = rospy.Timer(rospy.Duration(1.0 / rate), self.on_timer, reset=True)
        self.diag_timer = rospy.Timer(rospy.Duration(1.0), self.on_diagnostics, reset=True)

    # ---- model --------------------------------------------------------------------------------

    def _model_path(self, p) -> str:
        """~model, or the shipped model (with a WARN) when it is unset; '' if there is none."""
        path = p("model", "")
        if path:
            return str(path)
        shipped = find_shipped_model(package_roots())
        if shipped is None:
            rospy.logerr(
                "costmap_node: ~model is not set and the shipped model models/%s is not installed; publishing "
                "the local map only (set ~model, or ~local_map_only:=true to silence this)",
                SHIPPED_MODEL,
            )
            return ""
        rospy.logwarn(
            "costmap_node: ~model is not set: using the shipped model %s (trained in the simulated proving "
            "ground, not on your robot's terrain; set ~model to your own checkpoint)",
            shipped,
        )
        return str(shipped)

    def _load_model(self, p):
        """(model, metadata, training map resolution or None, path), or None when there is no usable
        model (reported in model_status; only the local map is published then)."""
        import warnings

        from hdif.learning.checkpoint import CheckpointError, load_checkpoint, map_resolution

        path = self._model_path(p)
        if not path:
            self.model_status = (DiagnosticStatus.ERROR, "no model: ~model unset and no shipped model; local map only")
            return None
        expect = p("expect_model", {}) or None
        try:
            model, meta, _ = load_checkpoint(path, expect=expect)
            with warnings.catch_warnings(record=True) as caught:  # an old checkpoint: warn, accept
                warnings.simplefilter("always")
                trained = map_resolution(meta, path)
            for w in caught:
                rospy.logwarn("costmap_node: %s", w.message)
        except (CheckpointError, ValueError, TypeError, OSError) as e:
            self.model_status = (DiagnosticStatus.ERROR, f"model not loaded, publishing the local map only: {e}")
            rospy.logerr("costmap_node: %s", self.model_status[1])
            return None
        return model, meta, trained, path

    def _build_predictor(self, p, model, meta, trained, path):
        from hdif.infer import check_map_resolution
        from hdif.quantize import calibration_path

        # The inference path follows the model (a dense model: the one-pass path, a patch model: the
        # paper's) unless ~method is set; a dense ~method with a patch model is refused below.
        method = p("method", "") or ("dense" if model.config["type"] in DENSE_TYPES else "patch")
        rospy.loginfo(
            "costmap_node: inference path %s (%s)", method, "~method set" if p("method", "") else "the model's type"
        )
        # Kept for the online swap: a new version gets a predictor built with the same settings.
        self.predictor_settings = dict(
            speeds=[float(s) for s in p("speeds", [3.0, 5.0, 7.0, 10.0])],
            method=method,
            stride_m=float(p("stride", 0.2)),
            batch_size=int(p("batch_size", 256)),
            unknown_threshold=float(p("unknown_threshold", 0.5)),
            unknown_cost=float(p("unknown_cost", 0.5)),
            autocast=p("bf16", None),
            device=p("device", None) or None,
            view_size=self.view_size,
            precision=p("precision", "") or None,
        )
        try:
            check_map_resolution(self.map_config.resolution, trained)  # an explicit ~map/resolution vs training
            predictor = CostmapPredictor(
                model,
                map_resolution=trained,
                int8_calibration=p("int8_calibration", "") or calibration_path(path),
                **self.predictor_settings,
            )
        except (ValueError, TypeError) as e:
            self.model_status = (DiagnosticStatus.ERROR, f"model {path} not loaded, publishing the local map only: {e}")
            rospy.logerr("costmap_node: %s", self.model_status[1])
            return None
        self.model_status = (
            DiagnosticStatus.OK,
            f"{model.config['type']} from {path} ({predictor.method} path, {predictor.precision})",
        )
        rospy.loginfo("costmap_node: %s", self.model_status[1])
        return predictor

    # ---- online model swap (~adapt_topic) -----------------------------------------------------

    def _connect_adapt(self, p, loaded) -> None:
        """With ~adapt_topic set: take the learner's announced versions (hdif/ModelVersion) and swap
        them in (hdif.online.swap); without it nothing changes."""
        topic = str(p("adapt_topic", "") or "")
        if not topic:
            return
        if self.predictor is None:
            rospy.logwarn("costmap_node: ~adapt_topic %s ignored: no model is running to adapt", topic)
            return
        from hdif.msg import ModelVersion

        self.model_config = dict(loaded[0].config)
        self.swap = ModelSwap(
            self.predictor,
            self._predictor_of,
            probation=int(p("adapt_probation", 5)),
            max_mean_shift=float(p("adapt_max_mean_shift", 0.15)),
            log=lambda level, line: (rospy.logerr if level >= logging.ERROR else rospy.loginfo)(
                f"costmap_node: {line}"
            ),
        )
        self.swap.start()
        rospy.on_shutdown(self.swap.stop)
        rospy.Subscriber(topic, ModelVersion, self.on_model_version, queue_size=2)
        rospy.loginfo("costmap_node: swapping in the versions announced on %s", rospy.resolve_name(topic))

    def _predictor_of(self, ann: Announcement) -> CostmapPredictor:
        """A predictor for an announced version (the swap's worker thread): the checks of
        load_announced, then the running predictor's settings. With ~precision int8 a version needs
        its own calibration beside it (`hdif quantize`): the ranges are keyed to the weights, so
        without one the predictor is refused and the swap keeps the running model."""
        from hdif.quantize import calibration_path

        model, meta = load_announced(ann, self.model_config, self.map_config.resolution)
        return CostmapPredictor(
            model,
            map_resolution=meta["map_resolution_m"],
            int8_calibration=calibration_path(ann.path),
            **self.predictor_settings,
        )

    def on_model_version(self, msg) -> None:
        """An announced version: queued for the swap's worker (a malformed one refused in one line)."""
        if msg.version < 1 or not msg.path or len(msg.sha256) != 64:
            self.counts["model versions refused (malformed)"] += 1
            rospy.logerr(f"costmap_node: model version {msg.version} refused: path or sha256 missing or malformed")
            return
        rospy.loginfo("costmap_node: %s", self.swap.announce(Announcement(int(msg.version), msg.path, msg.sha256)))

    # ---- inputs -------------------------------------------------------------------------------

    def _reset(self, why: str):
        rospy.logwarn("costmap_node: %s: resetting the local map", why)
        self.local_map = LocalMap(self.map_config)
        self.odom.clear()
        self.tf_buffer.clear()
        self.cloud_stamps.reset()
        self.odom_stamps.reset()
        self.last_cloud_stamp = None
        self.new_data = False
        self.counts["map resets"] += 1

    def on_odom(self, msg: Odometry):
        """Validate an odometry message and add it to the history (a jump or a confirmed step back in time resets the map)."""
        self.odom_rate.tick()
        try:
            o = odometry_sample(msg)
        except OdometryError as e:
            self.counts[f"odometry rejected ({e.reason})"] += 1
            rospy.logwarn_throttle(5.0, f"costmap_node: dropping odometry: {e}")
            return
        if o.quaternion_normalised:
            self.counts["odometry quaternions normalised"] += 1
        if self.base_frame and o.child_frame is not None and o.child_frame != self.base_frame:
            self.counts["odometry child frame mismatch"] += 1
            self.child_mismatch = (o.child_frame, time.monotonic())
            rospy.logwarn_throttle(
                5.0,
                f"costmap_node: odometry child_frame_id '{msg.child_frame_id}' is not ~base_frame '{self.base_frame}'",
            )
        t = o.stamp
        rec = (t, o.x, o.y, o.z, o.yaw, o.speed)
        with self.lock:
            verdict = self._check_stamp(self.odom_stamps, t, "odometry")
            if verdict in (Stamp.HELD, Stamp.OLD):
                return  # a held jump, a duplicate or a slightly out-of-order one: keep the newest
            if self.odom and verdict is not Stamp.RESET:
                last = self.odom[-1]
                if math.hypot(rec[1] - last[1], rec[2] - last[2]) > self.odom_jump_m:
                    self._reset(f"odometry jumped {math.hypot(rec[1] - last[1], rec[2] - last[2]):.1f} m")
                    self.odom_stamps.feed(t)
            self.odom.append(rec)

    def _check_stamp(self, filt: StampFilter, t: float, what: str) -> Stamp:
        """Feed one stamp to its filter (lock held); a confirmed jump back resets the map."""
        before = filt.outliers
        verdict = filt.feed(t)
        if filt.outliers > before:
            self.counts[f"{what} stamps ignored (outliers)"] += filt.outliers - before
            rospy.logwarn_throttle(5.0, f"costmap_node: ignored {what} stamped out of line with the stream")
        if verdict is Stamp.RESET:
            self._reset(f"{what} time went backwards (confirmed by {filt.confirm} messages; bag loop?)")
            filt.feed(t)  # the reset cleared both filters: this message begins the new timeline
        return verdict

    def _odom_covers(self, t: float) -> bool:
        return history_covers(self.odom, t)

    def _pose_at(self, t: float):
        """Robot (x, y, z, yaw, speed) at time t, interpolated from odometry; None if not covered."""
        return pose_at(self.odom, t)

    def on_cloud(self, msg: PointCloud2):
        """Insert a cloud into the map; in synchronous mode publish after every N-th cloud."""
        self._integrate_cloud(msg)
        if self.sync_every > 0:
            # Every received cloud counts, kept or dropped, so the N-cloud rhythm stays in phase
            # with a lock-stepped simulator that counts what it sent.
            with self.lock:
                self.clouds_since_publish += 1
                due = self.clouds_since_publish >= self.sync_every
                if due:
                    self.clouds_since_publish = 0
            if due:
                self.on_timer(None)

    def _integrate_cloud(self, msg: PointCloud2):
        self.cloud_rate.tick()
        seq = msg.header.seq
        if self.last_cloud_seq is not None and seq > self.last_cloud_seq + 1:
            self.counts["clouds dropped (queue full)"] += seq - self.last_cloud_seq - 1
        self.last_cloud_seq = seq
        t = msg.header.stamp.to_sec()
        try:
            xyz, rgb = pointcloud2_to_xyzrgb(msg)
        except MessageFormatError as e:
            self.counts["clouds rejected (malformed)"] += 1
            rospy.logwarn_throttle(5.0, f"costmap_node: dropping malformed cloud: {e}")
            return
        # rgb NaN: a point no camera coloured (hdif/ColorizeCloud ~out_of_view: nan). The map
        # averages colour per cell, so such points would paint it (NaN's bytes read as dark red):
        # they count as colourless and are left out.
        coloured = rgb_valid_mask(msg)
        if coloured is not None and not coloured.all():
            self.counts["points without colour (not mapped)"] += int((~coloured).sum())
            xyz, rgb = xyz[coloured], rgb[coloured]
        finite = np.isfinite(xyz).all(axis=1)
        if not finite.all():
            self.counts["points dropped (NaN/inf)"] += int((~finite).sum())
            xyz, rgb = xyz[finite], rgb[finite]
        if len(xyz) == 0:
            self.counts["clouds empty"] += 1
            return
        if len(xyz) > self.max_points:
            keep = self.rng.choice(len(xyz), self.max_points, replace=False)
            self.counts["points subsampled away (max_points)"] += len(xyz) - self.max_points
            xyz, rgb = xyz[keep], rgb[keep]
        try:
            frame_id = normalize_frame_id(msg.header.frame_id)
        except FrameIdError as e:
            self.counts["clouds rejected (frame_id)"] += 1
            rospy.logwarn_throttle(5.0, f"costmap_node: dropping cloud: {e}")
            return
        with self.lock:
            if self._check_stamp(self.cloud_stamps, t, "cloud") is Stamp.HELD:
                return
            pose = self._pose_at(t) if self._odom_covers(t) else None
        # Odometry arrives on its own connection and may trail the cloud by a few messages: wait
        # (wall time, bounded) for it to cover the cloud's stamp rather than drop the cloud.
        deadline = time.monotonic() + self.odom_wait_s
        while pose is None and time.monotonic() < deadline and not rospy.is_shutdown():
            time.sleep(0.002)
            with self.lock:
                pose = self._pose_at(t) if self._odom_covers(t) else None
        if pose is None:
            # The wait ran out: the cloud is placed by the odometry there is (or dropped), so a
            # lock-step run that gives up here may not repeat; counted for the trial's result.
            with self.lock:
                self.counts["odometry waits given up"] += 1
                pose = self._pose_at(t)
        if pose is None:
            self.counts["clouds dropped (no odometry at stamp)"] += 1
            return
        try:
            tf = self._lookup_transform(frame_id, msg.header.stamp)
            R = quaternion_to_matrix(tf.transform.rotation)
        except (
            tf2_ros.LookupException,
            tf2_ros.ConnectivityException,
            tf2_ros.ExtrapolationException,
            tf2_ros.InvalidArgumentException,
            QuaternionError,
        ) as e:
            self.counts["clouds dropped (tf)"] += 1
            rospy.logwarn_throttle(5.0, f"costmap_node: no transform {self.map_frame} <- {frame_id} at {t:.3f}: {e}")
            return
        tr = tf.transform.translation
        pts = xyz.astype(np.float64) @ R.T + np.array([tr.x, tr.y, tr.z])
        x, y, z, yaw, _ = pose
        with self.lock:
            self.local_map.insert(pts, rgb, pose=(x, y, yaw, z))
            self.last_cloud_stamp = t if self.last_cloud_stamp is None else max(t, self.last_cloud_stamp)
            self.last_cloud_arrival = time.monotonic()
            self.new_data = True

    def _lookup_transform(self, frame_id: str, stamp):
        """map_frame <- frame_id at stamp, waiting at most ``~tf_timeout`` *wall* seconds.

        tf2_ros's own timeout sleeps in ROS time: under a paused or lock-stepped /clock (a
        simulator waiting for this node's costmap) it never expires, and the node would hang."""
        deadline = time.monotonic() + self.tf_timeout
        while True:
            try:
                return self.tf_buffer.lookup_transform(self.map_frame, frame_id, stamp)
            except tf2_ros.ExtrapolationException:
                if time.monotonic() >= deadline or rospy.is_shutdown():
                    self.counts["tf waits given up"] += 1
                    raise
            time.sleep(0.002)

    # ---- outputs ------------------------------------------------------------------------------

    def on_timer(self, event):
        """Publish the map and costmap; an error is counted and logged, never raised into rospy's timer thread."""
        # rospy ends a Timer's thread on an uncaught exception: never let one escape.
        try:
            self._publish_outputs()
        except Exception as e:  # noqa: BLE001 (reported, counted, and the node keeps running)
            self.counts["output errors"] += 1
            rospy.logerr_throttle(5.0, f"costmap_node: failed to publish outputs: {e!r}")

    def _publish_outputs(self):
        with self.lock:
            if not self.new_data or self.last_cloud_stamp is None or not self.odom:
                return
            self.new_data = False
            stamp = rospy.Time.from_sec(self.last_cloud_stamp)
            layers = self.local_map.layers()  # heights relative to the base at the newest cloud
            map_z = self.local_map.pose[3]
            geometry = self.local_map.geometry
            counts = self.local_map.counts() if self.fill.enabled else None
            _, x, y, z, yaw, speed = self.odom[-1]
            # The model this costmap is computed with, wholly: a new version is swapped in only here.
            cycle = self.swap.begin_cycle() if self.swap is not None else Cycle(self.predictor, 0)
        published = list(LAYERS)
        if counts is not None:
            layers = apply_fill(layers, counts, self.fill, geometry, (x, y, yaw), self.view_size)
            published.append("confidence")
        header = dict(frame_id=self.map_frame, stamp=stamp, center_z=z)
        # The local map's centre height is the one its heights are relative to, so a reader (the
        # online learner, rviz's cloud) gets absolute heights back by adding it.
        map_header = dict(header, center_z=map_z)
        self.pub_map.publish(gridmap_from_arrays({n: layers[n] for n in published}, geometry, **map_header))
        if self.pub_cloud.get_num_connections() > 0:
            self.pub_cloud.publish(local_map_cloud(layers, geometry, map_z, self.map_frame, stamp))
        if cycle.predictor is None:
            return
        t0 = time.perf_counter()
        result = self._predict(cycle, layers, geometry, (x, y, yaw), speed)
        if result is None:
            return
        self.last_inference = time.perf_counter() - t0
        self.pub_cost.publish(gridmap_from_arrays(result.layers, geometry, basic_layers=["cost"], **header))
        grid = OccupancyGrid()
        grid.header.frame_id = self.map_frame
        grid.header.stamp = stamp
        grid.info.map_load_time = stamp
        grid.info.resolution = geometry.resolution
        grid.info.width, grid.info.height = geometry.rows, geometry.cols
        grid.info.origin.position.x = geometry.center_x - 0.5 * geometry.length_x
        grid.info.origin.position.y = geometry.center_y - 0.5 * geometry.length_y
        grid.info.origin.position.z = z
        grid.info.origin.orientation.w = 1.0
        # int8[]: genpy packs a sequence of ints (bytes would be read as unsigned).
        grid.data = occupancy_from_cost(result.layers["cost"], result.layers["unknown"]).reshape(-1).tolist()
        self.pub_grid.publish(grid)
        self.last_latency = (rospy.Time.now() - stamp).to_sec()
        self.counts["costmaps published"] += 1

    def _predict(self, cycle, layers, geometry, pose, speed):
        """The costmap of ``cycle``'s predictor; a new version that fails its probation is rolled back
        and the same costmap recomputed with the previous one (no cycle lost). None on an error."""
        try:
            result, error = cycle.predictor.predict(layers, geometry, pose, speed), None
        except (ValueError, RuntimeError) as e:
            result, error = None, e
        if self.swap is not None:
            verdict = self.swap.end_cycle(cycle, None if result is None else result.layers, error)
            if verdict.recompute_with is not None:
                self.counts["model rollbacks"] += 1  # logged by the swap
                return self._predict(Cycle(verdict.recompute_with, -1), layers, geometry, pose, speed)
        if error is not None:
            self.counts["inference failures"] += 1
            rospy.logerr_throttle(5.0, f"costmap_node: inference failed: {error}")
        return result

    def on_diagnostics(self, _event):
        """Publish the node's diagnostics: model status, input ages and rates, the counters."""
        st = DiagnosticStatus(name="hdif: costmap_node", hardware_id="costmap")
        level, msg = self.model_status
        with self.lock:
            age = (time.monotonic() - self.last_cloud_arrival) if self.last_cloud_arrival is not None else float("inf")
            counts = dict(self.counts)
        if level == DiagnosticStatus.OK and age > self.stale_after_s:
            level, msg = DiagnosticStatus.WARN, f"map is stale: newest cloud {age:.1f} s old (nothing republished)"
        mismatch = self.child_mismatch
        if level == DiagnosticStatus.OK and mismatch is not None and time.monotonic() - mismatch[1] < 2.0:
            level, msg = (
                DiagnosticStatus.WARN,
                (
                    f"odometry poses child frame '{mismatch[0]}', not ~base_frame "
                    f"'{self.base_frame}' (used as the robot pose all the same)"
                ),
            )
        st.level, st.message = level, msg
        st.values = [
            KeyValue("clouds/s", f"{self.cloud_rate.hz():.1f}"),
            KeyValue("odometry/s", f"{self.odom_rate.hz():.1f}"),
            KeyValue("map age [s]", f"{age:.2f}"),
            KeyValue("latency cloud->costmap [s]", f"{self.last_latency:.3f}"),
            KeyValue("inference [s]", f"{self.last_inference:.3f}"),
            KeyValue("model", self.model_status[1]),
            KeyValue("map resolution [m]", f"{self.map_config.resolution:g} ({self.resolution_source})"),
        ]
        st.values += [KeyValue(k, str(v)) for k, v in sorted(counts.items())]
        if self.swap is not None:
            st.values += [KeyValue(f"adapt: {k}", str(v)) for k, v in self.swap.status().items()]
            since = self.swap.last_event_time
            if st.level == DiagnosticStatus.OK and since is not None and time.monotonic() - since < 30.0:
                st.level, st.message = DiagnosticStatus.WARN, f"online model: {self.swap.last_event}"
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = rospy.Time.now()
        self.pub_diag.publish(arr)


def main():
    """Run the node; a bad parameter ends it with one fatal log line."""
    rospy.init_node("costmap_node")
    try:
        CostmapNode()
    except ValueError as e:
        rospy.logfatal(str(e))
        raise SystemExit(2) from None
    rospy.spin()
