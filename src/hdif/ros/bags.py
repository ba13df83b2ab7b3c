"""Reading ROS 1 bags into plain numpy records: the only module of hdif's core that imports rosbag.

It is glue, deliberately thin: it checks that a bag holds the topics a profile names (with the
right message types), reads odometry, IMU and transforms into arrays (:func:`read_motion`) and
yields point clouds one at a time (:func:`iter_clouds`). Everything that *decides* something
(ordering, interpolation, registration, sampling, labels) lives in :mod:`hdif.learning.dataset`, which is
ROS-free and tested on arrays.

Stamps are the messages' ``header.stamp`` (when the data were measured), not the bag's receive
time. Records come in bag order; :mod:`hdif.learning.dataset` sorts and validates them.

Every failure is a :class:`BagError` whose message names the bag and, where it applies, the topic.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdif.strict_keys import reject_unknown_keys

# Message types each role must have (``rosbag info`` spelling).
EXPECTED_TYPES = {
    "points": "sensor_msgs/PointCloud2",
    "imu": "sensor_msgs/Imu",
    "odom": "nav_msgs/Odometry",
    "tf": "tf2_msgs/TFMessage",
    "tf_static": "tf2_msgs/TFMessage",
}
REQUIRED_ROLES = ("points", "imu", "odom", "tf_static")  # tf is optional: a fallback for extrinsics


class BagError(ValueError):
    """A bag that cannot be used as asked; the message names the bag (and topic)."""


@dataclass(frozen=True)
class TopicConfig:
    """Topic names of one robot's bags (the profile's ``topics:`` section)."""

    points: str = "/points"
    imu: str = "/imu"
    odom: str = "/odom"
    tf: str | None = "/tf"
    tf_static: str | None = "/tf_static"

    @classmethod
    def from_dict(cls, d: dict | None) -> TopicConfig:
        """Topics by role from a mapping (None: the defaults); ValueError on unknown roles or non-strings."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise ValueError(f"topics: expected a mapping of role -> topic, got {type(d).__name__}")
        reject_unknown_keys(d, cls.__dataclass_fields__, "topics")
        for k, v in d.items():
            if v is not None and (not isinstance(v, str) or not v):
                raise ValueError(f"topics: {k} must be a topic name or null, got {v!r}")
            if v is None and k in ("points", "imu", "odom"):
                raise ValueError(f"topics: {k} is required, got null")
        return cls(**d)

    def to_dict(self) -> dict:
        """Every role's topic (None where unset)."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    def role_topics(self) -> dict:
        """The roles that have a topic: role -> topic."""
        return {r: getattr(self, r) for r in EXPECTED_TYPES if getattr(self, r) is not None}


@dataclass
class BagSummary:
    """What a bag holds: its time span, messages per role and the file identity a resume compares."""

    path: str
    start: float  # bag (receive) time of the first and last message, seconds
    end: float
    counts: dict  # role -> message count
    size_bytes: int
    mtime_ns: int

    @property
    def duration(self) -> float:
        """Receive-time span of the bag (s)."""
        return self.end - self.start

    def identity(self) -> dict:
        """What a resume compares: the same path, size and modification time."""
        return {"path": self.path, "size_bytes": self.size_bytes, "mtime_ns": self.mtime_ns}


@dataclass
class StaticTransform:
    """One static transform: the child frame's origin and axes in the parent frame."""

    parent: str
    child: str
    translation: np.ndarray  # (3,) child origin in the parent frame
    rotation: np.ndarray  # (4,) quaternion x, y, z, w: child axes in the parent frame


@dataclass
class MotionRecords:
    """Odometry, IMU and transforms of one bag as arrays (bag order, not yet validated)."""

    bag: str
    odom_stamps: np.ndarray  # (N,) s
    odom_position: np.ndarray  # (N, 3) child origin in the odom frame
    odom_orientation: np.ndarray  # (N, 4) x, y, z, w
    odom_linear_velocity: np.ndarray  # (N, 3) in the child frame (nav_msgs/Odometry convention)
    odom_frame: str
    base_frame: str
    imu_stamps: np.ndarray  # (M,) s
    imu_linear_acceleration: np.ndarray  # (M, 3) in the IMU frame, specific force (incl. gravity)
    imu_frame: str
    static_transforms: list = field(default_factory=list)  # from tf_static (latched)
    tf_transforms: list = field(default_factory=list)  # first of each non-odometry pair seen on tf
    cloud_frame: str | None = None  # frame of the first point cloud
    n_clouds: int = 0


@dataclass
class CloudRecord:
    """One point cloud as read from a bag: stamp, frame, points and colours."""

    stamp: float
    frame_id: str
    xyz: np.ndarray  # float32 (N, 3) in frame_id
    rgb: np.ndarray  # uint8 (N, 3)


def _import_rosbag():
    try:
        import rosbag
    except ImportError as e:  # pragma: no cover - depends on the installation
        raise BagError(f"reading bags needs the ROS 1 Python package rosbag ({e}); source your ROS setup") from e
    return rosbag


def open_bag(path):
    """Open a bag for reading; a missing, unreadable or non-bag file raises BagError naming it."""
    rosbag = _import_rosbag()
    p = Path(path)
    if not p.is_file():
        raise BagError(f"bag {str(path)!r}: no such file")
    try:
        return rosbag.Bag(str(p), "r")
    except (rosbag.ROSBagException, OSError, ValueError) as e:
        raise BagError(f"bag {str(path)!r}: cannot be read as a ROS 1 bag ({e})") from e


def summarize(path, topics: TopicConfig) -> BagSummary:
    """Check the bag holds every required role's topic with the expected type (BagError if not)."""
    p = Path(path)
    bag = open_bag(p)
    try:
        info = bag.get_type_and_topic_info()
        present = info.topics
        counts = {}
        problems = []
        for role, topic in topics.role_topics().items():
            entry = present.get(topic)
            if entry is None or entry.message_count == 0:
                if role in REQUIRED_ROLES:
                    problems.append(f"missing topic {topic!r} ({role}, {EXPECTED_TYPES[role]})")
                counts[role] = 0
                continue
            if entry.msg_type != EXPECTED_TYPES[role]:
                problems.append(f"topic {topic!r} ({role}) has type {entry.msg_type}, expected {EXPECTED_TYPES[role]}")
            counts[role] = int(entry.message_count)
        if problems:
            have = ", ".join(f"{t} [{e.msg_type}]" for t, e in sorted(present.items())) or "no topics"
            raise BagError(
                f"bag {str(path)!r}: " + "; ".join(problems) + f" (the bag has: {have}); "
                "map your robot's topics in the profile's topics: section"
            )
        start, end = bag.get_start_time(), bag.get_end_time()
    finally:
        bag.close()
    st = os.stat(p)
    return BagSummary(str(p.resolve()), float(start), float(end), counts, int(st.st_size), int(st.st_mtime_ns))


def _stamp(msg) -> float:
    s = msg.header.stamp
    return s.secs + 1e-9 * s.nsecs


def _transform(ts) -> StaticTransform:
    t, q = ts.transform.translation, ts.transform.rotation
    return StaticTransform(
        ts.header.frame_id.lstrip("/"),
        ts.child_frame_id.lstrip("/"),
        np.array([t.x, t.y, t.z], np.float64),
        np.array([q.x, q.y, q.z, q.w], np.float64),
    )


def read_motion(path, topics: TopicConfig) -> MotionRecords:
    """Odometry, IMU and transforms of a bag in one pass (plus the first cloud's frame)."""
    bag = open_bag(path)
    name = str(path)
    try:
        odom_t, odom_p, odom_q, odom_v = [], [], [], []
        odom_frames, base_frames = set(), set()
        imu_t, imu_a, imu_frames = [], [], set()
        static, dynamic, seen_pairs = [], [], set()
        wanted = [t for t in (topics.odom, topics.imu, topics.tf_static, topics.tf) if t]
        for topic, msg, _ in bag.read_messages(topics=wanted):
            if topic == topics.imu:
                imu_t.append(_stamp(msg))
                a = msg.linear_acceleration
                imu_a.append((a.x, a.y, a.z))
                imu_frames.add(msg.header.frame_id.lstrip("/"))
            elif topic == topics.odom:
                odom_t.append(_stamp(msg))
                pose, v = msg.pose.pose, msg.twist.twist.linear
                odom_p.append((pose.position.x, pose.position.y, pose.position.z))
                o = pose.orientation
                odom_q.append((o.x, o.y, o.z, o.w))
                odom_v.append((v.x, v.y, v.z))
                odom_frames.add(msg.header.frame_id.lstrip("/"))
                base_frames.add(msg.child_frame_id.lstrip("/"))
            elif topic == topics.tf_static:
                static.extend(_transform(ts) for ts in msg.transforms)
            else:  # tf: keep the first of each pair; odometry's own pair is read from odom instead
                for ts in msg.transforms:
                    pair = (ts.header.frame_id.lstrip("/"), ts.child_frame_id.lstrip("/"))
                    if pair not in seen_pairs:
                        seen_pairs.add(pair)
                        dynamic.append(_transform(ts))
        cloud_frame, n_clouds = None, 0
        for _, msg, _ in bag.read_messages(topics=[topics.points]):
            cloud_frame = msg.header.frame_id.lstrip("/")
            break
        n_clouds = int(bag.get_message_count(topic_filters=[topics.points]))
    except BagError:
        raise
    except Exception as e:  # genpy/rosbag raise a zoo of types for damaged data
        raise BagError(f"bag {name!r}: failed while reading odometry/IMU/tf ({type(e).__name__}: {e})") from e
    finally:
        bag.close()
    for role, frames in (("odom", odom_frames), ("odom child", base_frames), ("imu", imu_frames)):
        if len(frames) > 1:
            raise BagError(f"bag {name!r}: {role} messages use several frames {sorted(frames)}; expected one")
    if not odom_t:
        raise BagError(f"bag {name!r}: no messages on odometry topic {topics.odom!r}")
    if not imu_t:
        raise BagError(f"bag {name!r}: no messages on IMU topic {topics.imu!r}")
    return MotionRecords(
        bag=name,
        odom_stamps=np.asarray(odom_t, np.float64),
        odom_position=np.asarray(odom_p, np.float64).reshape(-1, 3),
        odom_orientation=np.asarray(odom_q, np.float64).reshape(-1, 4),
        odom_linear_velocity=np.asarray(odom_v, np.float64).reshape(-1, 3),
        odom_frame=odom_frames.pop(),
        base_frame=base_frames.pop(),
        imu_stamps=np.asarray(imu_t, np.float64),
        imu_linear_acceleration=np.asarray(imu_a, np.float64).reshape(-1, 3),
        imu_frame=imu_frames.pop(),
        static_transforms=static,
        tf_transforms=dynamic,
        cloud_frame=cloud_frame,
        n_clouds=n_clouds,
    )


def iter_clouds(path, topics: TopicConfig) -> Iterator[CloudRecord]:
    """Yield every point cloud of the bag (bag order) as float32 xyz + uint8 rgb arrays."""
    from hdif.ros.conversions import MessageFormatError, pointcloud2_to_xyzrgb

    bag = open_bag(path)
    name = str(path)
    try:
        for k, (_, msg, _) in enumerate(bag.read_messages(topics=[topics.points])):
            try:
                xyz, rgb = pointcloud2_to_xyzrgb(msg, require_rgb=True)
            except MessageFormatError as e:
                raise BagError(f"bag {name!r}: cloud {k} on {topics.points!r}: {e}") from e
            stamp = _stamp(msg)
            if not math.isfinite(stamp):
                raise BagError(f"bag {name!r}: cloud {k} on {topics.points!r} has a non-finite stamp")
            yield CloudRecord(stamp, msg.header.frame_id.lstrip("/"), xyz, rgb)
    finally:
        bag.close()


def read_imu_bag(path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """Header stamps and linear_acceleration.z of sensor_msgs/Imu messages on ``topic``.

    The IMU bandpower tool (hdif.bands) reads its input through this; the bands themselves stay
    ROS-free."""
    rosbag = _import_rosbag()
    t, a = [], []
    with rosbag.Bag(str(path)) as bag:
        topics = bag.get_type_and_topic_info().topics
        if topic not in topics:
            raise ValueError(f"bag {Path(path).name}: no topic {topic!r} (has: {sorted(topics)})")
        if topics[topic].msg_type != "sensor_msgs/Imu":
            raise ValueError(f"bag {Path(path).name}: {topic!r} is {topics[topic].msg_type}, not sensor_msgs/Imu")
        for _, msg, _ in bag.read_messages(topics=[topic]):
            t.append(msg.header.stamp.to_sec())
            a.append(msg.linear_acceleration.z)
    return np.array(t), np.array(a)
