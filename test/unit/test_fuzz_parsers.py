"""Property-based fuzzer of the input parsers: whatever arrives, a parser returns a valid result or
raises its own documented error, never anything else (an uncaught exception kills a callback).

Parsers: PointCloud2 layouts (``pointcloud2_to_xyzrgb``), GridMap as a message
(``gridmap_to_arrays``) and as bytes (``GridMapFast.deserialize``), Odometry (``odometry_sample``)
and the checkpoint sidecar (``validate_metadata`` + the model config check). OccupancyGrid and the
C++ GridMap reader are fuzzed through ``test_fuzz_cpp_parsers.py``.

``make test`` runs a few examples per parser; the long run is
``HDIF_FUZZ_EXAMPLES=10000 python3 -m pytest test/unit/test_fuzz_parsers.py --hypothesis-show-statistics``.
"""

import copy
import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

genpy = pytest.importorskip("genpy")
from geometry_msgs.msg import Quaternion  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402
from std_msgs.msg import Float32MultiArray, MultiArrayDimension  # noqa: E402

from hdif import features as feat  # noqa: E402
from hdif import models  # noqa: E402
from hdif.grid import GridGeometry  # noqa: E402
from hdif.learning.checkpoint_schema import SchemaError, validate_metadata  # noqa: E402
from hdif.odometry import OdometryError, OdometrySample, odometry_sample  # noqa: E402
from hdif.ros.conversions import (  # noqa: E402
    GridMapFast,
    MessageFormatError,
    gridmap_from_arrays,
    gridmap_to_arrays,
    pointcloud2_to_xyzrgb,
)

EXAMPLES = int(os.environ.get("HDIF_FUZZ_EXAMPLES", "40"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)

anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)
nice = st.one_of(
    st.floats(-1e3, 1e3), st.sampled_from([0.0, -0.0, 1.0, math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, 1e38])
)
u32 = st.integers(0, 2**32 - 1)
small = st.integers(0, 40)

# ---- PointCloud2 ----------------------------------------------------------------------------

FIELD_NAMES = st.sampled_from(["x", "y", "z", "rgb", "rgba", "intensity", "ring", "", "x "])
DATATYPES = st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 200])


@st.composite
def pointfields(draw):
    return PointField(
        name=draw(FIELD_NAMES), offset=draw(st.integers(0, 48)), datatype=draw(DATATYPES), count=draw(st.integers(0, 3))
    )


@st.composite
def clouds(draw):
    """Layouts near the valid ones (xyz float32/64, rgb/rgba, padding) and far from them."""
    width, height = draw(st.integers(0, 6)), draw(st.integers(0, 4))
    if draw(st.booleans()):
        dt = draw(st.sampled_from([PointField.FLOAT32, PointField.FLOAT64]))
        size = 4 if dt == PointField.FLOAT32 else 8
        fields = [PointField(name=n, offset=i * size, datatype=dt, count=1) for i, n in enumerate("xyz")]
        colour = draw(st.sampled_from(["rgb", "rgba", None]))
        step = 3 * size
        if colour:
            fields.append(PointField(name=colour, offset=step, datatype=draw(st.sampled_from([7, 6, 2])), count=1))
            step += 4
        step += draw(st.integers(0, 8))  # padding
        fields = draw(st.permutations(fields))
        fields += draw(st.lists(pointfields(), max_size=2))
    else:
        fields = draw(st.lists(pointfields(), max_size=6))
        step = draw(st.integers(0, 64))
    row_step = width * step + draw(st.sampled_from([0, 0, 0, 1, 4, -1]))
    n_bytes = max(0, row_step) * height + draw(st.sampled_from([0, 0, 0, 1, -1, 7]))
    data = draw(st.binary(min_size=max(0, n_bytes), max_size=max(0, n_bytes)))
    msg = PointCloud2(
        height=height,
        width=width,
        fields=fields,
        is_bigendian=draw(st.booleans()) and draw(st.booleans()),
        point_step=step,
        row_step=max(0, row_step),
        data=data,
        is_dense=draw(st.booleans()),
    )
    return msg


@FUZZ
@given(clouds(), st.booleans())
def test_fuzz_pointcloud2(msg, require_rgb):
    try:
        xyz, rgb = pointcloud2_to_xyzrgb(msg, require_rgb=require_rgb)
    except MessageFormatError:
        return
    assert xyz.dtype == np.float32 and xyz.shape == (msg.width * msg.height, 3)
    assert rgb is None or rgb.shape == xyz.shape


# ---- GridMap --------------------------------------------------------------------------------

LAYER_NAMES = st.sampled_from(["cost", "unknown", "cost_v2.0", "elevation", "", "cost"])


@st.composite
def gridmaps(draw):
    rows, cols = draw(st.integers(0, 5)), draw(st.integers(0, 5))
    res = draw(st.one_of(st.sampled_from([0.1, 0.25, 1.0]), nice))
    names = draw(st.lists(LAYER_NAMES, max_size=3))
    if draw(st.booleans()) and rows and cols and res > 0 and math.isfinite(res):  # a valid one, then mutated
        layers = {
            n: np.asarray(draw(st.lists(nice, min_size=rows * cols, max_size=rows * cols)), dtype=np.float32).reshape(
                rows, cols
            )
            for n in dict.fromkeys(n for n in names if n)
        }
        if not layers:
            layers = {"cost": np.zeros((rows, cols), np.float32)}
        msg = gridmap_from_arrays(layers, GridGeometry(res, rows, cols, draw(nice), draw(nice)), frame_id="odom")
    else:
        msg = GridMapFast()
        msg.info.resolution = res
        msg.info.length_x, msg.info.length_y = rows * abs(res) if math.isfinite(res) else draw(nice), draw(nice)
        msg.layers = names
        msg.data = []
        for _ in range(draw(st.integers(0, 3))):
            m = Float32MultiArray()
            m.layout.dim = [
                MultiArrayDimension(
                    label=draw(st.sampled_from(["column_index", "row_index", "x"])),
                    size=draw(st.integers(0, 6)),
                    stride=draw(st.integers(0, 40)),
                )
                for _ in range(draw(st.integers(0, 3)))
            ]
            m.layout.data_offset = draw(st.integers(0, 3))
            m.data = draw(st.lists(nice, max_size=30))
            msg.data.append(m)
    msg.basic_layers = draw(st.lists(LAYER_NAMES, max_size=2))
    msg.outer_start_index, msg.inner_start_index = draw(st.integers(0, 7)), draw(st.integers(0, 7))
    return msg


@FUZZ
@given(gridmaps())
def test_fuzz_gridmap_message(msg):
    try:
        data = gridmap_to_arrays(msg)
    except MessageFormatError:
        return
    for name in data.layers:
        assert data[name].shape == (data.geometry.rows, data.geometry.cols)


@FUZZ
@given(gridmaps(), st.data())
def test_fuzz_gridmap_bytes(msg, data):
    """Serialised GridMaps, truncated, extended or with bytes overwritten, through our deserialiser."""
    import io

    buf = io.BytesIO()
    try:
        msg.serialize(buf)
    except (genpy.SerializationError, MessageFormatError, OverflowError, ValueError, TypeError):
        return  # the fuzzed message itself cannot be written (e.g. a list holding NaN as an index)
    raw = bytearray(buf.getvalue())
    op = data.draw(st.sampled_from(["as is", "truncate", "extend", "overwrite"]))
    if op == "truncate" and raw:
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    elif op == "extend":
        raw += data.draw(st.binary(min_size=1, max_size=16))
    elif op == "overwrite" and raw:
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    try:
        out = GridMapFast().deserialize(bytes(raw))
        gridmap_to_arrays(out)
    except (genpy.DeserializationError, MessageFormatError):
        pass


# ---- Odometry -------------------------------------------------------------------------------


@st.composite
def odometries(draw):
    o = Odometry()
    o.header.stamp = genpy.Time(draw(st.integers(0, 2**31)), draw(st.integers(0, 999_999_999)))
    o.header.frame_id = draw(st.sampled_from(["odom", "/odom", "", " "]))
    o.child_frame_id = draw(st.sampled_from(["base_link", "/base_link", "", "//", "a b"]))
    p = o.pose.pose
    p.position.x, p.position.y, p.position.z = draw(nice), draw(nice), draw(nice)
    q = draw(
        st.one_of(
            st.tuples(nice, nice, nice, nice),
            st.just((0.0, 0.0, 0.0, 0.0)),
            st.tuples(st.just(0.0), st.just(0.0), st.floats(-2, 2), st.floats(-2, 2)),
        )
    )
    p.orientation = Quaternion(*q)
    tw = o.twist.twist.linear
    tw.x, tw.y, tw.z = draw(nice), draw(nice), draw(nice)
    return o


@FUZZ
@given(odometries())
def test_fuzz_odometry(msg):
    try:
        s = odometry_sample(msg)
    except OdometryError as e:
        assert e.reason in ("NaN/inf", "quaternion", "malformed")
        return
    assert isinstance(s, OdometrySample)
    assert all(math.isfinite(v) for v in (s.stamp, s.x, s.y, s.z, s.yaw, s.speed))
    assert -math.pi - 1e-9 <= s.yaw <= math.pi + 1e-9
    assert s.child_frame is None or not s.child_frame.startswith("/")


# ---- checkpoint JSON ------------------------------------------------------------------------

json_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**40), 2**40), st.floats(allow_nan=False), st.text(max_size=8)
)
json_value = st.recursive(
    json_leaf,
    lambda kids: st.one_of(st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=6), kids, max_size=4)),
    max_leaves=12,
)

GOOD_META = {
    "format": "hdif-checkpoint",
    "format_version": 1,
    "hdif_version": "0.0",
    "tensors_file": "m.safetensors",
    "tensors_sha256": "0" * 64,
    "tensors_bytes": 10,
    "training": {},
    "state": None,
    "map_resolution_m": 0.05,
    "cost_statistics": {"min": 0.0, "max": 1.0},
    "normalization": copy.deepcopy(feat.NORMALIZATION),
    "model": {
        "type": "dense-fourier-vel",
        "channels": list(range(8)),
        "embed": 16,
        "mlp_hidden": 16,
        "mlp_layers": 2,
        "fourier_m": 4,
        "fourier_sigma": 10.0,
        "fourier_seed": 0,
        "downsample": 1,
        "trunk_channels": [4, 8],
        "trunk_strides": [1, 2],
        "trunk_features": 8,
        "patch_pixels": 64,
        "patch_size_m": 2.0,
    },
}


@st.composite
def sidecars(draw):
    if draw(st.integers(0, 4)) == 0:
        return draw(json_value)  # anything at all
    meta = copy.deepcopy(GOOD_META)
    for _ in range(draw(st.integers(1, 3))):
        target = draw(st.sampled_from(["top", "model", "normalization", "cost_statistics"]))
        obj = meta if target == "top" else meta.get(target)
        if not isinstance(obj, dict) or not obj:
            continue
        key = draw(st.sampled_from(sorted(obj)))
        if draw(st.booleans()):
            obj[key] = draw(json_value)
        else:
            obj.pop(key)
    return json.loads(json.dumps(meta))  # exactly what json.loads of a sidecar can give


@FUZZ
@given(sidecars())
def test_fuzz_checkpoint_sidecar(meta):
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            validate_metadata(meta)
    except SchemaError:
        return
    try:
        cfg = models.complete_config(meta["model"])
    except models.ModelConfigError:
        return
    assert cfg["type"] in models.MODEL_TYPES
