"""IMU-cost node: publishes the self-supervised traversability cost of the last window.

in:  ``imu`` (sensor_msgs/Imu), ``odom`` (nav_msgs/Odometry, for the speed over the window)
out: ``hdif/traversability_cost`` (hdif/TraversabilityCost) at ``~rate`` Hz, ``/diagnostics``

Parameters: ``~profile`` (a name like ``sim_atv``/``tartandrive`` or a YAML path), ``~stats``
(optional ``{min, max}`` overriding the profile's normalisation), ``~rate`` (Hz), ``~base_frame``
(``base_link``), ``~assume_level_imu`` (false). The computation is ``hdif.cost.StreamingImuCost``
on the base frame's vertical acceleration (``hdif.imu_frame``: the IMU sample rotated by the static
tf ``~base_frame`` <- the message's frame), the same code that labels the training set, so online
and offline costs agree. Without that tf a sample is dropped, or taken on the IMU's own z when
``~assume_level_imu`` is true; both are counted in /diagnostics. Time going backwards (a looping
bag) resets the buffer and says so.
"""

from __future__ import annotations

import threading
from functools import partial

import numpy as np
import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu

from hdif.cost import CostStats, StreamingImuCost, load_profile
from hdif.frames import FrameIdError, normalize_frame_id
from hdif.imu_frame import VerticalAcceleration
from hdif.msg import TraversabilityCost
from hdif.ros.conversions import latest_rotation
from hdif.stamps import Stamp, StampFilter


class ImuCostNode:
    def __init__(self):
        profile = load_profile(rospy.get_param("~profile", "sim_atv"))
        stats = rospy.get_param("~stats", None)
        stats = CostStats.from_dict(stats) if stats else profile.stats
        if stats is None:
            rospy.logwarn(
                "imu_cost_node: profile '%s' has no normalisation statistics: publishing "
                "raw bandpower with cost = NaN until ~stats is set",
                profile.name,
            )
        self.profile = profile
        self.stream = StreamingImuCost(profile, stats)
        self.lock = threading.Lock()
        self.speeds: list = []  # (stamp, speed) over the last window
        self.frame_id = ""
        self.last_stamp = None
        # A jump back of more than 1 s resets only once ~time_jump_confirm IMU messages agree with it.
        self.stamps = StampFilter(1.0, int(rospy.get_param("~time_jump_confirm", 3)))
        self.resets = 0
        self.rotation_resets = 0
        self.published = 0
        base_frame = rospy.get_param("~base_frame", "base_link")
        try:
            base_frame = normalize_frame_id(base_frame)
        except FrameIdError as e:
            raise ValueError(f"imu_cost_node: ~base_frame: {e}") from None
        self.tf_buffer = tf2_ros.Buffer()
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        assume_level_imu = rospy.get_param("~assume_level_imu", False)
        if not isinstance(assume_level_imu, bool):  # bool("false") would be True
            raise ValueError(f"imu_cost_node: ~assume_level_imu must be true or false, got {assume_level_imu!r}")
        self.vertical = VerticalAcceleration(base_frame, assume_level_imu, partial(latest_rotation, self.tf_buffer))
        self.pub = rospy.Publisher("hdif/traversability_cost", TraversabilityCost, queue_size=10)
        self.diag = rospy.Publisher("/diagnostics", DiagnosticArray, queue_size=2)
        rospy.Subscriber("imu", Imu, self.on_imu, queue_size=400)
        rospy.Subscriber("odom", Odometry, self.on_odom, queue_size=50)
        rate = float(rospy.get_param("~rate", 10.0))
        if not rate > 0:
            raise ValueError(f"imu_cost_node: ~rate must be > 0, got {rate}")
        # reset=True: a bag loop moves ROS time backwards, which otherwise kills the timer thread.
        self.timer = rospy.Timer(rospy.Duration(1.0 / rate), self.on_timer, reset=True)
        self.diag_timer = rospy.Timer(rospy.Duration(1.0), self.on_diag, reset=True)

    def on_imu(self, msg: Imu):
        t = msg.header.stamp.to_sec()
        with self.lock:
            verdict = self.stamps.feed(t)
            if verdict is Stamp.HELD:
                return  # a lone bad stamp (or the first of a loop, not yet confirmed)
            if verdict is Stamp.RESET:
                rospy.logwarn(
                    "imu_cost_node: time went backwards by %.2f s (bag loop?): resetting", self.last_stamp - t
                )
                self.stream.reset()
                self.speeds.clear()
                self.resets += 1
            self.last_stamp = t
            self.frame_id = msg.header.frame_id.lstrip("/")
            a = msg.linear_acceleration
            v = self.vertical(msg.header.frame_id, (a.x, a.y, a.z))
            if v.value is None or v.rotation_changed:
                self._warn_frame()
            if v.rotation_changed:
                # The buffer holds samples on the other axis: a window across the switch would see a
                # step of gravity's share, broadband power that is no terrain.
                self.stream.reset()
                self.rotation_resets += 1
            if v.value is not None:
                self.stream.push(t, v.value)

    def _warn_frame(self):
        vert = self.vertical
        if vert.problem:
            then = "using the IMU's own z (~assume_level_imu)" if vert.assume_level_imu else "dropping IMU samples"
            rospy.logwarn_throttle(10.0, f"imu_cost_node: {vert.problem}: {then}")
        else:
            rospy.logwarn("imu_cost_node: the IMU's rotation to %s changed: window reset", vert.base_frame)

    def on_odom(self, msg: Odometry):
        v = msg.twist.twist.linear
        speed = float(np.sqrt(v.x * v.x + v.y * v.y + v.z * v.z))
        if not np.isfinite(speed):
            return
        with self.lock:
            t = msg.header.stamp.to_sec()
            self.speeds.append((t, speed))
            cutoff = t - self.profile.window_s
            while self.speeds and self.speeds[0][0] < cutoff:
                self.speeds.pop(0)

    def on_timer(self, _event):
        with self.lock:
            latest = self.stream.latest()
            speed = float(np.mean([s for _, s in self.speeds])) if self.speeds else float("nan")
            frame = self.frame_id
        if latest is None:
            return
        out = TraversabilityCost()
        out.header.stamp = rospy.Time.from_sec(latest.stamp)
        out.header.frame_id = frame
        out.cost = latest.cost
        out.bandpower = latest.bandpower
        out.speed = speed
        out.window_length = self.profile.window_s
        self.pub.publish(out)
        self.published += 1

    def on_diag(self, _event):
        st = DiagnosticStatus(name="hdif: imu_cost", hardware_id="imu")
        with self.lock:
            vert = self.vertical
            st.level = DiagnosticStatus.OK if self.stream.latest() is not None else DiagnosticStatus.WARN
            st.message = "ok" if st.level == DiagnosticStatus.OK else "no complete gap-free IMU window"
            if vert.problem:
                st.level = DiagnosticStatus.WARN
                then = "IMU z used as vertical" if vert.assume_level_imu else "samples dropped"
                st.message = f"{vert.problem} ({then})"
            st.values = [
                KeyValue("profile", self.profile.name),
                KeyValue("published", str(self.published)),
                KeyValue("resets (time went backwards)", str(self.resets)),
                KeyValue("stamps ignored (outliers)", str(self.stamps.outliers)),
                KeyValue("dropped late samples", str(self.stream.dropped_late)),
                KeyValue("dropped non-finite samples", str(self.stream.dropped_nonfinite)),
                KeyValue("base frame", vert.base_frame),
                KeyValue("dropped samples (no tf base <- imu)", str(vert.dropped_no_tf)),
                KeyValue("samples on the IMU's own z (no tf, assume_level_imu)", str(vert.level_assumed)),
                KeyValue("tf quaternions normalised", str(vert.tf_normalised)),
                KeyValue("resets (IMU rotation changed)", str(self.rotation_resets)),
            ]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = rospy.Time.now()
        self.diag.publish(arr)


def main():
    rospy.init_node("imu_cost_node")
    ImuCostNode()
    rospy.spin()
