"""Terrain classes of the proving ground and the deterministic noise fields they are built from.

Each ground class has four independent facets:

- **look**: a base colour, a per-patch tint (two slow noise fields, so the same class varies from
  patch to patch and hues of different classes overlap, e.g. dirt and fine gravel), and a *grain*:
  a brightness texture at the class's own spatial period (gravel speckles at 3 cm, cobbles at
  18 cm, dirt blotches at 40 cm). Colour alone is ambiguous; colour plus texture frequency is not.
- **geometry**: a micro-relief height field (a sum of plane waves drawn from the class's road
  spectrum). Only waves longer than ``LIDAR_MIN_WAVELENGTH_M`` are put into the heightfield the
  lidar sees; the short ones are felt, not seen (why fine gravel looks like dirt but rides rougher).
  Vegetation adds a compliant canopy of its own height that the lidar hits and the wheels ignore.
- **feel**: the same road spectrum, sampled under the wheels at the travelled positions, drives the
  suspension. A spatial spectrum ``G(n) = G0 (n / n0)^-w`` becomes, at speed ``v``, a temporal
  acceleration spectrum ``(2 pi f)^4 G(f / v) / v`` that grows with speed: nothing is scaled by speed
  by hand, it follows from driving over a fixed surface.
- **traction**: a drag rate (1/s, slows the vehicle against its speed loop) and a yaw slip fraction.

Everything is a pure function of world coordinates and the world seed, so tiles are seamless and a
place looks and feels the same whenever it is revisited.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Spatial reference frequency of the road spectra (as ISO 8608, n0 = 0.1 cycle/m); the spectra are
# scaled by their rms height instead of G(n0), which is easier to reason about for off-road relief.
ROAD_N0 = 0.1
# Waves shorter than this are not representable on the 0.1 m heightfield (its Nyquist limit): felt,
# not seen.
LIDAR_MIN_WAVELENGTH_M = 0.2
N_WAVES = 96


@dataclass(frozen=True)
class TerrainClass:
    name: str
    colour: tuple  # base RGB 0..255
    tint_dir: tuple  # RGB direction the per-patch hue shift moves along
    brightness_var: float  # per-patch brightness variation (fraction)
    tint_var: float  # per-patch hue shift amplitude (RGB units)
    grain_m: float  # texture period
    grain_amp: float  # texture brightness amplitude (fraction)
    road_rms_m: float  # rms height of the micro-relief over [road_n_min, road_n_max]
    road_w: float  # spectral slope: G(n) ~ n^-w
    road_n_min: float  # cycles/m
    road_n_max: float  # cycles/m
    roughness_var: float  # per-patch roughness modulation amplitude (fraction)
    veg_height_m: float  # compliant canopy height (0: none)
    canopy_fill: float  # how deep lidar returns reach into the canopy, 0 (top only) .. 1 (to ground)
    drag: float  # 1/s
    yaw_slip: float  # fraction of commanded yaw rate lost


# The designed feel order at equal speed (test_sim_feel checks it statistically):
# concrete < smooth_dirt < fine_gravel < {short_grass, tall_vegetation} < cobbles (the two grasses
# ride alike: short grass has more short waves, so it is the rougher one at low speed).
# tall_vegetation looks rough (1 m canopy) but its ground is soft, so it rides smoother than cobbles.
GROUND_CLASSES = (
    TerrainClass(
        "concrete",
        (152, 150, 144),
        (1.0, 1.0, 1.05),
        0.07,
        6.0,
        0.02,
        0.04,
        road_rms_m=0.0037,
        road_w=2.0,
        road_n_min=0.05,
        road_n_max=10.0,
        roughness_var=0.25,
        veg_height_m=0.0,
        canopy_fill=0.0,
        drag=0.0,
        yaw_slip=0.0,
    ),
    TerrainClass(
        "smooth_dirt",
        (128, 100, 74),
        (1.0, 0.55, 0.2),
        0.14,
        14.0,
        0.40,
        0.07,
        road_rms_m=0.013,
        road_w=2.3,
        road_n_min=0.05,
        road_n_max=10.0,
        roughness_var=0.25,
        veg_height_m=0.0,
        canopy_fill=0.0,
        drag=0.03,
        yaw_slip=0.03,
    ),
    # Hue overlaps dirt; a flatter spectrum (more short waves, below what the 0.1 m heightfield shows):
    # looks like dirt, rides rougher.
    TerrainClass(
        "fine_gravel",
        (130, 106, 80),
        (1.0, 0.8, 0.55),
        0.12,
        12.0,
        0.03,
        0.20,
        road_rms_m=0.0115,
        road_w=1.7,
        road_n_min=0.05,
        road_n_max=12.0,
        roughness_var=0.25,
        veg_height_m=0.0,
        canopy_fill=0.0,
        drag=0.06,
        yaw_slip=0.08,
    ),
    TerrainClass(
        "cobbles",
        (122, 117, 110),
        (1.0, 0.9, 0.8),
        0.12,
        10.0,
        0.18,
        0.28,
        road_rms_m=0.034,
        road_w=1.4,
        road_n_min=0.05,
        road_n_max=10.0,
        roughness_var=0.25,
        veg_height_m=0.0,
        canopy_fill=0.0,
        drag=0.10,
        yaw_slip=0.06,
    ),
    # Dry patches tint grass toward the dirt hues.
    TerrainClass(
        "short_grass",
        (86, 116, 56),
        (0.9, 0.5, 0.1),
        0.16,
        28.0,
        0.05,
        0.12,
        road_rms_m=0.023,
        road_w=1.8,
        road_n_min=0.05,
        road_n_max=10.0,
        roughness_var=0.25,
        veg_height_m=0.10,
        canopy_fill=0.6,
        drag=0.05,
        yaw_slip=0.05,
    ),
    TerrainClass(
        "tall_vegetation",
        (72, 104, 46),
        (1.0, 0.8, 0.2),
        0.18,
        30.0,
        0.08,
        0.22,
        road_rms_m=0.032,
        road_w=2.0,
        road_n_min=0.05,
        road_n_max=10.0,
        roughness_var=0.25,
        veg_height_m=1.0,
        canopy_fill=0.5,
        drag=0.18,
        yaw_slip=0.06,
    ),
    # Appended last so every earlier class keeps its id, its waves and its colour. Wet mud looks like
    # a darker, smoother dirt (blotchy wet sheen at 0.9 m, little texture) and is flat to the lidar:
    # all its relief is ruts and clods shorter than 0.2 m (felt, not seen), so it rides about as
    # hard as cobbles while a model that learned roughness from geometry and texture sees dirt.
    # It also drags hard and lets the vehicle slew.
    TerrainClass(
        "mud",
        (84, 64, 47),
        (1.0, 0.7, 0.4),
        0.10,
        8.0,
        0.90,
        0.06,
        road_rms_m=0.050,
        road_w=0.0,
        road_n_min=6.0,
        road_n_max=14.0,
        roughness_var=0.25,
        veg_height_m=0.0,
        canopy_fill=0.0,
        drag=0.30,
        yaw_slip=0.12,
    ),
)
CLASS_IDS = {c.name: i for i, c in enumerate(GROUND_CLASSES)}
N_GROUND = len(GROUND_CLASSES)
# Ground-truth raster classes: the ground classes, then objects that sit on the ground.
DEBRIS_ID = N_GROUND
OBSTACLE_ID = N_GROUND + 1
CLASS_NAMES = tuple(c.name for c in GROUND_CLASSES) + ("debris", "obstacle")

# Object kinds stored in the world's object layer.
# A stone is rigid but lower (0.25-0.45 m) than the paper's 0.5 m lethal height: an occupancy layer
# passes it, the vehicle cannot (the hazard of a rocky shoulder that a geometry-only stack drives into).
KIND_NONE, KIND_DEBRIS_ROCK, KIND_BRANCH, KIND_ROCK, KIND_TREE, KIND_LOG, KIND_STONE = range(7)
RIGID_KINDS = (KIND_ROCK, KIND_TREE, KIND_LOG, KIND_STONE)  # keep them the highest ids: kind >= KIND_ROCK
OBJECT_KINDS = {
    "debris": KIND_DEBRIS_ROCK,
    "branch": KIND_BRANCH,
    "rock": KIND_ROCK,
    "tree": KIND_TREE,
    "log": KIND_LOG,
    "stone": KIND_STONE,
}
KIND_NAMES = {v: k for k, v in OBJECT_KINDS.items()}
# Sizes drawn per object (uniform ranges, metres): radius, length (None: round, not lying), height
# (None: a lying cylinder, as high as thick).
OBJECT_SIZES = {
    KIND_DEBRIS_ROCK: ((0.08, 0.22), None, (0.05, 0.16)),
    KIND_BRANCH: ((0.03, 0.07), (0.8, 2.2), None),
    KIND_ROCK: ((0.45, 1.0), None, (0.6, 1.4)),
    KIND_TREE: ((0.15, 0.35), None, (6.0, 12.0)),
    KIND_LOG: ((0.3, 0.42), (2.0, 5.0), None),
    KIND_STONE: ((0.25, 0.45), None, (0.25, 0.45)),
}
OBJECT_COLOURS = np.array(
    [
        [0, 0, 0],
        [118, 114, 106],  # small rock
        [98, 78, 58],  # branch
        [108, 106, 100],  # boulder
        [78, 58, 40],  # trunk
        [92, 72, 52],  # log
        [112, 109, 102],  # stone
    ],
    dtype=np.float32,
)
assert len(OBJECT_COLOURS) == KIND_STONE + 1


def class_id(name: str) -> int:
    try:
        return CLASS_IDS[name]
    except KeyError:
        raise ValueError(f"unknown terrain class {name!r}; known: {', '.join(CLASS_IDS)}") from None


# ---------------------------------------------------------------------------------------------
# Deterministic hash noise (pure functions of integer lattice coordinates and a seed)
# ---------------------------------------------------------------------------------------------

_M1 = np.uint64(0x9E3779B97F4A7C15)
_M2 = np.uint64(0xC2B2AE3D27D4EB4F)
_M3 = np.uint64(0xFF51AFD7ED558CCD)
_M4 = np.uint64(0xC4CEB9FE1A85EC53)
_S33 = np.uint64(33)
_S11 = np.uint64(11)


def hash01(ix, iy, seed: int) -> np.ndarray:
    """Uniform [0, 1) per integer lattice point (splitmix-style avalanche; wraps modulo 2^64)."""
    ix = np.asarray(ix, dtype=np.int64).astype(np.uint64)
    iy = np.asarray(iy, dtype=np.int64).astype(np.uint64)
    h = ix * _M1 ^ (iy * _M2) ^ np.uint64((seed * 0x2545F4914F6CDD1D) & 0xFFFFFFFFFFFFFFFF)
    h ^= h >> _S33
    h *= _M3
    h ^= h >> _S33
    h *= _M4
    h ^= h >> _S33
    return (h >> _S11).astype(np.float64) * (1.0 / 9007199254740992.0)


def value_noise(x, y, wavelength: float, seed: int) -> np.ndarray:
    """Smooth value noise in [-1, 1] with features of about ``wavelength`` metres."""
    fx = np.asarray(x, dtype=np.float64) / wavelength
    fy = np.asarray(y, dtype=np.float64) / wavelength
    ix = np.floor(fx)
    iy = np.floor(fy)
    tx = fx - ix
    ty = fy - iy
    tx = tx * tx * (3.0 - 2.0 * tx)
    ty = ty * ty * (3.0 - 2.0 * ty)
    ix = ix.astype(np.int64)
    iy = iy.astype(np.int64)
    v00 = hash01(ix, iy, seed)
    v10 = hash01(ix + 1, iy, seed)
    v01 = hash01(ix, iy + 1, seed)
    v11 = hash01(ix + 1, iy + 1, seed)
    a = v00 + (v10 - v00) * tx
    b = v01 + (v11 - v01) * tx
    return 2.0 * (a + (b - a) * ty) - 1.0


def fbm(x, y, wavelength: float, octaves: int, seed: int, gain: float = 0.45) -> np.ndarray:
    """Fractal sum of value noise, normalised to about [-1, 1]."""
    total = 0.0
    norm = 0.0
    amp = 1.0
    lam = wavelength
    for o in range(octaves):
        total = total + amp * value_noise(x, y, lam, seed + 7919 * o)
        norm += amp
        amp *= gain
        lam /= 2.3
    return total / norm


def grain(x, y, period: float, seed: int) -> np.ndarray:
    """Blocky texture in [-1, 1] at ``period`` metres (unfiltered, like stones or grains)."""
    return 2.0 * hash01(np.floor(np.asarray(x) / period), np.floor(np.asarray(y) / period), seed) - 1.0


# ---------------------------------------------------------------------------------------------
# Road spectra as plane-wave sums
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WaveSet:
    """Plane waves per class: h(p) = sum_k amp[c,k] cos(kx[c,k] x + ky[c,k] y + phase[c,k])."""

    amp: np.ndarray  # (C, K) metres
    kx: np.ndarray  # (C, K) rad/m
    ky: np.ndarray
    phase: np.ndarray
    n: np.ndarray  # (C, K) cycles/m

    def lidar_part(self) -> WaveSet:
        keep = self.n <= 1.0 / LIDAR_MIN_WAVELENGTH_M
        return WaveSet(np.where(keep, self.amp, 0.0), self.kx, self.ky, self.phase, self.n)

    def filtered(self, contact_length_m: float) -> WaveSet:
        """Tyre enveloping: a contact patch averages out wavelengths shorter than itself."""
        h = 1.0 / (1.0 + (self.n * contact_length_m) ** 2)
        return WaveSet(self.amp * h, self.kx, self.ky, self.phase, self.n)

    def eval(self, x, y, cls) -> np.ndarray:
        """Height of each point's own class's waves (x, y, cls same shape, cls a ground class id)."""
        x = np.asarray(x, dtype=np.float64).ravel()
        y = np.asarray(y, dtype=np.float64).ravel()
        cls = np.asarray(cls).ravel()
        c0 = cls[0]
        if np.all(cls == c0):  # the usual case: all points on one class, no per-point gathers
            arg = np.multiply.outer(x, self.kx[c0]) + np.multiply.outer(y, self.ky[c0]) + self.phase[c0]
            return np.cos(arg) @ self.amp[c0]
        arg = self.kx[cls] * x[:, None] + self.ky[cls] * y[:, None] + self.phase[cls]
        return np.einsum("ij,ij->i", self.amp[cls], np.cos(arg))

    def eval_grid(self, xs, ys, c: int) -> np.ndarray:
        """Class ``c``'s waves on the grid xs (rows) x ys (cols): cos(a + b) = Re(e^ia e^ib), so the
        whole grid is one complex matrix product instead of one cosine per node and wave."""
        ex = np.exp(1j * np.outer(xs, self.kx[c]))  # (I, K)
        ey = np.exp(1j * (np.outer(ys, self.ky[c]) + self.phase[c]))  # (J, K)
        return ((ex * self.amp[c]) @ ey.T).real

    def eval_class(self, x, y, c: int) -> np.ndarray:
        """Height of class ``c``'s waves at every point (skips zero-amplitude waves)."""
        live = self.amp[c] > 0
        amp, kx, ky, ph = self.amp[c][live], self.kx[c][live], self.ky[c][live], self.phase[c][live]
        out = np.zeros(np.shape(x), dtype=np.float64)
        for k in range(len(amp)):  # loop over waves keeps memory at one field
            out += amp[k] * np.cos(kx[k] * x + ky[k] * y + ph[k])
        return out


def make_waves(seed: int, n_waves: int = N_WAVES) -> WaveSet:
    rng = np.random.default_rng([seed, 0x5EED])
    C = N_GROUND
    amp = np.zeros((C, n_waves))
    kx = np.zeros((C, n_waves))
    ky = np.zeros((C, n_waves))
    phase = np.zeros((C, n_waves))
    nn = np.zeros((C, n_waves))
    for c, tc in enumerate(GROUND_CLASSES):
        # Waves come in triplets of one frequency at three directions 60 degrees apart: summed,
        # their along-track acceleration (~cos^4 of the angle to the track) does not depend on the
        # heading, so every straight drive feels about the same spectrum (independent random
        # directions let a few waves lying across the track make one seed ride far smoother).
        m = n_waves // 3
        edges = np.geomspace(tc.road_n_min, tc.road_n_max, m + 1)
        nf = np.sqrt(edges[:-1] * edges[1:]) * np.exp(rng.uniform(-0.15, 0.15, m))
        dn = np.diff(edges)
        a = np.sqrt(2.0 * (nf / ROAD_N0) ** (-tc.road_w) * dn / 3.0)
        n = np.repeat(nf, 3)
        a = np.repeat(a, 3)
        theta = (np.repeat(rng.uniform(0.0, np.pi, m), 3) + np.tile([0.0, np.pi / 3, 2 * np.pi / 3], m)) % np.pi
        amp[c] = a * tc.road_rms_m / np.sqrt(0.5 * np.sum(a * a))
        kx[c] = 2 * np.pi * n * np.cos(theta)
        ky[c] = 2 * np.pi * n * np.sin(theta)
        phase[c] = rng.uniform(0.0, 2 * np.pi, n_waves)
        nn[c] = n
    return WaveSet(amp, kx, ky, phase, nn)
