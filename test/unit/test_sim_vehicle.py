"""Vehicle: the bicycle model with actuator lag, suspension at rest, command clamping, profiles."""

import logging
import math

import numpy as np
import pytest

from hdif.geometry import matrix_to_quaternion, rpy_to_matrix
from hdif.sim import RobotProfile, Simulator, World
from hdif.sim.robot import RobotError
from hdif.sim.sensors import ImuSample, Odometry
from hdif.sim.simulator import TruthState
from hdif.sim.vehicle import clamp_command, twist_to_steer

ATV = RobotProfile.load("atv")


def _sim(cls="concrete", robot=ATV, seed=0, **kw):
    return Simulator(World.uniform(cls, seed=seed, tile_size_m=12.8), robot, seed=seed, lidar=False, **kw)


def _run(sim, speed, steer, seconds):
    out = []
    for _ in range(int(round(seconds / sim.dt_ctrl))):
        out += sim.step(speed, steer)
    return out


def test_at_rest_imu_reads_gravity_and_nothing_moves():
    sim = _sim()
    ev = _run(sim, 0.0, 0.0, 2.0)
    acc = np.array([e.linear_acceleration for e in ev if isinstance(e, ImuSample)])
    assert abs(acc[:, 2].mean() - 9.80665) < 0.2  # bias is at most a few tenths
    assert np.all(np.abs(acc[:, :2].mean(axis=0)) < 0.2)
    t = sim.truth()
    assert abs(t.x) < 1e-9 and abs(t.y) < 1e-9 and t.speed == 0.0
    assert abs(t.z) < 0.01  # base_link stays at ground level at rest


def test_speed_follows_first_order_lag():
    sim = _sim()
    _run(sim, 4.0, 0.0, 1.0 / ATV.kinematics.k_v)
    v = sim.truth().speed
    # One time constant: 63 % of the setpoint (concrete has no drag; the accel limit of 3 m/s^2 is
    # not reached at k_v * 4 = 4 m/s^2 only in the first few tens of ms).
    assert 0.55 * 4.0 < v < 0.68 * 4.0


def test_constant_steer_gives_bicycle_yaw_rate():
    sim = _sim()
    sim.reset(0.0, 0.0, 0.0, speed=3.0)
    _run(sim, 3.0, 0.2, 4.0)  # steering settles (k_steer = 4/s)
    t = sim.truth()
    expected = t.speed * math.tan(t.steer) / ATV.kinematics.wheelbase_m  # concrete: no yaw slip
    assert t.yaw_rate == pytest.approx(expected, rel=1e-4)  # yaw rate of the last Euler substep
    assert t.steer == pytest.approx(0.2, abs=1e-3)


def test_loose_ground_slips_and_drags():
    conc, veg = _sim("concrete"), _sim("tall_vegetation")
    for s in (conc, veg):
        s.reset(0.0, 0.0, 0.0, speed=5.0)
        _run(s, 5.0, 0.2, 5.0)
    a, b = conc.truth(), veg.truth()
    assert b.speed < a.speed - 0.3  # vegetation drag
    assert abs(b.yaw_rate) < abs(a.yaw_rate) * 0.95  # yaw slip


@pytest.mark.parametrize(
    "speed, steer, want_speed, want_steer",
    [
        (float("nan"), 0.1, 0.0, 0.1),
        (3.0, float("inf"), 3.0, 0.0),
        (99.0, 0.0, 10.0, 0.0),
        (-50.0, 0.0, -2.0, 0.0),
        (2.0, -3.0, 2.0, -0.52),
        (None, None, 0.0, 0.0),
    ],
)
def test_clamp_command(speed, steer, want_speed, want_steer):
    v, d, problems = clamp_command(speed, steer, ATV)
    assert (v, d) == (pytest.approx(want_speed), pytest.approx(want_steer))
    assert problems


def test_bad_commands_are_clamped_warned_and_the_sim_keeps_running(caplog):
    sim = _sim()
    with caplog.at_level(logging.WARNING, logger="hdif.sim"):
        ev = _run(sim, float("nan"), float("nan"), 0.5)
        ev += _run(sim, 1e6, 5.0, 2.0)
    assert sim.stats["clamped_commands"] == 125
    assert any("not finite" in r.message for r in caplog.records)
    assert any("clamped" in r.message for r in caplog.records)
    assert len(caplog.records) <= 4  # rate-limited: about one line per simulated second
    t = sim.truth()
    assert np.isfinite([t.x, t.y, t.z, t.yaw, t.speed]).all()
    assert t.speed <= ATV.kinematics.max_speed_mps and abs(t.steer) <= ATV.kinematics.max_steer_rad + 1e-12
    assert sum(isinstance(e, Odometry) for e in ev) == 125


def test_twist_to_steer():
    assert twist_to_steer(2.0, 0.5, 2.0) == pytest.approx(math.atan(0.5))
    assert twist_to_steer(0.0, 1.0, 2.0) == 0.0
    assert math.isnan(twist_to_steer(float("nan"), 0.0, 2.0))
    sim = _sim()
    sim.reset(0.0, 0.0, 0.0, speed=2.0)
    for _ in range(200):
        sim.step_twist(2.0, 0.3)
    assert sim.truth().yaw_rate == pytest.approx(0.3, rel=0.02)


def test_reset_rejects_non_finite_pose():
    with pytest.raises(ValueError, match="non-finite"):
        _sim().reset(float("nan"), 0.0, 0.0)


def test_hills_pitch_the_body_and_base_link_follows_the_ground():
    w = World.from_course("blue", seed=0)
    sim = Simulator(w, ATV, seed=0, lidar=False)
    ev = []
    for _ in range(400):
        ev += sim.step(4.0, 0.0)
    truths = [e for e in ev if isinstance(e, TruthState)]
    t = truths[-1]
    ground = w.ground_height(np.array([t.x]), np.array([t.y]))[0]
    assert abs(t.z - ground) < 0.1
    pitches = np.array([e.pitch for e in truths])
    assert np.ptp(pitches) > 0.01  # the hills pitch the body


def test_profiles_load_and_differ():
    w = RobotProfile.load("warthog")
    assert w.lidar.z < ATV.lidar.z and w.suspension.spring_npm != ATV.suspension.spring_npm
    assert ATV.kinematics.wheelbase_m == pytest.approx(2.0) and ATV.kinematics.max_speed_mps == 10.0
    for parent, child, _xyz, q in ATV.static_transforms():
        assert parent == "base_link" and child in ("lidar", "camera", "imu_link")
        assert np.linalg.norm(q) == pytest.approx(1.0)
    sim = Simulator(World.uniform("concrete", tile_size_m=12.8), w, lidar=False)
    ev = _run(sim, 2.0, 0.0, 1.0)
    assert sum(isinstance(e, ImuSample) for e in ev) == 200  # the Warthog's IMU runs at 200 Hz


def test_robot_profile_errors(tmp_path):
    text = RobotProfile.load("atv").source and open(RobotProfile.load("atv").source).read()
    with pytest.raises(RobotError, match="unknown robot profile 'tank'"):
        RobotProfile.load("tank")
    with pytest.raises(RobotError, match=r"kinematics\.wheelbase_m: 99.0 outside"):
        RobotProfile.parse(text.replace("wheelbase_m: 2.0", "wheelbase_m: 99.0"), "x.yaml")
    with pytest.raises(RobotError, match=r"lidar: unknown keys \['colour'\]"):
        RobotProfile.parse(text.replace("lidar:", "lidar:\n  colour: 1"), "x.yaml")
    with pytest.raises(RobotError, match=r"imu\.rate_hz: missing"):
        RobotProfile.parse(text.replace("  rate_hz: 100.0\n", ""), "x.yaml")
    with pytest.raises(RobotError, match="malformed YAML"):
        RobotProfile.parse("a: [", "x.yaml")


@pytest.mark.parametrize("rpy", [(0.1, -0.2, 0.3), (0.0, 0.0, 3.1), (1.0, 0.5, -2.0), (0.0, 1.5, 0.0)])
def test_quaternion_round_trip(rpy):
    R = rpy_to_matrix(*rpy)
    x, y, z, w = matrix_to_quaternion(R)
    # Rebuild R from the quaternion.
    Q = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert np.allclose(Q, R, atol=1e-12)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.none()),
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.none()),
)
def test_clamped_commands_are_always_within_limits(speed, steer):
    v, d, problems = clamp_command(speed, steer, ATV)
    k = ATV.kinematics
    assert math.isfinite(v) and math.isfinite(d)
    assert -k.max_reverse_mps <= v <= k.max_speed_mps and abs(d) <= k.max_steer_rad
    valid = (
        speed is not None
        and steer is not None
        and math.isfinite(speed)
        and math.isfinite(steer)
        and -k.max_reverse_mps <= speed <= k.max_speed_mps
        and abs(steer) <= k.max_steer_rad
    )
    assert (not problems) == valid
    if valid:
        assert (v, d) == (speed, steer)
