"""sensor_msgs/PointCloud2 <-> numpy, duck-typed: works for rclpy and rosbags messages alike.

Decoding builds a structured dtype from ``fields`` (explicit offsets, ``itemsize=point_step``)
and views ``data`` through it without copying (a copy only when rows are padded). Encoding
keeps every input field at its input offset and appends new fields after the input
``point_step``; message construction is delegated to a :class:`CloudFactory` so the same code
serves rclpy (``motionbev_ros.cloud_factory``) and rosbags (:func:`rosbags_factory`).

Validity: a point is valid iff x, y and z are finite and not exactly (0, 0, 0). Drivers
(ouster-ros among them) write (0, 0, 0) for "no return", so such points are treated like NaN:
:func:`to_scan` turns them into NaN rows, and every downstream per-point array shares that mask.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from motionbev_core.errors import CloudFormatError
from motionbev_core.io.cloud_kernels import (
    float_offsets_into,
    int_offsets_into,
    loop_column,
    xyz_valid_into,
)
from motionbev_core.scan import Scan, finite_rows
from motionbev_core.stamps import split_stamp, stamp_to_ns

# PointField datatype -> numpy type code (byte order added per cloud).
DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
DATATYPE_NAMES: dict[int, str] = {
    1: "INT8", 2: "UINT8", 3: "INT16", 4: "UINT16",
    5: "INT32", 6: "UINT32", 7: "FLOAT32", 8: "FLOAT64",
}
_DATATYPE_OF_CODE = {code: datatype for datatype, code in DATATYPES.items()}

INTENSITY_FIELDS = ("intensity", "reflectivity", "i")
TIME_FIELDS = ("t", "time", "timestamp", "time_stamp", "offset_time")
# A float time field whose span over one scan exceeds this many units is taken as nanoseconds.
FLOAT_TIME_MAX_SECONDS_SPAN = 10.0
# The largest point_step a record layout can have (numpy's dtype itemsize is a C int).
MAX_POINT_STEP = 2**31 - 1


@dataclass(frozen=True)
class FieldSpec:
    """One sensor_msgs/PointField."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass
class DecodedCloud:
    """A decoded PointCloud2, flattened row-major to N = height * width points."""

    records: np.ndarray           # structured [N], every input field in input order (read-only)
    xyz: np.ndarray               # float32 [N, 3], raw values (invalid rows included)
    intensity: np.ndarray | None  # float32 [N]
    time: np.ndarray | None       # float64 [N], seconds since the earliest point of the scan
    valid: np.ndarray             # bool [N]: finite x, y, z and not exactly (0, 0, 0)
    height: int
    width: int

    def __len__(self) -> int:
        return len(self.records)


class CloudFactory(Protocol):
    """Builds a PointCloud2 message of one library from plain values (all keyword arguments).

    ``header`` is the input header (duck-typed: ``stamp`` and ``frame_id``; the factory makes its
    own copy in its library's types). ``data`` is a contiguous uint8 array of ``row_step * height``
    bytes; one from :meth:`buffer` becomes the message's data without a copy.
    """

    def __call__(
        self, *, header: Any, height: int, width: int, fields: list[FieldSpec],
        is_bigendian: bool, point_step: int, row_step: int, data: np.ndarray, is_dense: bool,
    ) -> Any: ...

    def buffer(self, nbytes: int) -> np.ndarray:
        """A zeroed, writable uint8 [nbytes] array that :meth:`__call__` takes as is."""
        ...


def field_specs(msg: Any) -> list[FieldSpec]:
    """The message's fields as :class:`FieldSpec`, checked for unknown types and duplicates."""
    specs: list[FieldSpec] = []
    seen: set[str] = set()
    for f in _attr(msg, "fields"):
        spec = FieldSpec(str(f.name), int(f.offset), int(f.datatype), int(f.count))
        if not spec.name:
            raise CloudFormatError("PointCloud2 has a field with an empty name")
        if spec.name in seen:
            raise CloudFormatError(f"PointCloud2 has duplicate field name '{spec.name}'")
        if spec.datatype not in DATATYPES:
            raise CloudFormatError(
                f"field '{spec.name}' has unknown datatype {spec.datatype} (expected 1..8)"
            )
        if spec.count < 1:
            raise CloudFormatError(f"field '{spec.name}' has count {spec.count} (expected >= 1)")
        if spec.offset < 0:
            raise CloudFormatError(f"field '{spec.name}' has offset {spec.offset} (expected >= 0)")
        seen.add(spec.name)
        specs.append(spec)
    return specs


def cloud_dtype(fields: list[FieldSpec], point_step: int, is_bigendian: bool) -> np.dtype:
    """Structured dtype with explicit offsets and ``itemsize=point_step`` (padding allowed)."""
    if not 0 < point_step <= MAX_POINT_STEP:
        raise CloudFormatError(f"point_step is {point_step} (must be in 1..{MAX_POINT_STEP})")
    order = ">" if is_bigendian else "<"
    formats = []
    for f in fields:
        base = np.dtype(order + DATATYPES[f.datatype])
        if f.offset + base.itemsize * f.count > point_step:
            raise CloudFormatError(
                f"field '{f.name}' (offset {f.offset}, {base.itemsize} bytes x {f.count}) "
                f"does not fit in point_step {point_step}"
            )
        formats.append(base if f.count == 1 else (base, (f.count,)))
    return np.dtype({
        "names": [f.name for f in fields],
        "formats": formats,
        "offsets": [f.offset for f in fields],
        "itemsize": point_step,
    })


def decode(msg: Any) -> DecodedCloud:
    """Decode a PointCloud2 (rclpy or rosbags) into a zero-copy record view plus xyz/valid."""
    height, width = int(_attr(msg, "height")), int(_attr(msg, "width"))
    point_step, row_step = int(_attr(msg, "point_step")), int(_attr(msg, "row_step"))
    fields = field_specs(msg)
    by_name = {f.name: f for f in fields}
    dtype = cloud_dtype(fields, point_step, bool(_attr(msg, "is_bigendian")))
    for axis in "xyz":
        spec = by_name.get(axis)
        if spec is None:
            raise CloudFormatError(
                f"PointCloud2 has no '{axis}' field (fields: {', '.join(by_name) or 'none'})"
            )
        if spec.datatype not in (7, 8) or spec.count != 1:
            raise CloudFormatError(
                f"field '{axis}' is {DATATYPE_NAMES[spec.datatype]} x {spec.count}; "
                "x, y, z must be FLOAT32 or FLOAT64 with count 1"
            )
    if height < 0 or width < 0:
        raise CloudFormatError(f"height {height} and width {width} must be >= 0")
    if row_step < width * point_step:
        raise CloudFormatError(
            f"row_step {row_step} < width * point_step = {width} * {point_step}"
        )
    buf = _as_bytes(_attr(msg, "data"))
    if len(buf) != row_step * height:
        raise CloudFormatError(
            f"data has {len(buf)} bytes, expected row_step * height = {row_step} * {height}"
        )
    records = _record_view(buf, dtype, height, width, row_step)
    xyz, valid = _xyz_and_valid(records)
    return DecodedCloud(
        records=records,
        xyz=xyz,
        intensity=_intensity_of(records, fields),
        time=_time_of(records, fields),
        valid=valid,
        height=height,
        width=width,
    )


def to_scan(msg: Any, stamp_ns: int | None = None) -> Scan:
    """Decode ``msg`` into a :class:`Scan`; invalid points become NaN rows (a copy)."""
    cloud = decode(msg)
    xyz = cloud.xyz  # already a fresh array
    if not cloud.valid.all():
        xyz[~cloud.valid] = np.nan
    header = _attr(msg, "header")
    return Scan(
        xyz=xyz,
        stamp_ns=stamp_to_ns(header.stamp) if stamp_ns is None else stamp_ns,
        frame_id=str(header.frame_id),
        intensity=cloud.intensity,
        fields=cloud.records,
        header=header,
        time=cloud.time,
        shape=(cloud.height, cloud.width) if cloud.height > 1 else None,
    )


def xyz_of(records: np.ndarray) -> np.ndarray:
    """Contiguous float32 [N, 3] copy of the records' x, y, z (any float type, any byte order)."""
    xyz = np.empty((len(records), 3), dtype=np.float32)
    with np.errstate(over="ignore"):  # a float64 beyond float32 becomes Inf: an invalid point
        for i, axis in enumerate("xyz"):
            xyz[:, i] = records[axis]
    return xyz


def _xyz_and_valid(records: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`xyz_of` and its :func:`valid_xyz`, in one compiled pass."""
    xyz = np.empty((len(records), 3), dtype=np.float32)
    valid = np.empty(len(records), dtype=bool)
    xyz_valid_into(*(loop_column(records[axis]) for axis in "xyz"), xyz, valid)
    return xyz, valid


def valid_xyz(xyz: np.ndarray) -> np.ndarray:
    """The one validity mask: finite x, y, z and not exactly (0, 0, 0) (a driver's 'no return')."""
    return finite_rows(xyz) & ((xyz[:, 0] != 0) | (xyz[:, 1] != 0) | (xyz[:, 2] != 0))


def encode(
    records: np.ndarray,
    extra: dict[str, np.ndarray],
    header: Any,
    msg_factory: CloudFactory,
    shape: tuple[int, int] | None = None,
    is_dense: bool | None = None,
    rows: np.ndarray | None = None,
) -> Any:
    """Build a little-endian PointCloud2 from ``records`` (or, with ``rows``, the records at
    those indices) plus ``extra`` fields: unorganised (height 1), or ``shape`` = (height, width)
    for an organised cloud (rows row-major).
    The points are written once, straight into the factory's :meth:`~CloudFactory.buffer`.

    Every input field keeps its input offset (padding bytes are copied too); each extra field
    is appended after the input point_step at the next offset aligned to its element size
    (e.g. ``label`` uint8 at point_step, ``moving_prob`` float32 at the next multiple of 4), and
    the output point_step is rounded up to the largest extra alignment. ``is_dense``: whether
    every x, y, z is finite (computed when not given). ``extra`` arrays have shape [N] or
    [N, count].
    """
    records = np.asarray(records)
    if records.dtype.names is None or records.ndim != 1:
        raise CloudFormatError(f"records must be a 1-D structured array, got {records.dtype}")
    n = len(records) if rows is None else len(rows)
    out_fields = _specs_of_dtype(records.dtype)
    end, align = records.dtype.itemsize, 1
    arrays = {}
    for name, values in extra.items():
        arr = np.asarray(values)
        if name in records.dtype.names:
            raise CloudFormatError(f"extra field '{name}' already exists in the input cloud")
        if arr.ndim not in (1, 2) or len(arr) != n:
            raise CloudFormatError(
                f"extra field '{name}' has shape {arr.shape}, expected [{n}] or [{n}, count]"
            )
        datatype = _datatype_of(arr.dtype, name)
        size = arr.dtype.itemsize
        offset = -(-end // size) * size
        count = 1 if arr.ndim == 1 else arr.shape[1]
        out_fields.append(FieldSpec(name, offset, datatype, count))
        end, align = offset + size * count, max(align, size)
        arrays[name] = arr
    point_step = -(-end // align) * align
    height, width = (1, n) if shape is None else shape
    if height * width != n:
        raise CloudFormatError(f"shape {shape} does not hold {n} points")
    data = msg_factory.buffer(n * point_step)
    out = data.view(cloud_dtype(out_fields, point_step, is_bigendian=False))
    _copy_records(records, out, rows)
    for name, arr in arrays.items():
        out[name] = arr
    if is_dense is None:
        is_dense = bool(np.isfinite(xyz_of(out)).all())
    return msg_factory(
        header=header,
        height=height,
        width=width,
        fields=out_fields,
        is_bigendian=False,
        point_step=point_step,
        row_step=point_step * width,
        data=data,
        is_dense=is_dense,
    )


def zeroed_bytes(nbytes: int) -> np.ndarray:
    """The default :meth:`CloudFactory.buffer`: a numpy uint8 array."""
    return np.zeros(nbytes, dtype=np.uint8)


class MessageFactory:
    """A :class:`CloudFactory` for any PointCloud2 message classes (rclpy or rosbags).

    ``cloud_cls`` is called with every field as a keyword; ``data_type`` turns the uint8 array
    into what its ``data`` field wants, and ``buffer`` allocates arrays it takes without a copy.
    A ROS 1 header's ``seq`` is copied when the header class has one.
    """

    def __init__(self, cloud_cls: Callable[..., Any], field_cls: Any, header_cls: Any,
                 time_cls: Any, data_type: Callable[[np.ndarray], Any] = np.asarray,
                 buffer: Callable[[int], np.ndarray] = zeroed_bytes) -> None:
        self.cloud_cls, self.field_cls, self.header_cls, self.time_cls = (
            cloud_cls, field_cls, header_cls, time_cls)
        self.data_type = data_type
        self._buffer = buffer
        fields_of = getattr(header_cls, "__dataclass_fields__", None) or {}
        self._has_seq = "seq" in fields_of

    def __call__(self, *, header: Any, height: int, width: int, fields: list[FieldSpec],
                 is_bigendian: bool, point_step: int, row_step: int, data: np.ndarray,
                 is_dense: bool) -> Any:
        sec, nanosec = split_stamp(stamp_to_ns(header.stamp))
        head = {"stamp": self.time_cls(sec=sec, nanosec=nanosec),
                "frame_id": str(header.frame_id)}
        if self._has_seq:
            head["seq"] = int(getattr(header, "seq", 0))
        return self.cloud_cls(
            header=self.header_cls(**head),
            height=height,
            width=width,
            fields=[self.field_cls(name=f.name, offset=f.offset, datatype=f.datatype,
                                   count=f.count) for f in fields],
            is_bigendian=is_bigendian,
            point_step=point_step,
            row_step=row_step,
            data=self.data_type(data),
            is_dense=is_dense,
        )

    def buffer(self, nbytes: int) -> np.ndarray:
        """A zeroed, writable uint8 [nbytes] array that :meth:`__call__` takes as is."""
        return self._buffer(nbytes)


def rosbags_factory(typestore: Any) -> CloudFactory:
    """A :class:`CloudFactory` building PointCloud2 dataclasses of a rosbags typestore
    (ROS 2 and ROS 1 stores)."""
    types = typestore.types
    return MessageFactory(types["sensor_msgs/msg/PointCloud2"],
                           types["sensor_msgs/msg/PointField"], types["std_msgs/msg/Header"],
                           types["builtin_interfaces/msg/Time"])


def _attr(msg: Any, name: str) -> Any:
    try:
        return getattr(msg, name)
    except AttributeError:
        raise CloudFormatError(f"not a PointCloud2: message has no '{name}'") from None


def _as_bytes(data: Any) -> np.ndarray:
    """uint8 view of a bytes-like ``data`` (array.array, bytes, numpy); a copy for a list."""
    try:
        buf = np.frombuffer(data, dtype=np.uint8)
    except (TypeError, ValueError):
        buf = np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)
    buf = buf.view()
    buf.flags.writeable = False  # never write into the message
    return buf


def _record_view(
    buf: np.ndarray, dtype: np.dtype, height: int, width: int, row_step: int
) -> np.ndarray:
    if height * width == 0:
        records = np.zeros(0, dtype=dtype)
    else:
        grid = np.ndarray(
            shape=(height, width), dtype=dtype, buffer=buf, strides=(row_step, dtype.itemsize)
        )
        records = grid.reshape(-1)  # a view unless rows are padded
    records.flags.writeable = False
    return records


def _scalar_field(records: np.ndarray, fields: list[FieldSpec], names: tuple[str, ...]):
    by_name = {f.name: f for f in fields}
    for name in names:
        if name in by_name and by_name[name].count == 1:
            return by_name[name], records[name]
    return None, None


def _intensity_of(records: np.ndarray, fields: list[FieldSpec]) -> np.ndarray | None:
    _, values = _scalar_field(records, fields, INTENSITY_FIELDS)
    if values is None:
        return None
    with np.errstate(over="ignore"):  # a float64 beyond float32 becomes inf, as in xyz_of
        return values.astype(np.float32)


def _time_of(records: np.ndarray, fields: list[FieldSpec]) -> np.ndarray | None:
    """Per-point seconds since the earliest point, from the first time field found.

    Heuristics: an integer field counts nanoseconds (Ouster ``t``, Livox ``offset_time``,
    Nebula ``time_stamp``). A float field counts seconds (Velodyne ``time``, Hesai
    ``timestamp``), unless its span over the scan exceeds ``FLOAT_TIME_MAX_SECONDS_SPAN``, which
    no sweep lasts: then it counts nanoseconds (livox_ros_driver2 absolute float64 ``timestamp``).
    Offsets are taken relative to the minimum finite value, so relative, negative (relative to
    the scan end) and absolute encodings all give [0, sweep duration].
    """
    spec, values = _scalar_field(records, fields, TIME_FIELDS)
    if spec is None or len(values) == 0:
        return None
    out = np.empty(len(values), dtype=np.float64)
    if spec.datatype < 7:
        int_offsets_into(loop_column(values), out)
    else:
        float_offsets_into(loop_column(values), FLOAT_TIME_MAX_SECONDS_SPAN, out)
    return out


def _datatype_of(dtype: np.dtype, name: str) -> int:
    datatype = _DATATYPE_OF_CODE.get(dtype.kind + str(dtype.itemsize))
    if datatype is None:
        raise CloudFormatError(
            f"field '{name}' has dtype {dtype}, which PointCloud2 cannot carry "
            "(int8/16/32, uint8/16/32, float32/64)"
        )
    return datatype


def _specs_of_dtype(dtype: np.dtype) -> list[FieldSpec]:
    specs = []
    fields: Mapping[str, tuple] = dtype.fields or {}   # callers pass structured dtypes only
    for name in dtype.names or ():
        fdt, offset = fields[name][:2]
        if fdt.base.names is not None or len(fdt.shape) > 1:
            raise CloudFormatError(f"field '{name}' has nested dtype {fdt}")
        count = fdt.shape[0] if fdt.shape else 1
        specs.append(FieldSpec(name, offset, _datatype_of(fdt.base, name), count))
    return specs


def _copy_records(records: np.ndarray, out: np.ndarray, rows: np.ndarray | None) -> None:
    """Copy every input field of ``records`` (of ``records[rows]``) into ``out`` (bytes as-is,
    padding too, when already little-endian)."""
    if len(out) == 0:
        return
    if records.dtype.newbyteorder("<") != records.dtype:
        src = records if rows is None else records[rows]
        for name in records.dtype.names or ():
            out[name] = src[name]
        return
    step = records.dtype.itemsize
    if rows is not None and out.dtype.itemsize == step:  # gathered straight into the output
        np.take(_opaque_rows(records), rows, out=out.view(f"V{step}"))
        return
    src = records if rows is None else take_records(records, rows)
    raw = np.ascontiguousarray(src).view(np.uint8).reshape(len(src), step)
    out.view(np.uint8).reshape(len(out), out.dtype.itemsize)[:, :step] = raw


def _opaque_rows(records: np.ndarray) -> np.ndarray:
    """The records as one opaque item each (numpy copies those 5x faster than
    [N, itemsize] bytes, and with their padding)."""
    return np.ascontiguousarray(records).view(np.uint8).reshape(-1).view(f"V{records.itemsize}")


def take_records(records: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``records[idx]`` with the padding bytes too (numpy's own fancy indexing of a structured
    array with gaps leaves them uninitialised, which would leak into the output cloud)."""
    return _opaque_rows(records)[idx].view(records.dtype)
