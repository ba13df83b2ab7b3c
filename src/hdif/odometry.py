"""One odometry message -> the pose and speed a node may use, or a one-line reason it may not; and
the pose at a cloud's stamp, interpolated from the recent messages.

Shared by the nodes that read ``nav_msgs/Odometry`` (duck-typed: anything with its attributes), so
they accept and refuse the same messages as the MPPI nodelet: every number finite, the orientation
a quaternion :mod:`hdif.geometry` accepts (normalised when it is off unit norm).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from hdif.frames import FrameIdError, normalize_frame_id
from hdif.geometry import QuaternionError, unit_quaternion_of, yaw_of_unit


class OdometryError(ValueError):
    """An odometry message that cannot be used; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class OdometrySample:
    """One usable odometry message: stamp, position, heading, speed and what was normalised."""

    stamp: float  # s
    x: float
    y: float
    z: float
    yaw: float  # rad, from the normalised quaternion
    speed: float  # |linear twist|, m/s
    quaternion_normalised: bool  # the message's quaternion was off unit norm
    child_frame: str | None  # normalised child_frame_id, None when the message leaves it empty


def odometry_sample(msg) -> OdometrySample:
    """Validate and reduce one Odometry message; :class:`OdometryError` with a ``reason`` otherwise."""
    try:
        t = float(msg.header.stamp.to_sec())
        pose, tw = msg.pose.pose, msg.twist.twist.linear
        p = (float(pose.position.x), float(pose.position.y), float(pose.position.z))
        v = (float(tw.x), float(tw.y), float(tw.z))
    except (AttributeError, TypeError, ValueError) as e:
        raise OdometryError("malformed", str(e)) from None
    if not all(math.isfinite(a) for a in (t, *p, *v)):
        raise OdometryError("NaN/inf", "a position, twist or stamp value is not finite")
    try:
        q, scaled = unit_quaternion_of(pose.orientation)
    except QuaternionError as e:
        raise OdometryError("quaternion", str(e)) from None
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if not math.isfinite(speed):  # finite components whose squares overflow
        raise OdometryError("NaN/inf", f"twist {v} has no finite magnitude")
    try:
        child = normalize_frame_id(msg.child_frame_id) if msg.child_frame_id else None
    except FrameIdError:
        child = None
    return OdometrySample(t, *p, yaw_of_unit(q), speed, scaled, child)


# How far past the ends of the history a pose is still taken from the nearest message: a cloud
# stamped a little before the first odometry (start-up) or after the last (odometry trailing).
EXTRAPOLATE_BEFORE_S = 0.1
EXTRAPOLATE_AFTER_S = 0.2


def history_covers(history, t: float) -> bool:
    """Whether the newest record of ``history`` ((stamp, ...) in stamp order) is at or after ``t``."""
    return bool(history) and history[-1][0] >= t - 1e-6


def pose_at(history, t: float):
    """(x, y, z, yaw, speed) at ``t`` from ``history``, records (stamp, x, y, z, yaw, speed) in stamp order.

    Between two records: position, speed and yaw linear in time, yaw along the shorter arc (for
    planar odometry the same heading as a slerp of the two orientations). Before the first record
    by less than :data:`EXTRAPOLATE_BEFORE_S`, or after the last by less than
    :data:`EXTRAPOLATE_AFTER_S`: that record's values. Otherwise (or with no history) None."""
    if not history:
        return None
    stamps = [o[0] for o in history]
    k = bisect.bisect_left(stamps, t)
    if k == 0:
        return tuple(history[0][1:]) if stamps[0] - t < EXTRAPOLATE_BEFORE_S else None
    if k == len(stamps):
        return tuple(history[-1][1:]) if t - stamps[-1] < EXTRAPOLATE_AFTER_S else None
    a, b = history[k - 1], history[k]
    w = (t - a[0]) / max(1e-9, b[0] - a[0])
    dyaw = math.remainder(b[4] - a[4], 2 * math.pi)
    return (
        a[1] + w * (b[1] - a[1]),
        a[2] + w * (b[2] - a[2]),
        a[3] + w * (b[3] - a[3]),
        a[4] + w * dyaw,
        a[5] + w * (b[5] - a[5]),
    )
