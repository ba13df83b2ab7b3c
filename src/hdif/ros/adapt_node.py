"""adapt_node: learns while driving; announces the models it accepts for costmap_node to swap in.

in:  ``odom`` (nav_msgs/Odometry), ``imu`` (sensor_msgs/Imu), ``hdif/local_map`` (hdif/GridMap, the
     costmap node's ``hdif/local_map``), tf (the IMU's mount)
out: ``hdif/model_version`` (hdif/ModelVersion, latched: the newest accepted checkpoint's path,
     SHA-256 and version), ``/diagnostics``

Thin glue over :mod:`hdif.online`: the messages feed a :class:`~hdif.online.samples.SampleStream`
(labels on the starting model's cost statistics), whose batches go to the
:class:`~hdif.online.learner.OnlineLearner` on its own thread (:class:`~hdif.online.adapt.LearnerWorker`).
Parameters: ``~model`` (the starting checkpoint; unset: the shipped one), ``~prior_data`` (the
shard folder of the prior data set: its train split fills the buffer's prior pool, its val split
is the forgetting check; required), ``~folder`` (versions, buffer and state; a restart resumes),
``~profile`` (the IMU cost profile), ``~base_frame``, ``~assume_level_imu``, ``~delay_m``,
``~threads`` (torch threads, 1), ``~learner`` (a mapping of :class:`~hdif.online.learner.LearnerConfig`
keys). A bad message is counted and dropped; the node keeps running.
"""

from __future__ import annotations

import os
import threading
import time
from functools import partial

import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu

from hdif.frames import FrameIdError, normalize_frame_id
from hdif.imu_frame import VerticalAcceleration
from hdif.msg import ModelVersion
from hdif.ros.conversions import GridMapFast, MessageFormatError, gridmap_to_arrays, latest_rotation


class AdaptNode:
    """The online learner's ROS side (module doc)."""

    def __init__(self):
        import torch

        from hdif.online.adapt import LearnerWorker

        p = lambda name, default: rospy.get_param("~" + name, default)  # noqa: E731
        torch.set_num_threads(int(p("threads", 1)))
        self.lock = threading.Lock()
        self.counts = {"odometry": 0, "imu": 0, "local maps": 0, "local maps cut": 0, "local maps rejected": 0}
        self.problem = ("", float("-inf"))  # the last dropped input's reason, and when (monotonic)
        self.pub_version = rospy.Publisher("hdif/model_version", ModelVersion, queue_size=1, latch=True)
        self.pub_diag = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=2)
        self.learner = self._open_learner(p)
        self.stream = self._open_stream(p)
        self._connect_imu_frame(p)
        self.worker = LearnerWorker(self.learner, self.announce, queue_size=int(p("queue_size", 64)))
        if self.learner.version > 0:
            self.announce(None)  # a resumed learner re-announces its incumbent for a fresh costmap_node
        self.worker.start()
        rospy.on_shutdown(self.worker.stop)
        rospy.Subscriber("odom", Odometry, self.on_odom, queue_size=50)
        rospy.Subscriber("imu", Imu, self.on_imu, queue_size=400)
        rospy.Subscriber("hdif/local_map", GridMapFast, self.on_local_map, queue_size=1, buff_size=2**26)
        self.diag_timer = rospy.Timer(rospy.Duration(1.0), self.on_diagnostics, reset=True)

    def _open_learner(self, p):
        from hdif.learning.shards import ShardDataset
        from hdif.model_settings import find_shipped_model, package_roots
        from hdif.online.learner import LearnerConfig, OnlineLearner

        model = str(p("model", "") or find_shipped_model(package_roots()) or "")
        prior = str(p("prior_data", "") or "")
        if not model or not prior:
            raise ValueError("adapt_node: ~model (or the shipped model) and ~prior_data (a shard folder) are needed")
        folder = os.path.expanduser(str(p("folder", "~/.ros/hdif_adapt")))
        config = LearnerConfig.from_dict(p("learner", {}) or None)
        learner = OnlineLearner(model, folder, ShardDataset(prior, "train"), ShardDataset(prior, "val"), config)
        rospy.loginfo(
            "adapt_node: learning from %s in %s (version %d, prior MSE %.5f, a round every %d samples)",
            model,
            folder,
            learner.version,
            learner.prior_bar_base,
            config.every_new,
        )
        return learner

    def _open_stream(self, p):
        from hdif.cost import CostStats
        from hdif.learning.dataset import DatasetError, load_dataset_profile
        from hdif.mapping import LocalMapConfig
        from hdif.online.samples import SampleStream

        if not self.learner.cost_statistics:
            raise ValueError("adapt_node: the starting checkpoint has no cost statistics; online labels need them")
        stats = CostStats.from_dict(self.learner.cost_statistics)
        try:
            profile = load_dataset_profile(p("profile", "sim_atv"))
        except DatasetError as e:
            raise ValueError(f"adapt_node: ~profile: {e}") from None
        cfg = self.learner.stream_config(profile.dataset)
        # The costmap node's map (~map, as in its config), at the checkpoint's cell size.
        self.map_config = LocalMapConfig.from_dict(dict(p("map", {}) or {}, resolution=cfg.resolution))
        # The vertical acceleration arrives already in the base frame (see on_imu): no rotation here.
        return SampleStream(profile.imu, stats, cfg, float(p("delay_m", 0.5)), self.map_config)

    def _connect_imu_frame(self, p) -> None:
        self.tf_buffer = tf2_ros.Buffer()
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        level = p("assume_level_imu", False)
        if not isinstance(level, bool):
            raise ValueError(f"adapt_node: ~assume_level_imu must be true or false, got {level!r}")
        try:
            base = normalize_frame_id(p("base_frame", "base_link"))
        except FrameIdError as e:
            raise ValueError(f"adapt_node: ~base_frame: {e}") from None
        self.vertical = VerticalAcceleration(base, level, partial(latest_rotation, self.tf_buffer))

    # ---- inputs -------------------------------------------------------------------------------

    def on_odom(self, msg: Odometry) -> None:
        """One odometry message into the stream (it counts and drops bad or late ones)."""
        q, pos, v = msg.pose.pose.orientation, msg.pose.pose.position, msg.twist.twist.linear
        with self.lock:
            self.counts["odometry"] += 1
            self.stream.add_odometry(
                msg.header.stamp.to_sec(), (pos.x, pos.y, pos.z), (q.x, q.y, q.z, q.w), (v.x, v.y, v.z)
            )

    def on_imu(self, msg: Imu) -> None:
        """One IMU sample: its vertical acceleration in the base frame (the mount from tf), into the stream."""
        a = msg.linear_acceleration
        with self.lock:
            self.counts["imu"] += 1
            v = self.vertical(msg.header.frame_id, (a.x, a.y, a.z))
            if v.value is None:
                self.problem = (f"IMU sample dropped: {self.vertical.problem}", time.monotonic())
                return
            self.stream.add_imu(msg.header.stamp.to_sec(), (0.0, 0.0, v.value))

    def on_local_map(self, msg) -> None:
        """Cut the samples that are due from a local map (decoded only when some are) and queue them."""
        from hdif.online.adapt import MapView

        with self.lock:
            self.counts["local maps"] += 1
            if self.stream.due() == 0:
                return
        try:
            data = gridmap_to_arrays(msg)
            view = MapView(data.layers, data.geometry, data.center_z)
        except (MessageFormatError, ValueError) as e:
            self._reject(f"local map refused: {e}")
            return
        g, c = data.geometry, self.map_config
        if (g.rows, g.cols) != (c.rows, c.cols) or abs(g.resolution - c.resolution) > 1e-9:
            self._reject(
                f"local map refused: {g.rows} x {g.cols} cells of {g.resolution:g} m, the learner's ~map is "
                f"{c.rows} x {c.cols} of {c.resolution:g} m (give adapt_node costmap_node's map settings)"
            )
            return
        with self.lock:
            try:
                batch = self.stream.cut(view)
            except ValueError as e:
                self._reject(str(e), locked=True)
                return
            self.counts["local maps cut"] += 1
        self.worker.submit(batch)

    def _reject(self, why: str, locked: bool = False) -> None:
        if locked:
            self.counts["local maps rejected"] += 1
        else:
            with self.lock:
                self.counts["local maps rejected"] += 1
        self.problem = (why, time.monotonic())
        rospy.logwarn_throttle(10.0, f"adapt_node: {why}")

    # ---- outputs ------------------------------------------------------------------------------

    def announce(self, result) -> None:
        """Publish (latched) an accepted version; None: the learner's current incumbent."""
        inc = self.learner.incumbent
        msg = ModelVersion()
        msg.header.stamp = rospy.Time.now()
        msg.version, msg.path, msg.sha256 = int(inc["version"]), str(inc["path"]), str(inc["sha256"])
        msg.new_mse = msg.prior_mse = float("nan")  # a re-announced incumbent: its scores are in its checkpoint
        if result is not None:
            msg.version, msg.path, msg.sha256 = result.version, result.path, result.sha256
            msg.new_mse, msg.prior_mse = result.new_mse, result.prior_mse
        msg.samples = int(self.learner.buffer.total_added + self.learner.holdout.total_added)
        self.pub_version.publish(msg)
        rospy.loginfo("adapt_node: announced version %d (%s)", msg.version, msg.path)

    def on_diagnostics(self, _event) -> None:
        """Samples, buffer, version, the last round's losses, the stream's drop counts."""
        st = DiagnosticStatus(name="hdif: adapt_node", hardware_id="adapt")
        report = self.worker.report()
        with self.lock:
            stream = dict(self.stream.report)
            counts = dict(self.counts)
            problem, when = self.problem
        st.level, st.message = DiagnosticStatus.OK, f"version {report['version']}, {report['rounds']} rounds"
        if report.get("round errors"):
            st.level, st.message = DiagnosticStatus.WARN, f"{report['round errors']} rounds failed (see the log)"
        elif problem and time.monotonic() - when < 10.0:
            st.level, st.message = DiagnosticStatus.WARN, problem
        values = {**report, **counts, **{f"stream: {k}": v for k, v in stream.items()}}
        st.values = [KeyValue(k, f"{v:.5f}" if isinstance(v, float) else str(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = rospy.Time.now()
        self.pub_diag.publish(arr)


def main():
    """Run the node; a bad parameter or unusable data ends it with one fatal log line."""
    from hdif.learning.checkpoint import CheckpointError
    from hdif.learning.shards import ShardError

    rospy.init_node("adapt_node")
    try:
        AdaptNode()
    except (ValueError, CheckpointError, ShardError, OSError) as e:
        rospy.logfatal(str(e).splitlines()[0])
        raise SystemExit(2) from None
    rospy.spin()
