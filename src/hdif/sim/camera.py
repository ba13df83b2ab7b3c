"""A pinhole colour camera rendered by the lidar's ray caster (hdif.sim.raycast).

Each pixel's ray is cast like a lidar beam: rays are grouped into thin azimuth bins (a fraction of a
pixel wide) that are the caster's columns, sampled at the lidar's ranges r_k; a ray of world
elevation e hits at the first k where the running maximum of (surface_k - z_camera) / r_k reaches
tan e (one sorted search over all rays), refined between samples. The pixel takes the world's colour
at the hit (ground texture, canopy or object, as the coloured cloud does); rays that hit nothing
within the lidar's range see the sky. Distortion-free: CameraInfo carries D = 0 (plumb_bob).

The optical frame (``camera_optical``: z forward, x right, y down) hangs off the profile's camera
frame (x forward, z up) by a fixed rotation; sim_node publishes it as a static transform.

The canopy is drawn anew for every cast, so the camera's canopy is not the lidar's: a lidar return
inside the canopy (tall grass) is hidden in the rendered image about half the time by the camera's
own draw of the grass in front of it, a coin toss no colouriser can call from the cloud and the
image. ``render(..., scene_depth=True)`` therefore also gives the depth of what every draw shows
(the canopy at its floor, the part light never gets through), and ``hidden_by_scene`` the points
hidden even behind that: hidden whatever the draw (docs/colorize.md, ground truth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .raycast import cast_columns, first_hits, hit_surface, range_samples
from .robot import RobotProfile

SKY_RGB = np.array([150, 190, 235], dtype=np.uint8)
# Optical frame axes in the camera body frame (columns: optical x = -body y, y = -body z, z = body x).
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
BODY_FROM_OPTICAL_QUAT = (-0.5, 0.5, -0.5, 0.5)  # (x, y, z, w) of the rotation above


@dataclass
class CameraImage:
    t: float
    rgb: np.ndarray  # uint8 (height, width, 3)
    fx: float
    fy: float
    cx: float
    cy: float
    frame_id: str = "camera_optical"
    depth: np.ndarray | None = None  # float32 (height, width) along the optical axis; inf: sky
    # Along the optical axis to what every canopy draw shows (render(scene_depth=True)); inf: sky
    scene_depth: np.ndarray | None = None


class _CanopyFloor:
    """Stands in for the camera's generator in a cast: every canopy sample drawn at its floor."""

    def random(self, n, dtype=np.float32):
        return np.ones(n, dtype=dtype)


class Camera:
    """Renders ``width`` x ``height`` images of the profile's camera (its hfov and vfov)."""

    def __init__(self, profile: RobotProfile, width: int = 320, height: int = 240, bin_px: float = 0.25, seed: int = 0):
        if width < 8 or height < 8 or width > 4096 or height > 4096:
            raise ValueError(f"camera: image size must be 8..4096 pixels, got {width} x {height}")
        C = profile.camera
        L = profile.lidar
        self.width, self.height = int(width), int(height)
        self.mount_xyz, self.mount_R = profile.mount("camera")
        self.fx = 0.5 * width / math.tan(0.5 * math.radians(C.hfov_deg))
        self.fy = 0.5 * height / math.tan(0.5 * math.radians(C.vfov_deg))
        self.cx, self.cy = 0.5 * width, 0.5 * height
        u = (np.arange(width) + 0.5 - self.cx) / self.fx
        v = (np.arange(height) + 0.5 - self.cy) / self.fy
        U, V = np.meshgrid(u, v)  # (H, W)
        d_opt = np.stack([U.ravel(), V.ravel(), np.ones(U.size)], axis=0)
        self.rays_body = BODY_FROM_OPTICAL @ d_opt  # (3, H*W), camera body frame
        self.bin = bin_px / self.fx  # azimuth bin (rad)
        self.ranges = range_samples(L.min_range_m, L.max_range_m, L.step0_m, L.step_gain)
        self.max_range = float(L.max_range_m)
        self.rng = np.random.default_rng([int(seed), 0xCA3])  # its own: the lidar's draws stay as they were

    def render(self, world, t: float, base_xyz, base_R, scene_depth: bool = False) -> CameraImage:
        """The image at a base pose; with ``scene_depth`` also the depth of what every canopy draw
        shows (a second cast, the canopy at its floor; the image and the draws are unchanged)."""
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
        dx, dy = np.cos(az), np.sin(az)
        cols = cast_columns(world, p, dx, dy, self.ranges, self.rng)
        m, bb, kk, te, rh = first_hits(cols, self.ranges, p[2], b, tan_e)
        # The hit along the pixel's own ray (its exact azimuth), at the bin's horizontal range.
        ux, uy = d[0, m] / horiz[m], d[1, m] / horiz[m]
        hx, hy, hz = p[0] + ux * rh, p[1] + uy * rh, p[2] + te * rh
        hs = hit_surface(cols, bb, kk, hz)
        rgb = world.colour(hx, hy, hs.cls, hs.kind, hs.on_canopy, tints=(hs.tint1, hs.tint2))
        img = np.empty((self.height * self.width, 3), dtype=np.uint8)
        img[:] = SKY_RGB
        img[m] = np.rint(rgb).astype(np.uint8)
        fwd = R[:, 0]  # the optical axis in the world
        depth = self._depth(m, d, horiz, te, rh, p, fwd)
        floor = None
        if scene_depth:
            fcols = cast_columns(world, p, dx, dy, self.ranges, _CanopyFloor())
            fm, _, _, fte, frh = first_hits(fcols, self.ranges, p[2], b, tan_e)
            floor = self._depth(fm, d, horiz, fte, frh, p, fwd)
        return CameraImage(
            t,
            img.reshape(self.height, self.width, 3),
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            depth=depth,
            scene_depth=floor,
        )

    def _depth(self, m, d, horiz, te, rh, p, fwd) -> np.ndarray:
        """(height, width) depth along the optical axis of the hits of rays ``m`` (inf elsewhere):
        each at horizontal range ``rh`` along its ray's own azimuth, ``te * rh`` above the camera."""
        hx = p[0] + d[0, m] / horiz[m] * rh
        hy = p[1] + d[1, m] / horiz[m] * rh
        hz = p[2] + te * rh
        depth = np.full(self.height * self.width, np.inf, dtype=np.float32)
        depth[m] = (hx - p[0]) * fwd[0] + (hy - p[1]) * fwd[1] + (hz - p[2]) * fwd[2]
        return depth.reshape(self.height, self.width)

    def seen(
        self,
        image: CameraImage,
        world_pts,
        base_xyz,
        base_R,
        margin_m: float = 0.3,
        margin_ratio: float = 0.1,
        depth: np.ndarray | None = None,
    ) -> np.ndarray:
        """Ground truth for a colouriser: which world points ``image`` shows, i.e. inside the image
        and not behind what its pixel hit (depth within ``margin_m + margin_ratio * depth``);
        against ``depth`` instead of the image's own where given."""
        return self._in_front(image, world_pts, base_xyz, base_R, margin_m, margin_ratio, depth)[1]

    def hidden_by_scene(
        self, image: CameraImage, world_pts, base_xyz, base_R, margin_m: float = 0.3, margin_ratio: float = 0.1
    ) -> np.ndarray:
        """Points inside the image and behind what every canopy draw shows (the image's
        ``scene_depth``; ValueError without it): hidden whatever the draw, unlike the points only
        the image's own draw of the canopy covers."""
        if image.scene_depth is None:
            raise ValueError("hidden_by_scene: the image was rendered without scene_depth")
        inside, front = self._in_front(image, world_pts, base_xyz, base_R, margin_m, margin_ratio, image.scene_depth)
        return inside & ~front

    def _in_front(self, image, world_pts, base_xyz, base_R, margin_m, margin_ratio, depth):
        """(inside the image, inside and within the margin of ``depth``) per world point."""
        depth = image.depth if depth is None else depth
        R = base_R @ self.mount_R
        p = base_xyz + base_R @ self.mount_xyz
        opt = ((np.asarray(world_pts, dtype=np.float64) - p) @ R) @ BODY_FROM_OPTICAL
        z = opt[:, 2]
        out = np.zeros(len(z), dtype=bool)
        front = z > 0.1
        u = np.full(len(z), -1.0)
        v = np.full(len(z), -1.0)
        u[front] = self.fx * opt[front, 0] / z[front] + self.cx
        v[front] = self.fy * opt[front, 1] / z[front] + self.cy
        inside = front & (u >= 0) & (v >= 0) & (u < self.width) & (v < self.height)
        iu, iv = u[inside].astype(int), v[inside].astype(int)
        zi = z[inside]
        out[inside] = zi <= depth[iv, iu] + margin_m + margin_ratio * zi
        return inside, out
