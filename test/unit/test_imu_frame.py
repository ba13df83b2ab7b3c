"""hdif.imu_frame: the imu_cost_node's IMU samples rotated to the base frame as the data set does."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif import cost as costmod
from hdif.geometry import rpy_to_matrix, rpy_to_quaternion
from hdif.imu_frame import VerticalAcceleration, rotation_from_quaternion, vertical_acceleration
from hdif.learning import dataset as ds
from hdif.ros.bags import StaticTransform

FS = 100.0
PROFILE = costmod.ImuCostProfile("t", window_s=1.0, band_hz=(1.0, 30.0))
STATS = costmod.CostStats(0.0, 2.0)
ROLL_30 = rpy_to_quaternion(math.radians(30.0), 0.0, 0.0)
IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


class Tf:
    """A lookup over fixed rotations (target, source) -> (x, y, z, w), recording its calls."""

    def __init__(self, rotations=None):
        self.rotations = dict(rotations or {})
        self.calls = []

    def __call__(self, target, source):
        self.calls.append((target, source))
        if (target, source) not in self.rotations:
            raise LookupError(f'"{source}" passed to lookupTransform argument source_frame does not exist')
        return self.rotations[(target, source)]


def drive(seconds=4.0, seed=0):
    """Stamps and base-frame specific force of a vibrating drive: vertical 12 Hz bumps plus gravity,
    lateral 5 Hz sway and longitudinal surges, all with noise."""
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(int(seconds * FS)) / FS
    ax = 0.5 * np.sin(2 * np.pi * 3.0 * t) + 0.1 * rng.normal(size=t.size)
    ay = 1.5 * np.sin(2 * np.pi * 5.0 * t) + 0.1 * rng.normal(size=t.size)
    az = 9.81 + 0.8 * np.sin(2 * np.pi * 12.0 * t) + 0.1 * rng.normal(size=t.size)
    return t, np.stack([ax, ay, az], axis=1)


def in_imu_frame(a_base, R_base_imu):
    """The same specific force as an IMU with axes R_base_imu (columns: IMU axes in the base) reads it."""
    return a_base @ R_base_imu  # row-wise R^T a


def online_costs(stamps, acc_imu, vert, frame="imu"):
    """Cost of the window ending at each sample, fed through the node's path (None where none)."""
    stream = costmod.StreamingImuCost(PROFILE, STATS)
    out = []
    for t, a in zip(stamps, acc_imu):
        v = vert(frame, a)
        if v.rotation_changed:
            stream.reset()
        if v.value is not None:
            stream.push(t, v.value)
        latest = stream.latest()
        out.append(None if latest is None else (latest.stamp, latest.bandpower, latest.cost))
    return out


def raw_z_costs(stamps, acc_imu):
    """The node's old computation: the IMU's own z, unrotated."""
    stream = costmod.StreamingImuCost(PROFILE, STATS)
    out = []
    for t, a in zip(stamps, acc_imu):
        stream.push(t, a[2])
        latest = stream.latest()
        out.append(None if latest is None else (latest.stamp, latest.bandpower, latest.cost))
    return out


def test_tilted_imu_matches_the_offline_labels_and_not_the_raw_z():
    t, a_base = drive()
    tree = ds.FrameTree([StaticTransform("base_link", "imu", np.zeros(3), np.array(ROLL_30))], "synthetic")
    R_bi, _ = tree.lookup("base_link", "imu")  # the data set's own lookup
    a_imu = in_imu_frame(a_base, R_bi)
    vert = VerticalAcceleration("base_link", False, Tf({("base_link", "imu"): ROLL_30}))
    online = [c for c in online_costs(t, a_imu, vert) if c is not None]
    assert len(online) > 200
    ends = np.array([c[0] for c in online])
    offline = costmod.imu_window_costs(t, vertical_acceleration(a_imu, R_bi), ends, PROFILE, STATS)
    assert offline.valid.all()
    np.testing.assert_allclose([c[1] for c in online], offline.bandpower, rtol=1e-12)
    np.testing.assert_allclose([c[2] for c in online], offline.cost, rtol=1e-12, atol=1e-15)
    # ... and the base's vertical is recovered, so the labels are those of a level IMU on this drive.
    level = costmod.imu_window_costs(t, a_base[:, 2], ends, PROFILE, STATS)
    np.testing.assert_allclose(offline.bandpower, level.bandpower, rtol=1e-9)
    # The old raw-z cost differs: the roll leaks the 5 Hz sway in and shrinks the 12 Hz bumps.
    raw = np.array([c[1] for c in raw_z_costs(t, a_imu) if c is not None])
    assert raw.shape == offline.bandpower.shape
    assert np.all(np.abs(raw - offline.bandpower) > 0.05 * offline.bandpower)
    assert vert.dropped_no_tf == 0 and vert.level_assumed == 0 and vert.problem == ""


@pytest.mark.parametrize(
    "how", ["identity tf", "frame is the base", "no tf, assume_level_imu", "leading slash, identity tf"]
)
def test_level_imu_is_bit_exact_with_the_raw_z(how):
    t, a = drive(seed=1)
    frame = "/imu" if how.startswith("leading") else "base_link" if how == "frame is the base" else "imu"
    tf = Tf({} if how.startswith("no tf") else {("base_link", "imu"): IDENTITY_Q})
    vert = VerticalAcceleration("base_link", how.startswith("no tf"), tf)
    online = online_costs(t, a, vert, frame)
    assert online == raw_z_costs(t, a)  # tuples of floats: bit for bit
    assert any(c is not None for c in online)
    if how == "frame is the base":
        assert tf.calls == []
    elif how.startswith("no tf"):
        assert vert.level_assumed == len(t) and "no tf base_link <- imu" in vert.problem
    else:
        assert tf.calls == [("base_link", "imu")]  # looked up once, then cached


def test_missing_tf_drops_by_default_until_it_comes():
    tf = Tf()
    vert = VerticalAcceleration("base_link", False, tf)
    for _ in range(5):
        assert vert("imu_link", (0.0, 0.0, 9.81)).value is None
    assert vert.dropped_no_tf == 5 and vert.level_assumed == 0
    assert vert.problem.startswith("no tf base_link <- imu_link: ") and "does not exist" in vert.problem
    tf.rotations[("base_link", "imu_link")] = ROLL_30
    v = vert("imu_link", (0.0, 0.0, 9.81))
    assert v.value == pytest.approx(9.81 * math.cos(math.radians(30.0)), rel=1e-12)
    assert not v.rotation_changed  # nothing was kept before: no window to reset
    assert vert.problem == "" and len(tf.calls) == 6


def test_assumed_level_then_the_tilted_tf_arrives_resets_once():
    tf = Tf()
    vert = VerticalAcceleration("base_link", True, tf)
    assert vert("imu", (0.0, 0.0, 9.81)).value == 9.81
    assert vert.level_assumed == 1 and vert.dropped_no_tf == 0
    tf.rotations[("base_link", "imu")] = ROLL_30
    assert vert("imu", (0.0, 0.0, 9.81)).rotation_changed
    assert not vert("imu", (0.0, 0.0, 9.81)).rotation_changed


@pytest.mark.parametrize("frame", ["", "/", "im u"])
def test_a_frame_id_naming_no_frame_is_treated_as_no_tf(frame):
    vert = VerticalAcceleration("base_link", False, Tf({("base_link", "imu"): IDENTITY_Q}))
    assert vert(frame, (0.0, 0.0, 9.81)).value is None
    assert vert.dropped_no_tf == 1 and vert.problem.startswith("IMU message ")
    assumed = VerticalAcceleration("base_link", True, Tf())
    assert assumed(frame, (1.0, 2.0, 9.81)).value == 9.81 and assumed.level_assumed == 1


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 1.0), (0.0, 0.0, 1e-9, 0.0)])
def test_unusable_tf_quaternion_is_no_tf(q):
    vert = VerticalAcceleration("base_link", False, Tf({("base_link", "imu"): q}))
    assert vert("imu", (0.0, 0.0, 9.81)).value is None
    assert "is unusable" in vert.problem and vert.dropped_no_tf == 1 and vert.rotations == {}


def test_non_unit_tf_quaternion_is_used_normalised_and_counted():
    scaled = tuple(2.5 * c for c in ROLL_30)
    vert = VerticalAcceleration("base_link", False, Tf({("base_link", "imu"): scaled}))
    unit = VerticalAcceleration("base_link", False, Tf({("base_link", "imu"): ROLL_30}))
    a = (0.3, -1.2, 9.7)
    assert vert("imu", a).value == pytest.approx(unit("imu", a).value, rel=1e-12)
    assert vert.tf_normalised == 1 and unit.tf_normalised == 0


def test_non_finite_sample_gives_a_non_finite_vertical_the_stream_drops():
    vert = VerticalAcceleration("base_link", False, Tf({("base_link", "imu"): IDENTITY_Q}))
    stream = costmod.StreamingImuCost(PROFILE, STATS)
    stream.push(1.0, vert("imu", (float("nan"), 0.0, 9.81)).value)
    assert stream.dropped_nonfinite == 1  # as the data set, whose rotation mixes all three axes


def test_bad_base_frame_is_refused():
    with pytest.raises(ValueError, match="empty frame_id"):
        VerticalAcceleration("", False, Tf())


ANGLE = st.floats(-math.pi, math.pi, allow_nan=False)
ACC = st.floats(-50.0, 50.0, allow_nan=False)


@settings(deadline=None, max_examples=200)
@given(roll=ANGLE, pitch=st.floats(-1.5, 1.5), yaw=ANGLE, a=st.tuples(ACC, ACC, ACC), scale=st.floats(0.01, 100.0))
def test_vertical_is_the_base_z_of_the_rotated_sample_for_any_mount(roll, pitch, yaw, a, scale):
    # Whatever the mount and however the quaternion is scaled: the base-frame vector's z.
    R = rpy_to_matrix(roll, pitch, yaw)
    q = tuple(scale * c for c in rpy_to_quaternion(roll, pitch, yaw))
    np.testing.assert_allclose(rotation_from_quaternion(q)[0], R, atol=1e-9)
    vert = VerticalAcceleration("base_link", False, Tf({("base_link", "imu"): q}))
    got = vert("imu", a).value
    assert got == pytest.approx((R @ np.asarray(a))[2], abs=1e-9 * (1.0 + np.linalg.norm(a)))
    assert abs(got) <= np.linalg.norm(a) * (1.0 + 1e-9) + 1e-12
