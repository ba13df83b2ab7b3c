"""Heightfield ray casting shared by the lidar (hdif.sim.sensors) and the camera (hdif.sim.camera).

Rays are grouped into columns: vertical half-planes from the sensor at world azimuths alpha_a. The
terrain is sampled once per column at horizontal ranges r_k (spacing growing with range), and every
ray of that column is resolved at once: with the surface seen from the sensor at slope
t_k = (surface_k - z_s) / r_k, a ray with elevation e first hits the surface at the first k where the
running maximum of t reaches tan(e) (one sorted search over all rays: each column's running maximum
is offset into its own band of a flat sorted array). The surface is the rigid ground plus objects,
or a compliant canopy whose apparent height at each sample is drawn between (1 - canopy_fill) and 1
times the canopy height, new every cast (lidar and light penetrate vegetation stochastically). The
hit is refined by interpolating between the bracketing samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import terrain

_SPAN = 1000.0  # band width per column in the flat sorted array (slopes are clipped to +-400)
_CLIP = 400.0


def range_samples(min_range_m: float, max_range_m: float, step0_m: float, step_gain: float) -> np.ndarray:
    """Horizontal ranges r_k: spacing step0 + step_gain * r (fine near the sensor, coarse far)."""
    r = [max(min_range_m, 0.3)]
    while r[-1] < max_range_m:
        r.append(r[-1] + step0_m + step_gain * r[-1])
    return np.array(r)


@dataclass
class Columns:
    """The terrain along each column of one cast: (A, K) arrays over column a and range r_k."""

    window: object  # the world window holding every sample (hdif.sim.world.Window)
    px: np.ndarray
    py: np.ndarray
    surf: np.ndarray  # apparent surface height (rigid top + drawn canopy)
    canopy: np.ndarray  # drawn canopy height above the ground, 0 where there is none
    run: np.ndarray  # running maximum of the slope (surf - z) / r along each column


def cast_columns(world, p, dx, dy, ranges, rng) -> Columns:
    """Sample the world along the columns with horizontal unit directions (dx, dy) from ``p``."""
    px = p[0] + dx[:, None] * ranges[None, :]
    py = p[1] + dy[:, None] * ranges[None, :]
    w = world.window_for_box(float(px.min()), float(py.min()), float(px.max()), float(py.max()))
    d = w.sample(px, py, nearest=("veg", "vfill"), bilinear=("top",))
    surf, veg = d["top"], d["veg"]
    canopy = np.zeros_like(veg)
    has = veg > 0
    if has.any():
        canopy[has] = veg[has] - d["vfill"][has] * rng.random(int(has.sum()), dtype=np.float32)
        surf = surf + canopy
    slope = (surf - p[2]) / ranges[None, :]
    return Columns(w, px, py, surf, canopy, np.maximum.accumulate(slope, axis=1))


def first_hits(cols: Columns, ranges, z, rows, tan_e):
    """The first surface crossing of rays given by their column ``rows`` (int, M) and the tangent
    of their world elevation ``tan_e`` (M). Returns (m, rows[m], k, tan_e[m], r): the indices of the
    rays that hit within range, their columns, the sample index just past the hit, their tan e and
    the horizontal range of the hit."""
    A, K = cols.run.shape
    flat = (np.clip(cols.run, -_CLIP, _CLIP) + (np.arange(A) * _SPAN)[:, None]).ravel()
    q = np.clip(tan_e, -_CLIP, _CLIP) + rows * _SPAN
    k = np.searchsorted(flat, q, side="left") - rows * K
    m = np.flatnonzero(k < K)
    kk, rr, te = k[m], rows[m], tan_e[m]
    surf = cols.surf
    r1 = ranges[kk]
    d1 = z + r1 * te - surf[rr, kk]
    k0 = np.maximum(kk - 1, 0)
    r0 = ranges[k0]
    d0 = z + r0 * te - surf[rr, k0]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(kk > 0, d0 / (d0 - d1), 0.0)
    frac = np.clip(np.nan_to_num(frac, nan=1.0), 0.0, 1.0)
    rh = np.where(kk > 0, r0 + frac * (r1 - r0), r1)
    return m, rr, kk, te, rh


@dataclass
class HitSurface:
    """What each hit struck: ground class, object kind (terrain.KIND_NONE for ground or canopy),
    whether it is the canopy, and the colour tint fields there (for World.colour)."""

    cls: np.ndarray
    kind: np.ndarray
    on_canopy: np.ndarray
    tint1: np.ndarray
    tint2: np.ndarray

    def subset(self, keep) -> HitSurface:
        return HitSurface(self.cls[keep], self.kind[keep], self.on_canopy[keep], self.tint1[keep], self.tint2[keep])


def hit_surface(cols: Columns, rows, kk, hz) -> HitSurface:
    """Look the world's layers up at the samples ``(rows, kk)`` of hits at heights ``hz``."""
    at = cols.window.sample(
        cols.px[rows, kk], cols.py[rows, kk], nearest=("solid", "kind", "cls", "ground", "tint1", "tint2")
    )
    hit_canopy = cols.canopy[rows, kk]
    is_obj = (at["solid"] >= hit_canopy) & (at["solid"] > 0.005)
    on_canopy = (~is_obj) & (hit_canopy > 0.0) & (hz > at["ground"] + 0.02)
    kind = np.where(is_obj, at["kind"], terrain.KIND_NONE)
    return HitSurface(at["cls"], kind, on_canopy, at["tint1"], at["tint2"])
