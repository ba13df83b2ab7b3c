"""Frame ids, quaternions and stamps as the nodes receive them (hdif.frames, hdif.geometry, hdif.stamps)."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.frames import FrameIdError, normalize_frame_id
from hdif.geometry import MIN_NORM, QuaternionError, matrix_of_unit, unit_quaternion, yaw_of_unit
from hdif.stamps import Stamp, StampFilter

# ---- frame ids ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "raw, expected", [("lidar", "lidar"), ("/lidar", "lidar"), ("//a/b", "a/b"), ("base_link", "base_link")]
)
def test_frame_id_leading_slashes_are_stripped(raw, expected):
    assert normalize_frame_id(raw) == expected


@pytest.mark.parametrize("raw", ["", "/", "///", "a b", "lidar\t", None, 3])
def test_frame_ids_that_name_no_frame_are_refused(raw):
    with pytest.raises(FrameIdError):
        normalize_frame_id(raw)


@given(st.text(max_size=20))
def test_frame_id_normaliser_returns_a_tf2_name_or_refuses(raw):
    try:
        name = normalize_frame_id(raw)
    except FrameIdError:
        return
    assert name and not name.startswith("/") and not any(c.isspace() for c in name)
    assert normalize_frame_id(name) == name  # idempotent


# ---- quaternions ----------------------------------------------------------------------------


def test_zero_quaternion_is_refused():
    with pytest.raises(QuaternionError):
        unit_quaternion(0, 0, 0, 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_quaternion_is_refused(bad):
    with pytest.raises(QuaternionError):
        unit_quaternion(0, 0, bad, 1)


def test_non_unit_quaternion_is_normalised_to_the_same_heading():
    # 90 degrees scaled by 0.8*sqrt(2): read raw by the unit-norm formula it is 126.9 degrees.
    q, scaled = unit_quaternion(0, 0, 0.8, 0.8)
    assert scaled
    assert math.degrees(yaw_of_unit(q)) == pytest.approx(90.0)
    q1, scaled1 = unit_quaternion(0, 0, math.sqrt(0.5), math.sqrt(0.5))
    assert not scaled1 and math.degrees(yaw_of_unit(q1)) == pytest.approx(90.0)


finite = st.floats(-1e6, 1e6, allow_nan=False)


@given(finite, finite, finite, finite)
def test_accepted_quaternions_are_unit_and_rotations(x, y, z, w):
    try:
        q, _ = unit_quaternion(x, y, z, w)
    except QuaternionError:
        assert math.sqrt(x * x + y * y + z * z + w * w) < MIN_NORM * (1 + 1e-9)
        return
    assert math.isclose(sum(v * v for v in q), 1.0, rel_tol=1e-9)
    R = matrix_of_unit(q)
    assert abs(float((R @ R.T - __import__("numpy").eye(3)).max())) < 1e-9
    assert math.isfinite(yaw_of_unit(q))


# ---- stamps ---------------------------------------------------------------------------------


def feed(f, stamps):
    return [f.feed(t) for t in stamps]


def test_a_lone_zero_stamp_is_an_outlier_not_a_loop():
    f = StampFilter(tolerance_s=0.5, confirm=3)
    out = feed(f, [100.0, 100.1, 0.0, 100.2, 100.3])
    assert out == [Stamp.ACCEPT, Stamp.ACCEPT, Stamp.HELD, Stamp.ACCEPT, Stamp.ACCEPT]
    assert f.outliers == 1 and f.newest == 100.3


def test_a_sustained_jump_back_is_a_reset():
    f = StampFilter(tolerance_s=0.5, confirm=3)
    out = feed(f, [100.0, 100.1, 1.0, 1.1, 1.2, 1.3])
    assert out == [Stamp.ACCEPT, Stamp.ACCEPT, Stamp.HELD, Stamp.HELD, Stamp.RESET, Stamp.ACCEPT]
    assert f.newest == 1.3 and f.outliers == 0


def test_confirm_one_resets_on_the_first_jump_back():
    f = StampFilter(tolerance_s=0.5, confirm=1)
    assert feed(f, [100.0, 0.0, 0.1]) == [Stamp.ACCEPT, Stamp.RESET, Stamp.ACCEPT]


def test_small_reorders_are_old_not_jumps():
    f = StampFilter(tolerance_s=0.5, confirm=3)
    assert feed(f, [10.0, 9.8, 10.0, 10.1]) == [Stamp.ACCEPT, Stamp.OLD, Stamp.OLD, Stamp.ACCEPT]


def test_scattered_bad_stamps_never_reset():
    f = StampFilter(tolerance_s=0.5, confirm=3)
    out = feed(f, [100.0, 0.0, 50.0, 7.0, 100.1])  # three bad stamps, but no one timeline
    assert Stamp.RESET not in out and f.newest == 100.1


def test_far_future_stamp_is_held_when_forward_jumps_are_checked():
    f = StampFilter(tolerance_s=0.5, confirm=3, forward_jump_s=60.0)
    out = feed(f, [100.0, 1e9, 100.1, 100.2])
    assert out == [Stamp.ACCEPT, Stamp.HELD, Stamp.ACCEPT, Stamp.ACCEPT] and f.outliers == 1


def test_non_finite_stamp_is_held_and_counted():
    f = StampFilter()
    assert feed(f, [1.0, math.nan, 1.1]) == [Stamp.ACCEPT, Stamp.HELD, Stamp.ACCEPT] and f.outliers == 1


@pytest.mark.parametrize("kw", [dict(confirm=0), dict(tolerance_s=-1), dict(window_s=0), dict(confirm=1.5)])
def test_stamp_filter_refuses_bad_settings(kw):
    with pytest.raises(ValueError):
        StampFilter(**kw)


@settings(max_examples=200)
@given(st.lists(st.floats(0, 1e4, allow_nan=False), min_size=1, max_size=40), st.integers(1, 5))
def test_accepted_stamps_never_go_back_beyond_tolerance_without_a_reset(stamps, confirm):
    f = StampFilter(tolerance_s=0.5, confirm=confirm)
    newest = None
    for t in stamps:
        v = f.feed(t)
        if v is Stamp.RESET:
            newest = f.newest
        elif v in (Stamp.ACCEPT, Stamp.OLD):
            assert newest is None or t >= newest - 0.5
            newest = t if newest is None else max(newest, t)
        assert f.newest is not None


@given(st.lists(st.floats(0, 1e4, allow_nan=False), min_size=1, max_size=30), st.integers(0, 29))
def test_one_outlier_in_a_monotonic_stream_never_resets(stamps, where):
    good = sorted(stamps)
    good = [t + 1e4 + 0.01 * i for i, t in enumerate(good)]  # increasing, all far from 0
    seq = good[:where] + [0.0] + good[where:]
    f = StampFilter(tolerance_s=0.5, confirm=2)
    assert Stamp.RESET not in feed(f, seq)


# ---- odometry -------------------------------------------------------------------------------


def odom_msg(q=(0.0, 0.0, 0.0, 1.0), x=1.0, vx=2.0, child="base_link", stamp=10.0):
    from types import SimpleNamespace as NS

    return NS(
        header=NS(stamp=NS(to_sec=lambda: stamp)),
        child_frame_id=child,
        pose=NS(pose=NS(position=NS(x=x, y=0.0, z=0.0), orientation=NS(x=q[0], y=q[1], z=q[2], w=q[3]))),
        twist=NS(twist=NS(linear=NS(x=vx, y=0.0, z=0.0))),
    )


def test_odometry_with_a_zero_quaternion_is_refused_not_heading_zero():
    from hdif.odometry import OdometryError, odometry_sample

    with pytest.raises(OdometryError) as e:
        odometry_sample(odom_msg(q=(0, 0, 0, 0)))
    assert e.value.reason == "quaternion"


def test_odometry_with_a_non_unit_quaternion_reads_the_heading_it_means():
    from hdif.odometry import odometry_sample

    s = odometry_sample(odom_msg(q=(0, 0, 0.8, 0.8), child="/base_link"))
    assert math.degrees(s.yaw) == pytest.approx(90.0) and s.quaternion_normalised
    assert s.child_frame == "base_link" and s.speed == pytest.approx(2.0)


@pytest.mark.parametrize("kw", [dict(x=math.nan), dict(vx=math.inf), dict(stamp=math.nan), dict(vx=1e200)])
def test_odometry_with_non_finite_values_is_refused(kw):
    from hdif.odometry import OdometryError, odometry_sample

    with pytest.raises(OdometryError) as e:
        odometry_sample(odom_msg(**kw))
    assert e.value.reason == "NaN/inf"
