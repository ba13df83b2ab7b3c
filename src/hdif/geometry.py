"""Rotations: quaternions from messages (one rule for every node, the same as the C++ side's), and
the roll/pitch/yaw, matrix and quaternion conversions the simulator and the bag writer share.

An odometry or tf quaternion is accepted when all four components are finite and its norm is at
least :data:`MIN_NORM`; it is then divided by its norm. A zero-norm quaternion is no rotation at all
(reading it as heading 0 would invent a pose) and a non-unit one is a rotation scaled: the heading
formulas below assume unit norm, so an unnormalised (0, 0, 0.8, 0.8) would read as 126.9 degrees
instead of 90. ``include/hdif/quaternion.hpp`` keeps the same threshold for the nodelet.
"""

from __future__ import annotations

import math

import numpy as np

MIN_NORM = 1e-6  # below this a quaternion carries no usable rotation (matches quaternion.hpp)
UNIT_TOLERANCE = 1e-6  # |norm - 1| above this counts as "was normalised"


class QuaternionError(ValueError):
    """A quaternion that is no rotation: a non-finite component or a norm below :data:`MIN_NORM`."""


def unit_quaternion(x, y, z, w) -> tuple[tuple[float, float, float, float], bool]:
    """(x, y, z, w) divided by its norm, and whether it was off unit norm; :class:`QuaternionError` if unusable."""
    try:
        vals = tuple(float(v) for v in (x, y, z, w))
    except (TypeError, ValueError) as e:
        raise QuaternionError(f"quaternion component is not a number ({e})") from None
    if not all(math.isfinite(v) for v in vals):
        raise QuaternionError(f"quaternion has a non-finite component {vals}")
    n = math.sqrt(sum(v * v for v in vals))
    if not (n >= MIN_NORM) or not math.isfinite(n):
        raise QuaternionError(f"quaternion norm {n:.3g} is below {MIN_NORM:g} (no rotation)")
    return tuple(v / n for v in vals), abs(n - 1.0) > UNIT_TOLERANCE


def unit_quaternion_of(q) -> tuple[tuple[float, float, float, float], bool]:
    """:func:`unit_quaternion` of a message with ``.x .y .z .w``."""
    return unit_quaternion(q.x, q.y, q.z, q.w)


def yaw_of_unit(q) -> float:
    """Heading [rad] of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def matrix_of_unit(q) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def wrap_angle(a: float) -> float:
    """``a`` [rad] mapped into [-pi, pi] (the angle with the same sine and cosine)."""
    return math.atan2(math.sin(a), math.cos(a))


def rpy_to_matrix(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (ROS fixed-axis XYZ convention)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_quaternion(roll, pitch, yaw) -> tuple:
    """(x, y, z, w) for R = Rz(yaw) Ry(pitch) Rx(roll), closed form (w may be negative).

    The simulator's odometry and tf use this form; :func:`rpy_to_quaternion` is the same rotation
    with w >= 0, for the static transforms a bag records."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def matrix_to_quaternion(R) -> tuple:
    """(x, y, z, w) with w >= 0 of a rotation matrix (Shepperd's method, robust near 180 degrees)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(v) for v in q)


def rpy_to_quaternion(roll, pitch, yaw) -> tuple:
    """(x, y, z, w) with w >= 0 of R = Rz(yaw) Ry(pitch) Rx(roll), through the matrix."""
    return matrix_to_quaternion(rpy_to_matrix(roll, pitch, yaw))
