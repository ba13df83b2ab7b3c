"""The simulator's speed-ups change no output: drives, scans and lookups are compared exactly with
plain reference implementations kept here (eagerly filled windows, the original lidar ray caster)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.sim import PurePursuit, RobotProfile, Simulator, World, drive, terrain
from hdif.sim.camera import SKY_RGB, Camera, CameraImage
from hdif.sim.sensors import ImuSample, Lidar, LidarScan, Odometry
from hdif.sim.world import _CANOPY_FILL, _LAYERS, Window

ATV = RobotProfile.load("atv")


class EagerWorld(World):
    """Reference: every window is assembled from all its tiles at once, as before lazy filling."""

    def window(self, xmin, ymin, xmax, ymax, need=None):
        T = self.tile_size
        a0, a1 = int(np.floor(xmin / T)), int(np.floor(xmax / T))
        b0, b1 = int(np.floor(ymin / T)), int(np.floor(ymax / T))
        key = (a0, a1, b0, b1)
        hit = self._windows.get(key)
        if hit is not None:
            self._windows.move_to_end(key)
            return hit
        n = self.n
        shape = ((a1 - a0 + 1) * n + 1, (b1 - b0 + 1) * n + 1)
        layers = {name: np.empty(shape, getattr(self.tile(a0, b0), name).dtype) for name in _LAYERS}
        for a in range(a0, a1 + 1):
            for b in range(b0, b1 + 1):
                t = self.tile(a, b)
                i, j = (a - a0) * n, (b - b0) * n
                for name in _LAYERS:
                    layers[name][i : i + n + 1, j : j + n + 1] = getattr(t, name)
        layers["top"] = layers["ground"] + layers["solid"]
        layers["vfill"] = layers["veg"] * _CANOPY_FILL[np.minimum(layers["cls"], terrain.N_GROUND - 1)]
        w = Window(a0 * T, b0 * T, self.res, layers)
        self._windows[key] = w
        while len(self._windows) > 3:
            self._windows.popitem(last=False)
        return w

    def window_for_box(self, x0, y0, x1, y1):
        for w in reversed(self._windows.values()):
            if w.contains_box(x0, y0, x1, y1):
                return w
        pad = 0.5 * self.tile_size
        return self.window(x0 - pad, y0 - pad, x1 + pad, y1 + pad)


def reference_scan(self, world, t, base_xyz, base_R, rng):
    """The lidar's ray caster as first written (one array expression per step, no caching)."""
    R = base_R @ self.mount_R
    p = base_xyz + base_R @ self.mount_xyz
    A, K = len(self.azimuths), len(self.ranges)
    ca, sa = np.cos(self.azimuths), np.sin(self.azimuths)
    col = R @ np.stack([ca, sa, np.zeros(A)])
    alpha = np.arctan2(col[1], col[0])
    dx, dy = np.cos(alpha), np.sin(alpha)
    ce, se = np.cos(self.elev), np.sin(self.elev)
    dz = (R[2, 0] * ca[:, None] + R[2, 1] * sa[:, None]) * ce[None, :] + R[2, 2] * se[None, :]
    tan_e = dz / np.sqrt(np.maximum(1.0 - dz * dz, 1e-12))
    px = p[0] + dx[:, None] * self.ranges[None, :]
    py = p[1] + dy[:, None] * self.ranges[None, :]
    w = world.window_for_box(float(px.min()), float(py.min()), float(px.max()), float(py.max()))
    d = w.sample(px, py, nearest=("veg", "vfill"), bilinear=("top",))
    surf, veg = d["top"], d["veg"]
    canopy = np.zeros_like(veg)
    has = veg > 0
    if has.any():
        canopy[has] = veg[has] - d["vfill"][has] * rng.random(int(has.sum()), dtype=np.float32)
        surf = surf + canopy
    slope = (surf - p[2]) / self.ranges[None, :]
    run = np.maximum.accumulate(slope, axis=1)
    off = (np.arange(A) * 1000.0)[:, None]
    flat = (np.clip(run, -400.0, 400.0) + off).ravel()
    q = np.clip(tan_e, -400.0, 400.0) + off
    k = np.searchsorted(flat, q.ravel(), side="left").reshape(A, -1) - (np.arange(A) * K)[:, None]
    ai, bi = np.nonzero(k < K)
    kk = k[ai, bi]
    te = tan_e[ai, bi]
    r1 = self.ranges[kk]
    d1 = p[2] + r1 * te - surf[ai, kk]
    k0 = np.maximum(kk - 1, 0)
    r0 = self.ranges[k0]
    d0 = p[2] + r0 * te - surf[ai, k0]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(kk > 0, d0 / (d0 - d1), 0.0)
    frac = np.clip(np.nan_to_num(frac, nan=1.0), 0.0, 1.0)
    rh = np.where(kk > 0, r0 + frac * (r1 - r0), r1)
    rng_3d = rh * np.sqrt(1.0 + te * te)
    ok = (rng_3d >= self.cfg.min_range_m) & (rng_3d <= self.cfg.max_range_m)
    ai, kk, te, rh, rng_3d = ai[ok], kk[ok], te[ok], rh[ok], rng_3d[ok]
    if self.cfg.range_noise_m > 0:
        rh = rh * (1.0 + rng.normal(0.0, self.cfg.range_noise_m, len(rh)) / np.maximum(rng_3d, 1e-6))
    hx, hy, hz = p[0] + dx[ai] * rh, p[1] + dy[ai] * rh, p[2] + te * rh
    at = w.sample(px[ai, kk], py[ai, kk], nearest=("solid", "kind", "cls", "ground", "tint1", "tint2"))
    hit_canopy = canopy[ai, kk]
    is_obj = (at["solid"] >= hit_canopy) & (at["solid"] > 0.005)
    on_canopy = (~is_obj) & (hit_canopy > 0.0) & (hz > at["ground"] + 0.02)
    kind = np.where(is_obj, at["kind"], terrain.KIND_NONE)
    world_pts = np.stack([hx, hy, hz], axis=1)
    Rc = base_R @ self.cam_R
    cam = (world_pts - (base_xyz + base_R @ self.cam_xyz)) @ Rc
    vis = (
        (cam[:, 0] > 0.1)
        & (np.abs(np.arctan2(cam[:, 1], cam[:, 0])) <= 0.5 * self.hfov)
        & (np.abs(np.arctan2(cam[:, 2], np.hypot(cam[:, 0], cam[:, 1]))) <= 0.5 * self.vfov)
    )
    if self.raw:
        rgb = world.colour(hx, hy, at["cls"], kind, on_canopy, tints=(at["tint1"], at["tint2"]))
        return LidarScan(
            t, ((world_pts - p) @ R).astype(np.float32), np.rint(rgb).astype(np.uint8), raw=True, in_view=vis
        )
    rgb = world.colour(
        hx[vis], hy[vis], at["cls"][vis], kind[vis], on_canopy[vis], tints=(at["tint1"][vis], at["tint2"][vis])
    )
    return LidarScan(t, ((world_pts[vis] - p) @ R).astype(np.float32), np.rint(rgb).astype(np.uint8))


class ReferenceLidar(Lidar):
    scan = reference_scan


class _FloorDraws:
    """Every canopy draw at its floor (1): what no draw of the canopy sees through."""

    def random(self, n, dtype=np.float32):
        return np.ones(n, dtype=dtype)


def reference_render(self, world, t, base_xyz, base_R, scene_depth=False):
    """The camera's renderer as first written (its own copy of the lidar's ray caster); with
    ``scene_depth`` a second cast with every canopy draw at its floor gives the depth of what every
    draw shows (the draws of the image are not touched by it)."""
    img, depth = _reference_cast(self, world, base_xyz, base_R, self.rng)
    floor = _reference_cast(self, world, base_xyz, base_R, _FloorDraws())[1] if scene_depth else None
    return CameraImage(
        t,
        img.reshape(self.height, self.width, 3),
        self.fx,
        self.fy,
        self.cx,
        self.cy,
        depth=depth.reshape(self.height, self.width),
        scene_depth=None if floor is None else floor.reshape(self.height, self.width),
    )


def _reference_cast(self, world, base_xyz, base_R, draws):
    """(image pixels (N, 3), depth (N,)) of one cast, canopy draws from ``draws``."""
    R = base_R @ self.mount_R
    p = base_xyz + base_R @ self.mount_xyz
    d = R @ self.rays_body  # world directions (3, M)
    horiz = np.hypot(d[0], d[1])
    alpha = np.arctan2(d[1], d[0])
    tan_e = d[2] / np.maximum(horiz, 1e-9)
    # Azimuth bins: unwrap around the view's centre so a view across +-pi stays one span.
    centre = math.atan2(R[1, 0], R[0, 0])
    rel = np.angle(np.exp(1j * (alpha - centre)))
    b = np.floor(rel / self.bin).astype(np.int64)
    b0 = int(b.min())
    b -= b0
    A = int(b.max()) + 1
    az = centre + (np.arange(A) + b0 + 0.5) * self.bin
    K = len(self.ranges)
    dx, dy = np.cos(az), np.sin(az)
    px = p[0] + dx[:, None] * self.ranges[None, :]
    py = p[1] + dy[:, None] * self.ranges[None, :]
    w = world.window_for_box(float(px.min()), float(py.min()), float(px.max()), float(py.max()))
    smp = w.sample(px, py, nearest=("veg", "vfill"), bilinear=("top",))
    surf, veg = smp["top"], smp["veg"]
    canopy = np.zeros_like(veg)
    has = veg > 0
    if has.any():
        canopy[has] = veg[has] - smp["vfill"][has] * draws.random(int(has.sum()), dtype=np.float32)
        surf = surf + canopy
    slope = (surf - p[2]) / self.ranges[None, :]
    run = np.maximum.accumulate(slope, axis=1)
    span = 1000.0
    flat = (np.clip(run, -400.0, 400.0) + (np.arange(A) * span)[:, None]).ravel()
    q = np.clip(tan_e, -400.0, 400.0) + b * span
    k = np.searchsorted(flat, q, side="left") - b * K
    hit = k < K
    m = np.flatnonzero(hit)
    kk, bb, te = k[m], b[m], tan_e[m]
    r1 = self.ranges[kk]
    d1 = p[2] + r1 * te - surf[bb, kk]
    k0 = np.maximum(kk - 1, 0)
    r0 = self.ranges[k0]
    d0 = p[2] + r0 * te - surf[bb, k0]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(kk > 0, d0 / (d0 - d1), 0.0)
    frac = np.clip(np.nan_to_num(frac, nan=1.0), 0.0, 1.0)
    rh = np.where(kk > 0, r0 + frac * (r1 - r0), r1)
    # The hit along the pixel's own ray (its exact azimuth), at the bin's horizontal range.
    ux, uy = d[0, m] / horiz[m], d[1, m] / horiz[m]
    hx, hy, hz = p[0] + ux * rh, p[1] + uy * rh, p[2] + te * rh
    at = w.sample(px[bb, kk], py[bb, kk], nearest=("solid", "kind", "cls", "ground", "tint1", "tint2"))
    hit_canopy = canopy[bb, kk]
    is_obj = (at["solid"] >= hit_canopy) & (at["solid"] > 0.005)
    on_canopy = (~is_obj) & (hit_canopy > 0.0) & (hz > at["ground"] + 0.02)
    kind = np.where(is_obj, at["kind"], terrain.KIND_NONE)
    rgb = world.colour(hx, hy, at["cls"], kind, on_canopy, tints=(at["tint1"], at["tint2"]))
    img = np.empty((self.height * self.width, 3), dtype=np.uint8)
    img[:] = SKY_RGB
    img[m] = np.rint(rgb).astype(np.uint8)
    depth = np.full(self.height * self.width, np.inf, dtype=np.float32)
    fwd = R[:, 0]  # the optical axis in the world
    depth[m] = (hx - p[0]) * fwd[0] + (hy - p[1]) * fwd[1] + (hz - p[2]) * fwd[2]
    return img, depth


class ReferenceCamera(Camera):
    render = reference_render


def _drive(reference: bool, raw: bool, seconds: float, camera: bool = False):
    world = (EagerWorld if reference else World).from_course("blue", seed=3)
    cam = (ReferenceCamera if reference else Camera)(ATV, 64, 48, seed=3) if camera else None
    sim = Simulator(world, ATV, seed=3, raw_lidar=raw, camera=cam, camera_every_n_scans=2)
    if reference:
        sim.lidar.__class__ = ReferenceLidar
    ctrl = PurePursuit(world.course.route, ATV, target_speed=6.0)
    return list(drive(sim, ctrl, duration_s=seconds)), world


def _assert_same_events(a, b):
    assert len(a) == len(b)
    n_scans = 0
    for x, y in zip(a, b):
        assert type(x) is type(y)
        if isinstance(x, LidarScan):
            n_scans += 1
            assert x.t == y.t and x.raw == y.raw
            np.testing.assert_array_equal(x.xyz, y.xyz)
            np.testing.assert_array_equal(x.rgb, y.rgb)
            if x.in_view is not None:
                np.testing.assert_array_equal(x.in_view, y.in_view)
            if x.seen is not None:
                np.testing.assert_array_equal(x.seen, y.seen)
        elif isinstance(x, CameraImage):
            np.testing.assert_array_equal(x.rgb, y.rgb)
            np.testing.assert_array_equal(x.depth, y.depth)
        elif isinstance(x, ImuSample):
            assert x.t == y.t and x.orientation == y.orientation
            np.testing.assert_array_equal(x.linear_acceleration, y.linear_acceleration)
            np.testing.assert_array_equal(x.angular_velocity, y.angular_velocity)
        elif isinstance(x, Odometry):
            np.testing.assert_array_equal(x.position, y.position)
            np.testing.assert_array_equal(x.rpy, y.rpy)
    assert n_scans > 10


def test_drive_with_lidar_matches_the_reference_exactly():
    fast, world = _drive(False, False, 7.0)
    ref, ref_world = _drive(True, False, 7.0)
    _assert_same_events(fast, ref)
    # Lazy filling generates no more tiles than the eager windows did (usually fewer).
    assert world.tiles_generated <= ref_world.tiles_generated


def test_raw_lidar_and_camera_match_the_reference_exactly():
    fast, _ = _drive(False, True, 2.0, camera=True)
    ref, _ = _drive(True, True, 2.0, camera=True)
    assert any(isinstance(e, CameraImage) for e in fast)
    _assert_same_events(fast, ref)


_lazy = World.from_course("blue", seed=5)
_eager = EagerWorld.from_course("blue", seed=5)


@settings(max_examples=12, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-40.0, 60.0), st.floats(-40.0, 60.0), st.floats(0.0, 30.0), st.floats(0.0, 30.0)),
        min_size=1,
        max_size=4,
    ),
    st.integers(0, 2**31 - 1),
)
def test_lazy_windows_sample_like_eager_ones(boxes, seed):
    """Any sequence of boxes (re-using and padding cached windows) reads the same values."""
    rng = np.random.default_rng(seed)
    for x0, y0, wx, wy in boxes:
        x = x0 + wx * rng.random(200)
        y = y0 + wy * rng.random(200)
        box = (float(x.min()), float(y.min()), float(x.max()), float(y.max()))
        a = _lazy.window_for_box(*box).sample(
            x, y, nearest=("cls", "kind", "veg", "vfill", "tint1"), bilinear=("top", "hills")
        )
        b = _eager.window_for_box(*box).sample(
            x, y, nearest=("cls", "kind", "veg", "vfill", "tint1"), bilinear=("top", "hills")
        )
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
