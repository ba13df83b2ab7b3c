"""The procedural world: a lazily generated, tiled heightfield with terrain classes and objects.

The world is unbounded; square tiles (default 25.6 m at 0.1 m) are generated on first use from pure
functions of (world seed, coordinates), so they are seamless and memory stays bounded by an LRU of
``max_tiles`` tiles (26 bytes a node over nine layers: 1.7 MB each at the defaults, 110 MB for 64)
and the lookup windows (at most three mosaics of tiles, filled lazily, 34 bytes a node, in mappings
that are reused: :class:`WindowMemory`). Every layer
is stored at the tile's grid *nodes*; node (i, j) of tile (tx, ty) lies at (tx * T + i * res,
ty * T + j * res), and the last row/column duplicates the first of the next tile, so bilinear
interpolation never crosses a tile.

Layers: ``ground`` (hills + the lidar-visible part of the micro-relief, m), ``cls`` (ground class id),
``veg`` (compliant canopy height above ground, m), ``solid`` (rigid object height above ground, m),
``kind`` (object kind, terrain.KIND_*), and for the wheels ``hills`` (the large-scale heightfield)
and ``rmod`` (per-patch roughness multiplier).

Rasters exported for evaluation use :class:`hdif.grid.GridGeometry` (grid_map conventions).
"""

from __future__ import annotations

import mmap
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..grid import GridGeometry
from . import terrain
from .course import (
    AreaFeature,
    Course,
    PathFeature,
    dist_to_polyline,
    load_course,
    polygon_contains,
    resample,
    uniform_course,
)

# Per-class appearance tables: (colour, tint direction) and (brightness var, tint var, grain, amp).
_LOOK_RGB = (
    np.array([c.colour for c in terrain.GROUND_CLASSES], dtype=np.float64),
    np.array([c.tint_dir for c in terrain.GROUND_CLASSES], dtype=np.float64),
)
_LOOK = np.array([[c.brightness_var, c.tint_var, c.grain_m, c.grain_amp] for c in terrain.GROUND_CLASSES]).T
_LAYERS = ("ground", "cls", "veg", "solid", "kind", "hills", "rmod", "tint1", "tint2")
_CANOPY_FILL = np.array([c.canopy_fill for c in terrain.GROUND_CLASSES], dtype=np.float32)
# A window's layers: the tiles' own, then "top" (ground + solid) and "vfill" derived at fill time.
_WINDOW_LAYERS = (
    ("ground", np.float32),
    ("cls", np.uint8),
    ("veg", np.float32),
    ("solid", np.float32),
    ("kind", np.uint8),
    ("hills", np.float32),
    ("rmod", np.float32),
    ("tint1", np.float16),
    ("tint2", np.float16),
    ("top", np.float32),
    ("vfill", np.float32),
)


_ALIGN = 64  # bytes: each layer of a window's mapping starts on a cache line


def _window_bytes(shape) -> int:
    """Bytes of one mapping holding every window layer of ``shape``, each aligned to _ALIGN."""
    n = int(np.prod(shape))
    return sum(-(-n * np.dtype(dtype).itemsize // _ALIGN) * _ALIGN for _, dtype in _WINDOW_LAYERS)


def window_tiles_for_box(box_m: float, tile_size_m: float) -> int:
    """At most how many tiles a side of a window made by :meth:`World.window_for_box` spans for a box
    side up to ``box_m``, wherever the box lies: the window covers the box padded by half a tile
    on each end, and a span of L touches floor(L / T) + 1 tiles, one more when it does not start
    on a tile edge."""
    if not (box_m >= 0 and tile_size_m > 0):
        raise ValueError(f"window_tiles_for_box: need box_m >= 0 and tile_size_m > 0, got {box_m}, {tile_size_m}")
    span = box_m + tile_size_m  # half a tile of padding on each end
    return int(np.floor(span / tile_size_m)) + 2


def _private_mapping(nbytes: int) -> mmap.mmap:
    """A private anonymous mapping (what malloc uses for large blocks; it counts as anonymous
    memory in /proc/PID/smaps, where a shared one would count as the file /dev/zero)."""
    return mmap.mmap(-1, max(int(nbytes), 1), flags=mmap.MAP_PRIVATE)


def _layers_in(buf, shape) -> tuple[np.ndarray, dict]:
    """(base, {name: layer}): every window layer of ``shape`` as a view into ``buf``. The layers'
    views all have ``base`` as their numpy base, so a view anyone still holds keeps it alive."""
    base = np.frombuffer(buf, dtype=np.uint8, count=_window_bytes(shape))
    n = int(np.prod(shape))
    layers, off = {}, 0
    for name, dtype in _WINDOW_LAYERS:
        size = n * np.dtype(dtype).itemsize
        layers[name] = base[off : off + size].view(dtype).reshape(shape)
        off += -(-size // _ALIGN) * _ALIGN
    return base, layers


class WindowMemory:
    """The windows' memory: one anonymous mapping per window, kept and reused for later windows.

    Windows are large (6.5 MB a float32 layer for 5 x 5 tiles) and come and go as the vehicle
    moves. From malloc, after the first one was freed glibc's dynamic mmap threshold rose to their
    size and the next ones came from the heap, whose freed middle stays resident (sim_node's RSS
    crept about 100 MB above its working set). In mappings of their own, unmapped when dropped, the
    RSS still swung by a window or two (27-36 MB each on a lap) with how many were alive and
    filled, and every new window started as fresh zero pages (page faults). Here a mapping whose
    window is gone (a weak reference to its arrays' base tells) is zeroed and reused, so the
    windows' RSS settles at the high-water of the mappings kept (``pool`` of them, each sized for
    the largest window so far) and stays there. A reused window reads as zeros where it is not
    filled yet, as a fresh mapping does, so lookups are unchanged bit for bit.

    ``pool=0``: a fresh mapping per window, unmapped when it is dropped (the previous behaviour).

    Sized only for the largest window so far, a mapping's RSS still steps up when a window larger
    than any before it comes (a reused mapping is zeroed, so made resident, as far as the new
    window reaches; a too small one is replaced). :meth:`presize` (``size_bytes``) makes all
    ``pool`` mappings at once, that large, and writes them, so the windows' RSS is at its plateau
    from the first window on and no window up to that size changes it."""

    def __init__(self, pool: int, size_bytes: int = 0):
        if pool < 0:
            raise ValueError(f"WindowMemory: pool must be >= 0, got {pool}")
        self.pool = int(pool)
        self._kept: list = []  # [mmap, weakref to the base of the window using it, or None]
        self._largest = 0
        self.size_bytes = 0
        self.mapped = 0  # mappings made so far (a new window's memory that was not reused)
        self.presize(size_bytes)

    def presize(self, size_bytes: int) -> None:
        """Make every kept mapping ``size_bytes`` large (0: sized by the windows as they come) and
        resident now. Mappings already kept that are smaller are replaced when free."""
        if size_bytes < 0:
            raise ValueError(f"WindowMemory: size_bytes must be >= 0, got {size_bytes}")
        self.size_bytes = int(size_bytes)
        if self.size_bytes == 0 or self.pool == 0:
            return
        self._largest = max(self._largest, self.size_bytes)
        for e in [e for e in self._kept if len(e[0]) < self.size_bytes and (e[1] is None or e[1]() is None)]:
            self._kept.remove(e)
            try:
                e[0].close()
            except BufferError:  # still exported somewhere: unmapped when that goes
                pass
        while len(self._kept) < self.pool:
            m = _private_mapping(self.size_bytes)
            # Written, not only mapped: a page counts in the RSS from its first write, and the
            # point is that no later window adds to it.
            np.frombuffer(m, dtype=np.uint8)[:] = 0
            self._kept.append([m, None])
            self.mapped += 1

    def layers(self, shape) -> dict:
        """{name: array of ``shape``, all zero} for a new window."""
        need = _window_bytes(shape)
        self._largest = max(self._largest, need)
        if self.pool == 0:
            self.mapped += 1
            return _layers_in(_private_mapping(need), shape)[1]
        free = [e for e in self._kept if e[1] is None or e[1]() is None]
        fit = next((e for e in free if len(e[0]) >= need), None)
        if fit is None:
            if free:  # a free mapping too small for this window: replaced by one for the largest
                self._kept.remove(free[0])
                try:
                    free[0][0].close()
                except BufferError:  # still exported somewhere: unmapped when that goes
                    pass
            elif len(self._kept) >= self.pool:  # every kept mapping is in use: this one is not kept
                self.mapped += 1
                return _layers_in(_private_mapping(need), shape)[1]
            fit = [_private_mapping(self._largest), None]
            self._kept.append(fit)
            self.mapped += 1
        else:
            np.frombuffer(fit[0], dtype=np.uint8, count=need)[:] = 0
        base, layers = _layers_in(fit[0], shape)
        fit[1] = weakref.ref(base)
        return layers


@dataclass
class Tile:
    x0: float
    y0: float
    ground: np.ndarray  # float32 (n+1, n+1)
    cls: np.ndarray  # uint8
    veg: np.ndarray  # float32
    solid: np.ndarray  # float32
    kind: np.ndarray  # uint8
    hills: np.ndarray  # float32: the large-scale heightfield alone (smooth: bilinear is exact enough)
    rmod: np.ndarray  # float32: per-patch roughness multiplier of the node's class
    tint1: np.ndarray  # float16: per-patch brightness field in [-1, 1]
    tint2: np.ndarray  # float16: per-patch hue-shift field in [-1, 1]


@dataclass
class Objects:
    kind: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    radius: np.ndarray
    length: np.ndarray
    height: np.ndarray

    @staticmethod
    def empty():
        z = np.zeros(0)
        return Objects(np.zeros(0, dtype=np.uint8), z, z, z, z, z, z)

    @staticmethod
    def concat(items):
        items = [o for o in items if len(o.x)]
        if not items:
            return Objects.empty()
        return Objects(
            *[
                np.concatenate([getattr(o, f) for o in items])
                for f in ("kind", "x", "y", "yaw", "radius", "length", "height")
            ]
        )


class Window:
    """A mosaic of tiles covering a rectangle, for fast vectorised lookups (lidar, rasters)."""

    def __init__(self, x0, y0, res, layers, tile0=(0, 0), filled=None):
        self.x0 = x0
        self.y0 = y0
        self.res = res
        self.layers = layers
        self.shape = layers["ground"].shape
        self.tile0 = tile0  # (tx, ty) of the mosaic's first tile
        self.filled = filled  # bool per tile of the mosaic: copied in yet (World fills lazily)

    def _frac(self, x, y):
        fi = (np.asarray(x) - self.x0) / self.res
        fj = (np.asarray(y) - self.y0) / self.res
        return fi, fj

    def contains_box(self, x0, y0, x1, y1):
        return (
            x0 >= self.x0
            and y0 >= self.y0
            and x1 <= self.x0 + (self.shape[0] - 1) * self.res
            and y1 <= self.y0 + (self.shape[1] - 1) * self.res
        )

    def contains(self, x, y):
        fi, fj = self._frac(x, y)
        return (fi >= 0) & (fj >= 0) & (fi <= self.shape[0] - 1) & (fj <= self.shape[1] - 1)

    def bilinear(self, name, x, y):
        a = self.layers[name]
        fi, fj = self._frac(x, y)
        fi = np.clip(fi, 0, self.shape[0] - 1.000001)
        fj = np.clip(fj, 0, self.shape[1] - 1.000001)
        i = fi.astype(np.int64)
        j = fj.astype(np.int64)
        ti = fi - i
        tj = fj - j
        v00 = a[i, j]
        v10 = a[i + 1, j]
        v01 = a[i, j + 1]
        v11 = a[i + 1, j + 1]
        return (v00 + (v10 - v00) * ti) * (1 - tj) + (v01 + (v11 - v01) * ti) * tj

    def sample(self, x, y, nearest=(), bilinear=()):
        """Several layers at once from one index computation: {name: values}.

        Gathers use flat indices into the contiguous mosaic (np.take), much faster than 2-D
        fancy indexing on large index arrays. Node indices are formed in float64 (exact: far below
        2**53) and converted once; the interpolation runs in place, in the same operation order."""
        fi, fj = self._frac(x, y)
        ncol = self.shape[1]
        out = {}
        if nearest:
            # The nearest node on the world's lattice, then its index in this window: rounding
            # x / res (not (x - x0) / res) gives a point halfway between two nodes the same node
            # whatever window or tiling holds it (the window origin is itself a lattice node).
            i = np.rint(np.asarray(x) / self.res)
            i -= np.rint(self.x0 / self.res)
            np.clip(i, 0, self.shape[0] - 1, out=i)
            j = np.rint(np.asarray(y) / self.res)
            j -= np.rint(self.y0 / self.res)
            np.clip(j, 0, ncol - 1, out=j)
            i *= ncol
            i += j
            flat = i.astype(np.int64)
            for name in nearest:
                out[name] = np.take(self.layers[name].reshape(-1), flat)
        if bilinear:
            gi = np.clip(fi, 0, self.shape[0] - 1.000001)
            gj = np.clip(fj, 0, ncol - 1.000001)
            i = np.floor(gi)  # gi >= 0: the same as truncation to int
            j = np.floor(gj)
            ti = (gi - i).astype(np.float32)
            tj = (gj - j).astype(np.float32)
            i *= ncol
            i += j
            f00 = i.astype(np.int64)
            f10, f01 = f00 + ncol, f00 + 1
            f11 = f10 + 1
            one_tj = 1 - tj
            for name in bilinear:
                a = self.layers[name].reshape(-1)
                v00 = np.take(a, f00)
                v01 = np.take(a, f01)
                if a.dtype != np.float32:  # in place would round intermediates to the layer's dtype
                    v10, v11 = np.take(a, f10), np.take(a, f11)
                    out[name] = (v00 + (v10 - v00) * ti) * (1 - tj) + (v01 + (v11 - v01) * ti) * tj
                    continue
                lo = np.take(a, f10)
                lo -= v00
                lo *= ti
                lo += v00  # v00 + (v10 - v00) * ti
                hi = np.take(a, f11)
                hi -= v01
                hi *= ti
                hi += v01  # v01 + (v11 - v01) * ti
                lo *= one_tj
                hi *= tj
                lo += hi
                out[name] = lo
        return out

    def nearest(self, name, x, y):
        a = self.layers[name]
        fi, fj = self._frac(x, y)
        i = np.clip(np.rint(fi), 0, self.shape[0] - 1).astype(np.int64)
        j = np.clip(np.rint(fj), 0, self.shape[1] - 1).astype(np.int64)
        return a[i, j]


class World:
    """Seeded procedural terrain for a course. Build with :meth:`from_course` or :meth:`uniform`."""

    def __init__(
        self,
        course: Course,
        seed: int | None = None,
        tile_size_m: float = 25.6,
        resolution_m: float = 0.1,
        max_tiles: int = 64,
        window_pool: int = 4,
    ):
        if resolution_m <= 0 or tile_size_m <= 0:
            raise ValueError("World: tile_size_m and resolution_m must be > 0")
        n = int(round(tile_size_m / resolution_m))
        if abs(n * resolution_m - tile_size_m) > 1e-9 or n < 8:
            raise ValueError(
                f"World: tile_size_m {tile_size_m} must be a multiple (>= 8) of resolution_m {resolution_m}"
            )
        if max_tiles < 4:
            raise ValueError(f"World: max_tiles must be >= 4, got {max_tiles}")
        self.course = course
        self.seed = int(course.seed if seed is None else seed)
        if self.seed < 0:
            raise ValueError(f"World: seed must be >= 0, got {seed}")
        self.tile_size = float(tile_size_m)
        self.res = float(resolution_m)
        self.n = n
        self.max_tiles = int(max_tiles)
        self._tiles: OrderedDict = OrderedDict()
        self._objects: OrderedDict = OrderedDict()
        self._windows: OrderedDict = OrderedDict()
        self._upsample_cache = {}
        self._window = None
        # Three windows are cached (the lidar's, the wheels', a transition); one more may be held
        # by a caller (a lidar cast's columns) while the cache has moved on.
        self.window_memory = WindowMemory(window_pool)
        self.tiles_generated = 0
        self.waves = terrain.make_waves(self.seed)
        self.lidar_waves = self.waves.lidar_part()
        # Dense centreline samples of every path, for distance transforms in tiles.
        self._path_samples = {
            f.name: resample(f.points, 0.5 * self.res) for f in course.features if isinstance(f, PathFeature)
        }

    def presize_windows(self, boxes) -> int:
        """Size the window mappings (:meth:`WindowMemory.presize`) for the largest window that
        :meth:`window_for_box` makes for a box up to any of ``boxes`` [(side x, side y) m], wherever
        it lies; returns the bytes of a mapping."""
        size = 0
        for bx, by in boxes:
            a, b = window_tiles_for_box(bx, self.tile_size), window_tiles_for_box(by, self.tile_size)
            size = max(size, _window_bytes((a * self.n + 1, b * self.n + 1)))
        if size == 0:
            raise ValueError("World.presize_windows: no boxes")
        self.window_memory.presize(size)
        return size

    @property
    def tiles_cached(self) -> int:
        """Tiles in the LRU now (at most ``max_tiles``)."""
        return len(self._tiles)

    # ---- construction --------------------------------------------------------------------------

    @classmethod
    def from_course(cls, name_or_path, seed: int | None = None, **kw) -> World:
        """A world for a course in config/courses/ (by name) or a course YAML path."""
        return cls(load_course(name_or_path), seed, **kw)

    @classmethod
    def uniform(cls, class_name: str, seed: int = 0, length_m: float = 200.0, **kw) -> World:
        """One flat, obstacle-free ground class everywhere (speed sweeps, feel statistics)."""
        return cls(uniform_course(class_name, length_m, seed), seed, **kw)

    # ---- point-wise pure functions ------------------------------------------------------------

    def hills(self, x, y):
        if self.course.hill_amplitude == 0:
            return np.zeros(np.shape(x))
        return self.course.hill_amplitude * terrain.fbm(x, y, self.course.hill_wavelength, 3, self.seed + 11)

    def _grade_points(self, x, y):
        h = 1.0
        gx = (self.hills(x + h, y) - self.hills(x - h, y)) / (2 * h)
        gy = (self.hills(x, y + h) - self.hills(x, y - h)) / (2 * h)
        return np.hypot(gx, gy)

    def _feature_distance(self, f, x, y, max_dist=None):
        return dist_to_polyline(x, y, f.points, max_dist=f.reach + 1.0 if max_dist is None else max_dist)

    def classify(self, x, y) -> np.ndarray:
        """Ground class id at arbitrary points (exact distances; used for object placement)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        cls = np.full(x.shape, self.course.background, dtype=np.uint8)
        grade = None
        for f in self.course.features:
            if isinstance(f, PathFeature):
                d = self._feature_distance(f, x, y)
                core = d <= 0.5 * f.width
                cls[core] = f.cls
                if f.slope_cls is not None:
                    if grade is None:
                        grade = self._grade_points(x, y)
                    cls[core & (grade >= f.slope_min_grade)] = f.slope_cls
                if f.border_cls is not None:
                    cls[(~core) & (d <= f.reach)] = f.border_cls
            elif isinstance(f, AreaFeature):
                cls[polygon_contains(x, y, f.points)] = f.cls
            else:
                cls[np.hypot(x - f.center[0], y - f.center[1]) <= f.radius] = f.cls
        return cls

    def _inside_feature(self, f, x, y, margin=0.0):
        if isinstance(f, PathFeature):
            far = f.reach + float(np.max(margin, initial=0.0)) + 1.0
            return self._feature_distance(f, x, y, max_dist=far) <= f.reach + margin
        if isinstance(f, AreaFeature):
            inside = polygon_contains(x, y, f.points)
            if margin > 0:
                inside |= (
                    dist_to_polyline(x, y, np.vstack([f.points, f.points[:1]]), max_dist=float(np.max(margin)) + 1.0)
                    <= margin
                )
            return inside
        return np.hypot(x - f.center[0], y - f.center[1]) <= f.radius + margin

    # ---- objects --------------------------------------------------------------------------------

    def tile_objects(self, tx: int, ty: int) -> Objects:
        key = (tx, ty)
        if key in self._objects:
            self._objects.move_to_end(key)
            return self._objects[key]
        out = []
        T = self.tile_size
        for si, spec in enumerate(self.course.scatter):
            rng = np.random.default_rng([self.seed, 101, si, tx + 2**31, ty + 2**31])
            n = rng.poisson(spec.density_per_100m2 * T * T / 100.0)
            if n == 0:
                continue
            x = tx * T + rng.uniform(0, T, n)
            y = ty * T + rng.uniform(0, T, n)
            yaw = rng.uniform(0, np.pi, n)
            kind = terrain.OBJECT_KINDS[spec.kind]
            r_range, length_range, height_range = terrain.OBJECT_SIZES[kind]
            radius = rng.uniform(*r_range, n)
            length = rng.uniform(*length_range, n) if length_range else np.zeros(n)
            height = rng.uniform(*height_range, n) if height_range else 2 * radius  # lying: as thick as wide
            keep = np.ones(n, dtype=bool)
            if spec.within_classes:
                keep &= np.isin(self.classify(x, y), spec.within_classes)
            if spec.within_features:
                inside = np.zeros(n, dtype=bool)
                for name in spec.within_features:
                    inside |= self._inside_feature(self.course.feature(name), x, y)
                keep &= inside
            reach = radius + 0.5 * length
            for name in spec.clear_of:
                f = self.course.feature(name)
                keep &= self._clear(f, x, y, reach + spec.clearance_m)
            k = np.full(n, kind, dtype=np.uint8)
            out.append(Objects(k[keep], x[keep], y[keep], yaw[keep], radius[keep], length[keep], height[keep]))
        obj = Objects.concat(out)
        self._objects[key] = obj
        while len(self._objects) > 4 * self.max_tiles:
            self._objects.popitem(last=False)
        return obj

    def _clear(self, f, x, y, margin):
        return ~self._inside_feature(f, x, y, margin=margin)

    def _rasterise_objects(self, tx, ty, xs, ys):
        solid = np.zeros((self.n + 1, self.n + 1), dtype=np.float32)
        kind = np.zeros((self.n + 1, self.n + 1), dtype=np.uint8)
        objs = Objects.concat([self.tile_objects(tx + a, ty + b) for a in (-1, 0, 1) for b in (-1, 0, 1)])
        x0, y0 = tx * self.tile_size, ty * self.tile_size
        for o in range(len(objs.x)):
            ext = objs.radius[o] + 0.5 * objs.length[o]
            i0 = int(np.floor((objs.x[o] - ext - x0) / self.res))
            i1 = int(np.ceil((objs.x[o] + ext - x0) / self.res))
            j0 = int(np.floor((objs.y[o] - ext - y0) / self.res))
            j1 = int(np.ceil((objs.y[o] + ext - y0) / self.res))
            i0, j0 = max(i0, 0), max(j0, 0)
            i1, j1 = min(i1, self.n), min(j1, self.n)
            if i1 < i0 or j1 < j0:
                continue
            px = xs[i0 : i1 + 1, None] - objs.x[o]
            py = ys[None, j0 : j1 + 1] - objs.y[o]
            r = objs.radius[o]
            k = objs.kind[o]
            if objs.length[o] > 0:  # capsule lying on the ground
                c, s = np.cos(objs.yaw[o]), np.sin(objs.yaw[o])
                along = px * c + py * s
                across = -px * s + py * c
                half = 0.5 * objs.length[o]
                d = np.hypot(np.maximum(np.abs(along) - half, 0.0), across)
                h = np.where(d < r, r + np.sqrt(np.maximum(r * r - d * d, 0.0)), 0.0)
            elif k == terrain.KIND_TREE:
                h = np.where(px * px + py * py <= r * r, objs.height[o], 0.0)
            else:  # hemi-ellipsoid rock
                q = 1.0 - (px * px + py * py) / (r * r)
                h = np.where(q > 0, objs.height[o] * np.sqrt(np.maximum(q, 0.0)), 0.0)
            sub = solid[i0 : i1 + 1, j0 : j1 + 1]
            higher = h > sub
            sub[higher] = h[higher]
            kind[i0 : i1 + 1, j0 : j1 + 1][higher] = k
        return solid, kind

    # ---- tiles ----------------------------------------------------------------------------------

    def tile(self, tx: int, ty: int) -> Tile:
        key = (int(tx), int(ty))
        t = self._tiles.get(key)
        if t is not None:
            self._tiles.move_to_end(key)
            return t
        t = self._make_tile(*key)
        self._tiles[key] = t
        self.tiles_generated += 1
        while len(self._tiles) > self.max_tiles:
            self._tiles.popitem(last=False)
        return t

    def _path_distance_tile(self, f, x0, y0, n_nodes):
        """Distance (m) from each tile node to a path's centreline via a distance transform."""
        reach = f.reach + 2 * self.res
        pad = int(np.ceil(reach / self.res)) + 2
        s = self._path_samples[f.name]
        lo_x, lo_y = x0 - pad * self.res, y0 - pad * self.res
        size = n_nodes + 2 * pad
        ii = np.rint((s[:, 0] - lo_x) / self.res).astype(np.int64)
        jj = np.rint((s[:, 1] - lo_y) / self.res).astype(np.int64)
        ok = (ii >= 0) & (jj >= 0) & (ii < size) & (jj < size)
        if not ok.any():
            return None
        mask = np.ones((size, size), dtype=bool)
        mask[ii[ok], jj[ok]] = False
        d = ndimage.distance_transform_edt(mask, sampling=self.res)
        return d[pad : pad + n_nodes, pad : pad + n_nodes]

    def _smooth_field(self, fn, x0, y0):
        """A slowly varying field (features >= 3 m) evaluated on every 4th node and linearly
        upsampled: the coarse nodes sit on a global lattice, so tiles still agree on shared edges."""
        step = 4 if self.n % 4 == 0 else 1
        nc = self.n // step + 1
        cx = x0 + np.arange(nc) * step * self.res
        cy = y0 + np.arange(nc) * step * self.res
        CX, CY = np.meshgrid(cx, cy, indexing="ij")
        coarse = fn(CX, CY)
        if step == 1:
            return coarse
        W = self._upsample_matrix(nc, step)
        return W @ coarse @ W.T

    def _upsample_matrix(self, nc, step):
        key = (nc, step)
        W = self._upsample_cache.get(key)
        if W is None:
            n1 = (nc - 1) * step + 1
            W = np.zeros((n1, nc))
            f = np.arange(n1) / step
            i = np.minimum(np.floor(f).astype(int), nc - 2)
            t = f - i
            W[np.arange(n1), i] = 1 - t
            W[np.arange(n1), i + 1] = t
            self._upsample_cache[key] = W
        return W

    def _make_tile(self, tx, ty) -> Tile:
        n1 = self.n + 1
        x0, y0 = tx * self.tile_size, ty * self.tile_size
        xs = x0 + np.arange(n1) * self.res
        ys = y0 + np.arange(n1) * self.res
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        hills = self._smooth_field(self.hills, x0, y0)
        cls = np.full((n1, n1), self.course.background, dtype=np.uint8)
        grade = None
        for f in self.course.features:
            if isinstance(f, PathFeature):
                d = self._path_distance_tile(f, x0, y0, n1)
                if d is None:
                    continue
                core = d <= 0.5 * f.width
                cls[core] = f.cls
                if f.slope_cls is not None and core.any():
                    if grade is None:
                        gx, gy = np.gradient(hills, self.res)
                        grade = np.hypot(gx, gy)
                    cls[core & (grade >= f.slope_min_grade)] = f.slope_cls
                if f.border_cls is not None:
                    cls[(~core) & (d <= f.reach)] = f.border_cls
            elif isinstance(f, AreaFeature):
                lo = f.points.min(axis=0)
                hi = f.points.max(axis=0)
                if hi[0] < x0 or lo[0] > xs[-1] or hi[1] < y0 or lo[1] > ys[-1]:
                    continue
                cls[polygon_contains(X, Y, f.points)] = f.cls
            else:
                cls[np.hypot(X - f.center[0], Y - f.center[1]) <= f.radius] = f.cls
        relief = np.zeros((n1, n1))
        veg = np.zeros((n1, n1), dtype=np.float32)
        mod_noise = self._smooth_field(lambda a, b: terrain.value_noise(a, b, 7.0, self.seed + 23), x0, y0)
        rmod = np.empty((n1, n1), dtype=np.float32)
        veg_noise = None
        for c in np.unique(cls):
            m = cls == c
            var = terrain.GROUND_CLASSES[c].roughness_var
            rmod[m] = 1.0 + var * mod_noise[m]
            relief[m] = self.lidar_waves.eval_grid(xs, ys, int(c))[m] * rmod[m]
            vh = terrain.GROUND_CLASSES[c].veg_height_m
            if vh > 0:
                if veg_noise is None:
                    veg_noise = self._smooth_field(lambda a, b: terrain.value_noise(a, b, 3.0, self.seed + 31), x0, y0)
                veg[m] = vh * (1.0 + 0.25 * veg_noise[m])
        solid, kind = self._rasterise_objects(tx, ty, xs, ys)
        ground = (hills + relief).astype(np.float32)
        veg[solid > 0] = 0.0
        tint1 = self._smooth_field(self._tint1_fn, x0, y0).astype(np.float16)
        tint2 = self._smooth_field(self._tint2_fn, x0, y0).astype(np.float16)
        return Tile(x0, y0, ground, cls, veg, solid, kind, hills.astype(np.float32), rmod, tint1, tint2)

    def _tint1_fn(self, x, y):
        return terrain.value_noise(x, y, 9.0, self.seed + 41)

    def _tint2_fn(self, x, y):
        return terrain.value_noise(x, y, 13.0, self.seed + 43)

    def _smooth_points(self, fn, x, y):
        """The same upsampled field as :meth:`_smooth_field`, at arbitrary points."""
        step = (4 if self.n % 4 == 0 else 1) * self.res
        fx, fy = x / step, y / step
        ix, iy = np.floor(fx), np.floor(fy)
        tx, ty = fx - ix, fy - iy
        a, b = ix * step, iy * step
        v00, v10 = fn(a, b), fn(a + step, b)
        v01, v11 = fn(a, b + step), fn(a + step, b + step)
        return (v00 * (1 - tx) + v10 * tx) * (1 - ty) + (v01 * (1 - tx) + v11 * tx) * ty

    # ---- lookups --------------------------------------------------------------------------------

    def window(self, xmin, ymin, xmax, ymax, need=None) -> Window:
        """A mosaic of the tiles covering [xmin, xmax] x [ymin, ymax] (cached while unchanged).

        Tiles are copied in lazily: only those that ``need`` (a box, default the whole rectangle)
        touches now, the rest when a later box reaches them (:meth:`window_for_box`). Tiles agree
        exactly on their shared edge nodes, so the mosaic's values do not depend on fill order."""
        T = self.tile_size
        a0, a1 = int(np.floor(xmin / T)), int(np.floor(xmax / T))
        b0, b1 = int(np.floor(ymin / T)), int(np.floor(ymax / T))
        key = (a0, a1, b0, b1)
        w = self._windows.get(key)
        if w is not None:
            self._windows.move_to_end(key)
        else:
            n = self.n
            shape = ((a1 - a0 + 1) * n + 1, (b1 - b0 + 1) * n + 1)
            # The least recently used window goes before the new one is made, so that its memory
            # can be reused (the cache ends the same as evicting after the insertion).
            while len(self._windows) >= 3:  # the lidar's and the wheels' windows, plus a transition
                _, gone = self._windows.popitem(last=False)
                if self._window is gone:
                    self._window = None
                del gone
            layers = self.window_memory.layers(shape)
            w = Window(a0 * T, b0 * T, self.res, layers, (a0, b0), np.zeros((a1 - a0 + 1, b1 - b0 + 1), dtype=bool))
            self._windows[key] = w
        self._window = w
        self._fill(w, *((xmin, ymin, xmax, ymax) if need is None else need))
        return w

    def _fill(self, w: Window, x0, y0, x1, y1):
        """Copy into ``w`` the tiles that the box [x0, x1] x [y0, y1] touches and it lacks.

        The box is widened by one node first: a point within rounding of a tile's edge can index
        the neighbouring tile's first node (its tile from floor(x / T), its node from
        (x - x0) / res), and that node must be there."""
        x0, y0, x1, y1 = x0 - self.res, y0 - self.res, x1 + self.res, y1 + self.res
        T = self.tile_size
        a0, b0 = w.tile0
        na, nb = w.filled.shape
        i0, i1 = max(int(np.floor(x0 / T)) - a0, 0), min(int(np.floor(x1 / T)) - a0, na - 1)
        j0, j1 = max(int(np.floor(y0 / T)) - b0, 0), min(int(np.floor(y1 / T)) - b0, nb - 1)
        if w.filled[i0 : i1 + 1, j0 : j1 + 1].all():
            return
        n = self.n
        L = w.layers
        for a in range(i0, i1 + 1):
            for b in range(j0, j1 + 1):
                if w.filled[a, b]:
                    continue
                t = self.tile(a0 + a, b0 + b)
                blk = (slice(a * n, a * n + n + 1), slice(b * n, b * n + n + 1))
                for name in _LAYERS:
                    L[name][blk] = getattr(t, name)
                # The rigid surface the lidar hits, and the canopy depth it can reach into
                # (veg * canopy_fill of the node's class).
                np.add(t.ground, t.solid, out=L["top"][blk])
                np.multiply(t.veg, _CANOPY_FILL[np.minimum(t.cls, terrain.N_GROUND - 1)], out=L["vfill"][blk])
                w.filled[a, b] = True

    def around(self, x, y, radius) -> Window:
        return self.window(x - radius, y - radius, x + radius, y + radius)

    def lookup(self, x, y):
        """Nearest-node ground class, rigid height and object kind at points (any spread)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if x.size == 0:
            return np.zeros(x.shape, np.uint8), np.zeros(x.shape, np.float32), np.zeros(x.shape, np.uint8)
        d = self._window_for(x, y).sample(x, y, nearest=("cls", "solid", "kind"))
        return d["cls"], d["solid"], d["kind"]

    def _window_for(self, x, y) -> Window:
        return self.window_for_box(float(x.min()), float(y.min()), float(x.max()), float(y.max()))

    def window_for_box(self, x0, y0, x1, y1) -> Window:
        """A cached window holding the box, or a new one padded by half a tile on every side so
        that the next boxes nearby (the moving vehicle's) still fit in it. Either way only the
        tiles the box itself touches are generated and copied in."""
        # No loop variable left holding a cached window: the one evicted next must be free to reuse.
        w = next((w for w in reversed(self._windows.values()) if w.contains_box(x0, y0, x1, y1)), None)
        if w is not None:
            self._window = w
            self._fill(w, x0, y0, x1, y1)
            return w
        # Pad to whole neighbouring tiles so the next few lookups around here hit this window.
        pad = 0.5 * self.tile_size
        return self.window(x0 - pad, y0 - pad, x1 + pad, y1 + pad, need=(x0, y0, x1, y1))

    def ground_height(self, x, y):
        """Heightfield as the lidar sees it (bilinear)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return self._window_for(x, y).bilinear("ground", x, y)

    def road_height(self, x, y, waves: terrain.WaveSet | None = None):
        """What a wheel rolls on: hills + full micro-relief (tyre-filtered waves) + debris.

        Rigid obstacles are not ridden over (the vehicle stops against them), so they add nothing.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        d = self._window_for(x, y).sample(x, y, nearest=("cls", "solid", "kind", "rmod"), bilinear=("hills",))
        cls, solid, kind = d["cls"], d["solid"], d["kind"]
        ws = self.waves if waves is None else waves
        relief = ws.eval(x, y, cls).reshape(x.shape) * d["rmod"]
        debris = np.where((kind == terrain.KIND_DEBRIS_ROCK) | (kind == terrain.KIND_BRANCH), solid, 0.0)
        return d["hills"] + relief + debris, cls, solid, kind

    def colour(self, x, y, cls, kind, on_canopy, tints=None):
        """RGB (float 0..255) of surface points: ground texture, canopy or object. ``tints``: the
        (tint1, tint2) layers already looked up at the points (else evaluated here, same field)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        cls = np.minimum(np.asarray(cls), terrain.N_GROUND - 1)
        base, tdir = _LOOK_RGB[0][cls], _LOOK_RGB[1][cls]
        bvar, tvar, gper, gamp = _LOOK[0][cls], _LOOK[1][cls], _LOOK[2][cls], _LOOK[3][cls]
        if tints is None:
            t1, t2 = self._smooth_points(self._tint1_fn, x, y), self._smooth_points(self._tint2_fn, x, y)
        else:
            t1, t2 = (np.asarray(t, dtype=np.float64) for t in tints)
        # Canopy and the ground beneath it have unrelated grain (different seeds).
        gx, gy = x / gper, y / gper
        g = terrain.grain(gx, gy, 1.0, self.seed + 47)
        canopy = np.asarray(on_canopy, dtype=bool)
        if canopy.any():
            g[canopy] = terrain.grain(gx[canopy], gy[canopy], 1.0, self.seed + 49)
        bright = 1.0 + bvar * t1 + gamp * g
        rgb = base * bright[:, None] + tdir * (tvar * t2)[:, None]
        kind = np.asarray(kind)
        obj = kind != terrain.KIND_NONE
        if obj.any():
            og = terrain.grain(x[obj], y[obj], 0.1, self.seed + 53)
            rgb[obj] = terrain.OBJECT_COLOURS[kind[obj]] * (1.0 + 0.12 * og)[:, None]
        return np.clip(rgb, 0, 255)

    # ---- evaluation rasters (grid_map conventions) -------------------------------------------

    def _raster_points(self, geometry: GridGeometry):
        r, c = np.meshgrid(np.arange(geometry.rows), np.arange(geometry.cols), indexing="ij")
        return geometry.position(r, c)

    def class_raster(self, geometry: GridGeometry) -> np.ndarray:
        """Ground-truth class per cell (terrain.CLASS_NAMES; objects override the ground)."""
        x, y = self._raster_points(geometry)
        w = self.window(float(x.min()), float(y.min()), float(x.max()), float(y.max()))
        cls = w.nearest("cls", x, y).astype(np.uint8)
        kind = w.nearest("kind", x, y)
        cls[np.isin(kind, (terrain.KIND_DEBRIS_ROCK, terrain.KIND_BRANCH))] = terrain.DEBRIS_ID
        cls[np.isin(kind, terrain.RIGID_KINDS)] = terrain.OBSTACLE_ID
        return cls

    def class_map_around(self, x: float, y: float, length_m: float = 12.0, resolution_m: float = 0.1):
        """(GridGeometry, class raster) of a square centred at (x, y): evaluation ground truth."""
        n = int(round(length_m / resolution_m))
        if n < 1:
            raise ValueError(f"class_map_around: length_m {length_m} below one cell of {resolution_m}")
        g = GridGeometry(resolution_m, n, n, float(x), float(y))
        return g, self.class_raster(g)

    def height_raster(self, geometry: GridGeometry) -> np.ndarray:
        """Top of the rigid surface (ground + objects) per cell, m."""
        x, y = self._raster_points(geometry)
        w = self.window(float(x.min()), float(y.min()), float(x.max()), float(y.max()))
        return (w.bilinear("ground", x, y) + w.nearest("solid", x, y)).astype(np.float32)
