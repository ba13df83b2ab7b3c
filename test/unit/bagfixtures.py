"""Writes tiny synthetic drive bags at test time (never commit bag files).

A robot drives a gentle arc over a known world: ground height ``world_height(x, y)``, colour red on
a rough band (``ROUGH_X``) and green elsewhere. The bag follows the simulator's bag contract:
``/points`` (PointCloud2 x, y, z, rgb in frame ``lidar``), ``/imu`` (frame ``imu``, specific force
incl. gravity), ``/odom`` (odom -> base_link, twist in the child frame), ``/tf`` and latched
``/tf_static`` (base_link -> lidar, base_link -> imu). Both sensors are mounted with non-trivial
extrinsics so registration mistakes show. The IMU vibrates at 12 Hz with an amplitude that grows
with speed, varies smoothly over the ground and jumps on the rough band, so the bandpower label
of a window is predictable and spread out.

Faults for the bad-input tests are switched on by keyword (see :func:`write_drive_bag`). The PointCloud2
layout is built here by hand (not with hdif's own converter) so the reader is checked against an
independent writer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

G = 9.81
ROUGH_X = (6.0, 9.0)  # the rough band: x in this range (odom frame)


def world_height(x, y):
    return 0.15 * np.sin(0.4 * np.asarray(x)) + 0.05 * np.cos(0.6 * np.asarray(y))


def world_rough(x, y):
    x = np.asarray(x)
    return (x >= ROUGH_X[0]) & (x <= ROUGH_X[1])


def world_rgb(x, y):
    rough = world_rough(x, y)
    rgb = np.empty(np.shape(x) + (3,), np.uint8)
    rgb[...] = (40, 160, 40)
    rgb[rough] = (200, 30, 30)
    return rgb


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _quat_from_matrix(R):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()  # x, y, z, w


@dataclass
class Drive:
    duration_s: float = 8.0
    speed: float = 2.0  # m/s
    yaw_rate: float = 0.05  # rad/s: a gentle left arc
    t0: float = 1000.0
    odom_hz: float = 50.0
    imu_hz: float = 200.0
    cloud_hz: float = 10.0
    points_per_cloud: int = 3000
    view_forward_m: tuple = (-1.0, 8.0)  # ground the sensor sees, along the heading (base frame)
    start_xy: tuple = (0.0, 0.0)
    base_height: float = 0.4  # base_link above the ground
    # lidar 0.6 m ahead, 1.2 m up, pitched 0.2 rad down, yawed 0.1 rad; imu yawed 90 degrees
    lidar_t: tuple = (0.6, 0.0, 1.2)
    lidar_R: np.ndarray = field(default_factory=lambda: _rot_z(0.1) @ _rot_y(0.2))
    imu_t: tuple = (0.0, 0.2, 0.3)
    imu_R: np.ndarray = field(default_factory=lambda: _rot_z(math.pi / 2))
    seed: int = 0

    def state(self, t):
        """Base pose at time(s) t since start: x, y, z, yaw (odom), speed."""
        t = np.asarray(t, np.float64)
        yaw = self.yaw_rate * t
        if abs(self.yaw_rate) > 1e-12:
            x = self.start_xy[0] + self.speed / self.yaw_rate * np.sin(yaw)
            y = self.start_xy[1] + self.speed / self.yaw_rate * (1 - np.cos(yaw))
        else:
            x = self.start_xy[0] + self.speed * t
            y = self.start_xy[1] + 0 * t
        z = world_height(x, y) + self.base_height
        return x, y, z, yaw

    def vibration(self, t):
        """Vertical acceleration (base frame, without gravity) at time(s) t since start."""
        x, y, _, _ = self.state(t)
        amp = self.speed * (0.1 + 0.3 * (1 + np.sin(0.8 * x + 0.3 * y)) + 1.5 * world_rough(x, y))
        return amp * np.sin(2 * math.pi * 12.0 * np.asarray(t))


def _pointcloud2(xyz, rgb, frame, stamp):
    from sensor_msgs.msg import PointCloud2, PointField

    n = len(xyz)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "rgb"],
            "formats": ["<f4", "<f4", "<f4", "<u4"],
            "offsets": [0, 4, 8, 16],
            "itemsize": 20,
        }
    )  # 4 bytes of padding after z
    pts = np.zeros(n, dt)
    pts["x"], pts["y"], pts["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    pts["rgb"] = (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    msg = PointCloud2()
    msg.header.frame_id = frame
    msg.header.stamp = stamp
    msg.height, msg.width = 1, n
    msg.fields = [
        PointField("x", 0, PointField.FLOAT32, 1),
        PointField("y", 4, PointField.FLOAT32, 1),
        PointField("z", 8, PointField.FLOAT32, 1),
        PointField("rgb", 16, PointField.UINT32, 1),
    ]
    msg.is_bigendian = False
    msg.point_step, msg.row_step = 20, 20 * n
    msg.data = pts.tobytes()
    msg.is_dense = bool(np.isfinite(xyz).all())
    return msg


def _tf(parent, child, R, t, stamp):
    from geometry_msgs.msg import TransformStamped

    ts = TransformStamped()
    ts.header.frame_id, ts.header.stamp, ts.child_frame_id = parent, stamp, child
    ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = (float(v) for v in t)
    q = _quat_from_matrix(R)
    r = ts.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in q)
    return ts


def write_drive_bag(
    path,
    drive: Drive = None,
    *,
    skip_topics=(),
    imu_swap_every=0,
    cloud_swap_every=0,
    nan_fraction=0.0,
    empty_every=0,
    backwards_at_s=None,
    backwards_topic="/odom",
    no_lidar_tf=False,
    topic_names=None,
):
    """Write a synthetic drive bag; returns the Drive.

    Faults: ``skip_topics`` (topic names not written), ``imu_swap_every`` (every k-th IMU message is
    written after its successor: stamps out of order by one sample), ``cloud_swap_every`` (every k-th
    pair of clouds is written in swapped order), ``nan_fraction`` (NaN coordinates in that
    fraction of each cloud's points), ``empty_every`` (every k-th cloud has no points),
    ``backwards_at_s`` (from that time on, ``backwards_topic``'s stamps jump back 5 s),
    ``no_lidar_tf`` (tf_static lacks base_link -> lidar), ``topic_names`` (role -> name remap).
    """
    import genpy
    import rosbag
    from tf2_msgs.msg import TFMessage

    d = drive or Drive()
    names = {"points": "/points", "imu": "/imu", "odom": "/odom", "tf": "/tf", "tf_static": "/tf_static"}
    names.update(topic_names or {})
    rng = np.random.default_rng(d.seed)

    def stamp_of(t_rel, topic):
        t = d.t0 + t_rel
        if backwards_at_s is not None and topic == backwards_topic and t_rel >= backwards_at_s:
            t -= 5.0
        return genpy.Time.from_sec(t)

    msgs = []  # (receive time, topic, msg)

    def put(topic, msg, t_rel):
        if topic not in skip_topics:
            msgs.append((d.t0 + t_rel, topic, msg))

    st = genpy.Time.from_sec(d.t0)
    static = [_tf("base_link", "imu", d.imu_R, d.imu_t, st)]
    if not no_lidar_tf:
        static.append(_tf("base_link", "lidar", d.lidar_R, d.lidar_t, st))
    put(names["tf_static"], TFMessage(transforms=static), 0.0)

    _put_odometry(d, names, stamp_of, put)
    _put_imu(d, names, stamp_of, put, imu_swap_every)
    _put_clouds(
        d,
        names,
        stamp_of,
        put,
        rng,
        empty_every=empty_every,
        nan_fraction=nan_fraction,
        cloud_swap_every=cloud_swap_every,
    )

    msgs.sort(key=lambda m: m[0])
    with rosbag.Bag(str(path), "w") as bag:
        for t_recv, topic, msg in msgs:
            bag.write(topic, msg, genpy.Time.from_sec(t_recv))
    return d


def _put_odometry(d: Drive, names, stamp_of, put):
    """The odometry and its odom -> base_link tf, at the drive's odometry rate."""
    from nav_msgs.msg import Odometry
    from tf2_msgs.msg import TFMessage

    for t in np.arange(0.0, d.duration_s, 1.0 / d.odom_hz):
        x, y, z, yaw = (float(v) for v in d.state(t))
        o = Odometry()
        o.header.frame_id, o.child_frame_id = "odom", "base_link"
        o.header.stamp = stamp_of(t, names["odom"])
        o.pose.pose.position.x, o.pose.pose.position.y, o.pose.pose.position.z = x, y, z
        q = _quat_from_matrix(_rot_z(yaw))
        o.pose.pose.orientation.x, o.pose.pose.orientation.y, o.pose.pose.orientation.z, o.pose.pose.orientation.w = q
        o.twist.twist.linear.x = d.speed
        o.twist.twist.angular.z = d.yaw_rate
        put(names["odom"], o, t)
        put(names["tf"], TFMessage(transforms=[_tf("odom", "base_link", _rot_z(yaw), (x, y, z), o.header.stamp)]), t)


def _put_imu(d: Drive, names, stamp_of, put, imu_swap_every):
    """The IMU samples (gravity plus the terrain's vibration, in the IMU frame); every k-th pair's
    stamps swapped when ``imu_swap_every`` is set."""
    from sensor_msgs.msg import Imu

    imu_times = np.arange(0.0, d.duration_s, 1.0 / d.imu_hz)
    a_base = np.zeros((imu_times.size, 3))
    a_base[:, 2] = G + d.vibration(imu_times)
    a_base[:, 0] = 0.05 * np.sin(2 * math.pi * 3.0 * imu_times)  # some forward wobble
    a_imu = a_base @ d.imu_R  # a_imu = R_bi^T a_base
    stamps = imu_times.copy()
    if imu_swap_every:
        order = np.arange(stamps.size)
        for i in range(1, stamps.size - 1, imu_swap_every):
            order[i], order[i + 1] = order[i + 1], order[i]
        stamps, a_imu = stamps[order], a_imu[order]
    for slot, t_rel, a in zip(imu_times, stamps, a_imu):
        m = Imu()
        m.header.frame_id, m.header.stamp = "imu", stamp_of(t_rel, names["imu"])
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = (float(v) for v in a)
        m.orientation.w = 1.0
        put(names["imu"], m, float(slot))  # received in its slot: the stamps are what is out of order


def _put_clouds(d: Drive, names, stamp_of, put, rng, *, empty_every, nan_fraction, cloud_swap_every):
    """The lidar clouds of the world around the vehicle, with the empty, NaN and swapped-order faults."""
    cloud_times = np.arange(0.0, d.duration_s, 1.0 / d.cloud_hz)
    clouds = []
    for k, t in enumerate(cloud_times):
        n = 0 if (empty_every and k % empty_every == empty_every - 1) else d.points_per_cloud
        lidar, rgb = _cloud_points(d, t, n, rng)
        if nan_fraction and n:
            bad = rng.random(n) < nan_fraction
            lidar[bad, rng.integers(0, 3, int(bad.sum()))] = np.nan
        clouds.append((t, _pointcloud2(lidar, rgb, "lidar", stamp_of(t, names["points"]))))
    if cloud_swap_every:
        for k in range(0, len(clouds) - 1, cloud_swap_every):
            (ta, ma), (tb, mb) = clouds[k], clouds[k + 1]
            clouds[k], clouds[k + 1] = (ta, mb), (tb, ma)  # received in the slot of the other
    for t, m in clouds:
        put(names["points"], m, t)


def _cloud_points(d: Drive, t, n, rng):
    """n world points in view of the vehicle at time t, in the lidar frame (float32), and their colours."""
    x, y, z, yaw = (float(v) for v in d.state(t))
    fwd = rng.uniform(*d.view_forward_m, n)  # by default forward and a little behind
    left = rng.uniform(-3.0, 3.0, n)
    wx = x + fwd * math.cos(yaw) - left * math.sin(yaw)
    wy = y + fwd * math.sin(yaw) + left * math.cos(yaw)
    wz = world_height(wx, wy)
    rgb = world_rgb(wx, wy).reshape(-1, 3)
    world = np.stack([wx, wy, wz], axis=1)
    base = (world - np.array([x, y, z])) @ _rot_z(yaw)  # R_ob^T (p - p_ob)
    lidar = (base - np.array(d.lidar_t)) @ d.lidar_R  # R_bl^T (p_b - t_bl)
    return lidar.astype(np.float32), rgb
