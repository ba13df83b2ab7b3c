"""``hdif record-sim``: drive the proving ground offline (no ROS master) and write a bag.

The bag looks like a real robot's (the contract in docs/dataset.md):

==========================  ===========================  =============================
topic                       type                         notes
==========================  ===========================  =============================
/points                     sensor_msgs/PointCloud2      lidar frame, x y z rgb, 10 Hz
/imu                        sensor_msgs/Imu              imu_link, 100-200 Hz, gravity incl.
/odom                       nav_msgs/Odometry            odom -> base_link, 50 Hz
/tf                         tf2_msgs/TFMessage           odom -> base_link
/tf_static                  tf2_msgs/TFMessage           base_link -> lidar, camera, imu_link
/hdif/ground_truth/terrain  hdif/GridMap                 layer ``class`` (ids: hdif.sim.terrain),
                                                         1 Hz, for evaluation only
/hdif/ground_truth/odom     nav_msgs/Odometry            true base pose, 10 Hz
/hdif/ground_truth/events   std_msgs/String              JSON: interventions, collisions
==========================  ===========================  =============================

Bag time equals the header stamps (simulated seconds from ``--start-time``), so ``rosbag play
--clock`` replays it in sim time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import rosbag
import rospy
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry as OdometryMsg
from sensor_msgs.msg import CameraInfo, Image, Imu
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from hdif.geometry import rpy_to_quaternion
from hdif.grid import GridGeometry
from hdif.ros import colorize_truth
from hdif.ros.conversions import gridmap_from_arrays, xyzi_to_pointcloud2, xyzrgb_to_pointcloud2

TOPICS = {
    "points": "/points",
    "imu": "/imu",
    "odom": "/odom",
    "tf": "/tf",
    "tf_static": "/tf_static",
    "terrain": "/hdif/ground_truth/terrain",
    "truth": "/hdif/ground_truth/odom",
    "events": "/hdif/ground_truth/events",
    # Only with raw sensors (Simulator(raw_lidar=True, camera=...)):
    "points_raw": "/points_raw",
    "truth_points": "/hdif/ground_truth/points",
    "image": "/camera/image_raw",
    "camera_info": "/camera/camera_info",
}


class SimMessages:
    """Turns the simulator's event stream (hdif.sim) into ROS messages, handed to ``sink(key, msg,
    t)`` with ``key`` one of :data:`TOPICS` and ``t`` the simulated time. The bag writer's sink
    writes to a bag; sim_node's publishes."""

    def __init__(
        self,
        sink,
        sim,
        start_time: float = 1000.0,
        truth_rate: float = 10.0,
        terrain_rate: float = 1.0,
        terrain_size_m: float = 20.0,
        terrain_resolution: float = 0.1,
    ):
        self.sink = sink
        self.sim = sim
        self.t0 = float(start_time)
        self.truth_period = 1.0 / truth_rate
        self.terrain_period = 1.0 / terrain_rate
        n = int(round(terrain_size_m / terrain_resolution))
        self.terrain_cells = n
        self.terrain_resolution = terrain_resolution
        self.next_truth = -1.0
        self.next_terrain = -1.0
        self.counts = {k: 0 for k in TOPICS}
        self.odom_seq = 0

    def stamp(self, t: float) -> rospy.Time:
        """The ROS time of simulated time ``t`` (offset by the start time)."""
        return rospy.Time.from_sec(self.t0 + t)

    def _write(self, key, msg, t):
        self.sink(key, msg, t)
        self.counts[key] += 1

    def static_transforms(self) -> TFMessage:
        """base_link -> sensor transforms of the robot profile, stamped at the start."""
        msg = TFMessage()
        for parent, child, xyz, q in self.sim.robot.static_transforms():
            tr = TransformStamped()
            tr.header.stamp = self.stamp(0.0)
            tr.header.frame_id, tr.child_frame_id = parent, child
            tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z = xyz
            (tr.transform.rotation.x, tr.transform.rotation.y, tr.transform.rotation.z, tr.transform.rotation.w) = q
            msg.transforms.append(tr)
        if getattr(self.sim, "camera", None) is not None:
            from hdif.sim.camera import BODY_FROM_OPTICAL_QUAT

            tr = TransformStamped()
            tr.header.stamp = self.stamp(0.0)
            tr.header.frame_id, tr.child_frame_id = "camera", "camera_optical"
            (tr.transform.rotation.x, tr.transform.rotation.y, tr.transform.rotation.z, tr.transform.rotation.w) = (
                BODY_FROM_OPTICAL_QUAT
            )
            msg.transforms.append(tr)
        return msg

    def on_events(self, events):
        """Turn simulator events into messages, each passed to the sink with its topic key."""
        from hdif.sim.camera import CameraImage
        from hdif.sim.safety import Intervention
        from hdif.sim.sensors import ImuSample, LidarScan, Odometry
        from hdif.sim.simulator import Collision, TruthState

        for e in events:
            if isinstance(e, ImuSample):
                m = Imu()
                m.header.stamp = self.stamp(e.t)
                m.header.frame_id = e.frame_id
                m.orientation_covariance[0] = -1.0  # no orientation estimate
                (m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z) = (
                    float(v) for v in e.angular_velocity
                )
                (m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z) = (
                    float(v) for v in e.linear_acceleration
                )
                self._write("imu", m, e.t)
            elif isinstance(e, Odometry):
                m = self._odometry(
                    e.t, e.position, e.rpy, e.linear_velocity, e.angular_velocity, e.frame_id, e.child_frame_id
                )
                self._write("odom", m, e.t)
                tr = TransformStamped()
                tr.header = m.header
                tr.child_frame_id = m.child_frame_id
                p = m.pose.pose.position
                tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z = p.x, p.y, p.z
                tr.transform.rotation = m.pose.pose.orientation
                self._write("tf", TFMessage(transforms=[tr]), e.t)
            elif isinstance(e, LidarScan) and e.raw:
                self._write_raw_scan(e)
            elif isinstance(e, LidarScan):
                self._write("points", xyzrgb_to_pointcloud2(e.xyz, e.rgb, e.frame_id, self.stamp(e.t)), e.t)
            elif isinstance(e, CameraImage):
                self._write_image(e)
            elif isinstance(e, TruthState):
                if e.t >= self.next_truth:
                    self.next_truth = e.t + self.truth_period
                    m = self._odometry(
                        e.t,
                        (e.x, e.y, e.z),
                        (e.roll, e.pitch, e.yaw),
                        (e.speed, 0.0, 0.0),
                        (0.0, 0.0, e.yaw_rate),
                        "odom",
                        "base_link_truth",
                    )
                    self._write("truth", m, e.t)
                if e.t >= self.next_terrain:
                    self.next_terrain = e.t + self.terrain_period
                    self._write_terrain(e)
            elif isinstance(e, Collision):
                self._write(
                    "events",
                    String(
                        data=json.dumps(
                            {"type": "collision", "t": self.t0 + e.t, "x": e.x, "y": e.y, "kind": int(e.kind)}
                        )
                    ),
                    e.t,
                )
            elif isinstance(e, Intervention):
                self._write(
                    "events",
                    String(
                        data=json.dumps(
                            {"type": "intervention", "t": self.t0 + e.t, "reason": e.reason, "x": e.x, "y": e.y}
                        )
                    ),
                    e.t,
                )

    def _write_raw_scan(self, e):
        """The lidar's own message (x, y, z, intensity; intensity a stand-in: the hit's grey level)
        and, for evaluation, the same points with the world's colour, NaN where the camera does not
        show them (outside its view, or hidden when an image was rendered at the scan), and then a
        uint8 field ``hidden``: 1 where whatever the canopy's draw hides them."""
        stamp = self.stamp(e.t)
        grey = e.rgb.astype(np.float32).mean(axis=1) / 255.0
        self._write("points_raw", xyzi_to_pointcloud2(e.xyz, grey, e.frame_id, stamp), e.t)
        truth = xyzrgb_to_pointcloud2(e.xyz, e.rgb, e.frame_id, stamp)
        shown = e.seen if e.seen is not None else e.in_view
        if shown is not None and not shown.all():
            pts = np.frombuffer(truth.data, dtype=np.uint8).copy().reshape(-1, 16)
            nan = np.full(int((~shown).sum()), np.nan, dtype="<f4")
            pts[~shown, 12:16] = nan.view(np.uint8).reshape(-1, 4)
            truth.data = pts.tobytes()
        if e.hidden is not None:
            truth = colorize_truth.with_hidden_field(truth, e.hidden)
        self._write("truth_points", truth, e.t)

    def _write_image(self, e):
        h, w = e.rgb.shape[:2]
        img = Image()
        img.header.stamp = self.stamp(e.t)
        img.header.frame_id = e.frame_id
        img.height, img.width = h, w
        img.encoding = "rgb8"
        img.is_bigendian = 0
        img.step = 3 * w
        img.data = np.ascontiguousarray(e.rgb, dtype=np.uint8).tobytes()
        self._write("image", img, e.t)
        info = CameraInfo()
        info.header = img.header
        info.height, info.width = h, w
        info.distortion_model = "plumb_bob"
        info.D = [0.0] * 5
        info.K = [e.fx, 0.0, e.cx, 0.0, e.fy, e.cy, 0.0, 0.0, 1.0]
        info.R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.P = [e.fx, 0.0, e.cx, 0.0, 0.0, e.fy, e.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        self._write("camera_info", info, e.t)

    def _odometry(self, t, xyz, rpy, v, w, frame, child):
        m = OdometryMsg()
        m.header.stamp = self.stamp(t)
        m.header.frame_id, m.child_frame_id = frame, child
        m.header.seq = self.odom_seq
        self.odom_seq += 1
        m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (float(c) for c in xyz)
        q = rpy_to_quaternion(*(float(a) for a in rpy))
        (m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z, m.pose.pose.orientation.w) = q
        m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z = (float(c) for c in v)
        m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z = (float(c) for c in w)
        return m

    def _write_terrain(self, e):
        res = self.terrain_resolution
        # Centre on the lattice so consecutive rasters share cells.
        cx, cy = round(e.x / res) * res, round(e.y / res) * res
        geom = GridGeometry(res, self.terrain_cells, self.terrain_cells, cx, cy)
        cls = self.sim.world.class_raster(geom).astype(np.float32)
        msg = gridmap_from_arrays({"class": cls}, geom, "odom", self.stamp(e.t), basic_layers=["class"])
        self._write("terrain", msg, e.t)


def record(
    out,
    course="proving_ground",
    robot="atv",
    controller="data_collection",
    duration_s=60.0,
    seed=None,
    lidar=True,
    target_speed=3.5,
    start_time=1000.0,
    compression="lz4",
    progress=True,
):
    """Drive and write ``out``; returns (counts per topic, simulated seconds, wall seconds)."""
    from hdif.sim.course import load_course
    from hdif.sim.offline import drive, make_controller
    from hdif.sim.robot import RobotProfile
    from hdif.sim.safety import SafetyDriver
    from hdif.sim.simulator import Simulator
    from hdif.sim.world import World

    crs = load_course(course)
    seed = crs.seed if seed is None else int(seed)
    world = World(crs, seed)
    sim = Simulator(world, RobotProfile.load(robot), seed=seed, lidar=lidar)
    ctrl = make_controller(controller, sim, target_speed=target_speed, seed=seed)
    safety = SafetyDriver(sim)
    t_wall = time.perf_counter()
    tmp = str(out) + ".tmp"
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=float(duration_s),
            unit="sim s",
            desc=f"record {crs.name}",
            leave=False,
            bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s [{elapsed}<{remaining}]",
        )
    with rosbag.Bag(tmp, "w", compression=compression) as bag:
        writer = SimMessages(
            lambda key, msg, t: bag.write(TOPICS[key], msg, writer.stamp(t)), sim, start_time=start_time
        )
        static = writer.static_transforms()
        # Latched, as tf2_ros.StaticTransformBroadcaster publishes it, so `rosbag play` latches it too.
        header = {
            "topic": TOPICS["tf_static"],
            "type": static._type,
            "md5sum": static._md5sum,
            "message_definition": static._full_text,
            "callerid": "/hdif_record_sim",
            "latching": "1",
        }
        bag.write(TOPICS["tf_static"], static, writer.stamp(0.0), connection_header=header)
        writer.counts["tf_static"] += 1
        buf, last = [], 0.0
        for ev in drive(sim, ctrl, duration_s=duration_s, safety=safety):
            buf.append(ev)
            if len(buf) >= 256:
                writer.on_events(buf)
                buf = []
                if bar is not None:
                    bar.update(sim.t - last)
                    last = sim.t
        writer.on_events(buf)
    if bar is not None:
        bar.close()
    os.replace(tmp, out)  # a bag appears complete or not at all
    return writer.counts, sim.t, time.perf_counter() - t_wall


def main(argv=None) -> int:
    """``hdif record-sim``: drive a course in the simulator and write the bag; 2 with a one-line error."""
    from hdif.sim.course import CourseError, available_courses
    from hdif.sim.offline import CONTROLLERS
    from hdif.sim.robot import RobotError

    ap = argparse.ArgumentParser(
        prog="hdif record-sim", description=__doc__.split("\n\n")[0], epilog="Topics: " + ", ".join(TOPICS.values())
    )
    ap.add_argument("--out", required=True, help="bag file to write (written as OUT.tmp, then renamed)")
    ap.add_argument(
        "--course",
        default="proving_ground",
        help=f"course name ({', '.join(available_courses())}) or a course YAML path",
    )
    ap.add_argument("--robot", default="atv", help="robot profile (atv, warthog) or YAML path")
    ap.add_argument(
        "--controller",
        default="data_collection",
        choices=CONTROLLERS,
        help="data_collection covers all terrains at 1-10 m/s; pure_pursuit follows the waypoints",
    )
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    ap.add_argument("--seed", type=int, default=None, help="world and sensor seed (default: the course's)")
    ap.add_argument("--speed", type=float, default=3.5, help="target speed for pure_pursuit, m/s")
    ap.add_argument("--no-lidar", action="store_true", help="no point clouds (IMU/odometry only, much faster)")
    ap.add_argument("--compression", default="lz4", choices=("none", "bz2", "lz4"))
    ap.add_argument("--start-time", type=float, default=1000.0, help="stamp of simulated t = 0 [s]")
    a = ap.parse_args(argv)
    try:
        counts, sim_s, wall = record(
            a.out,
            a.course,
            a.robot,
            a.controller,
            a.duration,
            a.seed,
            not a.no_lidar,
            a.speed,
            a.start_time,
            a.compression,
        )
    except (CourseError, RobotError, ValueError) as e:
        print(f"hdif record-sim: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {a.out}: {sim_s:.1f} simulated s in {wall:.1f} s ({sim_s / max(wall, 1e-9):.1f} x real time)")
    for k, n in counts.items():
        print(f"  {TOPICS[k]:<28} {n:7d} messages")
    return 0
