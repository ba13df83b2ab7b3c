"""Rotated patches cut from a BEV map (paper §III-D: the 2 x 2 m patch under the robot).

``extract_patches(layers, geometry, poses)`` returns a (K, 8, P, P) float32 array, one patch per
pose (x, y, yaw), all poses at once.

Orientation (the one convention everything downstream relies on): a patch is a little grid_map
in the pose's frame. Pixel (i, j) is centred at

    forward u = S/2 - (i + 0.5) S/P,   left v = S/2 - (j + 0.5) S/P      (S = size_m, P = pixels)

i.e. row 0 is the front edge, the row index grows backward, column 0 is the left edge and the
column index grows to the right; the world position is (x + u cos yaw - v sin yaw,
y + u sin yaw + v cos yaw). With yaw = 0 a patch is an upsampled sub-grid of the map, no flip or
transpose, exactly like the map's own (row = -x, col = -y) layout.

Channels (:data:`PATCH_CHANNELS`): r, g, b in 0..1; height_min, height_max, height_mean,
height_std in metres (optionally relative to a per-pose ``height_reference``); unknown (1 =
unknown). Continuous channels are bilinear over the four surrounding cell centres, renormalised
over the neighbours that hold a value, so an unknown neighbour contributes nothing rather than a
zero. The unknown channel is the nearest cell's mask (``unknown_mode="nearest"``) or 1 if any of
the four neighbours is unknown (``"any"``, conservative). Cells outside the map are unknown, not
valid zeros (the reference implementation's defect), and a pixel marked unknown has NaN in every
continuous channel. Models map NaN to 0 and normalise on their side.
"""

from __future__ import annotations

import math

import numpy as np

from hdif.grid import GridGeometry
from hdif.mapping import LAYERS, AggregatedMap

PATCH_CHANNELS = LAYERS
_CONTINUOUS = LAYERS[:-1]
_HEIGHT_CHANNELS = (3, 4, 5)  # min, max, mean: shifted by a height reference (std is not)
UNKNOWN_MODES = ("nearest", "any")


def patch_pixel_offsets(size_m: float = 2.0, pixels: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Pose-frame (forward u, left v) of every pixel centre, each of shape (pixels, pixels)."""
    step = size_m / pixels
    centres = 0.5 * size_m - (np.arange(pixels) + 0.5) * step
    u = np.repeat(centres[:, None], pixels, axis=1)
    v = np.repeat(centres[None, :], pixels, axis=0)
    return u, v


def patch_world_positions(poses, size_m: float = 2.0, pixels: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) of every pixel centre of each pose's patch, each of shape (K, pixels, pixels)."""
    poses = _check_poses(poses)
    u, v = patch_pixel_offsets(size_m, pixels)
    c = np.cos(poses[:, 2])[:, None, None]
    s = np.sin(poses[:, 2])[:, None, None]
    x = poses[:, 0, None, None] + c * u - s * v
    y = poses[:, 1, None, None] + s * u + c * v
    return x, y


def _check_poses(poses) -> np.ndarray:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == 3:
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"patches: poses must have shape (K, 3) = (x, y, yaw), got {np.shape(poses)}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"patches: {int((~np.isfinite(p)).any(axis=1).sum())} pose(s) with NaN/inf")
    return p


class _MapTable:
    """Layers packed cell-major for one gather per neighbour: (cells, 7 values + validity)."""

    def __init__(self, layers: dict, geometry: GridGeometry):
        missing = [k for k in LAYERS if k not in layers]
        if missing:
            raise ValueError(f"patches: layers missing {missing} (need {list(LAYERS)})")
        for k in LAYERS:
            if np.shape(layers[k]) != geometry.shape:
                raise ValueError(
                    f"patches: layer {k!r} has shape {np.shape(layers[k])}, geometry says {geometry.shape}"
                )
        n = geometry.rows * geometry.cols
        values = np.stack([np.asarray(layers[k], dtype=np.float32).reshape(n) for k in _CONTINUOUS], axis=1)
        unknown = np.asarray(layers["unknown"], dtype=np.float32).reshape(n) >= 0.5
        finite = np.isfinite(values)
        finite[unknown] = False
        # Usually a cell holds all values or none; then one validity column serves all channels.
        self.per_channel = not np.array_equal(finite, np.repeat(~unknown[:, None], len(_CONTINUOUS), axis=1))
        values = np.where(finite, values, np.float32(0.0))
        valid = finite.astype(np.float32) if self.per_channel else (~unknown).astype(np.float32)[:, None]
        # A final sentinel row stands for every out-of-map cell: no value, unknown.
        self.table = np.concatenate(
            [np.hstack([values, valid]), np.zeros((1, values.shape[1] + valid.shape[1]), np.float32)]
        )
        self.unknown = np.concatenate([unknown, [True]])
        self.outside = n
        self.geometry = geometry


def _extract_chunk(tab: _MapTable, poses: np.ndarray, size_m: float, pixels: int, unknown_mode: str) -> np.ndarray:
    g = tab.geometry
    x, y = patch_world_positions(poses, size_m, pixels)
    # Fractional cell coordinates with cell centres at integers.
    fr = (g.center_x + 0.5 * g.length_x - x) / g.resolution - 0.5
    fc = (g.center_y + 0.5 * g.length_y - y) / g.resolution - 0.5
    r0 = np.floor(fr)
    c0 = np.floor(fc)
    ar = (fr - r0).astype(np.float32)
    ac = (fc - c0).astype(np.float32)
    r0 = r0.astype(np.int64)
    c0 = c0.astype(np.int64)

    def flat(r, c):
        inside = (r >= 0) & (r < g.rows) & (c >= 0) & (c < g.cols)
        return np.where(inside, r * g.cols + c, tab.outside)

    nv = len(_CONTINUOUS)
    # acc[..., :nv] = sum of w * value, acc[..., nv:] = sum of w * validity (one or nv columns);
    # whole table rows are scaled and summed in place: contiguous, no per-channel temporaries.
    acc = np.zeros(x.shape + (tab.table.shape[1],), np.float32)
    any_unknown = np.zeros(x.shape, bool)
    for dr, dc, w in (
        (0, 0, (1 - ar) * (1 - ac)),
        (1, 0, ar * (1 - ac)),
        (0, 1, (1 - ar) * ac),
        (1, 1, ar * ac),
    ):
        idx = flat(r0 + dr, c0 + dc)
        rows = tab.table[idx]
        rows *= w[..., None]
        acc += rows
        if unknown_mode == "any":
            any_unknown |= tab.unknown[idx] & (w > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        vals = acc[..., :nv] / acc[..., nv:]  # 0/0 -> NaN where no neighbour holds a value
    if unknown_mode == "nearest":
        unknown = tab.unknown[flat(np.floor(fr + 0.5).astype(np.int64), np.floor(fc + 0.5).astype(np.int64))]
    else:
        unknown = any_unknown
    vals[unknown] = np.nan
    out = np.empty((len(poses), nv + 1, pixels, pixels), np.float32)
    out[:, :nv] = np.moveaxis(vals, -1, 1)
    out[:, nv] = unknown
    return out


def _check_patch_args(caller: str, size_m: float, pixels: int, unknown_mode: str) -> None:
    """ValueError, naming ``caller``, for a patch size that is not finite and > 0, fewer than one
    pixel, or an unknown-cell rule outside :data:`UNKNOWN_MODES`."""
    if not (math.isfinite(size_m) and size_m > 0):
        raise ValueError(f"{caller}: size_m must be finite and > 0, got {size_m}")
    if int(pixels) < 1:
        raise ValueError(f"{caller}: pixels must be >= 1, got {pixels}")
    if unknown_mode not in UNKNOWN_MODES:
        raise ValueError(f"{caller}: unknown_mode must be one of {UNKNOWN_MODES}, got {unknown_mode!r}")


def _height_reference(caller: str, height_reference, k: int):
    """``height_reference`` (scalar or (K,)) as K float64 values, or None; ValueError if not finite."""
    if height_reference is None:
        return None
    href = np.broadcast_to(np.asarray(height_reference, dtype=np.float64), (k,))
    if not np.all(np.isfinite(href)):
        raise ValueError(f"{caller}: height_reference must be finite")
    return href


def extract_patches(
    layers: dict,
    geometry: GridGeometry,
    poses,
    size_m: float = 2.0,
    pixels: int = 64,
    height_reference=None,
    unknown_mode: str = "nearest",
    chunk: int = 16,
) -> np.ndarray:
    """Patches (K, 8, pixels, pixels) float32 centred at each pose (x, y, yaw), rotated to yaw.

    ``height_reference`` (scalar or (K,)) is subtracted from height_min/max/mean of each patch,
    e.g. the robot's base height at that pose when cutting from an aggregated map of absolute
    heights. Poses are processed ``chunk`` at a time (about 0.5 MB of work arrays per pose at
    64 x 64): small chunks keep the working set in cache, which is faster than one big batch.
    """
    poses = _check_poses(poses)
    _check_patch_args("extract_patches", size_m, pixels, unknown_mode)
    href = _height_reference("extract_patches", height_reference, len(poses))
    tab = _MapTable(layers, geometry)
    out = np.empty((len(poses), len(LAYERS), int(pixels), int(pixels)), np.float32)
    step = max(1, int(chunk))
    for s in range(0, len(poses), step):
        out[s : s + step] = _extract_chunk(tab, poses[s : s + step], float(size_m), int(pixels), unknown_mode)
    if href is not None:
        out[:, _HEIGHT_CHANNELS] -= href[:, None, None, None].astype(np.float32)
    return out


def extract_patches_from_aggregated(
    amap: AggregatedMap,
    poses,
    size_m: float = 2.0,
    pixels: int = 64,
    height_reference=None,
    unknown_mode: str = "nearest",
    max_window_cells: int = 1024,
) -> np.ndarray:
    """Patches at poses from an :class:`AggregatedMap` (heights absolute minus ``height_reference``).

    Consecutive poses are grouped while their patches fit in one window of at most
    ``max_window_cells`` per side, which is rendered once; trajectory-ordered poses thus render a
    handful of windows instead of the whole (possibly huge) map.
    """
    poses = _check_poses(poses)
    if height_reference is not None:
        height_reference = np.broadcast_to(np.asarray(height_reference, dtype=np.float64), (len(poses),))
    res = amap.resolution
    margin = size_m / math.sqrt(2.0) + 2 * res
    limit = max_window_cells * res - 2 * margin
    if limit <= 0:
        raise ValueError(
            f"extract_patches_from_aggregated: max_window_cells {max_window_cells} too small for {size_m} m patches"
        )
    out = np.empty((len(poses), len(LAYERS), int(pixels), int(pixels)), np.float32)
    start = 0
    while start < len(poses):
        lo = poses[start, :2].copy()
        hi = lo.copy()
        end = start + 1
        while end < len(poses):
            nlo = np.minimum(lo, poses[end, :2])
            nhi = np.maximum(hi, poses[end, :2])
            if np.any(nhi - nlo > limit):
                break
            lo, hi, end = nlo, nhi, end + 1
        centre = 0.5 * (lo + hi)
        rows = int(math.ceil((hi[0] - lo[0] + 2 * margin) / res)) + 2
        cols = int(math.ceil((hi[1] - lo[1] + 2 * margin) / res)) + 2
        geom = amap.aligned_geometry(centre[0], centre[1], rows, cols)
        layers = amap.window(geom)
        href = None if height_reference is None else height_reference[start:end]
        out[start:end] = extract_patches(layers, geom, poses[start:end], size_m, pixels, href, unknown_mode)
        start = end
    return out


# ---------------------------------------------------------------------------------------------
# Torch twin (GPU): same convention and semantics, for the online costmap's batched queries
# ---------------------------------------------------------------------------------------------


def extract_patches_torch(
    layers: dict,
    geometry: GridGeometry,
    poses,
    size_m: float = 2.0,
    pixels: int = 64,
    height_reference=None,
    unknown_mode: str = "nearest",
    device=None,
):
    """:func:`extract_patches` on a torch device: returns a (K, 8, P, P) float32 tensor.

    Bilinear sampling is ``torch.nn.functional.grid_sample`` over [value x validity, validity]
    with zero padding (so out-of-map neighbours weigh nothing, exactly as the NumPy version), then
    renormalised; the unknown channel uses the same nearest/any cell rule computed here, not
    grid_sample's rounding. Agrees with :func:`extract_patches` to float32 rounding of the sample
    coordinates (about 1e-4 cell), tested on CPU.
    """
    import torch
    import torch.nn.functional as F

    poses = _check_poses(poses)
    _check_patch_args("extract_patches_torch", size_m, pixels, unknown_mode)
    pixels = int(pixels)
    k = len(poses)
    href = _height_reference("extract_patches_torch", height_reference, k)
    tab = _MapTable(layers, geometry)
    g = geometry
    dev = torch.device(device) if device is not None else torch.device("cpu")
    nv = len(_CONTINUOUS)
    # (1, C, rows, cols) image of [sum-ready values, validity]; the sentinel row is not needed here.
    img = torch.from_numpy(np.ascontiguousarray(tab.table[: g.rows * g.cols].T)).to(dev).view(1, -1, g.rows, g.cols)
    fr, fc = _torch_sample_cells(g, poses, size_m, pixels, dev)
    # align_corners=False: normalised -1 and 1 are the outer edges, so centre-based index i maps
    # to (i + 0.5) * 2 / size - 1.
    grid = torch.stack([(fc + 0.5) * (2.0 / g.cols) - 1.0, (fr + 0.5) * (2.0 / g.rows) - 1.0], dim=-1)
    acc = F.grid_sample(
        img, grid.reshape(1, k * pixels, pixels, 2), mode="bilinear", padding_mode="zeros", align_corners=False
    )
    acc = acc[0].reshape(img.shape[1], k, pixels, pixels).permute(1, 0, 2, 3)
    vals = acc[:, :nv] / acc[:, nv:]  # 0/0 -> NaN where no neighbour holds a value
    unknown = _torch_unknown(torch.from_numpy(tab.unknown).to(dev), g, fr, fc, unknown_mode)
    vals = vals.masked_fill(unknown[:, None], float("nan"))
    out = torch.cat([vals, unknown[:, None].float()], dim=1)
    if href is not None:
        out[:, list(_HEIGHT_CHANNELS)] -= torch.from_numpy(href.astype(np.float32)).to(dev)[:, None, None, None]
    return out


def _torch_sample_cells(g: GridGeometry, poses: np.ndarray, size_m: float, pixels: int, dev):
    """(row, col) sample coordinates in cells, centre-based (cell centre at integers), (K, P, P) each.

    The pose part is computed in float64, the per-pixel offsets in float32 (they are small), so
    large odometry coordinates lose nothing."""
    import torch

    u, v = patch_pixel_offsets(size_m, pixels)
    du = torch.from_numpy((u / g.resolution).astype(np.float32)).to(dev)
    dv = torch.from_numpy((v / g.resolution).astype(np.float32)).to(dev)
    fr0 = torch.from_numpy(((g.center_x + 0.5 * g.length_x - poses[:, 0]) / g.resolution - 0.5).astype(np.float32)).to(
        dev
    )
    fc0 = torch.from_numpy(((g.center_y + 0.5 * g.length_y - poses[:, 1]) / g.resolution - 0.5).astype(np.float32)).to(
        dev
    )
    c = torch.from_numpy(np.cos(poses[:, 2]).astype(np.float32)).to(dev)[:, None, None]
    s = torch.from_numpy(np.sin(poses[:, 2]).astype(np.float32)).to(dev)[:, None, None]
    fr = fr0[:, None, None] - (c * du - s * dv)  # world x grows -> row decreases
    fc = fc0[:, None, None] - (s * du + c * dv)
    return fr, fc


def _torch_unknown(unknown_flat, g: GridGeometry, fr, fc, unknown_mode: str):
    """The unknown mask at the sample coordinates by the nearest/any cell rule (``unknown_flat``
    has rows x cols + 1 entries, the last for outside the map)."""
    import torch

    n = g.rows * g.cols

    def unknown_at(r, cc):
        inside = (r >= 0) & (r < g.rows) & (cc >= 0) & (cc < g.cols)
        return unknown_flat[torch.where(inside, r * g.cols + cc, torch.full_like(r, n))]

    if unknown_mode == "nearest":
        return unknown_at(torch.floor(fr + 0.5).long(), torch.floor(fc + 0.5).long())
    r0, c0 = torch.floor(fr), torch.floor(fc)
    ar, ac = fr - r0, fc - c0
    r0, c0 = r0.long(), c0.long()
    unknown = torch.zeros_like(fr, dtype=torch.bool)
    for dr, dc, w in ((0, 0, (1 - ar) * (1 - ac)), (1, 0, ar * (1 - ac)), (0, 1, (1 - ar) * ac), (1, 1, ar * ac)):
        unknown |= unknown_at(r0 + dr, c0 + dc) & (w > 0)
    return unknown
