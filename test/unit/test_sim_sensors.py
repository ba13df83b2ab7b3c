"""Sensors: lidar geometry and colour, camera culling, rates, frames, odometry drift."""

import numpy as np
import pytest

from hdif.sim import RobotProfile, Simulator, World, terrain
from hdif.sim.robot import Section
from hdif.sim.sensors import ImuSample, LidarScan, Odometry

ATV = RobotProfile.load("atv")


def _to_world(sim, scan):
    xyz, R, _ = sim.base_pose
    m, Rm = sim.robot.mount("lidar")
    return scan.xyz.astype(np.float64) @ (R @ Rm).T + (xyz + R @ m)


def test_lidar_on_flat_concrete_hits_the_ground_inside_the_camera_view():
    w = World.uniform("concrete", seed=0)
    sim = Simulator(w, ATV, seed=0)
    xyz, R, _ = sim.base_pose
    scan = sim.lidar.scan(w, 0.0, xyz, R, sim.rng)
    assert scan.xyz.dtype == np.float32 and scan.xyz.shape[1] == 3
    assert scan.rgb.dtype == np.uint8 and scan.rgb.shape == scan.xyz.shape
    assert len(scan.xyz) > 2000
    p = _to_world(sim, scan)
    ground = w.ground_height(p[:, 0], p[:, 1])
    assert np.percentile(np.abs(p[:, 2] - ground), 95) < 0.05  # concrete is flat, noise is 1.5 cm
    # Sensor frame: ground lies about 1.8 m below the lidar.
    assert np.median(scan.xyz[:, 2]) == pytest.approx(-1.8, abs=0.1)
    # Camera culling: every point is inside the camera's 90 x 60 deg view (camera frame, x forward).
    cm, Rc = sim.robot.mount("camera")
    cam = (p - (xyz + R @ cm)) @ (R @ Rc)
    assert np.all(cam[:, 0] > 0)
    assert np.all(np.abs(np.degrees(np.arctan2(cam[:, 1], cam[:, 0]))) <= 45.0 + 1e-6)
    assert np.all(np.abs(np.degrees(np.arctan2(cam[:, 2], np.hypot(cam[:, 0], cam[:, 1])))) <= 30.0 + 1e-6)
    # ... and the view is filled up to its edges (culling, not a narrower scan).
    assert np.degrees(np.arctan2(cam[:, 1], cam[:, 0])).max() > 40
    # Colours are concrete grey (no green, no brown).
    assert np.all(np.abs(scan.rgb[:, 0].astype(int) - scan.rgb[:, 2]) < 30)


def test_lidar_sees_trees_and_colours_them_as_wood():
    w = World.from_course("forest_fork", seed=4)
    sim = Simulator(w, ATV, seed=0, start=(10.0, 0.0, np.pi / 2))  # facing the forest north of the stem
    xyz, R, _ = sim.base_pose
    scan = sim.lidar.scan(w, 0.0, xyz, R, sim.rng)
    p = _to_world(sim, scan)
    high = p[:, 2] - w.ground_height(p[:, 0], p[:, 1]) > 1.6
    assert high.sum() > 20  # trunks above the 1 m canopy
    rgb = scan.rgb[high].astype(float)
    trunk = terrain.OBJECT_COLOURS[terrain.KIND_TREE]
    assert np.median(np.abs(rgb - trunk)) < 25


def test_canopy_returns_spread_and_change_every_scan():
    w = World.uniform("tall_vegetation", seed=2)
    sim = Simulator(w, ATV, seed=0)
    xyz, R, _ = sim.base_pose
    a = _to_world(sim, sim.lidar.scan(w, 0.0, xyz, R, sim.rng))
    b = _to_world(sim, sim.lidar.scan(w, 0.1, xyz, R, sim.rng))
    ha = a[:, 2] - w.ground_height(a[:, 0], a[:, 1])
    assert 0.3 < np.median(ha) < 1.3 and np.std(ha) > 0.1
    assert len(a) != len(b) or not np.allclose(a, b)


def test_stream_rates_and_frames():
    sim = Simulator(World.uniform("smooth_dirt", tile_size_m=12.8), ATV, seed=0)
    ev = []
    for _ in range(100):  # 2 s
        ev += sim.step(3.0, 0.0)
    imu = [e for e in ev if isinstance(e, ImuSample)]
    odo = [e for e in ev if isinstance(e, Odometry)]
    lid = [e for e in ev if isinstance(e, LidarScan)]
    assert len(imu) == 200 and len(odo) == 100 and len(lid) == 20
    assert np.allclose(np.diff([e.t for e in imu]), 0.01)
    assert np.allclose(np.diff([e.t for e in odo]), 0.02)
    assert np.allclose(np.diff([e.t for e in lid]), 0.1)
    assert imu[0].frame_id == "imu_link" and lid[0].frame_id == "lidar"
    assert (odo[0].frame_id, odo[0].child_frame_id) == ("odom", "base_link")
    # Stamps are time ordered within the stream of events.
    stamps = [e.t for e in ev]
    assert all(b >= a - 0.02 for a, b in zip(stamps, stamps[1:]))


def _with(profile, section, **kv):
    vals = dict(getattr(profile, section).values)
    vals.update(kv)
    d = {k: getattr(profile, k) for k in ("kinematics", "suspension", "lidar", "camera", "imu", "odometry", "safety")}
    d[section] = Section(vals)
    return type(profile)(profile.name, profile.description, source=profile.source, **d)


def test_odometry_is_truth_without_drift_and_drifts_with_it():
    w = World.uniform("smooth_dirt", tile_size_m=12.8)
    clean = Simulator(w, ATV, seed=1, lidar=False)
    drifty = Simulator(w, _with(ATV, "odometry", drift_yaw_radps=0.02, drift_scale=0.05), seed=1, lidar=False)
    for sim in (clean, drifty):
        for _ in range(500):
            ev = sim.step(4.0, 0.1)
        sim.last = [e for e in ev if isinstance(e, Odometry)][-1]
    t = clean.truth()
    assert np.allclose(clean.last.position[:2], [t.x, t.y]) and clean.last.rpy[2] == pytest.approx(t.yaw)
    td = drifty.truth()
    assert np.hypot(drifty.last.position[0] - td.x, drifty.last.position[1] - td.y) > 0.3


def test_quaternions_match_rotation_matrices():
    from hdif.geometry import matrix_to_quaternion, rpy_quaternion, rpy_to_matrix

    for rpy in [(0.1, -0.2, 0.3), (0.0, 0.0, -3.0), (0.4, 0.3, 2.0)]:
        q = np.array(rpy_quaternion(*rpy))
        r = np.array(matrix_to_quaternion(rpy_to_matrix(*rpy)))
        assert np.allclose(q, r) or np.allclose(q, -r)
    sim = Simulator(World.uniform("smooth_dirt", tile_size_m=12.8), ATV, seed=0, lidar=False)
    ev = sim.step(2.0, 0.1)
    imu = [e for e in ev if isinstance(e, ImuSample)][-1]
    odo = [e for e in ev if isinstance(e, Odometry)][-1]
    assert np.allclose(imu.orientation, odo.quaternion, atol=1e-9)


def test_class_map_around_is_centred():
    w = World.from_course("grass_patch")
    g, cls = w.class_map_around(55.0, 0.0, length_m=4.0, resolution_m=0.1)
    assert cls.shape == (40, 40) and (g.center_x, g.center_y) == (55.0, 0.0)
    assert np.all(cls == terrain.CLASS_IDS["tall_vegetation"])


def test_scans_registered_with_odometry_and_static_transforms_land_on_the_world():
    """What a mapping node does: odom -> base_link from Odometry at the scan stamp, then the static
    base_link -> lidar transform. On Blue's hills (pitch, heave) the cloud must land on the ground."""
    from hdif.geometry import rpy_to_matrix

    w = World.from_course("blue", seed=0)
    sim = Simulator(w, ATV, seed=0)
    tf = {child: (np.array(xyz), q) for _, child, xyz, q in ATV.static_transforms()}
    m_xyz, m_R = ATV.mount("lidar")
    assert np.allclose(tf["lidar"][0], m_xyz)
    odom, errs = None, []
    for _ in range(100):
        for e in sim.step(4.0, 0.0):
            if isinstance(e, Odometry):
                odom = e
            elif isinstance(e, LidarScan):
                assert odom is not None and odom.t == pytest.approx(e.t)
                R = rpy_to_matrix(*odom.rpy)
                pts = e.xyz.astype(np.float64) @ (R @ m_R).T + (odom.position + R @ m_xyz)
                cls, solid, _ = w.lookup(pts[:, 0], pts[:, 1])
                bare = (
                    w.window_for_box(pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()).nearest(
                        "veg", pts[:, 0], pts[:, 1]
                    )
                    == 0
                ) & (solid == 0)  # trail, no canopy
                assert bare.sum() > 200
                p = pts[bare]
                errs.append(np.median(np.abs(p[:, 2] - w.ground_height(p[:, 0], p[:, 1]))))
    # On the bare trail the registered returns lie on the ground within the 1.5 cm range noise when
    # the pose chain odom -> base_link -> lidar is right (a pitch error of 0.01 rad alone would put
    # them 10 cm off at 10 m). Returns at the canopy's edge above trail nodes are the tail, not the
    # median: the hit is interpolated between the last trail sample and the first canopy sample.
    assert len(errs) == 20 and max(errs) < 0.01
