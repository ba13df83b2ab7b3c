"""Bird's-eye-view maps from colourised points (docs/design.md, paper §III-B).

Two maps share one per-cell accumulator (:class:`CellStatistics`):

- :class:`LocalMap`: the robot-centred local map, a gravity-aligned grid in the odom frame
  (default 12 x 12 m at 0.02 m, 600 x 600 cells) centred at the robot plus a 4 m look-ahead along
  its heading. It scrolls with the robot by whole cells (data are moved, never resampled), so the
  ground under and behind the robot, which a forward sensor cannot see, stays known.
- :class:`AggregatedMap`: an unbounded tiled map of the same lattice, for building data sets (the
  paper registers all clouds of a drive, then crops the patch under the robot at each pose).

Both follow grid_map's conventions (:class:`hdif.grid.GridGeometry`): rows along x, index (0, 0)
at the (+x, +y) corner, row index growing toward -x and column index toward -y. All maps share
one world lattice, cell boundaries at integer multiples of the resolution, so a cell of the local
map is exactly a cell of the aggregated map.

Layers (:data:`LAYERS`), each a (rows, cols) float32 array, NaN where a cell has no point:
``r, g, b`` mean colour in 0..1; ``height_min, height_max, height_mean, height_std`` of the point
heights in metres, relative to a reference height (for the local map: the robot's current base
height); ``unknown`` 1.0 where a cell has no point, else 0.0 (never NaN). ``height_std`` is the
population standard deviation (0 for a single point).

Points more than ``max_height_above_base`` (2 m) above the robot's base height at insertion time
are dropped (overhangs: branches, roofs), as are points with NaN/inf coordinates; every drop is
counted in the returned :class:`InsertReport`. Heights are stored absolute (odom z) and made
relative when layers are read, so a map built while climbing a hill stays consistent.

Variance is accumulated with Chan et al.'s parallel combination of per-batch statistics: each
cloud's per-cell count, mean and sum of squared deviations about that mean (two passes over the
batch, so no catastrophic cancellation) are merged into the running values. Everything is
vectorised with ``np.bincount`` and ``np.minimum.at``/``np.maximum.at`` (unbuffered, fast since
NumPy 1.25); no Python loop runs per point or per cell.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from hdif.grid import GridGeometry
from hdif.strict_keys import reject_unknown_keys, require_mapping

LAYERS = ("r", "g", "b", "height_min", "height_max", "height_mean", "height_std", "unknown")

# Rows of the statistics array.
_COUNT, _SUM_R, _SUM_G, _SUM_B, _MEAN, _M2, _MIN, _MAX = range(8)
_N_STATS = 8
_FILL = np.array([0, 0, 0, 0, 0, 0, np.inf, -np.inf], dtype=np.float64)


@dataclass
class InsertReport:
    """What happened to the points of one insertion."""

    n_points: int = 0
    n_inserted: int = 0
    n_nonfinite: int = 0  # NaN/inf coordinates
    n_too_high: int = 0  # more than max_height_above_base above the robot
    n_outside: int = 0  # outside the map (or outside an aggregated map's region)

    def __iadd__(self, other: InsertReport) -> InsertReport:
        for k in ("n_points", "n_inserted", "n_nonfinite", "n_too_high", "n_outside"):
            setattr(self, k, getattr(self, k) + getattr(other, k))
        return self


def _validate_points(xyz, rgb) -> tuple[np.ndarray, np.ndarray]:
    xyz = np.asarray(xyz)
    rgb = np.asarray(rgb)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"points: xyz must have shape (N, 3), got {xyz.shape}")
    if rgb.shape != xyz.shape:
        raise ValueError(f"points: rgb must have shape {xyz.shape} like xyz, got {rgb.shape}")
    if not np.issubdtype(xyz.dtype, np.floating):
        raise ValueError(f"points: xyz must be floating point, got {xyz.dtype}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"points: rgb must be uint8 (0..255), got {rgb.dtype}")
    return xyz, rgb


def _filter_points(xyz, rgb, base_z: float, max_height_above_base: float, report: InsertReport):
    """Drop non-finite and too-high points; return float64 x, y, z and the rgb rows kept."""
    report.n_points += len(xyz)
    # One isfinite over the row sum instead of three: NaN/inf in any coordinate propagates
    # (inf - inf = NaN). Only coordinates beyond ~1e38 could overflow the sum: absurd anyway.
    finite = np.isfinite(xyz[:, 0] + xyz[:, 1] + xyz[:, 2])
    z = xyz[:, 2]
    low = z <= base_z + max_height_above_base  # False for NaN, counted as non-finite below
    keep = finite & low
    report.n_nonfinite += int(len(xyz) - np.count_nonzero(finite))
    report.n_too_high += int(np.count_nonzero(finite & ~low))
    if not keep.all():
        xyz = xyz[keep]
        rgb = rgb[keep]
    return xyz[:, 0].astype(np.float64), xyz[:, 1].astype(np.float64), xyz[:, 2].astype(np.float64), rgb


class CellStatistics:
    """Running per-cell statistics of a grid of ``rows x cols`` cells: the maps' accumulator.

    ``data`` has shape (8, rows, cols): count, sum of r, g, b, mean height, M2 (sum of squared
    deviations from the mean), min and max height. Heights are stored minus ``z_offset`` so that
    float32 storage (used by the aggregated map to halve memory) keeps millimetres at any altitude.
    """

    def __init__(self, rows: int, cols: int, dtype=np.float64, z_offset: float = 0.0):
        self.rows, self.cols = int(rows), int(cols)
        self.dtype = np.dtype(dtype)
        self.z_offset = float(z_offset)
        self.data = np.empty((_N_STATS, self.rows, self.cols), dtype=self.dtype)
        self.clear()

    def clear(self) -> None:
        """Reset every cell to empty."""
        self.data[...] = _FILL.astype(self.dtype)[:, None, None]

    @property
    def n_cells(self) -> int:
        """Cells in the grid (rows x cols)."""
        return self.rows * self.cols

    def add(self, flat: np.ndarray, z: np.ndarray, rgb: np.ndarray) -> None:
        """Add points already inside the grid: flat cell index (int), height (float64), rgb uint8."""
        if flat.size == 0:
            return
        n = self.n_cells
        d = self.data.reshape(_N_STATS, n)
        zr = z - self.z_offset
        cnt_b = np.bincount(flat, minlength=n).astype(np.float64)
        # A cloud at 2 cm touches most cells of the map it covers, with about one point each: then
        # contiguous whole-array arithmetic beats gathering and scattering the touched cells.
        dense = flat.size * 16 > n
        if dense:
            cells = slice(None)
            nb = cnt_b
        else:
            cells = np.flatnonzero(cnt_b)
            nb = cnt_b[cells]
        sum_z = np.bincount(flat, weights=zr, minlength=n)
        mean_b_full = sum_z / np.maximum(cnt_b, 1.0)  # 0 in untouched cells, which get weight 0 below
        dev = zr - mean_b_full[flat]
        m2_b = np.bincount(flat, weights=dev * dev, minlength=n)[cells]
        mean_b = mean_b_full[cells]
        # Chan et al. parallel combination of (n_a, mean_a, M2_a) with the batch (n_b, mean_b, M2_b);
        # untouched cells have n_b = 0, hence frac_b = 0 and M2_b = 0: they do not change.
        na = d[_COUNT, cells].astype(np.float64, copy=False)
        mean_a = d[_MEAN, cells].astype(np.float64, copy=False)
        ntot = na + nb
        frac_b = nb / np.maximum(ntot, 1.0)
        delta = mean_b - mean_a
        d[_M2, cells] += m2_b + delta * delta * na * frac_b
        d[_MEAN, cells] += delta * frac_b
        d[_COUNT, cells] = ntot
        for row, ch in ((_SUM_R, 0), (_SUM_G, 1), (_SUM_B, 2)):
            d[row, cells] += np.bincount(flat, weights=rgb[:, ch], minlength=n)[cells]
        zs = zr.astype(self.dtype, copy=False)
        np.minimum.at(d[_MIN], flat, zs)
        np.maximum.at(d[_MAX], flat, zs)

    def clear_rows(self, rows) -> None:
        """Reset the given rows to empty (cells scrolled out of the map)."""
        self.data[:, rows, :] = _FILL.astype(self.dtype)[:, None, None]

    def clear_cols(self, cols) -> None:
        """Reset the given columns to empty (cells scrolled out of the map)."""
        self.data[:, :, cols] = _FILL.astype(self.dtype)[:, None, None]

    def layers(self, reference_z: float = 0.0, data: np.ndarray | None = None) -> dict:
        """The 8 map layers (see module doc), heights relative to ``reference_z``."""
        d = self.data if data is None else data
        count = d[_COUNT].astype(np.float64)
        known = count > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            inv = np.where(known, 1.0 / count, np.nan)
            off = self.z_offset - reference_z
            out = {
                "r": d[_SUM_R] * inv / 255.0,
                "g": d[_SUM_G] * inv / 255.0,
                "b": d[_SUM_B] * inv / 255.0,
                "height_min": np.where(known, d[_MIN] + off, np.nan),
                "height_max": np.where(known, d[_MAX] + off, np.nan),
                "height_mean": np.where(known, d[_MEAN] + off, np.nan),
                # M2 can come out a hair below 0 from float round-off; it is a sum of squares.
                "height_std": np.sqrt(np.maximum(d[_M2], 0.0) * inv),
                "unknown": (~known).astype(np.float32),
            }
        return {k: np.ascontiguousarray(out[k], dtype=np.float32) for k in LAYERS}


# ---------------------------------------------------------------------------------------------
# Local map
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LocalMapConfig:
    """Size, cell size and placement of the robot-centred local map (m)."""

    resolution: float = 0.02
    length_x: float = 12.0
    length_y: float = 12.0
    lookahead: float = 4.0  # map centre = robot + lookahead along the heading
    max_height_above_base: float = 2.0

    def __post_init__(self):
        for name in ("resolution", "length_x", "length_y"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"LocalMapConfig: {name} must be finite and > 0, got {v}")
        for name in ("lookahead", "max_height_above_base"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"LocalMapConfig: {name} must be finite, got {getattr(self, name)}")
        for name in ("length_x", "length_y"):
            cells = getattr(self, name) / self.resolution
            if abs(cells - round(cells)) > 1e-6 * max(1.0, cells):
                raise ValueError(
                    f"LocalMapConfig: {name} ({getattr(self, name)}) is not a whole number of cells of {self.resolution}"
                )

    @property
    def rows(self) -> int:
        """Cells along x."""
        return int(round(self.length_x / self.resolution))

    @property
    def cols(self) -> int:
        """Cells along y."""
        return int(round(self.length_y / self.resolution))

    @classmethod
    def from_dict(cls, d: dict) -> LocalMapConfig:
        """A config from a mapping of its fields; ValueError on unknown keys."""
        require_mapping(d, "LocalMapConfig.from_dict")
        reject_unknown_keys(d, cls.__dataclass_fields__, "LocalMapConfig.from_dict")
        return cls(**{k: float(v) for k, v in d.items()})


def _check_pose(x, y, yaw, z) -> tuple[float, float, float, float]:
    vals = tuple(float(v) for v in (x, y, yaw, z))
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"pose must be finite (x, y, yaw, z), got {vals}")
    return vals


class LocalMap:
    """Robot-centred scrolling local map. Call :meth:`insert` with each registered cloud and the
    robot pose (x, y, yaw, z in odom), then :meth:`layers`.

    Storage is a circular buffer (as grid_map's): logical cell (r, c) lives at storage cell
    ((r + off_r) mod rows, (c + off_c) mod cols). Scrolling changes the offsets and clears only
    the rows/columns that entered the map, so it costs O(cells scrolled in), not a copy of the
    whole map; :meth:`layers` unrolls the buffer into grid_map order.
    """

    def __init__(self, config: LocalMapConfig = LocalMapConfig()):
        self.config = config
        self.stats = CellStatistics(config.rows, config.cols, np.float64)
        self._off_r = 0
        self._off_c = 0
        # Integer lattice position of the map's (+x, +y) edge: edge = index * resolution. Keeping
        # integers means scrolling never accumulates float drift.
        self._edge_ix: int | None = None
        self._edge_iy: int | None = None
        self.pose: tuple[float, float, float, float] | None = None
        self.n_scrolls = 0

    @property
    def geometry(self) -> GridGeometry:
        """The map's grid at the current pose; RuntimeError before the first pose."""
        if self._edge_ix is None:
            raise RuntimeError("LocalMap: no pose yet; call set_pose or insert with a pose first")
        c = self.config
        return GridGeometry(
            c.resolution,
            c.rows,
            c.cols,
            self._edge_ix * c.resolution - 0.5 * c.rows * c.resolution,
            self._edge_iy * c.resolution - 0.5 * c.cols * c.resolution,
        )

    def set_pose(self, x: float, y: float, yaw: float, z: float = 0.0) -> tuple[int, int]:
        """Move the map with the robot; returns the (rows, cols) the contents scrolled by."""
        x, y, yaw, z = _check_pose(x, y, yaw, z)
        c = self.config
        cx = x + c.lookahead * math.cos(yaw)
        cy = y + c.lookahead * math.sin(yaw)
        ix = int(round(cx / c.resolution + 0.5 * c.rows))
        iy = int(round(cy / c.resolution + 0.5 * c.cols))
        self.pose = (x, y, yaw, z)
        if self._edge_ix is None:
            self._edge_ix, self._edge_iy = ix, iy
            return (0, 0)
        # Moving the +x edge by k cells moves every world cell k rows down (rows grow toward -x).
        drow, dcol = ix - self._edge_ix, iy - self._edge_iy
        if drow or dcol:
            self._scroll(drow, dcol)
            self._edge_ix, self._edge_iy = ix, iy
            self.n_scrolls += 1
        return (drow, dcol)

    def _scroll(self, drow: int, dcol: int) -> None:
        rows, cols = self.config.rows, self.config.cols
        if abs(drow) >= rows or abs(dcol) >= cols:
            self.stats.clear()
            self._off_r = self._off_c = 0
            return
        # A world cell keeps its storage cell: logical r becomes r + drow, so the offset drops by drow.
        self._off_r = (self._off_r - drow) % rows
        self._off_c = (self._off_c - dcol) % cols
        if drow:
            entered = np.arange(drow) if drow > 0 else np.arange(rows + drow, rows)
            self.stats.clear_rows((entered + self._off_r) % rows)
        if dcol:
            entered = np.arange(dcol) if dcol > 0 else np.arange(cols + dcol, cols)
            self.stats.clear_cols((entered + self._off_c) % cols)

    def insert(self, xyz, rgb, pose: Iterable[float] | None = None) -> InsertReport:
        """Add a cloud (odom-frame xyz float (N, 3), rgb uint8 (N, 3)); ``pose`` = (x, y, yaw, z)
        of the robot when the cloud was taken (scrolls the map there first)."""
        xyz, rgb = _validate_points(xyz, rgb)
        if pose is not None:
            self.set_pose(*pose)
        if self.pose is None:
            raise RuntimeError("LocalMap.insert: no pose yet; pass pose=(x, y, yaw, z)")
        report = InsertReport()
        x, y, z, rgb = _filter_points(xyz, rgb, self.pose[3], self.config.max_height_above_base, report)
        g = self.geometry
        res = g.resolution
        fr = (g.center_x + 0.5 * g.length_x - x) / res
        fc = (g.center_y + 0.5 * g.length_y - y) / res
        inside = (fr >= 0) & (fc >= 0) & (fr < g.rows) & (fc < g.cols)
        if not inside.all():
            fr, fc, z, rgb = fr[inside], fc[inside], z[inside], rgb[inside]
        report.n_outside += int(len(inside) - len(z))
        r = fr.astype(np.int64)  # >= 0 here, so truncation = floor
        c = fc.astype(np.int64)
        if self._off_r:
            r += self._off_r
            r[r >= g.rows] -= g.rows
        if self._off_c:
            c += self._off_c
            c[c >= g.cols] -= g.cols
        self.stats.add(r * g.cols + c, z, rgb)
        report.n_inserted += int(len(z))
        return report

    def layers(self, reference_z: float | None = None) -> dict:
        """The 8 layers, heights relative to ``reference_z`` (default: the robot's current z)."""
        if self.pose is None:
            raise RuntimeError("LocalMap.layers: no pose yet")
        stored = self.stats.layers(self.pose[3] if reference_z is None else float(reference_z))
        if self._off_r == 0 and self._off_c == 0:
            return stored
        return {k: np.roll(v, (-self._off_r, -self._off_c), axis=(0, 1)) for k, v in stored.items()}

    def counts(self) -> np.ndarray:
        """Points per cell (rows, cols) float32 in grid_map order, the layers' order: the weights
        :func:`hdif.sparse_fill.fill_sparse` fills empty cells with."""
        stored = self.stats.data[_COUNT].astype(np.float32)
        if self._off_r == 0 and self._off_c == 0:
            return stored
        return np.roll(stored, (-self._off_r, -self._off_c), axis=(0, 1))

    def clear(self) -> None:
        """Forget every point (the pose stays)."""
        self.stats.clear()


def far_view_config(
    base: LocalMapConfig, speed: float, horizon_s: float, behind_m: float = 2.0, margin_m: float = 1.0
) -> tuple:
    """The far view's map and inference window: ``(config, (along, across))``.

    The map reaches ``speed * horizon_s`` (the planner's rollouts) plus ``margin_m`` ahead of the
    robot and ``behind_m`` behind it, never less than ``base``. The local map is axis-aligned in
    odom while the robot may head anywhere, so it is square (as the paper's 12 x 12 m map is) and
    centred that far ahead; the model only needs the heading-aligned rectangle ``along`` (the
    map's length) x ``across`` (``base``'s width), which :class:`hdif.infer.CostmapPredictor`
    takes as ``view_size``. Resolution is kept (the model needs its training resolution). The
    margin is half the model's 2 m window: a cost needs its window in the map to be known."""
    for name, v in (("speed", speed), ("horizon_s", horizon_s), ("behind_m", behind_m), ("margin_m", margin_m)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"far_view_config: {name} must be finite and >= 0, got {v}")
    res = base.resolution
    want = behind_m + speed * horizon_s + margin_m
    if want <= base.length_x:
        return base, (base.length_x, base.length_y)
    length = math.ceil(want / res - 1e-9) * res
    cfg = LocalMapConfig(
        resolution=res,
        length_x=length,
        length_y=length,
        lookahead=0.5 * length - behind_m,
        max_height_above_base=base.max_height_above_base,
    )
    return cfg, (length, min(base.length_y, length))


# ---------------------------------------------------------------------------------------------
# Aggregated (tiled) map
# ---------------------------------------------------------------------------------------------


class AggregatedMap:
    """Unbounded map of square tiles on the shared lattice, allocated where points fall.

    Global cell (gr, gc) = (floor(-x / res), floor(-y / res)) so that a lattice-aligned
    GridGeometry with +x edge at ``ex * res`` has row = ex + gr (rows grow toward -x); tile
    (tr, tc) = (gr // tile_cells, gc // tile_cells). Stored as float32 with heights relative to
    the first cloud's base height (``z_offset``): 32 bytes per cell, 2 MiB per 256 x 256 tile.
    :meth:`restrict_to` limits allocation to tiles near a trajectory (data set building needs only
    the swath the patches are cut from).
    """

    def __init__(
        self, resolution: float = 0.02, tile_cells: int = 256, max_height_above_base: float = 2.0, dtype=np.float32
    ):
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"AggregatedMap: resolution must be finite and > 0, got {resolution}")
        if int(tile_cells) < 1:
            raise ValueError(f"AggregatedMap: tile_cells must be >= 1, got {tile_cells}")
        self.resolution = float(resolution)
        self.tile_cells = int(tile_cells)
        self.max_height_above_base = float(max_height_above_base)
        self.dtype = np.dtype(dtype)
        self.z_offset: float | None = None
        self.tiles: dict[tuple[int, int], CellStatistics] = {}
        self._allowed: set | None = None

    # --- construction --------------------------------------------------------------------------

    def restrict_to(self, xy, radius: float) -> None:
        """Only keep points in tiles within ``radius`` metres (square) of the given positions (K, 2)."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or not np.all(np.isfinite(xy)):
            raise ValueError(f"AggregatedMap.restrict_to: positions must be finite (K, 2), got {xy.shape}")
        if not (math.isfinite(radius) and radius >= 0):
            raise ValueError(f"AggregatedMap.restrict_to: radius must be >= 0, got {radius}")
        T, res = self.tile_cells, self.resolution
        # Rows grow toward -x: x + radius gives the smallest global row.
        r0 = np.floor(-(xy[:, 0] + radius) / res).astype(np.int64) // T
        r1 = np.floor(-(xy[:, 0] - radius) / res).astype(np.int64) // T
        c0 = np.floor(-(xy[:, 1] + radius) / res).astype(np.int64) // T
        c1 = np.floor(-(xy[:, 1] - radius) / res).astype(np.int64) // T
        allowed = set()
        for a, b, c, d in zip(r0, r1, c0, c1):
            for tr in range(a, b + 1):
                for tc in range(c, d + 1):
                    allowed.add((int(tr), int(tc)))
        self._allowed = allowed if self._allowed is None else (self._allowed | allowed)

    def insert(self, xyz, rgb, base_z: float) -> InsertReport:
        """Add an odom-frame cloud taken while the robot's base was at height ``base_z``."""
        xyz, rgb = _validate_points(xyz, rgb)
        base_z = float(base_z)
        if not math.isfinite(base_z):
            raise ValueError(f"AggregatedMap.insert: base_z must be finite, got {base_z}")
        if self.z_offset is None:
            self.z_offset = base_z
        report = InsertReport()
        x, y, z, rgb = _filter_points(xyz, rgb, base_z, self.max_height_above_base, report)
        if z.size == 0:
            return report
        T = self.tile_cells
        gr = np.floor(-x / self.resolution).astype(np.int64)
        gc = np.floor(-y / self.resolution).astype(np.int64)
        tr, tc = gr // T, gc // T
        tr0, tc0 = int(tr.min()), int(tc.min())
        span_c = int(tc.max()) - tc0 + 1
        key = (tr - tr0) * span_c + (tc - tc0)
        counts = np.bincount(key)
        touched = np.flatnonzero(counts)
        if len(touched) == 1:
            groups = [(int(touched[0]), slice(None))]
        else:
            order = np.argsort(key, kind="stable")
            ends = np.cumsum(counts[touched])
            groups = [(int(k), order[e - c : e]) for k, c, e in zip(touched, counts[touched], ends)]
        for k, sel in groups:
            tile_key = (tr0 + k // span_c, tc0 + k % span_c)
            if self._allowed is not None and tile_key not in self._allowed:
                report.n_outside += int(counts[k])
                continue
            tile = self.tiles.get(tile_key)
            if tile is None:
                tile = self.tiles[tile_key] = CellStatistics(T, T, self.dtype, self.z_offset)
            lr = gr[sel] - tile_key[0] * T
            lc = gc[sel] - tile_key[1] * T
            tile.add(lr * T + lc, z[sel], rgb[sel])
            report.n_inserted += int(counts[k])
        return report

    # --- reading -------------------------------------------------------------------------------

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the allocated tiles."""
        return sum(t.data.nbytes for t in self.tiles.values())

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) covered by allocated tiles."""
        if not self.tiles:
            raise ValueError("AggregatedMap.bounds: the map is empty")
        keys = np.array(list(self.tiles))
        T, res = self.tile_cells, self.resolution
        # global row gr covers x in (-(gr+1) res, -gr res]
        x_max = -keys[:, 0].min() * T * res
        x_min = -(keys[:, 0].max() + 1) * T * res
        y_max = -keys[:, 1].min() * T * res
        y_min = -(keys[:, 1].max() + 1) * T * res
        return float(x_min), float(x_max), float(y_min), float(y_max)

    def aligned_geometry(self, center_x: float, center_y: float, rows: int, cols: int) -> GridGeometry:
        """A window of rows x cols cells on this map's lattice, centred as close as possible to (x, y)."""
        res = self.resolution
        ex = round(center_x / res + 0.5 * rows)
        ey = round(center_y / res + 0.5 * cols)
        return GridGeometry(res, int(rows), int(cols), ex * res - 0.5 * rows * res, ey * res - 0.5 * cols * res)

    def window(self, geometry: GridGeometry, reference_z: float = 0.0) -> dict:
        """Layers of a lattice-aligned window (heights relative to ``reference_z``, absolute by default)."""
        res = self.resolution
        if abs(geometry.resolution - res) > 1e-12 * res:
            raise ValueError(f"AggregatedMap.window: resolution {geometry.resolution} != map resolution {res}")
        ex_f = (geometry.center_x + 0.5 * geometry.length_x) / res
        ey_f = (geometry.center_y + 0.5 * geometry.length_y) / res
        ex, ey = int(round(ex_f)), int(round(ey_f))
        if abs(ex_f - ex) > 1e-6 or abs(ey_f - ey) > 1e-6:
            raise ValueError("AggregatedMap.window: geometry is not aligned to the map lattice (use aligned_geometry)")
        rows, cols, T = geometry.rows, geometry.cols, self.tile_cells
        acc = CellStatistics(rows, cols, self.dtype, self.z_offset or 0.0)
        gr0, gc0 = -ex, -ey  # global row/col of window cell (0, 0)
        for tr in range(gr0 // T, (gr0 + rows - 1) // T + 1):
            for tc in range(gc0 // T, (gc0 + cols - 1) // T + 1):
                tile = self.tiles.get((tr, tc))
                if tile is None:
                    continue
                r_lo, r_hi = max(gr0, tr * T), min(gr0 + rows, (tr + 1) * T)
                c_lo, c_hi = max(gc0, tc * T), min(gc0 + cols, (tc + 1) * T)
                acc.data[:, r_lo - gr0 : r_hi - gr0, c_lo - gc0 : c_hi - gc0] = tile.data[
                    :, r_lo - tr * T : r_hi - tr * T, c_lo - tc * T : c_hi - tc * T
                ]
        return acc.layers(reference_z)
