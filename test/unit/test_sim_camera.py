"""The rendered camera and the raw lidar (hdif.sim.camera, Lidar(raw=True)): geometry consistent
with the cloud, sky and ground, its own random stream, defaults unchanged."""

import numpy as np
import pytest

from hdif.sim import RobotProfile, Simulator, World
from hdif.sim.camera import BODY_FROM_OPTICAL, BODY_FROM_OPTICAL_QUAT, Camera, CameraImage
from hdif.sim.course import load_course
from hdif.sim.sensors import LidarScan

ATV = RobotProfile.load("atv")


def _quat_matrix(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_optical_frame_rotation_and_its_quaternion_agree():
    assert np.allclose(_quat_matrix(BODY_FROM_OPTICAL_QUAT), BODY_FROM_OPTICAL)
    # Optical z looks along the body's x, optical x to the body's right, optical y down.
    assert np.allclose(BODY_FROM_OPTICAL @ [0, 0, 1], [1, 0, 0])
    assert np.allclose(BODY_FROM_OPTICAL @ [1, 0, 0], [0, -1, 0])
    assert np.allclose(BODY_FROM_OPTICAL @ [0, 1, 0], [0, 0, -1])


def test_image_shows_sky_above_and_ground_below():
    w = World.uniform("concrete", seed=0)
    cam = Camera(ATV, 64, 48, seed=0)
    sim = Simulator(w, ATV, seed=0)
    xyz, R, _ = sim.base_pose
    img = cam.render(w, 0.0, xyz, R)
    assert isinstance(img, CameraImage) and img.rgb.shape == (48, 64, 3) and img.rgb.dtype == np.uint8
    from hdif.sim.camera import SKY_RGB

    # Pitched 10 deg down with a 60 deg vertical view: the top 20 deg are sky on flat ground.
    assert np.all(img.rgb[0] == SKY_RGB)
    assert not np.any(np.all(img.rgb[-1] == SKY_RGB, axis=1))
    assert img.fx == pytest.approx(32.0)  # 90 deg over 64 pixels
    assert img.cx == 32.0 and img.cy == 24.0


def _project(img, sim, scan):
    """Pixel (u, v) of each scan point through the image's pinhole model; None where outside."""
    xyz, R, _ = sim.base_pose
    ml, Rl = sim.robot.mount("lidar")
    mc, Rc = sim.robot.mount("camera")
    world = scan.xyz.astype(np.float64) @ (R @ Rl).T + (xyz + R @ ml)
    opt = ((world - (xyz + R @ mc)) @ (R @ Rc)) @ BODY_FROM_OPTICAL
    z = opt[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = img.fx * opt[:, 0] / z + img.cx
        v = img.fy * opt[:, 1] / z + img.cy
    h, wdt = img.rgb.shape[:2]
    ok = (z > 0.1) & (u >= 0) & (v >= 0) & (u < wdt) & (v < h)
    return u, v, ok


@pytest.mark.parametrize("course", ["grass_patch", "forest_fork"])
def test_raw_scan_points_land_on_pixels_of_their_own_colour(course):
    c = load_course(course)
    w = World(c, c.seed)
    cam = Camera(ATV, 320, 240, seed=c.seed)
    sim = Simulator(w, ATV, seed=c.seed, raw_lidar=True)
    xyz, R, _ = sim.base_pose
    scan = sim.lidar.scan(w, 0.0, xyz, R, sim.rng)
    img = cam.render(w, 0.0, xyz, R)
    u, v, ok = _project(img, sim, scan)
    assert ok.sum() > 2000
    # The frustum the scan marks is the one the image covers.
    assert np.mean(ok == scan.in_view) > 0.99
    pix = img.rgb[v[ok].astype(int), u[ok].astype(int)].astype(int)
    err = np.abs(pix - scan.rgb[ok].astype(int)).max(axis=1)
    # Texture varies within a pixel's footprint and canopy heights are drawn anew; object and
    # class edges fall a pixel either way.
    assert np.mean(err <= 40) > 0.95


def test_raw_lidar_casts_the_whole_circle_and_marks_the_view():
    w = World.uniform("concrete", seed=0)
    raw = Simulator(w, ATV, seed=0, raw_lidar=True)
    cut = Simulator(w, ATV, seed=0)
    xyz, R, _ = raw.base_pose
    s_raw = raw.lidar.scan(w, 0.0, xyz, R, raw.rng)
    s_cut = cut.lidar.scan(w, 0.0, xyz, R, cut.rng)
    assert s_raw.raw and not s_cut.raw and s_cut.in_view is None
    az = np.degrees(np.arctan2(s_raw.xyz[:, 1], s_raw.xyz[:, 0]))
    assert az.min() < -175 and az.max() > 175
    assert s_raw.in_view.dtype == bool and s_raw.in_view.shape == (len(s_raw.xyz),)
    assert abs(int(s_raw.in_view.sum()) - len(s_cut.xyz)) <= 0.03 * len(s_cut.xyz)


def test_camera_leaves_the_simulation_unchanged_and_defaults_render_nothing():
    c = load_course("grass_patch")
    w = World(c, 1)
    plain = Simulator(w, ATV, seed=1)
    with_cam = Simulator(w, ATV, seed=1, camera=Camera(ATV, 32, 24, seed=1))
    assert plain.camera is None and not plain.lidar.raw
    ev_a = [e for _ in range(10) for e in plain.step(3.0, 0.0)]
    ev_b = [e for _ in range(10) for e in with_cam.step(3.0, 0.0)]
    assert not any(isinstance(e, CameraImage) for e in ev_a)
    imgs = [e for e in ev_b if isinstance(e, CameraImage)]
    scans_a = [e for e in ev_a if isinstance(e, LidarScan)]
    scans_b = [e for e in ev_b if isinstance(e, LidarScan)]
    assert len(imgs) == len(scans_b) == 2
    assert [i.t for i in imgs] == [s.t for s in scans_b]  # same stamps as the clouds
    for a, b in zip(scans_a, scans_b):  # the camera draws from its own random stream
        assert np.array_equal(a.xyz, b.xyz) and np.array_equal(a.rgb, b.rgb)


def test_camera_every_n_scans():
    w = World.uniform("concrete", seed=0)
    sim = Simulator(w, ATV, seed=0, camera=Camera(ATV, 16, 12), camera_every_n_scans=2)
    ev = [e for _ in range(25) for e in sim.step(0.0, 0.0)]
    assert sum(isinstance(e, LidarScan) for e in ev) == 5
    assert sum(isinstance(e, CameraImage) for e in ev) == 2


def test_camera_rejects_a_bad_size():
    with pytest.raises(ValueError, match="image size"):
        Camera(ATV, 0, 240)


def test_scene_depth_marks_what_every_canopy_draw_hides():
    # Beside tall grass (grass_patch, x 20-90 m, |y| < 5 m) looking along it. The camera's canopy is
    # its own draw: of the raw returns inside the image that it does not show, most are hidden only
    # by that draw (a second draw shows about half of them); the scene hides few whatever the draw.
    course = load_course("grass_patch")
    world = World(course, course.seed)
    cam = Camera(ATV, 160, 120, seed=course.seed)
    sim = Simulator(world, ATV, seed=course.seed, raw_lidar=True, camera=cam)
    unseen = by_scene = seen_and_hidden = 0
    for x in (22.0, 28.0, 34.0):
        sim.reset(x, -6.5, 0.0)
        xyz, R, _ = sim.base_pose
        scan = sim.lidar.scan(world, 0.0, xyz, R, sim.rng)
        plain = Camera(ATV, 160, 120, seed=7).render(world, 0.0, xyz, R)
        img = Camera(ATV, 160, 120, seed=7).render(world, 0.0, xyz, R, scene_depth=True)
        np.testing.assert_array_equal(img.rgb, plain.rgb)  # the image and its draws are unchanged
        assert plain.scene_depth is None and img.scene_depth.shape == img.depth.shape
        # The canopy at its floor is nowhere above the drawn one: rays reach at least as far.
        finite = np.isfinite(img.depth)
        assert np.all(img.scene_depth[finite] >= img.depth[finite] - 0.05 * img.depth[finite] - 0.05)
        pts = sim.lidar.to_world(scan, xyz, R)
        inside = cam.seen(img, pts, xyz, R, margin_m=1e9)
        seen = cam.seen(img, pts, xyz, R)
        hidden = cam.hidden_by_scene(img, pts, xyz, R)
        assert not np.any(hidden & ~inside)
        unseen += int((inside & ~seen).sum())
        by_scene += int((hidden & ~seen).sum())
        seen_and_hidden += int((hidden & seen).sum())
    assert unseen > 20
    assert by_scene < 0.5 * unseen
    assert seen_and_hidden <= 0.01 * unseen + 1
    with pytest.raises(ValueError, match="scene_depth"):
        cam.hidden_by_scene(plain, pts, xyz, R)


def test_simulator_marks_raw_scans_hidden_by_the_scene():
    course = load_course("grass_patch")
    world = World(course, course.seed)
    cam = Camera(ATV, 64, 48, seed=course.seed)
    sim = Simulator(world, ATV, seed=course.seed, raw_lidar=True, camera=cam)
    sim.reset(25.0, -6.5, 0.0)
    scan = next(e for e in sim._scan(sim.base_pose) if isinstance(e, LidarScan))
    assert scan.hidden is not None and scan.hidden.shape == scan.seen.shape
    assert not np.any(scan.hidden & scan.seen)
