"""Conversions between ROS messages and numpy, the only place in Python that knows both.

GridMap (``hdif/GridMap``, wire-compatible with ``grid_map_msgs/GridMap``) follows grid_map exactly
(docs/design.md): the info pose is the map centre, each layer is a column-major ``Float32MultiArray``
with ``dim[0] = column_index`` and ``dim[1] = row_index``, index (0, 0) is the (+x, +y) corner, the
circular-buffer start indices are honoured on read and written as zero, NaN marks an invalid cell.

PointCloud2 is read without Python loops through a structured numpy dtype built from the message's
own field table, so any field order, padding, ``point_step`` and ``row_step`` work.

Large float arrays are the whole cost of a GridMap message, and genpy's generated code packs them
element by element (tens of milliseconds per 600 x 600 layer) while its numpy variant calls
``ndarray.tostring``, which numpy 2 removed. :class:`GridMapFast` is therefore a drop-in subclass of
``hdif/GridMap`` (same type and MD5) that (de)serialises layers with ``tobytes``/``frombuffer``;
publish and subscribe with it. Its wire bytes are tested to equal genpy's.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import genpy
import numpy as np
from geometry_msgs.msg import Pose
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float32MultiArray, Header, MultiArrayDimension

from hdif.grid import GridGeometry
from hdif.msg import GridMap, GridMapInfo

__all__ = [
    "GridMapData",
    "GridMapFast",
    "gridmap_from_arrays",
    "gridmap_to_arrays",
    "pointcloud2_to_xyzrgb",
    "xyzrgb_to_pointcloud2",
    "xyzi_to_pointcloud2",
    "rgb_valid_mask",
    "MessageFormatError",
]


class MessageFormatError(ValueError):
    """A message that cannot be interpreted; the text names what is wrong."""


# --------------------------------------------------------------------------------------------
# GridMap
# --------------------------------------------------------------------------------------------


@dataclass
class GridMapData:
    """A decoded GridMap: geometry plus layers of shape (rows, cols) in logical index order."""

    geometry: GridGeometry
    layers: dict[str, np.ndarray]
    frame_id: str = ""
    stamp: genpy.Time = field(default_factory=genpy.Time)
    basic_layers: tuple[str, ...] = ()
    center_z: float = 0.0

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.layers[name]
        except KeyError:
            raise KeyError(f"GridMap has no layer '{name}' (layers: {list(self.layers)})") from None


def _check_layer_names(names: Sequence[str], basic: Sequence[str]) -> None:
    seen = set()
    for n in names:
        if not isinstance(n, str) or not n:
            raise MessageFormatError(f"GridMap layer names must be non-empty strings, got {n!r}")
        if n in seen:
            raise MessageFormatError(f"GridMap layer name '{n}' is repeated")
        seen.add(n)
    for b in basic:
        if b not in seen:
            raise MessageFormatError(f"GridMap basic layer '{b}' is not one of the layers {list(names)}")


def gridmap_from_arrays(
    layers: Mapping[str, np.ndarray],
    geometry: GridGeometry,
    frame_id: str = "",
    stamp: genpy.Time | None = None,
    basic_layers: Iterable[str] = (),
    center_z: float = 0.0,
    seq: int = 0,
) -> GridMapFast:
    """Builds a GridMap from ``{name: (rows, cols) array}``; start indices are written as zero."""
    names = list(layers.keys())
    basic = list(basic_layers)
    _check_layer_names(names, basic)
    rows, cols = geometry.rows, geometry.cols
    msg = GridMapFast()
    msg.info.header.seq = seq
    msg.info.header.frame_id = frame_id
    msg.info.header.stamp = stamp if stamp is not None else genpy.Time()
    msg.info.resolution = float(geometry.resolution)
    msg.info.length_x = float(geometry.length_x)
    msg.info.length_y = float(geometry.length_y)
    msg.info.pose.position.x = float(geometry.center_x)
    msg.info.pose.position.y = float(geometry.center_y)
    msg.info.pose.position.z = float(center_z)
    msg.info.pose.orientation.w = 1.0
    msg.layers = names
    msg.basic_layers = basic
    msg.data = []
    for name in names:
        arr = np.asarray(layers[name])
        if arr.shape != (rows, cols):
            raise MessageFormatError(f"GridMap layer '{name}' has shape {arr.shape}, geometry is {rows} x {cols}")
        m = Float32MultiArray()
        m.layout.dim = [
            MultiArrayDimension(label="column_index", size=cols, stride=rows * cols),
            MultiArrayDimension(label="row_index", size=rows, stride=rows),
        ]
        m.layout.data_offset = 0
        # Column-major: element (row, col) at col * rows + row, i.e. the transpose in C order.
        m.data = np.ascontiguousarray(arr.T, dtype=np.float32).reshape(-1)
        msg.data.append(m)
    msg.outer_start_index = 0
    msg.inner_start_index = 0
    return msg


MAX_CELLS = 1 << 20  # cells a side: a length / resolution beyond this is a corrupt header, not a map


def gridmap_to_arrays(msg: GridMap) -> GridMapData:
    """Decodes any GridMap (any start index, list or ndarray data) into logical-order arrays."""
    info = msg.info
    res = float(info.resolution)
    if not (np.isfinite(res) and res > 0):
        raise MessageFormatError(f"GridMap resolution must be finite and > 0, got {res}")
    cells_x, cells_y = info.length_x / res, info.length_y / res
    if not (np.isfinite(cells_x) and np.isfinite(cells_y) and abs(cells_x) <= MAX_CELLS and abs(cells_y) <= MAX_CELLS):
        raise MessageFormatError(
            f"GridMap length {info.length_x} x {info.length_y} m at {res} m is not a grid of "
            f"at most {MAX_CELLS} cells a side"
        )
    rows = int(round(info.length_x / res))
    cols = int(round(info.length_y / res))
    if (
        rows < 0
        or cols < 0
        or abs(rows * res - info.length_x) > 1e-6 * max(1.0, info.length_x)
        or abs(cols * res - info.length_y) > 1e-6 * max(1.0, info.length_y)
    ):
        raise MessageFormatError(
            f"GridMap length {info.length_x} x {info.length_y} m is not a whole number of {res} m cells"
        )
    names = list(msg.layers)
    _check_layer_names(names, list(msg.basic_layers))
    if len(msg.data) != len(names):
        raise MessageFormatError(f"GridMap has {len(names)} layer names but {len(msg.data)} data arrays")
    outer, inner = int(msg.outer_start_index), int(msg.inner_start_index)
    if (rows and outer >= rows) or (cols and inner >= cols):
        raise MessageFormatError(f"GridMap start index ({outer}, {inner}) outside the {rows} x {cols} buffer")
    layers: dict[str, np.ndarray] = {}
    for name, arr_msg in zip(names, msg.data):
        dims = arr_msg.layout.dim
        if len(dims) != 2:
            raise MessageFormatError(f"GridMap layer '{name}' has {len(dims)} dims, expected 2")
        if dims[0].label != "column_index" or dims[1].label != "row_index":
            raise MessageFormatError(
                f"GridMap layer '{name}' is not column-major: dim labels "
                f"({dims[0].label!r}, {dims[1].label!r}), expected ('column_index', 'row_index')"
            )
        if dims[0].size != cols or dims[1].size != rows:
            raise MessageFormatError(
                f"GridMap layer '{name}' dims {dims[1].size} rows x {dims[0].size} cols disagree "
                f"with the info's {rows} x {cols}"
            )
        data = np.asarray(arr_msg.data, dtype=np.float32)
        offset = int(arr_msg.layout.data_offset)
        if data.size - offset != rows * cols:
            raise MessageFormatError(f"GridMap layer '{name}' has {data.size - offset} values, dims say {rows * cols}")
        buf = data[offset:].reshape(cols, rows).T  # storage order (row, col)
        if outer or inner:
            # Storage index = (logical + start) mod size, so logical = roll by -start.
            buf = np.roll(buf, shift=(-outer, -inner), axis=(0, 1))
        layers[name] = np.ascontiguousarray(buf)
    p = info.pose.position
    geometry = GridGeometry(res, rows, cols, float(p.x), float(p.y))
    return GridMapData(geometry, layers, info.header.frame_id, info.header.stamp, tuple(msg.basic_layers), float(p.z))


_U32 = struct.Struct("<I")
_HEADER_NUMS = struct.Struct("<3I")
_INFO_NUMS = struct.Struct("<10d")
_DIM_NUMS = struct.Struct("<2I")
_START = struct.Struct("<2H")


def _write_string(buff, s: str) -> None:
    b = s.encode("utf-8")
    buff.write(_U32.pack(len(b)))
    buff.write(b)


class _Reader:
    __slots__ = ("data", "pos")

    def __init__(self, data):
        self.data = memoryview(data)
        self.pos = 0

    def take(self, n: int) -> memoryview:
        end = self.pos + n
        if end > len(self.data):
            raise genpy.DeserializationError(f"GridMap buffer truncated: need {end} bytes, have {len(self.data)}")
        out = self.data[self.pos : end]
        self.pos = end
        return out

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def string(self) -> str:
        raw = bytes(self.take(self.u32()))
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise genpy.DeserializationError(f"GridMap string is not UTF-8 ({e})") from None


class GridMapFast(GridMap):
    """``hdif/GridMap`` with vectorised layer (de)serialisation; same type, MD5 and wire bytes."""

    __slots__ = ()

    def serialize(self, buff):
        h = self.info.header
        buff.write(_HEADER_NUMS.pack(h.seq, h.stamp.secs, h.stamp.nsecs))
        _write_string(buff, h.frame_id)
        p, q = self.info.pose.position, self.info.pose.orientation
        buff.write(
            _INFO_NUMS.pack(
                self.info.resolution, self.info.length_x, self.info.length_y, p.x, p.y, p.z, q.x, q.y, q.z, q.w
            )
        )
        for names in (self.layers, self.basic_layers):
            buff.write(_U32.pack(len(names)))
            for n in names:
                _write_string(buff, n)
        buff.write(_U32.pack(len(self.data)))
        for arr in self.data:
            buff.write(_U32.pack(len(arr.layout.dim)))
            for d in arr.layout.dim:
                _write_string(buff, d.label)
                buff.write(_DIM_NUMS.pack(d.size, d.stride))
            buff.write(_U32.pack(arr.layout.data_offset))
            values = np.asarray(arr.data, dtype="<f4")
            buff.write(_U32.pack(values.size))
            buff.write(values.tobytes())
        buff.write(_START.pack(self.outer_start_index, self.inner_start_index))

    def deserialize(self, str_):
        r = _Reader(str_)
        info = GridMapInfo()
        seq, secs, nsecs = _HEADER_NUMS.unpack(r.take(12))
        info.header = Header(seq=seq, stamp=genpy.Time(secs, nsecs), frame_id=r.string())
        nums = _INFO_NUMS.unpack(r.take(80))
        info.resolution, info.length_x, info.length_y = nums[:3]
        info.pose = Pose()
        (
            info.pose.position.x,
            info.pose.position.y,
            info.pose.position.z,
            info.pose.orientation.x,
            info.pose.orientation.y,
            info.pose.orientation.z,
            info.pose.orientation.w,
        ) = nums[3:]
        self.info = info
        self.layers = [r.string() for _ in range(r.u32())]
        self.basic_layers = [r.string() for _ in range(r.u32())]
        self.data = []
        for _ in range(r.u32()):
            m = Float32MultiArray()
            dims = []
            for _ in range(r.u32()):
                label = r.string()
                size, stride = _DIM_NUMS.unpack(r.take(8))
                dims.append(MultiArrayDimension(label=label, size=size, stride=stride))
            m.layout.dim = dims
            m.layout.data_offset = r.u32()
            n = r.u32()
            m.data = np.frombuffer(r.take(4 * n), dtype="<f4").astype(np.float32, copy=False)
            self.data.append(m)
        self.outer_start_index, self.inner_start_index = _START.unpack(r.take(4))
        if r.pos != len(r.data):
            raise genpy.DeserializationError(f"GridMap buffer has {len(r.data) - r.pos} trailing bytes")
        return self


# --------------------------------------------------------------------------------------------
# PointCloud2
# --------------------------------------------------------------------------------------------

_PF_NUMPY = {
    PointField.INT8: "i1",
    PointField.UINT8: "u1",
    PointField.INT16: "i2",
    PointField.UINT16: "u2",
    PointField.INT32: "i4",
    PointField.UINT32: "u4",
    PointField.FLOAT32: "f4",
    PointField.FLOAT64: "f8",
}


def _field_table(msg: PointCloud2) -> dict[str, PointField]:
    table = {}
    for f in msg.fields:
        if f.datatype not in _PF_NUMPY:
            raise MessageFormatError(f"PointCloud2 field '{f.name}' has unknown datatype {f.datatype}")
        size = np.dtype(_PF_NUMPY[f.datatype]).itemsize * max(1, f.count)
        if f.offset + size > msg.point_step:
            raise MessageFormatError(
                f"PointCloud2 field '{f.name}' (offset {f.offset}, {size} bytes) overruns point_step {msg.point_step}"
            )
        table[f.name] = f
    return table


def pointcloud2_to_xyzrgb(msg: PointCloud2, require_rgb: bool = True, drop_invalid: bool = False):
    """Returns ``(xyz float32 (N, 3), rgb uint8 (N, 3) or None)`` for a PointCloud2.

    Accepts x, y, z as float32 or float64 and colour as ``rgb`` (packed float32 or uint32, PCL's
    0x00RRGGBB layout) or ``rgba`` (uint32); any field order, padding, ``point_step`` and
    ``row_step``; organised or not. Points are returned row by row; with ``drop_invalid`` those with
    a non-finite coordinate are removed (``is_dense`` false clouds carry NaNs). Big-endian clouds,
    missing fields and sizes that disagree with the data raise :class:`MessageFormatError`.
    """
    if msg.is_bigendian:
        raise MessageFormatError("PointCloud2 is big-endian; only little-endian clouds are supported")
    table = _field_table(msg)
    missing = [n for n in ("x", "y", "z") if n not in table]
    if missing:
        raise MessageFormatError(f"PointCloud2 is missing field(s) {missing} (has {list(table)})")
    colour = next((n for n in ("rgb", "rgba") if n in table), None)
    if colour is None and require_rgb:
        raise MessageFormatError(f"PointCloud2 has no 'rgb' or 'rgba' field (has {list(table)})")
    width, height, step, row_step = msg.width, msg.height, msg.point_step, msg.row_step
    data = msg.data
    n_points = width * height
    if step <= 0 and n_points:
        raise MessageFormatError(f"PointCloud2 point_step is {step}")
    if row_step < width * step:
        raise MessageFormatError(f"PointCloud2 row_step {row_step} < width {width} x point_step {step}")
    if len(data) != row_step * height:
        raise MessageFormatError(
            f"PointCloud2 data has {len(data)} bytes, row_step {row_step} x height {height} = {row_step * height}"
        )
    names, formats, offsets = [], [], []
    for n in ("x", "y", "z"):
        f = table[n]
        names.append(n)
        formats.append(_PF_NUMPY[f.datatype])
        offsets.append(f.offset)
    if colour is not None:
        f = table[colour]
        if f.datatype not in (PointField.FLOAT32, PointField.UINT32):
            raise MessageFormatError(
                f"PointCloud2 field '{colour}' must be packed float32 or uint32, got datatype {f.datatype}"
            )
        # Little-endian 0x00RRGGBB (or 0xAARRGGBB): bytes are B, G, R[, A]; read them directly.
        names += ["b", "g", "r"]
        formats += ["u1", "u1", "u1"]
        offsets += [f.offset, f.offset + 1, f.offset + 2]
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    if n_points == 0:
        pts = np.zeros(0, dtype=dtype)
    elif row_step == width * step:
        pts = np.frombuffer(data, dtype=dtype, count=n_points)
    else:  # padded rows: drop each row's tail, then view as points
        raw = np.frombuffer(data, dtype=np.uint8).reshape(height, row_step)[:, : width * step]
        pts = np.ascontiguousarray(raw).view(dtype).reshape(-1)
    xyz = np.empty((n_points, 3), dtype=np.float32)
    xyz[:, 0] = pts["x"]
    xyz[:, 1] = pts["y"]
    xyz[:, 2] = pts["z"]
    rgb = None
    if colour is not None:
        rgb = np.empty((n_points, 3), dtype=np.uint8)
        rgb[:, 0] = pts["r"]
        rgb[:, 1] = pts["g"]
        rgb[:, 2] = pts["b"]
    if drop_invalid:
        ok = np.isfinite(xyz).all(axis=1)
        if not ok.all():
            xyz = xyz[ok]
            rgb = rgb[ok] if rgb is not None else None
    return xyz, rgb


_XYZRGB_FIELDS = [
    PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1),
    PointField(name="y", offset=4, datatype=PointField.FLOAT32, count=1),
    PointField(name="z", offset=8, datatype=PointField.FLOAT32, count=1),
    PointField(name="rgb", offset=12, datatype=PointField.FLOAT32, count=1),
]
_XYZRGB_DTYPE = np.dtype(
    {
        "names": ["x", "y", "z", "b", "g", "r", "a"],
        "formats": ["<f4", "<f4", "<f4", "u1", "u1", "u1", "u1"],
        "offsets": [0, 4, 8, 12, 13, 14, 15],
        "itemsize": 16,
    }
)


def xyzrgb_to_pointcloud2(
    xyz: np.ndarray, rgb: np.ndarray | None, frame_id: str = "", stamp: genpy.Time | None = None
) -> PointCloud2:
    """Builds an unorganised x, y, z, rgb (PCL packed float32) cloud from (N, 3) arrays."""
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise MessageFormatError(f"xyz must have shape (N, 3), got {xyz.shape}")
    n = xyz.shape[0]
    pts = np.zeros(n, dtype=_XYZRGB_DTYPE)
    pts["x"], pts["y"], pts["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.shape != (n, 3):
            raise MessageFormatError(f"rgb must have shape ({n}, 3), got {rgb.shape}")
        pts["r"], pts["g"], pts["b"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp if stamp is not None else genpy.Time()
    msg.height = 1
    msg.width = n
    msg.fields = list(_XYZRGB_FIELDS)
    msg.is_bigendian = False
    msg.point_step = 16
    msg.row_step = 16 * n
    msg.data = pts.tobytes()
    msg.is_dense = bool(np.isfinite(xyz).all())
    return msg


_XYZI_FIELDS = [
    PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1),
    PointField(name="y", offset=4, datatype=PointField.FLOAT32, count=1),
    PointField(name="z", offset=8, datatype=PointField.FLOAT32, count=1),
    PointField(name="intensity", offset=12, datatype=PointField.FLOAT32, count=1),
]


def xyzi_to_pointcloud2(
    xyz: np.ndarray, intensity: np.ndarray, frame_id: str = "", stamp: genpy.Time | None = None
) -> PointCloud2:
    """Builds an unorganised x, y, z, intensity (float32) cloud: a raw lidar scan, no colour."""
    xyz = np.asarray(xyz, dtype=np.float32)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise MessageFormatError(f"xyz must have shape (N, 3), got {xyz.shape}")
    n = xyz.shape[0]
    intensity = np.asarray(intensity, dtype=np.float32).reshape(-1)
    if intensity.shape != (n,):
        raise MessageFormatError(f"intensity must have shape ({n},), got {intensity.shape}")
    pts = np.empty((n, 4), dtype="<f4")
    pts[:, :3] = xyz
    pts[:, 3] = intensity
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp if stamp is not None else genpy.Time()
    msg.height, msg.width = 1, n
    msg.fields = list(_XYZI_FIELDS)
    msg.is_bigendian = False
    msg.point_step, msg.row_step = 16, 16 * n
    msg.data = pts.tobytes()
    msg.is_dense = bool(np.isfinite(xyz).all())
    return msg


def rgb_valid_mask(msg: PointCloud2) -> np.ndarray | None:
    """Per point (row by row), False where the packed float32 ``rgb`` field is NaN: the colouriser's
    (and PCL's) mark for a point no camera coloured. None when the cloud has no float32 ``rgb``
    field (a uint32 or ``rgba`` colour cannot carry the mark)."""
    table = _field_table(msg)
    f = table.get("rgb")
    if f is None or f.datatype != PointField.FLOAT32:
        return None
    n = msg.width * msg.height
    if n == 0:
        return np.zeros(0, dtype=bool)
    raw = np.frombuffer(msg.data, dtype=np.uint8).reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step]
    raw = np.ascontiguousarray(raw).reshape(n, msg.point_step)[:, f.offset : f.offset + 4]
    return ~np.isnan(np.ascontiguousarray(raw).view("<f4").reshape(-1))


def latest_rotation(tf_buffer, target: str, source: str) -> tuple:
    """Rotation (x, y, z, w) of the latest tf ``target`` <- ``source`` in ``tf_buffer``; a
    LookupError carrying tf2's reason when there is none (the nodes that rotate the IMU into the
    base frame, hdif.imu_frame.VerticalAcceleration, take it as their lookup)."""
    import rospy
    import tf2_ros

    try:
        r = tf_buffer.lookup_transform(target, source, rospy.Time(0)).transform.rotation
    except (
        tf2_ros.LookupException,
        tf2_ros.ConnectivityException,
        tf2_ros.ExtrapolationException,
        tf2_ros.InvalidArgumentException,
    ) as e:
        raise LookupError(str(e).strip().rstrip(".") or type(e).__name__) from None
    return (r.x, r.y, r.z, r.w)
