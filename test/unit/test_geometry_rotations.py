"""hdif.geometry's roll/pitch/yaw conversions and angle wrap: one rotation, whichever form."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hdif.geometry import (
    matrix_of_unit,
    matrix_to_quaternion,
    rpy_quaternion,
    rpy_to_matrix,
    rpy_to_quaternion,
    wrap_angle,
    yaw_of_unit,
)

angle = st.floats(-math.pi, math.pi)
half_pi = st.floats(-1.5, 1.5)  # pitch away from the +-90 degree singularity


@given(st.floats(-1e3, 1e3))
def test_wrap_angle_is_in_range_and_keeps_the_direction(a):
    w = wrap_angle(a)
    assert -math.pi <= w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


@given(angle, half_pi, angle)
def test_rpy_matrix_is_a_rotation(roll, pitch, yaw):
    R = rpy_to_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(R), 1.0, abs_tol=1e-12)


@given(angle, half_pi, angle)
def test_the_quaternion_forms_are_one_rotation(roll, pitch, yaw):
    R = rpy_to_matrix(roll, pitch, yaw)
    closed = rpy_quaternion(roll, pitch, yaw)
    canonical = rpy_to_quaternion(roll, pitch, yaw)
    assert canonical[3] >= 0
    assert math.isclose(abs(np.dot(closed, canonical)), 1.0, abs_tol=1e-9)  # same up to sign
    np.testing.assert_allclose(matrix_of_unit(closed), R, atol=1e-9)
    np.testing.assert_allclose(matrix_of_unit(matrix_to_quaternion(R)), R, atol=1e-9)


@given(angle)
def test_yaw_round_trips_through_the_quaternion(yaw):
    got = yaw_of_unit(rpy_quaternion(0.0, 0.0, yaw))
    assert math.isclose(math.cos(got - yaw), 1.0, abs_tol=1e-9)


def test_rpy_matrix_convention():
    # Yaw 90 degrees turns x into y; roll 90 degrees turns y into z.
    np.testing.assert_allclose(rpy_to_matrix(0, 0, math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rpy_to_matrix(math.pi / 2, 0, 0) @ [0, 1, 0], [0, 0, 1], atol=1e-12)
