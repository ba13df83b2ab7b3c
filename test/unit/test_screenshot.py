"""hdif.screenshot: the XWD reader against an encoder written from X11's XWDFile.h layout, and the
colour tests the rviz screenshot check uses."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.screenshot import (
    UNKNOWN_RGB,
    Box,
    bounding_box,
    colour_mask,
    costmap_mask,
    costmap_scheme_rgb,
    grid_pixels,
    largest_rectangle_of,
    read_xwd,
    rviz_costmap_and_plan,
)


def encode_xwd(rgb: np.ndarray, bpp: int = 32, lsb_first: bool = True, pad: int = 0, ncolors: int = 256) -> bytes:
    """An XWD file as Xvfb writes it: 25 big-endian CARD32, a name, ncolors XWDColor, pixels."""
    height, width, _ = rgb.shape
    name = b"Xvfb main window\0"
    header_size = 100 + len(name)
    step = bpp // 8
    bytes_per_line = width * step + pad
    header = [
        header_size, 7, 2, 24, width, height, 0, 0 if lsb_first else 1, 32, 0 if lsb_first else 1, 32, bpp,
        bytes_per_line, 4, 0xFF0000, 0x00FF00, 0x0000FF, 8, ncolors, ncolors, width, height, 0, 0, 0,
    ]  # fmt: skip
    value = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
    order = "<" if lsb_first else ">"
    if bpp == 32:
        px = value.astype(order + "u4").view(np.uint8).reshape(height, width * 4)
    else:
        b = [(value >> (8 * k)) & 255 for k in range(3)]
        px = np.stack(b if lsb_first else b[::-1], axis=-1).astype(np.uint8).reshape(height, width * 3)
    rows = np.zeros((height, bytes_per_line), np.uint8)
    rows[:, : width * step] = px
    return struct.pack(">25I", *header) + name + bytes(12 * ncolors) + rows.tobytes()


images = st.tuples(st.integers(1, 9), st.integers(1, 9), st.integers(0, 2**32 - 1)).map(
    lambda t: np.random.default_rng(t[2]).integers(0, 256, (t[0], t[1], 3)).astype(np.uint8)
)


@settings(max_examples=60, deadline=None)
@given(images, st.sampled_from([24, 32]), st.booleans(), st.integers(0, 5), st.sampled_from([0, 2, 256]))
def test_read_xwd_round_trip(rgb, bpp, lsb_first, pad, ncolors):
    data = encode_xwd(rgb, bpp=bpp, lsb_first=lsb_first, pad=pad, ncolors=ncolors)
    np.testing.assert_array_equal(read_xwd(data), rgb)


@settings(max_examples=40, deadline=None)
@given(images, st.integers(0, 200))
def test_read_xwd_rejects_a_cut_file_with_a_message(rgb, cut):
    data = encode_xwd(rgb)
    short = data[: max(0, len(data) - 1 - cut)]
    with pytest.raises(ValueError, match="xwd: .* bytes"):
        read_xwd(short)


def test_read_xwd_rejects_other_formats():
    data = bytearray(encode_xwd(np.zeros((2, 2, 3), np.uint8)))
    data[8:12] = struct.pack(">I", 1)  # XYPixmap
    with pytest.raises(ValueError, match="only ZPixmap TrueColor"):
        read_xwd(bytes(data))


def test_costmap_mask_takes_the_scheme_colours_only():
    spectrum = [(255 * v // 100, 0, 255 - 255 * v // 100) for v in range(1, 99)]
    special = [(0, 255, 255), (255, 0, 255), UNKNOWN_RGB]
    others = [(48, 48, 48), (25, 255, 0), (255, 255, 255), (128, 20, 128), (0, 0, 0), (200, 0, 20), (255, 0, 0)]
    others += [(0, 0, 255)]  # an odometry arrow, a tf axis
    rgb = np.array([spectrum + special + others], np.uint8)
    mask = costmap_mask(rgb)[0]
    assert mask[: len(spectrum) + len(special)].all()
    assert not mask[len(spectrum) + len(special) :].any()


def test_boxes():
    mask = np.zeros((20, 30), bool)
    assert bounding_box(mask) is None
    mask[3:7, 10:25] = True
    box = bounding_box(mask)
    assert (box.x0, box.y0, box.x1, box.y1) == (10, 3, 24, 6)
    assert (box.width, box.height) == (15, 4)
    assert box.contains(*box.centre) and not box.contains(0, 0)
    # A render area with a stray pixel of its colour elsewhere: the stray one does not widen it.
    mask[15, 2] = True
    area = largest_rectangle_of(mask, min_fraction=0.1)
    assert (area.x0, area.y0, area.x1, area.y1) == (10, 3, 24, 6)
    assert colour_mask(np.array([[[25, 255, 0], [25, 250, 0]]], np.uint8), (25, 255, 0), tol=2).tolist() == [
        [True, False]
    ]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(-1, 100), min_size=1, max_size=50))
def test_scheme_colours_are_what_costmap_mask_takes(values):
    rgb, drawn = costmap_scheme_rgb(values)
    v = np.array(values)
    assert (drawn == (v != 0)).all()
    assert costmap_mask(rgb[None, drawn])[0].all()
    assert tuple(costmap_scheme_rgb([-1])[0][0]) == UNKNOWN_RGB
    assert tuple(costmap_scheme_rgb([50])[0][0]) == (127, 0, 128)


def test_grid_pixels_puts_the_corners_on_the_box():
    # A 40 x 20 cell grid of 0.5 m from (-3, 2), drawn at 10 px/m from column 100, row 50.
    box = Box(100, 50, 100 + 200 - 1, 50 + 100 - 1)
    col, row = grid_pixels(box, 40, 20, 0.5, (-3.0, 2.0), np.array([-3.0, 17.0, -3.0]), np.array([2.0, 12.0, 12.0]))
    np.testing.assert_allclose(col, [100, 300, 100])
    np.testing.assert_allclose(row, [150, 50, 50])  # y up on the screen


class _Info:
    def __init__(self, width, height, resolution, ox, oy):
        self.width, self.height, self.resolution = width, height, resolution
        self.origin = type("Pose", (), {"position": type("P", (), {"x": ox, "y": oy})()})()


class _Grid:
    def __init__(self, info, data):
        self.info, self.data = info, data


BACKGROUND, PATH = (48, 48, 48), (25, 255, 0)
CFG = {
    "Visualization Manager": {
        "Global Options": {"Background Color": "48; 48; 48"},
        "Views": {"Current": {"Scale": 10, "X": 4, "Y": 0}},
        "Displays": [{"Class": "rviz/Path", "Topic": "hdif/plan", "Color": "25; 255; 0"}],
    }
}


def render(values, plan_row=160, transpose=False, px_per_cell=5):
    """A 400 x 300 screen as rviz would draw it at 10 px/m: a white panel, the view (columns
    100-399, rows 20-299), a 24 x 24 grid of 0.5 m from (8, -1) with its box at column 190, row 100
    (the robot, at (10, 5), 20 px right of the box's left edge), the plan along y = 5 from x = 10."""
    rgb = np.full((300, 400, 3), 255, np.uint8)
    rgb[20:, 100:] = BACKGROUND
    v = np.asarray(values).reshape(24, 24)  # [iy, ix]
    if transpose:
        v = v.T
    colours, drawn = costmap_scheme_rgb(v.reshape(-1))
    for k in np.nonzero(drawn)[0]:
        iy, ix = divmod(k, 24)
        r0, c0 = 100 + (23 - iy) * px_per_cell, 190 + ix * px_per_cell
        rgb[r0 : r0 + px_per_cell, c0 : c0 + px_per_cell] = colours[k]
    if plan_row is not None:
        rgb[plan_row - 1 : plan_row + 2, 210:291] = PATH
    return rgb


def scene(seed=0):
    g = np.random.default_rng(seed)
    values = g.integers(0, 101, (24, 24))
    values[[0, -1], :] = -1  # the map's edge: unknown, so its box is the grid's
    values[:, [0, -1]] = -1
    grid = _Grid(_Info(24, 24, 0.5, 8.0, -1.0), values.reshape(-1).tolist())
    plan = np.stack([np.arange(10.0, 18.01, 0.25), np.full(33, 5.0)], axis=1)
    return values, grid, plan


def test_rviz_check_passes_a_faithful_rendering():
    values, grid, plan = scene()
    ok, fig = rviz_costmap_and_plan(render(values), CFG, grid, plan)
    assert ok, fig
    assert fig["costmap box px"] == (120, 120) and fig["cells of their colour"] == 1.0
    assert fig["plan poses on the path"] == 1.0 and fig["robot in costmap box"]


@pytest.mark.parametrize(
    "how, figure",
    [
        ("no plan", "plan poses on the path"),
        ("plan elsewhere", "plan poses on the path"),
        ("cells transposed", "cells of their colour"),
        ("grid drawn too small", "costmap box px"),
    ],
)
def test_rviz_check_fails_what_is_not_rendered_right(how, figure):
    values, grid, plan = scene(1)
    rgb = {
        "no plan": lambda: render(values, plan_row=None),
        "plan elsewhere": lambda: render(values, plan_row=190),
        "cells transposed": lambda: render(values, transpose=True),
        "grid drawn too small": lambda: render(values, px_per_cell=4),
    }[how]()
    ok, fig = rviz_costmap_and_plan(rgb, CFG, grid, plan)
    assert not ok, fig
    assert figure in fig
