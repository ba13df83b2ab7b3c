"""IMU-cost node: publishes the self-supervised traversability cost of the last window.

in:  ``imu`` (sensor_msgs/Imu), ``odom`` (nav_msgs/Odometry, for the speed over the window)
out: ``hdif/traversability_cost`` (hdif/TraversabilityCost) at ``~rate`` Hz, ``/diagnostics``

Parameters: ``~profile`` (a name like ``sim_atv``/``tartandrive`` or a YAML path), ``~stats``
(optional ``{min, max}`` overriding the profile's normalisation), ``~rate`` (Hz). The computation is
``hdif.cost.StreamingImuCost``, the same code that labels the training set, so online and offline
costs agree. Time going backwards (a looping bag) resets the buffer and says so.
"""

from __future__ import annotations

import threading

import numpy as np
import rospy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu

from hdif.cost import CostStats, StreamingImuCost, load_profile
from hdif.msg import TraversabilityCost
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
        self.published = 0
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
            self.stream.push(t, msg.linear_acceleration.z)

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
            st.level = DiagnosticStatus.OK if self.stream.latest() is not None else DiagnosticStatus.WARN
            st.message = "ok" if st.level == DiagnosticStatus.OK else "no complete gap-free IMU window"
            st.values = [
                KeyValue("profile", self.profile.name),
                KeyValue("published", str(self.published)),
                KeyValue("resets (time went backwards)", str(self.resets)),
                KeyValue("stamps ignored (outliers)", str(self.stamps.outliers)),
                KeyValue("dropped late samples", str(self.stream.dropped_late)),
                KeyValue("dropped non-finite samples", str(self.stream.dropped_nonfinite)),
            ]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = rospy.Time.now()
        self.diag.publish(arr)


def main():
    rospy.init_node("imu_cost_node")
    ImuCostNode()
    rospy.spin()
