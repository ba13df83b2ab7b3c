"""Quaternions from messages: one rule for every node, the same as the C++ side's.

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
