"""Courses as data: a YAML file describes the layout, the route and its waypoints.

Schema (every key is checked; an unknown key, a wrong type or an unknown class fails fast with a
message naming the file and the offending entry)::

    name: blue                       # must match the file name
    description: free text
    seed: 3                          # default world seed (World.from_course may override it)
    background: tall_vegetation      # ground class everywhere no feature covers
    hills: {amplitude_m: 8.0, wavelength_m: 220.0}     # optional, default flat
    features:                        # painted in order, later over earlier
      - {type: path, name: trail, class: fine_gravel, width_m: 4.0, smooth: 3,
         points: [[0, 0], [100, 20], ...],
         border: {class: fine_gravel, width_m: 1.5},            # optional strip on both sides
         on_slope: {class: cobbles, min_grade: 0.06}}           # optional: class where steep
      - {type: area, name: patch, class: short_grass, points: [[x, y], ...]}   # polygon
      - {type: circle, class: concrete, center: [x, y], radius_m: 5}
    scatter:                         # objects: debris, branch, rock, tree, log, stone
      - {kind: tree, density_per_100m2: 0.6, within_classes: [tall_vegetation],
         within_features: [..], clear_of: [trail], clearance_m: 2.0}
    route: {feature: trail}          # or {points: [[x, y], ...]} (a polyline, not smoothed)
    waypoint_spacing_m: 50           # optional, default 50

Units are metres in the world (= odom) frame, x east, y north.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from hdif.config import config_dir
from hdif.strict_keys import reject_unknown_keys, require_mapping

from . import terrain


def course_dir() -> Path:
    """config/courses of the package (source tree or install share: hdif.config)."""
    return config_dir("courses")


class CourseError(ValueError):
    """A course that cannot be loaded: unknown name, malformed YAML or an invalid entry."""


@dataclass(frozen=True)
class PathFeature:
    """A road or trail: a smoothed centre line with a width, optional border and slope class."""

    name: str
    cls: int
    width: float
    points: np.ndarray  # smoothed centreline (M, 2)
    border_cls: int | None = None
    border_width: float = 0.0
    slope_cls: int | None = None
    slope_min_grade: float = 0.0

    @property
    def reach(self) -> float:
        """Distance from the centre line to the outer edge of the border (m)."""
        return 0.5 * self.width + self.border_width


@dataclass(frozen=True)
class AreaFeature:
    """A polygon of one ground class."""

    name: str
    cls: int
    points: np.ndarray  # polygon (M, 2)


@dataclass(frozen=True)
class CircleFeature:
    """A disc of one ground class."""

    name: str
    cls: int
    center: tuple
    radius: float


@dataclass(frozen=True)
class ScatterSpec:
    """Objects of one kind scattered at a density, limited to classes or features and kept clear of others."""

    kind: str
    density_per_100m2: float
    within_classes: tuple = ()
    within_features: tuple = ()
    clear_of: tuple = ()
    clearance_m: float = 1.0


@dataclass(frozen=True)
class Course:
    """A proving-ground course: background, hills, features, scattered objects and the route to drive."""

    name: str
    description: str
    seed: int
    background: int
    hill_amplitude: float
    hill_wavelength: float
    features: tuple
    scatter: tuple
    route: np.ndarray  # (M, 2) polyline the safety driver and the scorer follow
    waypoints: np.ndarray  # (W, 2) every waypoint_spacing along the route, incl. both ends
    waypoint_spacing: float
    source: str = ""

    @property
    def start_pose(self) -> tuple:
        """(x, y, yaw) at the route's start, facing along its first segment."""
        d = self.route[1] - self.route[0]
        return float(self.route[0, 0]), float(self.route[0, 1]), float(np.arctan2(d[1], d[0]))

    @property
    def goal(self) -> np.ndarray:
        """The route's last point."""
        return self.route[-1]

    @property
    def length(self) -> float:
        """Length of the route (m)."""
        return float(np.sum(np.linalg.norm(np.diff(self.route, axis=0), axis=1)))

    def feature(self, name: str):
        """The feature called ``name``; KeyError if there is none."""
        for f in self.features:
            if f.name == name:
                return f
        raise KeyError(name)

    def bounds(self, margin: float = 20.0) -> tuple:
        """(x_min, x_max, y_min, y_max) of the route and features, widened by ``margin``."""
        pts = [self.route]
        for f in self.features:
            if isinstance(f, (PathFeature, AreaFeature)):
                pts.append(f.points)
            else:
                c = np.asarray(f.center)
                pts.append(np.array([c - f.radius, c + f.radius]))
        p = np.concatenate(pts)
        lo = p.min(axis=0) - margin
        hi = p.max(axis=0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


# ---------------------------------------------------------------------------------------------
# Geometry helpers
# ---------------------------------------------------------------------------------------------


def chaikin(points: np.ndarray, iterations: int) -> np.ndarray:
    """Corner cutting (keeps the end points): smooth trails from a few control points."""
    p = np.asarray(points, dtype=np.float64)
    for _ in range(iterations):
        if len(p) < 3:
            break
        q = 0.75 * p[:-1] + 0.25 * p[1:]
        r = 0.25 * p[:-1] + 0.75 * p[1:]
        mid = np.empty((2 * (len(p) - 1), 2))
        mid[0::2] = q
        mid[1::2] = r
        p = np.concatenate([p[:1], mid[1:-1], p[-1:]])
    return p


def resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres of arc length along a polyline, both ends included."""
    p = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    si = np.arange(0.0, total, spacing)
    if len(si) > 1 and total - si[-1] < 0.01 * spacing:  # avoid a near-duplicate end point
        si = si[:-1]
    si = np.concatenate([si, [total]])
    return np.stack([np.interp(si, s, p[:, 0]), np.interp(si, s, p[:, 1])], axis=1)


def dist_to_polyline(x, y, pts: np.ndarray, chunk: int = 64, max_dist: float | None = None) -> np.ndarray:
    """Euclidean distance of points (any shape) to a polyline, chunked over segments.

    With ``max_dist``, segments farther than that from the points' bounding box are skipped, so
    distances beyond ``max_dist`` may come back larger than the truth (inf when nothing is near):
    for threshold tests on long routes."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    shape = x.shape
    px = x.ravel()[:, None]
    py = y.ravel()[:, None]
    best = np.full(px.shape[0], np.inf)
    a = pts[:-1]
    b = pts[1:]
    if max_dist is not None and len(a) > chunk and px.size:
        lo_x, hi_x = px.min() - max_dist, px.max() + max_dist
        lo_y, hi_y = py.min() - max_dist, py.max() + max_dist
        near = (
            (np.maximum(a[:, 0], b[:, 0]) >= lo_x)
            & (np.minimum(a[:, 0], b[:, 0]) <= hi_x)
            & (np.maximum(a[:, 1], b[:, 1]) >= lo_y)
            & (np.minimum(a[:, 1], b[:, 1]) <= hi_y)
        )
        a, b = a[near], b[near]
    for i in range(0, len(a), chunk):
        ax, ay = a[i : i + chunk, 0], a[i : i + chunk, 1]
        dx, dy = b[i : i + chunk, 0] - ax, b[i : i + chunk, 1] - ay
        L2 = np.maximum(dx * dx + dy * dy, 1e-12)
        t = np.clip(((px - ax) * dx + (py - ay) * dy) / L2, 0.0, 1.0)
        ex = px - (ax + t * dx)
        ey = py - (ay + t * dy)
        best = np.minimum(best, np.min(ex * ex + ey * ey, axis=1))
    return np.sqrt(best).reshape(shape)


def project_to_polyline(p, pts: np.ndarray):
    """Closest point on a polyline to p: (arc length s, lateral distance, segment index)."""
    a = pts[:-1]
    d = pts[1:] - a
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-12)
    t = np.clip(np.sum((p - a) * d, axis=1) / L2, 0.0, 1.0)
    q = a + t[:, None] * d
    dist = np.linalg.norm(p - q, axis=1)
    i = int(np.argmin(dist))
    seglen = np.sqrt(L2)
    s = float(np.sum(seglen[:i]) + t[i] * seglen[i])
    return s, float(dist[i]), i


def point_at(pts: np.ndarray, s: float):
    """Position and heading at arc length s along a polyline (clamped to its ends)."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cs = np.concatenate([[0.0], np.cumsum(seg)])
    s = float(np.clip(s, 0.0, cs[-1]))
    i = int(np.clip(np.searchsorted(cs, s, side="right") - 1, 0, len(seg) - 1))
    t = (s - cs[i]) / max(seg[i], 1e-12)
    p = pts[i] + t * (pts[i + 1] - pts[i])
    d = pts[i + 1] - pts[i]
    return p, float(np.arctan2(d[1], d[0]))


def polygon_contains(x, y, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule, vectorised over points (and looped over the polygon's few edges)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    inside = np.zeros(x.shape, dtype=bool)
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < xint)
    return inside


# ---------------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------------

_TOP_KEYS = {"name", "description", "seed", "background", "hills", "features", "scatter", "route", "waypoint_spacing_m"}
_FEATURE_KEYS = {
    "path": {"type", "name", "class", "width_m", "points", "smooth", "border", "on_slope"},
    "area": {"type", "name", "class", "points"},
    "circle": {"type", "name", "class", "center", "radius_m"},
}
_SCATTER_KEYS = {"kind", "density_per_100m2", "within_classes", "within_features", "clear_of", "clearance_m"}


def available_courses() -> list:
    """Names of the shipped courses."""
    return sorted(p.stem for p in course_dir().glob("*.yaml"))


def resolve_course_path(name_or_path) -> Path:
    """The YAML file of a course name or path; CourseError if it does not exist."""
    s = str(name_or_path)
    if s.endswith((".yaml", ".yml")) or os.sep in s:
        p = Path(s)
        if not p.is_file():
            raise CourseError(f"course file not found: {p}")
        return p
    p = course_dir() / f"{s}.yaml"
    if not p.is_file():
        raise CourseError(f"unknown course {s!r}; known courses: {', '.join(available_courses())}")
    return p


def load_course(name_or_path) -> Course:
    """Read and parse a course by name or path; CourseError naming the problem."""
    path = resolve_course_path(name_or_path)
    try:
        text = path.read_text()
    except OSError as e:
        raise CourseError(f"course {path}: cannot read: {e}") from None
    return parse_course(text, source=str(path))


class _Checker:
    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, msg: str):
        """Raise CourseError for ``where``."""
        raise CourseError(f"course {self.source}: {where}: {msg}")

    def keys(self, d, allowed, where):
        """CourseError unless ``d`` is a mapping of allowed keys."""
        require_mapping(d, f"course {self.source}: {where}", CourseError)
        reject_unknown_keys(d, allowed, f"course {self.source}: {where}", CourseError)

    def number(self, v, where, lo=None, hi=None, positive=False):
        """``v`` as a float, checked finite and within the bounds given."""
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            self.fail(where, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            self.fail(where, f"must be > 0, got {v!r}")
        if lo is not None and v < lo:
            self.fail(where, f"must be >= {lo}, got {v!r}")
        if hi is not None and v > hi:
            self.fail(where, f"must be <= {hi}, got {v!r}")
        return float(v)

    def cls(self, v, where):
        """The id of a terrain class name."""
        if not isinstance(v, str) or v not in terrain.CLASS_IDS:
            self.fail(where, f"unknown terrain class {v!r}; known: {', '.join(terrain.CLASS_IDS)}")
        return terrain.CLASS_IDS[v]

    def points(self, v, where, min_n=2):
        """A list of at least ``min_n`` finite [x, y] pairs as an (N, 2) array."""
        ok = (
            isinstance(v, list)
            and len(v) >= min_n
            and all(
                isinstance(p, list)
                and len(p) == 2
                and all(isinstance(c, (int, float)) and not isinstance(c, bool) and np.isfinite(c) for c in p)
                for p in v
            )
        )
        if not ok:
            self.fail(where, f"expected a list of at least {min_n} [x, y] pairs of finite numbers")
        return np.asarray(v, dtype=np.float64)


def _load_course_doc(text: str, source: str) -> dict:
    """The YAML's top-level mapping; :class:`CourseError` naming the line of a syntax error."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise CourseError(f"course {source}: malformed YAML{at}: {getattr(e, 'problem', e)}") from None
    if not isinstance(doc, dict):
        raise CourseError(f"course {source}: expected a mapping at the top level, got {type(doc).__name__}")
    return doc


def _parse_header(ck: _Checker, doc: dict, source: str):
    """(name, seed, background class, hill amplitude, hill wavelength) of the top level."""
    ck.keys(doc, _TOP_KEYS, "top level")
    for req in ("name", "background", "route"):
        if req not in doc:
            ck.fail("top level", f"missing required key {req!r}")
    name = doc["name"]
    if not isinstance(name, str) or not name:
        ck.fail("name", f"expected a non-empty string, got {name!r}")
    stem = Path(source).stem
    if source.endswith((".yaml", ".yml")) and stem != name:
        ck.fail("name", f"{name!r} does not match the file name {stem!r}")
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        ck.fail("seed", f"expected a non-negative integer, got {seed!r}")
    background = ck.cls(doc["background"], "background")
    hills = doc.get("hills") or {}
    ck.keys(hills, {"amplitude_m", "wavelength_m"}, "hills")
    hill_amp = ck.number(hills.get("amplitude_m", 0.0), "hills.amplitude_m", lo=0.0, hi=100.0)
    hill_wl = ck.number(hills.get("wavelength_m", 200.0), "hills.wavelength_m", positive=True)
    return name, seed, background, hill_amp, hill_wl


def _parse_path_feature(ck: _Checker, f: dict, where: str, fname: str, cls: int) -> PathFeature:
    width = ck.number(f.get("width_m"), where + ".width_m", positive=True)
    pts = ck.points(f.get("points"), where + ".points")
    smooth = f.get("smooth", 3)
    if isinstance(smooth, bool) or not isinstance(smooth, int) or not 0 <= smooth <= 8:
        ck.fail(where + ".smooth", f"expected an integer 0..8, got {smooth!r}")
    centre = resample(chaikin(pts, smooth), 1.0)
    bcls, bw, scls, sg = None, 0.0, None, 0.0
    if "border" in f:
        b = f["border"]
        ck.keys(b, {"class", "width_m"}, where + ".border")
        bcls = ck.cls(b.get("class"), where + ".border.class")
        bw = ck.number(b.get("width_m"), where + ".border.width_m", positive=True)
    if "on_slope" in f:
        s = f["on_slope"]
        ck.keys(s, {"class", "min_grade"}, where + ".on_slope")
        scls = ck.cls(s.get("class"), where + ".on_slope.class")
        sg = ck.number(s.get("min_grade"), where + ".on_slope.min_grade", positive=True)
    return PathFeature(fname, cls, width, centre, bcls, bw, scls, sg)


def _parse_features(ck: _Checker, feats) -> tuple[list, set]:
    """The ``features`` list (paths, areas, circles) and the set of their names."""
    if not isinstance(feats, list):
        ck.fail("features", "expected a list")
    features = []
    names = set()
    for i, f in enumerate(feats):
        where = f"features[{i}]"
        if not isinstance(f, dict) or f.get("type") not in _FEATURE_KEYS:
            ck.fail(
                where + ".type",
                f"expected one of {sorted(_FEATURE_KEYS)}, got {f.get('type') if isinstance(f, dict) else f!r}",
            )
        ck.keys(f, _FEATURE_KEYS[f["type"]], where)
        fname = f.get("name", f"{f['type']}{i}")
        if not isinstance(fname, str) or fname in names:
            ck.fail(where + ".name", f"expected a unique string, got {fname!r}")
        names.add(fname)
        if "class" not in f:
            ck.fail(where, "missing required key 'class'")
        cls = ck.cls(f["class"], where + ".class")
        if f["type"] == "path":
            features.append(_parse_path_feature(ck, f, where, fname, cls))
        elif f["type"] == "area":
            pts = ck.points(f.get("points"), where + ".points", min_n=3)
            features.append(AreaFeature(fname, cls, pts))
        else:
            c = ck.points([f.get("center")], where + ".center", min_n=1)[0]
            r = ck.number(f.get("radius_m"), where + ".radius_m", positive=True)
            features.append(CircleFeature(fname, cls, (float(c[0]), float(c[1])), r))
    return features, names


def _parse_scatter(ck: _Checker, scat, names: set) -> list:
    """The ``scatter`` list: object kinds, densities and where they may stand."""
    if not isinstance(scat, list):
        ck.fail("scatter", "expected a list")
    scatter = []
    for i, s in enumerate(scat):
        where = f"scatter[{i}]"
        ck.keys(s, _SCATTER_KEYS, where)
        kind = s.get("kind")
        if kind not in terrain.OBJECT_KINDS:
            ck.fail(where + ".kind", f"unknown object kind {kind!r}; known: {', '.join(terrain.OBJECT_KINDS)}")
        dens = ck.number(s.get("density_per_100m2"), where + ".density_per_100m2", lo=0.0, hi=50.0)
        wc = s.get("within_classes", [])
        if not isinstance(wc, list):
            ck.fail(where + ".within_classes", "expected a list of class names")
        wc = tuple(ck.cls(c, where + ".within_classes") for c in wc)
        lists = {}
        for key in ("within_features", "clear_of"):
            v = s.get(key, [])
            if not isinstance(v, list) or any(n not in names for n in v):
                ck.fail(where + "." + key, f"expected a list of feature names from {sorted(names)}, got {v!r}")
            lists[key] = tuple(v)
        clr = ck.number(s.get("clearance_m", 1.0), where + ".clearance_m", lo=0.0)
        scatter.append(ScatterSpec(kind, dens, wc, lists["within_features"], lists["clear_of"], clr))
    return scatter


def _parse_route(ck: _Checker, doc: dict, features: list):
    """(route resampled at 1 m, waypoints, waypoint spacing): a path feature's centre line or points."""
    r = doc["route"]
    ck.keys(r, {"feature", "points"}, "route")
    if ("feature" in r) == ("points" in r):
        ck.fail("route", "give exactly one of 'feature' (a path feature's name) or 'points'")
    if "feature" in r:
        match = [f for f in features if f.name == r["feature"] and isinstance(f, PathFeature)]
        if not match:
            ck.fail("route.feature", f"no path feature named {r['feature']!r}")
        route = match[0].points
    else:
        route = resample(ck.points(r["points"], "route.points"), 1.0)
    spacing = ck.number(doc.get("waypoint_spacing_m", 50.0), "waypoint_spacing_m", positive=True)
    if len(route) < 2 or np.sum(np.linalg.norm(np.diff(route, axis=0), axis=1)) < 1.0:
        ck.fail("route", "shorter than 1 m")
    return route, resample(route, spacing), spacing


def parse_course(text: str, source: str = "<string>") -> Course:
    """A course from its YAML text; :class:`CourseError` naming the first problem (``source`` in the message)."""
    ck = _Checker(source)
    doc = _load_course_doc(text, source)
    name, seed, background, hill_amp, hill_wl = _parse_header(ck, doc, source)
    features, names = _parse_features(ck, doc.get("features") or [])
    scatter = _parse_scatter(ck, doc.get("scatter") or [], names)
    route, waypoints, spacing = _parse_route(ck, doc, features)
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        ck.fail("description", "expected a string")
    return Course(
        name,
        desc,
        seed,
        background,
        hill_amp,
        hill_wl,
        tuple(features),
        tuple(scatter),
        route,
        waypoints,
        spacing,
        source,
    )


def uniform_course(class_name: str, length_m: float = 200.0, seed: int = 0) -> Course:
    """A flat, obstacle-free world of one ground class with a straight route along +x."""
    cid = terrain.class_id(class_name)
    route = resample(np.array([[0.0, 0.0], [float(length_m), 0.0]]), 1.0)
    return Course(
        f"uniform_{class_name}",
        f"uniform {class_name}",
        seed,
        cid,
        0.0,
        200.0,
        (),
        (),
        route,
        resample(route, 50.0),
        50.0,
        "<uniform>",
    )
