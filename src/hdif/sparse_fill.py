"""Filling sparse local-map cells from their observed neighbours, with a confidence layer (ROS-free).

Far ahead, a lidar's ground rings are metres apart and a fine map cell between two rings holds no
point: the dense model then sees a window that is mostly unknown, which it was not trained on (its
training maps are whole drives registered together, densely observed). :func:`fill_sparse` gives
such a cell the count-weighted mean of the observed cells in a square neighbourhood (normalised
convolution with a box applicability, the certainty being each cell's point count), so the model
sees input like its training data, and says how much of the input was really there:

``confidence``  1 for a cell that holds at least one point (its values are untouched); for an
                empty cell, the share of observed cells in its (2k+1) x (2k+1) neighbourhood
                (cells beyond the map count as unobserved), which is below 1 because the cell
                itself is empty; 0 for an empty cell left empty (fewer than ``min_confidence``).
``unknown``     0 for observed and filled cells, 1 for the rest (as before the fill).

Every filled value is a convex combination of observed values of the same layer, so it lies
within their range. :func:`cell_confidence` gives the confidence of a map that was not filled
(1 observed, 0 empty), and :func:`window_mean` the mean of a layer over a square window, the
form in which :mod:`hdif.infer` publishes the confidence of a cost (its 2 m input window).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from hdif.mapping import LAYERS

# Layers filled by the count-weighted mean; "unknown" is recomputed.
FILLED_LAYERS = tuple(n for n in LAYERS if n != "unknown")


def box_sum(a: np.ndarray, k: int, dtype=np.float64) -> np.ndarray:
    """Sum of ``a`` (rows, cols) over the (2k+1) x (2k+1) square centred on each cell, zero beyond
    the array (two running sums, O(cells) for any k), computed in ``dtype``."""
    if k < 0:
        raise ValueError(f"box_sum: k must be >= 0, got {k}")
    a = np.asarray(a, dtype=dtype)
    if k == 0:
        return a.copy()
    size = 2 * k + 1
    out = ndimage.uniform_filter(a, size=size, mode="constant", cval=0.0)
    out *= dtype(size * size)
    return out


def window_mean(a: np.ndarray, k: int) -> np.ndarray:
    """Mean of ``a`` over the (2k+1) x (2k+1) square centred on each cell, cells beyond the array
    counting as 0 (for a confidence: unobserved)."""
    return (box_sum(a, k) / float((2 * k + 1) ** 2)).astype(np.float32)


def cell_confidence(layers: dict[str, np.ndarray]) -> np.ndarray:
    """A map's per-cell input confidence: its ``confidence`` layer if it has one (a filled map),
    else 1 where a cell is observed and 0 where it is unknown."""
    if "confidence" in layers:
        return np.asarray(layers["confidence"], dtype=np.float32)
    return (np.asarray(layers["unknown"]) < 0.5).astype(np.float32)


@dataclass(frozen=True)
class FillConfig:
    """``radius`` (m): half the side of the square neighbourhood (0: no fill, the paper's map);
    ``min_confidence``: an empty cell is filled only when at least this share of its neighbourhood
    is observed; ``from_m`` (-inf: everywhere): only cells at least this far ahead of the robot (along its heading)
    are filled, so the near field, which the lidar covers densely, stays the input the model was
    trained on (filling its few holes raises its cost, docs/costmap.md)."""

    radius: float = 0.0
    min_confidence: float = 0.05
    from_m: float = -math.inf  # -inf (or anything behind the map): everywhere

    def __post_init__(self):
        if not (math.isfinite(self.radius) and self.radius >= 0):
            raise ValueError(f"FillConfig: radius must be finite and >= 0, got {self.radius}")
        if not (math.isfinite(self.min_confidence) and 0 < self.min_confidence <= 1):
            raise ValueError(f"FillConfig: min_confidence must be in (0, 1], got {self.min_confidence}")
        if math.isnan(self.from_m) or self.from_m == math.inf:
            raise ValueError(f"FillConfig: from_m must be a number below +inf, got {self.from_m}")

    @property
    def enabled(self) -> bool:
        return self.radius > 0

    def cells(self, resolution: float) -> int:
        """The neighbourhood's half-width k in cells (>= 1 when enabled)."""
        if not self.enabled:
            return 0
        return max(1, int(round(self.radius / resolution)))


def fill_region(
    geometry, pose, from_m: float = -math.inf, view: Sequence[float] | None = None, margin_m: float = 1.0
) -> np.ndarray | None:
    """(rows, cols) bool: the cells worth filling for a map on ``geometry`` seen from ``pose`` (x,
    y, yaw): at least ``from_m`` ahead of the robot along its heading and, with ``view`` = (along,
    across), inside the heading-aligned rectangle the model is run on (centred on the map centre,
    :class:`hdif.infer.CostmapPredictor` ``view_size``) grown by ``margin_m`` (half the model's
    window, which reads that far beyond its centre). None: everywhere."""
    if from_m == -math.inf and view is None:
        return None
    x, y, yaw = (float(v) for v in pose[:3])
    c, s = math.cos(yaw), math.sin(yaw)
    px, py = geometry.position(np.arange(geometry.rows)[:, None], np.arange(geometry.cols)[None, :])
    region = np.ones(geometry.shape, dtype=bool)
    if from_m != -math.inf:
        region &= (px - x) * c + (py - y) * s >= from_m
    if view is not None:
        dx, dy = px - geometry.center_x, py - geometry.center_y
        region &= np.abs(dx * c + dy * s) <= 0.5 * float(view[0]) + margin_m
        region &= np.abs(-dx * s + dy * c) <= 0.5 * float(view[1]) + margin_m
    return region


def apply_fill(
    layers: dict[str, np.ndarray],
    counts: np.ndarray,
    config: FillConfig,
    geometry,
    pose,
    view: Sequence[float] | None = None,
) -> dict[str, np.ndarray]:
    """:func:`fill_sparse` as ``config`` says, for a map on ``geometry`` seen from ``pose``, only
    where the model will look (``view``, see :func:`fill_region`)."""
    region = fill_region(geometry, pose, config.from_m, view)
    return fill_sparse(layers, counts, config.cells(geometry.resolution), config.min_confidence, region)


def fill_sparse(
    layers: dict[str, np.ndarray],
    counts: np.ndarray,
    k: int,
    min_confidence: float = 0.05,
    eligible: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The map layers with empty cells filled from observed neighbours within ``k`` cells, plus
    ``confidence`` (module doc). ``counts``: points per cell (0 = unobserved); ``eligible``
    (bool, optional): only these cells may be filled. ``k`` = 0 returns the layers unchanged plus
    the unfilled confidence. The work is done on the bounding box of the eligible empty cells grown
    by ``k`` (the far view fills a strip ahead, a fraction of its square map)."""
    counts = np.asarray(counts, dtype=np.float64)
    missing = [n for n in LAYERS if n not in layers]
    if missing:
        raise ValueError(f"fill_sparse: the map is missing layer(s) {missing}")
    shape = np.shape(layers["unknown"])
    if counts.shape != shape:
        raise ValueError(f"fill_sparse: counts have shape {counts.shape}, the layers {shape}")
    if not np.all(np.isfinite(counts)) or np.any(counts < 0):
        raise ValueError("fill_sparse: counts must be finite and >= 0")
    if eligible is not None:
        eligible = np.asarray(eligible, dtype=bool)
        if eligible.shape != shape:
            raise ValueError(f"fill_sparse: eligible has shape {eligible.shape}, the layers {shape}")
    observed = counts > 0
    out = {n: np.asarray(layers[n], dtype=np.float32) for n in LAYERS}
    conf = observed.astype(np.float32)
    out["confidence"] = conf
    target = ~observed if eligible is None else ~observed & eligible
    if k <= 0 or not target.any():
        return out
    # The crop: every target cell's whole neighbourhood is inside it (or beyond the map, zero in both).
    rows, cols = np.flatnonzero(target.any(axis=1)), np.flatnonzero(target.any(axis=0))
    crop = (
        slice(max(rows[0] - k, 0), min(rows[-1] + k + 1, shape[0])),
        slice(max(cols[0] - k, 0), min(cols[-1] + k + 1, shape[1])),
    )
    cnt, obs = counts[crop], observed[crop]
    support = box_sum(obs.astype(np.float64), k) / float((2 * k + 1) ** 2)
    fill = target[crop] & (support >= min_confidence)
    # float32 sums: half the memory traffic of float64 on a map of a million cells; their rounding
    # (~1e-6 relative) is far below the layers' noise, and the clip below bounds it.
    f32 = np.float32
    cnt32 = cnt.astype(f32)
    weight_sum = box_sum(cnt32, k, f32)
    for n in FILLED_LAYERS:
        v = out[n][crop]
        # A cell's value enters with its point count as weight; a known cell with a NaN value (none
        # in a local map, but guard it) would poison the sums, so it is left out of its layer.
        # Whole-array where/min/max throughout: gathering by boolean masks costs more on this size.
        finite = np.isfinite(v)
        good = obs & finite
        all_good = np.count_nonzero(good) == np.count_nonzero(obs)
        wsum = weight_sum if all_good else box_sum(np.where(good, cnt32, f32(0)), k, f32)
        num = box_sum(np.where(good, v * cnt32, f32(0)), k, f32)
        ok = fill & (wsum > 0.5)  # wsum is a sum of whole counts: > 0.5 is > 0 without rounding doubt
        if not ok.any():
            continue
        # Clipped to the observed range of the layer: the running sums round, and a filled value
        # must never leave the range of the values it was made from.
        # (In a local map exactly the observed cells are finite: then nanmin/nanmax of the layer.)
        vals = v if np.array_equal(good, finite) else np.where(good, v, f32(np.nan))
        lo, hi = np.nanmin(vals), np.nanmax(vals)
        # Divided and clipped everywhere (numpy's masked divide is several times slower); only the
        # ``ok`` cells are copied out, and there the quotient is the same.
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(num, wsum, out=num)
        np.clip(num, lo, hi, out=num)
        filled = out[n].copy()
        filled[crop] = np.where(ok, num, filled[crop])  # what copyto(where=ok) does, in less time
        out[n] = filled
    conf = conf.copy()
    np.copyto(conf[crop], support.astype(np.float32), where=fill)
    out["confidence"] = conf
    out["unknown"] = (conf <= 0).astype(np.float32)
    return out
