"""hdif.odometry.pose_at: the pose at a cloud's stamp from the recent odometry (costmap_node's rule)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from hdif.odometry import EXTRAPOLATE_AFTER_S, EXTRAPOLATE_BEFORE_S, history_covers, pose_at

coord = st.floats(-100, 100)
yaw = st.floats(-math.pi, math.pi)


@st.composite
def histories(draw):
    n = draw(st.integers(2, 8))
    gaps = draw(st.lists(st.floats(0.01, 0.5), min_size=n - 1, max_size=n - 1))
    stamps = np.concatenate([[draw(st.floats(0, 100))], np.cumsum(gaps)])
    stamps[1:] += stamps[0]
    return [(float(t), draw(coord), draw(coord), draw(coord), draw(yaw), draw(st.floats(0, 10))) for t in stamps]


def test_empty_history():
    assert pose_at([], 1.0) is None
    assert not history_covers([], 1.0)


@given(histories(), st.floats(0, 1))
def test_between_records_is_linear_and_yaw_follows_the_slerp(h, frac):
    k = len(h) // 2
    a, b = h[k - 1], h[k]
    t = a[0] + frac * (b[0] - a[0])
    x, y, z, heading, speed = pose_at(h, t)
    w = (t - a[0]) / (b[0] - a[0])
    for got, i in ((x, 1), (y, 2), (z, 3), (speed, 5)):
        assert got == pytest.approx(a[i] + w * (b[i] - a[i]), abs=1e-6)
    # Half a turn apart, the shorter arc is not unique: no slerp to compare with.
    assume(abs(math.remainder(b[4] - a[4], 2 * math.pi)) < math.pi - 1e-6)
    # Planar odometry: the heading equals a slerp of the two orientations (dataset.Trajectory's rule).
    slerp = Slerp([a[0], b[0]], Rotation.from_euler("z", [[a[4]], [b[4]]]))
    expected = slerp([t]).as_euler("zyx")[0][0]
    assert math.cos(heading - expected) == pytest.approx(1.0, abs=1e-6)


@given(histories(), st.floats(0, 1))
def test_outside_the_history_takes_the_nearest_record_within_the_margins(h, frac):
    before = h[0][0] - frac * 2 * EXTRAPOLATE_BEFORE_S
    after = h[-1][0] + frac * 2 * EXTRAPOLATE_AFTER_S
    got_before, got_after = pose_at(h, before), pose_at(h, after)
    if before < h[0][0]:
        assert got_before == (tuple(h[0][1:]) if h[0][0] - before < EXTRAPOLATE_BEFORE_S else None)
    if after > h[-1][0]:
        assert got_after == (tuple(h[-1][1:]) if after - h[-1][0] < EXTRAPOLATE_AFTER_S else None)
    assert history_covers(h, h[-1][0]) and not history_covers(h, h[-1][0] + 1e-3)


def test_yaw_takes_the_short_way_across_pi():
    h = [(0.0, 0, 0, 0, math.pi - 0.1, 0), (1.0, 0, 0, 0, -math.pi + 0.1, 0)]
    heading = pose_at(h, 0.5)[3]
    assert math.cos(heading - math.pi) == pytest.approx(1.0)
