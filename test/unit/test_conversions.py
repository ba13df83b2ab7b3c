"""GridMap and PointCloud2 conversions (hdif.ros.conversions), message MD5 sums, bad input."""

import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

pytest.importorskip("hdif.msg", reason="generated messages need the catkin devel space")

import genpy  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402

from hdif.grid import GridGeometry  # noqa: E402
from hdif.msg import AckermannDrive, AckermannDriveStamped, GridMap, TraversabilityCost  # noqa: E402
from hdif.ros.conversions import (  # noqa: E402
    GridMapFast,
    MessageFormatError,
    gridmap_from_arrays,
    gridmap_to_arrays,
    pointcloud2_to_xyzrgb,
    xyzrgb_to_pointcloud2,
)

# ---------------------------------------------------------------------------------------------
# Upstream wire compatibility
# ---------------------------------------------------------------------------------------------


def test_gridmap_md5_matches_grid_map_msgs():
    assert GridMap._md5sum == "95681e052b1f73bf87b7eb984382b401"


def test_ackermann_stamped_md5_matches_ackermann_msgs():
    assert AckermannDriveStamped._md5sum == "1fd5d7f58889cefd44d29f6653240d0c"
    assert AckermannDrive._md5sum == "3512e91b48d69674a0e86fadf1ea8231"


def test_traversability_cost_fields():
    m = TraversabilityCost(cost=0.5, bandpower=3.0, speed=2.0, window_length=1.0)
    buf = io.BytesIO()
    m.serialize(buf)
    back = TraversabilityCost().deserialize(buf.getvalue())
    assert (back.cost, back.bandpower, back.speed, back.window_length) == (0.5, 3.0, 2.0, 1.0)


# ---------------------------------------------------------------------------------------------
# GridMap: the index convention, pinned by hand
# ---------------------------------------------------------------------------------------------


def test_hand_computed_grid_map_convention():
    # 3 rows (x) by 2 cols (y), 1 m cells, centre (10, 20): the map spans x 8.5..11.5, y 19..21.
    geom = GridGeometry(1.0, 3, 2, 10.0, 20.0)
    # (0,0) is the (+x,+y) corner; rows grow toward -x, cols toward -y.
    assert geom.position(0, 0) == (11.0, 20.5)
    assert geom.position(2, 1) == (9.0, 19.5)
    r, c, inside = geom.index(11.4, 19.1)
    assert (int(r), int(c), bool(inside)) == (0, 1, True)
    assert not geom.index(11.6, 20.0)[2]
    layer = np.array([[0, 1], [2, 3], [4, 5]], dtype=np.float32)  # value = 2 * row + col
    msg = gridmap_from_arrays({"v": layer}, geom, "odom")
    d = msg.data[0]
    assert [x.label for x in d.layout.dim] == ["column_index", "row_index"]
    assert [(x.size, x.stride) for x in d.layout.dim] == [(2, 6), (3, 3)]
    # Column-major: column 0 (rows 0,1,2) first, then column 1.
    assert list(d.data) == [0, 2, 4, 1, 3, 5]
    assert (msg.info.length_x, msg.info.length_y) == (3.0, 2.0)
    assert (msg.info.pose.position.x, msg.info.pose.position.y) == (10.0, 20.0)
    assert (msg.outer_start_index, msg.inner_start_index) == (0, 0)


def test_start_index_is_honoured_on_read():
    geom = GridGeometry(1.0, 3, 2)
    logical = np.array([[0, 1], [2, 3], [4, 5]], dtype=np.float32)
    # A circular buffer with outer (row) start 1 and inner (col) start 1 stores logical (i, j)
    # at storage ((i + 1) % 3, (j + 1) % 2).
    storage = np.empty_like(logical)
    for i in range(3):
        for j in range(2):
            storage[(i + 1) % 3, (j + 1) % 2] = logical[i, j]
    msg = gridmap_from_arrays({"v": storage}, geom)
    msg.outer_start_index, msg.inner_start_index = 1, 1
    np.testing.assert_array_equal(gridmap_to_arrays(msg)["v"], logical)


# ---------------------------------------------------------------------------------------------
# GridMap: round trips (property tests)
# ---------------------------------------------------------------------------------------------

layer_names = st.lists(st.text(alphabet="abcdefghij_", min_size=1, max_size=6), min_size=1, max_size=4, unique=True)


@settings(max_examples=60, deadline=None)
@given(
    rows=st.integers(1, 9),
    cols=st.integers(1, 9),
    names=layer_names,
    res=st.sampled_from([0.02, 0.1, 0.25, 1.0]),
    cx=st.floats(-1e3, 1e3),
    cy=st.floats(-1e3, 1e3),
    data=st.data(),
)
def test_gridmap_roundtrip_through_wire(rows, cols, names, res, cx, cy, data):
    geom = GridGeometry(res, rows, cols, cx, cy)
    layers = {
        n: data.draw(
            hnp.arrays(np.float32, (rows, cols), elements=st.floats(width=32, allow_infinity=False) | st.just(np.nan))
        )
        for n in names
    }
    msg = gridmap_from_arrays(layers, geom, "odom", genpy.Time(12, 34), basic_layers=names[:1])
    buf = io.BytesIO()
    msg.serialize(buf)
    back = gridmap_to_arrays(GridMapFast().deserialize(buf.getvalue()))
    assert back.geometry == geom
    assert back.frame_id == "odom" and back.stamp == genpy.Time(12, 34)
    assert back.basic_layers == tuple(names[:1])
    assert list(back.layers) == names
    for n in names:
        np.testing.assert_array_equal(back[n], layers[n])  # NaN compares equal here


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(1, 7), cols=st.integers(1, 7), outer=st.integers(0, 6), inner=st.integers(0, 6), data=st.data())
def test_any_start_index_unrolls_to_logical(rows, cols, outer, inner, data):
    outer, inner = outer % rows, inner % cols
    logical = data.draw(hnp.arrays(np.float32, (rows, cols), elements=st.floats(-10, 10, width=32)))
    storage = np.roll(logical, shift=(outer, inner), axis=(0, 1))
    msg = gridmap_from_arrays({"a": storage}, GridGeometry(0.5, rows, cols))
    msg.outer_start_index, msg.inner_start_index = outer, inner
    np.testing.assert_array_equal(gridmap_to_arrays(msg)["a"], logical)


@settings(max_examples=30, deadline=None)
@given(rows=st.integers(1, 6), cols=st.integers(1, 6), names=layer_names, data=st.data())
def test_fast_serialiser_matches_genpy_bytes(rows, cols, names, data):
    layers = {n: data.draw(hnp.arrays(np.float32, (rows, cols), elements=st.floats(-5, 5, width=32))) for n in names}
    fast = gridmap_from_arrays(layers, GridGeometry(0.1, rows, cols, 1.0, -2.0), "map", genpy.Time(5, 6))
    fast.outer_start_index = 1 % rows
    plain = GridMap()
    plain.info = fast.info
    plain.layers, plain.basic_layers = fast.layers, fast.basic_layers
    plain.data = [Float32MultiArray(layout=d.layout, data=[float(v) for v in d.data]) for d in fast.data]
    plain.outer_start_index, plain.inner_start_index = fast.outer_start_index, fast.inner_start_index
    b_fast, b_plain = io.BytesIO(), io.BytesIO()
    fast.serialize(b_fast)
    plain.serialize(b_plain)
    assert b_fast.getvalue() == b_plain.getvalue()
    # And genpy reads what the fast path writes, and vice versa.
    assert list(GridMap().deserialize(b_fast.getvalue()).layers) == names
    np.testing.assert_array_equal(
        gridmap_to_arrays(GridMapFast().deserialize(b_plain.getvalue()))[names[0]], gridmap_to_arrays(fast)[names[0]]
    )


def test_truncated_wire_buffer_is_rejected():
    msg = gridmap_from_arrays({"a": np.zeros((2, 2), np.float32)}, GridGeometry(1, 2, 2))
    buf = io.BytesIO()
    msg.serialize(buf)
    with pytest.raises(genpy.DeserializationError, match="truncated"):
        GridMapFast().deserialize(buf.getvalue()[:-9])


# ---------------------------------------------------------------------------------------------
# GridMap: bad input
# ---------------------------------------------------------------------------------------------


def _msg():
    return gridmap_from_arrays(
        {"a": np.arange(6, dtype=np.float32).reshape(3, 2), "b": np.zeros((3, 2), np.float32)}, GridGeometry(1.0, 3, 2)
    )


def test_data_length_disagreeing_with_dims_is_rejected():
    msg = _msg()
    msg.data[1].data = np.zeros(5, np.float32)
    with pytest.raises(MessageFormatError, match="layer 'b' has 5 values, dims say 6"):
        gridmap_to_arrays(msg)


def test_dims_disagreeing_with_info_are_rejected():
    msg = _msg()
    msg.info.length_x = 4.0
    with pytest.raises(MessageFormatError, match="disagree with the info's 4 x 2"):
        gridmap_to_arrays(msg)


def test_repeated_layer_names_are_rejected():
    msg = _msg()
    msg.layers = ["a", "a"]
    with pytest.raises(MessageFormatError, match="'a' is repeated"):
        gridmap_to_arrays(msg)
    with pytest.raises(MessageFormatError, match="basic layer 'zz' is not one of the layers"):
        gridmap_from_arrays({"a": np.zeros((1, 1))}, GridGeometry(1, 1, 1), basic_layers=["zz"])


def test_other_malformations_are_rejected():
    msg = _msg()
    msg.data = msg.data[:1]
    with pytest.raises(MessageFormatError, match="2 layer names but 1 data arrays"):
        gridmap_to_arrays(msg)
    msg = _msg()
    msg.data[0].layout.dim[0].label = "row_index"
    with pytest.raises(MessageFormatError, match="not column-major"):
        gridmap_to_arrays(msg)
    msg = _msg()
    msg.outer_start_index = 3
    with pytest.raises(MessageFormatError, match="start index"):
        gridmap_to_arrays(msg)
    msg = _msg()
    msg.info.resolution = 0.0
    with pytest.raises(MessageFormatError, match="resolution"):
        gridmap_to_arrays(msg)
    msg = _msg()
    msg.info.length_x = 2.5
    with pytest.raises(MessageFormatError, match="whole number"):
        gridmap_to_arrays(msg)
    with pytest.raises(MessageFormatError, match="shape"):
        gridmap_from_arrays({"a": np.zeros((2, 3))}, GridGeometry(1.0, 3, 2))
    with pytest.raises(KeyError, match="no layer 'zz'"):
        gridmap_to_arrays(_msg())["zz"]


# ---------------------------------------------------------------------------------------------
# PointCloud2
# ---------------------------------------------------------------------------------------------


def _cloud(fields, step, records, width=None, height=1, row_pad=0, bigendian=False):
    """Packs `records` (list of dicts name->value) by the given field table, as a driver would."""
    n = len(records)
    width = n // height if width is None else width
    np_types = {PointField.FLOAT32: "<f4", PointField.FLOAT64: "<f8", PointField.UINT32: "<u4", PointField.UINT8: "u1"}
    dtype = np.dtype(
        {
            "names": [f.name for f in fields],
            "formats": [np_types[f.datatype] for f in fields],
            "offsets": [f.offset for f in fields],
            "itemsize": step,
        }
    )
    arr = np.zeros(n, dtype=dtype)
    for k, rec in enumerate(records):
        for name, v in rec.items():
            arr[name][k] = v
    rows = arr.tobytes()
    row_step = width * step + row_pad
    data = b"".join(rows[r * width * step : (r + 1) * width * step] + b"\xee" * row_pad for r in range(height))
    return PointCloud2(
        height=height,
        width=width,
        fields=fields,
        is_bigendian=bigendian,
        point_step=step,
        row_step=row_step,
        data=data,
        is_dense=False,
    )


def _packed(r, g, b):
    return np.array([(r << 16) | (g << 8) | b], dtype=np.uint32).view(np.float32)[0]


def test_reordered_padded_float_rgb_cloud():
    F = PointField
    fields = [
        F(name="rgb", offset=0, datatype=F.FLOAT32, count=1),
        F(name="intensity", offset=4, datatype=F.FLOAT32, count=1),
        F(name="z", offset=8, datatype=F.FLOAT32, count=1),
        F(name="x", offset=16, datatype=F.FLOAT32, count=1),
        F(name="y", offset=20, datatype=F.FLOAT32, count=1),
    ]
    recs = [
        dict(x=1.0, y=2.0, z=3.0, rgb=_packed(10, 20, 30), intensity=7.0),
        dict(x=np.nan, y=0.0, z=0.0, rgb=_packed(255, 0, 128), intensity=1.0),
        dict(x=-4.0, y=5.0, z=-6.0, rgb=_packed(1, 2, 3), intensity=0.0),
        dict(x=0.5, y=0.25, z=0.125, rgb=_packed(0, 0, 0), intensity=2.0),
    ]
    msg = _cloud(fields, 32, recs, width=2, height=2, row_pad=8)  # organised, padded rows
    xyz, rgb = pointcloud2_to_xyzrgb(msg)
    np.testing.assert_array_equal(xyz[[0, 2, 3]], [[1, 2, 3], [-4, 5, -6], [0.5, 0.25, 0.125]])
    assert np.isnan(xyz[1, 0])
    np.testing.assert_array_equal(rgb, [[10, 20, 30], [255, 0, 128], [1, 2, 3], [0, 0, 0]])
    xyz2, rgb2 = pointcloud2_to_xyzrgb(msg, drop_invalid=True)
    assert xyz2.shape == (3, 3) and rgb2.tolist() == [[10, 20, 30], [1, 2, 3], [0, 0, 0]]


def test_uint32_rgba_and_float64_xyz():
    F = PointField
    fields = [
        F(name="x", offset=0, datatype=F.FLOAT64, count=1),
        F(name="y", offset=8, datatype=F.FLOAT64, count=1),
        F(name="z", offset=16, datatype=F.FLOAT64, count=1),
        F(name="rgba", offset=24, datatype=F.UINT32, count=1),
    ]
    recs = [dict(x=1.5, y=-2.5, z=0.25, rgba=(0xFF << 24) | (9 << 16) | (8 << 8) | 7)]
    xyz, rgb = pointcloud2_to_xyzrgb(_cloud(fields, 28, recs))
    np.testing.assert_array_equal(xyz, [[1.5, -2.5, 0.25]])
    np.testing.assert_array_equal(rgb, [[9, 8, 7]])


@settings(max_examples=40, deadline=None)
@given(
    pts=hnp.arrays(
        np.float32,
        st.tuples(st.integers(0, 50), st.just(3)),
        elements=st.floats(-100, 100, width=32) | st.just(np.float32(np.nan)),
    ),
    seed=st.integers(0, 2**31 - 1),
)
def test_pointcloud_roundtrip(pts, seed):
    rgb = np.random.default_rng(seed).integers(0, 256, size=pts.shape, dtype=np.uint8)
    msg = xyzrgb_to_pointcloud2(pts, rgb, "lidar", genpy.Time(1, 2))
    assert msg.is_dense == bool(np.isfinite(pts).all())
    buf = io.BytesIO()
    msg.serialize(buf)
    xyz2, rgb2 = pointcloud2_to_xyzrgb(PointCloud2().deserialize(buf.getvalue()))
    np.testing.assert_array_equal(xyz2, pts)
    np.testing.assert_array_equal(rgb2, rgb)


def test_bad_clouds_are_rejected_with_the_reason():
    good = xyzrgb_to_pointcloud2(np.zeros((4, 3), np.float32), np.zeros((4, 3), np.uint8))
    msg = xyzrgb_to_pointcloud2(np.zeros((4, 3), np.float32), np.zeros((4, 3), np.uint8))
    msg.is_bigendian = True
    with pytest.raises(MessageFormatError, match="big-endian"):
        pointcloud2_to_xyzrgb(msg)
    msg = xyzrgb_to_pointcloud2(np.zeros((4, 3), np.float32), None)
    msg.fields = [f for f in msg.fields if f.name != "z"]
    with pytest.raises(MessageFormatError, match=r"missing field\(s\) \['z'\]"):
        pointcloud2_to_xyzrgb(msg)
    msg = xyzrgb_to_pointcloud2(np.zeros((4, 3), np.float32), None)
    msg.fields = [f for f in msg.fields if f.name != "rgb"]
    with pytest.raises(MessageFormatError, match="no 'rgb' or 'rgba'"):
        pointcloud2_to_xyzrgb(msg)
    assert pointcloud2_to_xyzrgb(msg, require_rgb=False)[1] is None
    msg = good
    msg.data = msg.data[:-1]
    with pytest.raises(MessageFormatError, match="data has 63 bytes"):
        pointcloud2_to_xyzrgb(msg)
    msg = xyzrgb_to_pointcloud2(np.zeros((4, 3), np.float32), np.zeros((4, 3), np.uint8))
    msg.row_step = 10
    with pytest.raises(MessageFormatError, match="row_step 10"):
        pointcloud2_to_xyzrgb(msg)
    msg = xyzrgb_to_pointcloud2(np.zeros((4, 3), np.float32), np.zeros((4, 3), np.uint8))
    msg.point_step = 12
    msg.row_step = 48
    msg.data = msg.data[:48]
    with pytest.raises(MessageFormatError, match="overruns point_step 12"):
        pointcloud2_to_xyzrgb(msg)
    with pytest.raises(MessageFormatError, match=r"shape \(N, 3\)"):
        xyzrgb_to_pointcloud2(np.zeros((4, 2)), None)


def test_empty_cloud():
    xyz, rgb = pointcloud2_to_xyzrgb(xyzrgb_to_pointcloud2(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)))
    assert xyz.shape == (0, 3) and rgb.shape == (0, 3)
