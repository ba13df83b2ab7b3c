"""Screenshots of an X display as RGB arrays, and what rviz's displays look like in one.

Xvfb's ``-fbdir DIR`` keeps its screen as an XWD file (``DIR/Xvfb_screen0``), so a screenshot is
a read of that file: no X client library, no ImageMagick. ``read_xwd`` decodes the ZPixmap
TrueColor images Xvfb writes (X11's XWDFile.h layout: a big-endian header of 25 CARD32, the
window name, a colour map of 12-byte entries, then the pixels in the header's byte order).

The colour tests below, and ``rviz_costmap_and_plan`` built on them, are what
``test/rostest/rviz_screenshot_check.py`` asks of a screenshot of the shipped rviz config
(``config/rviz/hdif.rviz``, docs/integration.md): rviz's Map display in its ``costmap`` colour
scheme paints a cell of value v (1..98) as r = 255 v // 100, g = 0, b = 255 - r, 99 cyan, 100
magenta and an unknown cell (-1) grey-green (112, 137, 134); value 0 is transparent.
"""

from __future__ import annotations

import dataclasses
import struct

import numpy as np

HEADER_WORDS = 25
ZPIXMAP = 2
TRUECOLOR, DIRECTCOLOR = 4, 5
UNKNOWN_RGB = (112, 137, 134)  # rviz's costmap scheme, value -1
PLAN_SKIP_M = 2.5  # the plan's first metres lie under the vehicle's odometry arrows and tf axes


def read_xwd(data: bytes) -> np.ndarray:
    """(height, width, 3) uint8 RGB of an XWD image; ValueError naming what is wrong otherwise."""
    if len(data) < 4 * HEADER_WORDS:
        raise ValueError(f"xwd: {len(data)} bytes, shorter than the {4 * HEADER_WORDS}-byte header")
    h = struct.unpack(">25I", data[: 4 * HEADER_WORDS])
    header_size, version, fmt, depth, width, height = h[:6]
    byte_order, bpp, bytes_per_line, visual = h[7], h[11], h[12], h[13]
    masks = h[14:17]
    ncolors = h[19]
    if version != 7:
        raise ValueError(f"xwd: file version {version}, expected 7")
    if fmt != ZPIXMAP or visual not in (TRUECOLOR, DIRECTCOLOR) or bpp not in (24, 32) or depth < 24:
        raise ValueError(
            f"xwd: format {fmt}, visual class {visual}, {bpp} bits per pixel, depth {depth}: "
            "only ZPixmap TrueColor at 24 or 32 bits per pixel is read"
        )
    if bytes_per_line < width * bpp // 8:
        raise ValueError(f"xwd: {bytes_per_line} bytes per line for {width} pixels of {bpp} bits")
    start = header_size + 12 * ncolors
    need = start + bytes_per_line * height
    if len(data) < need:
        raise ValueError(f"xwd: {len(data)} bytes, the header says {need}")
    rows = np.frombuffer(data, np.uint8, count=bytes_per_line * height, offset=start).reshape(height, bytes_per_line)
    step = bpp // 8
    px = rows[:, : width * step].reshape(height, width, step).astype(np.uint32)
    # Assemble each pixel's value from its bytes in the file's byte order (0: LSB first).
    weights = [1 << (8 * k) for k in range(step)]
    if byte_order != 0:
        weights = weights[::-1]
    value = sum(px[..., k] * np.uint32(w) for k, w in enumerate(weights))
    out = np.empty((height, width, 3), np.uint8)
    for c, mask in enumerate(masks):
        if mask == 0:
            raise ValueError("xwd: a colour mask is zero")
        shift = (mask & -mask).bit_length() - 1
        bits = (mask >> shift).bit_length()
        chan = (value & np.uint32(mask)) >> np.uint32(shift)
        out[..., c] = (chan * 255 // ((1 << bits) - 1)).astype(np.uint8)
    return out


def costmap_mask(rgb: np.ndarray, tol: int = 2) -> np.ndarray:
    """Pixels in one of the colours of rviz's costmap scheme (opaque: the display's alpha 1)."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    # Values 1..98, blue to red: r from 2 to 249 (pure red or blue is some other display's).
    spectrum = (g <= tol) & (np.abs(r + b - 255) <= tol) & (r >= 2) & (r <= 249)
    special = np.zeros(r.shape, bool)
    for colour in ((0, 255, 255), (255, 0, 255), UNKNOWN_RGB):
        special |= colour_mask(rgb, colour, tol)
    return spectrum | special


def costmap_scheme_rgb(values) -> tuple[np.ndarray, np.ndarray]:
    """The colour rviz's costmap scheme gives each OccupancyGrid value, and whether it draws it
    at all (value 0 is transparent): ((N, 3) uint8, (N,) bool)."""
    v = np.asarray(values, dtype=int).reshape(-1)
    rgb = np.zeros((len(v), 3), np.uint8)
    mid = (v >= 1) & (v <= 98)
    red = 255 * v[mid] // 100
    rgb[mid, 0], rgb[mid, 2] = red, 255 - red
    rgb[v == 99] = (0, 255, 255)
    rgb[v == 100] = (255, 0, 255)
    rgb[v == -1] = UNKNOWN_RGB
    drawn = mid | (v == 99) | (v == 100) | (v == -1)
    return rgb, drawn


def grid_pixels(box: Box, width: int, height: int, resolution: float, origin_xy, x, y):
    """Pixel (column, row) of map points (x, y) in a top-down view where ``box`` is the grid's
    rendered extent (``width`` x ``height`` cells from ``origin_xy``, x to the right, y up)."""
    sx = box.width / (width * resolution)
    sy = box.height / (height * resolution)
    col = box.x0 + (np.asarray(x) - origin_xy[0]) * sx
    row = box.y0 + (origin_xy[1] + height * resolution - np.asarray(y)) * sy
    return col, row


def colour_mask(rgb: np.ndarray, colour, tol: int = 2) -> np.ndarray:
    """Pixels within ``tol`` per channel of ``colour``."""
    return np.all(np.abs(rgb.astype(int) - np.asarray(colour, int)) <= tol, axis=-1)


@dataclasses.dataclass
class Box:
    """A pixel rectangle, inclusive: columns x0..x1, rows y0..y1."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0 + 1

    @property
    def height(self) -> int:
        return self.y1 - self.y0 + 1

    @property
    def centre(self) -> tuple[float, float]:
        return 0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


def bounding_box(mask: np.ndarray) -> Box | None:
    """The smallest box holding every True pixel, None when there is none."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return None
    return Box(int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max()))


def largest_rectangle_of(mask: np.ndarray, min_fraction: float = 0.02) -> Box | None:
    """The box of the rows and columns in which ``mask`` covers at least ``min_fraction``: rviz's
    3D view, found by its background colour (the panels around it never have it)."""
    cols = np.nonzero(mask.mean(axis=0) >= min_fraction)[0]
    rows = np.nonzero(mask.mean(axis=1) >= min_fraction)[0]
    if len(cols) == 0 or len(rows) == 0:
        return None
    return Box(int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max()))


def rgb_of(text: str) -> tuple[int, ...]:
    """An rviz config colour ("25; 255; 0") as a tuple."""
    return tuple(int(v) for v in str(text).split(";"))


def rviz_display(cfg: dict, cls: str, topic: str) -> dict:
    """The display of class ``cls`` on ``topic`` in a parsed rviz config; ValueError if none."""
    for d in cfg["Visualization Manager"]["Displays"]:
        if d.get("Class") == cls and d.get("Topic") == topic:
            return d
    raise ValueError(f"the rviz config has no {cls} display on {topic}")


def rviz_costmap_and_plan(rgb: np.ndarray, cfg: dict, grid, plan_xy: np.ndarray) -> tuple[bool, dict]:
    """Whether rviz's screenshot ``rgb`` (the whole screen) shows the costmap ``grid`` (a
    nav_msgs/OccupancyGrid, or anything with its ``info`` and ``data``) and the plan (poses (N, 2),
    in the grid's frame) where they should be, in the view and colours of the rviz config ``cfg``
    (the parsed .rviz YAML: a TopDownOrtho view following the robot); the figures either way.

    - the view: the rows and columns of the config's background colour;
    - the costmap: the box of the costmap scheme's colours has the grid's size (+-5 %) and holds
      the robot (the view's centre less its X, Y offset), and >= 90 % of the cells the scheme
      draws show their value's colour at their centre pixel (the box places the grid);
    - the plan: >= 90 % of its poses past the first PLAN_SKIP_M, placed by the costmap's box, have
      a pixel of the ``hdif/plan`` Path display's colour within 3 px.
    """
    vm = cfg["Visualization Manager"]
    view = vm["Views"]["Current"]
    scale = float(view["Scale"])
    figures = {}
    area = largest_rectangle_of(colour_mask(rgb, rgb_of(vm["Global Options"]["Background Color"])))
    if area is None:
        return False, {"problem": "no 3D view (no pixel of the background colour)"}
    figures["view px"] = (area.width, area.height)
    sub = rgb[area.y0 : area.y1 + 1, area.x0 : area.x1 + 1]
    cx, cy = area.centre
    # The view's centre is (X, Y) m from the robot; screen x is the map's x, screen y its -y.
    rx, ry = cx - float(view["X"]) * scale - area.x0, cy + float(view["Y"]) * scale - area.y0
    box = bounding_box(costmap_mask(sub))
    if box is None:
        return False, dict(figures, problem="no pixel of the costmap's colours")
    info = grid.info
    figures["costmap box px"] = (box.width, box.height)
    figures["expected box px"] = (
        round(info.width * info.resolution * scale),
        round(info.height * info.resolution * scale),
    )
    figures["robot in costmap box"] = box.contains(rx, ry)
    origin = (info.origin.position.x, info.origin.position.y)
    # Every drawn cell: the pixel at its centre has the scheme's colour of its value.
    iy, ix = np.divmod(np.arange(info.width * info.height), info.width)
    want, drawn = costmap_scheme_rgb(grid.data)
    cell_x = origin[0] + (ix + 0.5) * info.resolution
    cell_y = origin[1] + (iy + 0.5) * info.resolution
    col, row = grid_pixels(box, info.width, info.height, info.resolution, origin, cell_x, cell_y)
    col, row = np.floor(col).astype(int), np.floor(row).astype(int)
    inside = drawn & (col >= 0) & (col < sub.shape[1]) & (row >= 0) & (row < sub.shape[0])
    got = sub[row[inside], col[inside]].astype(int)
    match = np.all(np.abs(got - want[inside].astype(int)) <= 2, axis=1)
    figures["cells drawn"] = int(inside.sum())
    figures["cells of their colour"] = round(float(match.mean()), 3) if inside.any() else 0.0
    # The plan: a pixel of the path's colour within 3 px of each of its poses in view.
    path_colour = rgb_of(rviz_display(cfg, "rviz/Path", "hdif/plan")["Color"])
    pm = colour_mask(sub, path_colour, tol=3)
    figures["path px"] = int(pm.sum())
    # Past the vehicle: its odometry arrows and tf axes are drawn above the plan's first metres.
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(plan_xy, axis=0).T))])
    ahead = plan_xy[along >= PLAN_SKIP_M]
    pc, pr = grid_pixels(box, info.width, info.height, info.resolution, origin, ahead[:, 0], ahead[:, 1])
    in_view = (pc >= 3) & (pc < sub.shape[1] - 3) & (pr >= 3) & (pr < sub.shape[0] - 3)
    hits = [pm[int(r) - 3 : int(r) + 4, int(c) - 3 : int(c) + 4].any() for c, r in zip(pc[in_view], pr[in_view])]
    figures["plan poses in view"] = len(hits)
    figures["plan poses on the path"] = round(float(np.mean(hits)), 3) if hits else 0.0
    ok = (
        all(0.95 * e <= s <= 1.05 * e for s, e in zip(figures["costmap box px"], figures["expected box px"]))
        and figures["robot in costmap box"]
        and figures["cells drawn"] >= 0.5 * info.width * info.height
        and figures["cells of their colour"] >= 0.9
        and figures["plan poses in view"] >= 10
        and figures["plan poses on the path"] >= 0.9
    )
    return ok, figures
