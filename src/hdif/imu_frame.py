"""The IMU's acceleration in the base frame: one rule for the data set and the imu_cost_node.

The cost is the bandpower of the *base frame's* vertical acceleration. An IMU is rarely mounted
with its axes on base_link's (a chassis IMU, a driver's own axis convention), so its z is not the
robot's vertical: with a 30 degree roll a third of the lateral acceleration leaks into it and the
vertical shrinks by cos 30. ``hdif dataset`` rotates each sample by the static tf base <- imu
(:func:`vertical_acceleration`); :class:`VerticalAcceleration` does the same for a live stream, so
the node's published costs are the training labels' rule.

Online the tf can be missing (not published, or not yet received). Then the sample is dropped,
unless ``assume_level_imu`` says the IMU's axes are the base's, in which case its own z is used
(the rotation is the identity, through the same function). Both are counted. Dropping is the
default because the offline tool refuses a bag without that tf: a cost computed on the wrong axis
looks plausible and is wrong, while no cost is visible at once in the diagnostics.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hdif.frames import FrameIdError, normalize_frame_id
from hdif.geometry import QuaternionError, matrix_of_unit, unit_quaternion

logger = logging.getLogger(__name__)

IDENTITY = np.eye(3)


def vertical_acceleration(linear_acceleration, R_base_imu) -> np.ndarray:
    """The base frame's z component of IMU accelerations (N, 3) given in the IMU frame."""
    return np.asarray(linear_acceleration, np.float64) @ np.asarray(R_base_imu, np.float64)[2]


def rotation_from_quaternion(q) -> tuple[np.ndarray, bool]:
    """(R, whether ``q`` was off unit norm) of a tf rotation (x, y, z, w); :class:`QuaternionError`
    for a zero or non-finite one (the shared quaternion rule of :mod:`hdif.geometry`)."""
    unit, normalised = unit_quaternion(*q)
    return matrix_of_unit(unit), normalised


@dataclass(frozen=True)
class Vertical:
    """One sample's verdict: the vertical acceleration (None: drop the sample) and whether the
    rotation in use changed with it (the buffered samples were on another axis: reset the window)."""

    value: float | None
    rotation_changed: bool = False


class VerticalAcceleration:
    """Live IMU samples to the base frame's vertical acceleration, ROS-free.

    ``lookup(target, source)`` returns the rotation (x, y, z, w) of the transform target <- source
    or raises :class:`LookupError` with the reason. A found rotation is cached per IMU frame (the
    mount is static); a frame without one is looked up again at each sample until it comes.
    A frame id equal to ``base_frame`` needs no lookup.
    """

    def __init__(self, base_frame: str, assume_level_imu: bool, lookup: Callable):
        self.base_frame = normalize_frame_id(base_frame)
        self.assume_level_imu = bool(assume_level_imu)
        self.lookup = lookup
        self.rotations: dict = {}  # imu frame -> R_base_imu
        self.in_use = None  # the rotation of the last sample (None before the first kept one)
        self.level_assumed = 0  # samples whose frame had no tf, used with the IMU's own z
        self.dropped_no_tf = 0  # samples whose frame had no tf, dropped
        self.tf_normalised = 0  # transforms whose quaternion was off unit norm (used normalised)
        self.problem = ""  # why the last sample had no rotation ("" once one was found)

    def _rotation(self, frame_id) -> np.ndarray | None:
        try:
            frame = normalize_frame_id(frame_id)
        except FrameIdError as e:
            self.problem = f"IMU message {e}"
            return None
        if frame == self.base_frame:
            return IDENTITY
        R = self.rotations.get(frame)
        if R is not None:
            return R
        try:
            R, normalised = rotation_from_quaternion(self.lookup(self.base_frame, frame))
        except LookupError as e:
            self.problem = f"no tf {self.base_frame} <- {frame}: {e}"
            return None
        except QuaternionError as e:
            self.problem = f"tf {self.base_frame} <- {frame} is unusable: {e}"
            return None
        if normalised:
            self.tf_normalised += 1
            logger.warning("tf %s <- %s: quaternion off unit norm, used normalised", self.base_frame, frame)
        self.rotations[frame] = R
        return R

    def __call__(self, frame_id, linear_acceleration) -> Vertical:
        """The vertical acceleration of one sample (3,) given in frame ``frame_id``."""
        R = self._rotation(frame_id)
        if R is None:
            if not self.assume_level_imu:
                self.dropped_no_tf += 1
                return Vertical(None)
            self.level_assumed += 1
            R = IDENTITY
        else:
            self.problem = ""
        changed = self.in_use is not None and not np.array_equal(R, self.in_use)
        self.in_use = R
        acc = np.asarray(linear_acceleration, np.float64).reshape(1, 3)
        return Vertical(float(vertical_acceleration(acc, R)[0]), changed)
