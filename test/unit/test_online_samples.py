"""hdif.online.samples: the streaming path forms the samples the offline ``hdif dataset`` path forms
from the same drive (plan_bag + make_plan + crop_bag_batches on the same records)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from hdif import cost as costmod
from hdif.learning import dataset as ds
from hdif.mapping import LocalMap, LocalMapConfig
from hdif.online.samples import SampleStream, max_delay_m

ODOM_HZ, IMU_HZ, CLOUD_HZ = 50, 200, 10
DURATION_S = 7.0
RES = 0.02
R_BASE_SENSOR = np.array([[math.cos(0.1), -math.sin(0.1), 0.0], [math.sin(0.1), math.cos(0.1), 0.0], [0.0, 0.0, 1.0]])
T_BASE_SENSOR = np.array([0.3, 0.05, 0.8])


def _ground(x, y):
    z = 0.05 * np.sin(1.3 * x) + 0.03 * np.cos(2.1 * y) + 0.02 * x
    rgb = np.stack([(x * 40) % 255, (y * 60) % 255, 100 + 50 * np.sin(x + y)], axis=-1)
    return z, rgb.astype(np.uint8)


def _drive():
    """A curving drive with a varying speed (a stop in the middle) and a rough stretch."""
    n = int(DURATION_S * ODOM_HZ) + 1
    t = np.arange(n) / ODOM_HZ  # exact: odometry and cloud stamps coincide where they should
    speed = np.clip(1.6 + 0.9 * np.sin(0.9 * t), 0.0, None)
    speed[(t > 3.0) & (t < 3.6)] = 0.02  # below min_speed: no travel, no samples
    yaw = 0.3 + 0.08 * t
    x = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.cos(yaw[:-1]) / ODOM_HZ)])
    y = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.sin(yaw[:-1]) / ODOM_HZ)])
    z, _ = _ground(x, y)
    pos = np.stack([x, y, z], axis=1)
    quat = np.stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    vel = np.stack([speed, np.zeros(n), np.zeros(n)], axis=1)  # child frame
    return t, pos, quat, vel


def _imu(t_odom, pos):
    rng = np.random.default_rng(3)
    t = np.arange(int(DURATION_S * IMU_HZ) + 1) / IMU_HZ
    x = np.interp(t, t_odom, pos[:, 0])
    rough = 0.3 + 3.0 * (np.sin(0.8 * x) > 0.3)
    acc = np.zeros((t.size, 3))
    acc[:, 2] = 9.81 + rough * rng.standard_normal(t.size)
    acc[:, 0] = 0.1 * rng.standard_normal(t.size)
    acc[1000:1012] = np.nan  # a dropout: the windows over it are skipped
    return t, acc


def _clouds(traj):
    """A forward sensor seeing the ground 1.5-2.5 m ahead, +-2 m to the side, one point per cell,
    silent for 2.5 s (the ground it missed then leaves patches too unknown to keep)."""
    clouds = []
    for k in range(int(DURATION_S * CLOUD_HZ) + 1):
        tc = k / CLOUD_HZ
        if 4.0 < tc < 6.5:
            continue
        R, p = traj.pose([tc])
        fwd, left = np.meshgrid(np.arange(1.5, 2.5, RES), np.arange(-2.0, 2.0, RES), indexing="ij")
        wx = p[0, 0] + R[0, 0, 0] * fwd + R[0, 0, 1] * left
        wy = p[0, 1] + R[0, 1, 0] * fwd + R[0, 1, 1] * left
        # Snap to cell centres of the world lattice, so both maps bin every point the same.
        wx = (np.floor(wx.ravel() / RES) + 0.5) * RES
        wy = (np.floor(wy.ravel() / RES) + 0.5) * RES
        wz, rgb = _ground(wx, wy)
        world = np.stack([wx, wy, wz], axis=1)
        R_os = R[0] @ R_BASE_SENSOR
        t_os = R[0] @ T_BASE_SENSOR + p[0]
        sensor = (world - t_os) @ R_os  # R_os^T (world - t_os)
        clouds.append(SimpleNamespace(stamp=tc, frame_id="lidar", xyz=sensor.astype(np.float32), rgb=rgb))
    return clouds


@pytest.fixture(scope="module")
def drive():
    t, pos, quat, vel = _drive()
    ti, acc = _imu(t, pos)
    traj = ds.Trajectory(t, pos, quat, vel)
    clouds = _clouds(traj)
    stats = costmod.CostStats(min=0.05, max=20.0)
    profile = costmod.ImuCostProfile("test", stats=stats)
    cfg = ds.DatasetConfig(val_fraction=0.0, balance_ratio=None)
    return SimpleNamespace(t=t, pos=pos, quat=quat, vel=vel, ti=ti, acc=acc, clouds=clouds, profile=profile, cfg=cfg)


def _offline(d):
    from hdif.ros.bags import MotionRecords, StaticTransform, TopicConfig

    q = np.array([0.0, 0.0, math.sin(0.05), math.cos(0.05)])
    motion = MotionRecords(
        bag="synthetic",
        odom_stamps=d.t,
        odom_position=d.pos,
        odom_orientation=d.quat,
        odom_linear_velocity=d.vel,
        odom_frame="odom",
        base_frame="base_link",
        imu_stamps=d.ti,
        imu_linear_acceleration=d.acc,
        imu_frame="base_link",
        static_transforms=[StaticTransform("base_link", "lidar", T_BASE_SENSOR, q)],
        cloud_frame="lidar",
        n_clouds=len(d.clouds),
    )
    summary = SimpleNamespace(identity=lambda: {"path": "synthetic"}, duration=DURATION_S)
    profile = ds.DatasetProfile("test", d.profile, TopicConfig(), d.cfg)
    bp = ds.plan_bag(0, motion, summary, profile, d.cfg)
    ds.make_plan([bp], profile, d.cfg)
    got = []
    written = ds.crop_bag_batches(bp, d.clouds, d.cfg, None, lambda split, a: got.append(a))
    bp.report.update(unknown_dropped=written["unknown_dropped"])
    return {k: np.concatenate([g[k] for g in got]) for k in got[0]}, bp


def _online(d, delay_m=0.5):
    stream = SampleStream(d.profile, config=d.cfg, delay_m=delay_m)
    local = LocalMap(LocalMapConfig())
    events = [(t, 0, i) for i, t in enumerate(d.t)]
    events += [(t, 1, i) for i, t in enumerate(d.ti)]
    events += [(c.stamp, 2, i) for i, c in enumerate(d.clouds)]
    batches, waiting = [], []  # clouds the odometry does not cover yet (as the costmap node waits)
    for _, kind, i in sorted(events):
        if kind == 0:
            stream.add_odometry(d.t[i], d.pos[i], d.quat[i], d.vel[i])
            waiting = [
                c
                for c in waiting
                if not stream.insert_cloud(local, c.xyz, c.rgb, c.stamp, R_BASE_SENSOR, T_BASE_SENSOR)
            ]
            batches.append(stream.cut(local))
        elif kind == 1:
            stream.add_imu(d.ti[i], d.acc[i])
        else:
            c = d.clouds[i]
            if not stream.insert_cloud(local, c.xyz, c.rgb, c.stamp, R_BASE_SENSOR, T_BASE_SENSOR):
                waiting.append(c)
    assert not waiting
    batches.append(stream.cut(local, flush=True))
    return batches, stream


def test_streaming_gives_the_offline_samples(drive):
    off, bp = _offline(drive)
    batches, stream = _online(drive)
    on = {k: np.concatenate([getattr(b, k) for b in batches]) for k in off if k != "bag"}
    assert len(on["cost"]) == len(off["cost"]) > 20
    # Where, when, how fast and the label: the same functions on the same numbers, bit for bit.
    for k in ("time", "pose", "speed", "cost", "bandpower", "trajectory"):
        np.testing.assert_array_equal(on[k], off[k], err_msg=k)
    # The window: a float64 local map against a float32 aggregated map of the same points.
    np.testing.assert_array_equal(np.isnan(on["patches"]), np.isnan(off["patches"]))
    np.testing.assert_allclose(on["patches"], off["patches"], atol=2e-5, equal_nan=True)
    np.testing.assert_array_equal(on["unknown_fraction"], off["unknown_fraction"])
    # The guards dropped the same candidates, for the same reasons.
    assert stream.report["candidates"] == bp.report["candidates"]
    assert stream.report["imu_window_invalid"] == bp.report["imu_window_invalid"] > 0
    assert stream.report["unknown_dropped"] == bp.report["unknown_dropped"] > 0
    assert stream.pending == 0


def test_samples_wait_delay_m_of_travel_and_flush_hands_out_the_rest(drive):
    batches, stream = _online(drive, delay_m=0.8)
    seen = 0
    for b in batches[:-1]:
        seen += len(b)
    assert 0 < seen < seen + len(batches[-1])


def test_late_and_nonfinite_messages_are_counted_not_raised(drive):
    stream = SampleStream(drive.profile, config=drive.cfg)
    stream.add_odometry(1.0, [0, 0, 0], [0, 0, 0, 1], [1, 0, 0])
    stream.add_odometry(0.5, [0, 0, 0], [0, 0, 0, 1], [1, 0, 0])
    stream.add_odometry(1.1, [np.nan, 0, 0], [0, 0, 0, 1], [1, 0, 0])
    stream.add_odometry(1.2, [0, 0, 0], [0, 0, 0, 0], [1, 0, 0])
    stream.add_imu(1.0, [0, 0, 9.8])
    stream.add_imu(0.9, [0, 0, 9.8])
    stream.add_imu(1.1, [0, np.inf, 9.8])
    assert stream.report["odometry_late"] == 1 and stream.report["odometry_nonfinite"] == 2
    assert stream.report["imu_late"] == 1 and stream.report["imu_nonfinite"] == 1
    assert stream.pose_at(1.0) is None  # one message: nothing to interpolate
    local = LocalMap(LocalMapConfig())
    assert not stream.insert_cloud(local, np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8), 5.0)
    assert stream.report["clouds_without_odometry"] == 1


def test_bad_settings_are_one_line_errors(drive):
    with pytest.raises(ValueError, match="no cost statistics"):
        SampleStream(costmod.ImuCostProfile("bare"))
    with pytest.raises(ValueError, match="keeps behind the robot"):
        SampleStream(drive.profile, delay_m=1.5)
    with pytest.raises(ValueError, match="resolution"):
        SampleStream(drive.profile, map_config=LocalMapConfig(resolution=0.05))


def test_max_delay_is_the_worst_heading():
    # Along x the patch may lie d behind the robot while (4 + d) cos + (cos + sin) <= 6 (12 m map, 4 m
    # look-ahead, 1 m half patch): worst at sin = 1/6, d = sqrt(6^2 - 1) - 1 - 4, not at heading 0 (1 m).
    assert max_delay_m(LocalMapConfig()) == pytest.approx(math.sqrt(35.0) - 5.0, abs=1e-4)
    assert max_delay_m(LocalMapConfig(length_x=16.0, length_y=16.0)) == pytest.approx(math.sqrt(63.0) - 5.0, abs=1e-4)


def test_an_imu_too_slow_for_the_band_is_a_diagnostic_not_a_crash(caplog):
    # 20 Hz cannot resolve a band up to 30 Hz: every window is skipped, logged once, and counted.
    profile = costmod.ImuCostProfile("slow", stats=costmod.CostStats(min=0.0, max=1.0))
    stream = SampleStream(profile)
    for k in range(200):
        t = k / 50
        stream.add_odometry(t, [2.0 * t, 0, 0], [0, 0, 0, 1], [2.0, 0, 0])
        if k % 2 == 0:
            stream.add_imu(t + 0.001, [0, 0, 9.8 + 0.1 * math.sin(k)])
    assert stream.report["candidates"] > 10
    assert stream.report["imu_window_invalid"] == stream.report["candidates"] - stream.pending
    assert caplog.text.count("IMU windows skipped") == 1 and "Nyquist" in stream.last_error
