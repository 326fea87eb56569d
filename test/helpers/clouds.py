"""PointCloud2 test messages: layouts, random records, headers and clouds of either library."""

from __future__ import annotations

import numpy as np
from rosbags.typesys import Stores, get_typestore

from motionbev_core.io.pointcloud2 import FieldSpec, decode, encode, rosbags_factory
from motionbev_core.stamps import stamp_to_ns

ROS2 = get_typestore(Stores.ROS2_JAZZY)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
CODES = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 8}
STAMP_NS = 1_700_000_123_456_789_012


def layout(spec: list[tuple[str, str, int, int]], point_step: int, big: bool = False) -> np.dtype:
    """dtype from (name, code, offset, count) tuples."""
    order = ">" if big else "<"
    return np.dtype({
        "names": [s[0] for s in spec],
        "formats": [np.dtype(order + s[1]) if s[3] == 1 else (order + s[1], (s[3],))
                    for s in spec],
        "offsets": [s[2] for s in spec],
        "itemsize": point_step,
    })


def random_records(dtype: np.dtype, n: int, seed: int = 0) -> np.ndarray:
    """Random field values; padding bytes are garbage (0xAB) so they cannot be mistaken."""
    rng = np.random.default_rng(seed)
    raw = np.full(n * dtype.itemsize, 0xAB, dtype=np.uint8)
    rec = raw.view(dtype)
    for name in dtype.names:
        fdt = dtype.fields[name][0]
        shape = (n, *fdt.shape)
        if fdt.base.kind == "f":
            rec[name] = rng.uniform(-50, 50, shape)
        else:
            info = np.iinfo(fdt.base)
            rec[name] = rng.integers(info.min, info.max, shape, endpoint=True)
    return rec


def ros2_header(stamp_ns: int = STAMP_NS, frame_id: str = "lidar", store=ROS2):
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    time = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    extra = {"seq": 7} if store is ROS1 else {}
    return store.types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id, **extra)


def specs_of(spec: list[tuple[str, str, int, int]]) -> list[FieldSpec]:
    return [FieldSpec(name, offset, CODES[code], count) for name, code, offset, count in spec]


def make_cloud(spec, rows: np.ndarray, *, row_step: int | None = None, big: bool = False,
               factory=None, header=None):
    """Message holding ``rows`` ([H, W] structured) with optional row padding (0xCD bytes)."""
    height, width = rows.shape
    point_step = rows.dtype.itemsize
    row_step = row_step or width * point_step
    data = np.full((height, row_step), 0xCD, dtype=np.uint8)
    data[:, : width * point_step] = rows.view(np.uint8).reshape(height, width * point_step)
    data = data.reshape(-1)
    data.flags.writeable = False  # rosbags hands out read-only arrays
    return (factory or rosbags_factory(ROS2))(
        header=header or ros2_header(), height=height, width=width, fields=specs_of(spec),
        is_bigendian=big, point_step=point_step, row_step=row_step, data=data, is_dense=False,
    )


def bits(values: np.ndarray) -> np.ndarray:
    """Values as native little-endian raw bytes, for bit-exact comparison (NaN-safe)."""
    arr = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("<"))
    return arr.view(np.uint8)


XYZI = [("x", "f4", 0, 1), ("y", "f4", 4, 1), ("z", "f4", 8, 1), ("intensity", "f4", 16, 1),
        ("ring", "u2", 20, 1)]                      # 4 bytes padding after z, 10 at the end
LIVOX = [("x", "f4", 0, 1), ("y", "f4", 4, 1), ("z", "f4", 8, 1), ("intensity", "f4", 12, 1),
         ("tag", "u1", 16, 1), ("line", "u1", 17, 1), ("timestamp", "f8", 18, 1)]
# (spec, point_step, big endian, row padding) of the bit-exact round trips
ROUND_TRIP_LAYOUTS = [(XYZI, 32, False, 0), (XYZI, 24, True, 4), (LIVOX, 26, False, 0),
                      (LIVOX, 26, True, 2)]


def labelled(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    label = rng.choice(np.array([0, 1, 255], dtype=np.uint8), n)
    prob = np.where(label == 255, np.nan, rng.random(n)).astype(np.float32)
    return label, prob


def assert_round_trip(cloud, out, label, prob, idx=slice(None)):
    names = cloud.records.dtype.names
    assert out.records.dtype.names == (*names, "label", "moving_prob")
    for name in names:
        np.testing.assert_array_equal(bits(out.records[name]), bits(cloud.records[name][idx]))
        assert out.records.dtype.fields[name][1] == cloud.records.dtype.fields[name][1]
    np.testing.assert_array_equal(out.records["label"], label[idx])
    np.testing.assert_array_equal(bits(out.records["moving_prob"]), bits(prob[idx]))


def check_round_trip(factory, spec, point_step: int, big: bool, row_pad: int) -> None:
    """Decode a 3 x 7 cloud, encode it with labels through ``factory``, decode it again: every
    input field bit-exact, in input order, for the whole cloud and for a subset."""
    rec = random_records(layout(spec, point_step, big), 3 * 7).reshape(3, 7)
    rec["x"][1, 2] = np.nan
    msg = make_cloud(spec, rec, big=big, row_step=7 * point_step + row_pad)
    cloud = decode(msg)
    label, prob = labelled(len(cloud))
    out_msg = encode(cloud.records, {"label": label, "moving_prob": prob}, msg.header, factory)
    assert (out_msg.height, out_msg.width, out_msg.is_bigendian) == (1, 21, False)
    assert out_msg.is_dense is False
    assert stamp_to_ns(out_msg.header.stamp) == STAMP_NS and out_msg.header.frame_id == "lidar"
    assert_round_trip(cloud, decode(out_msg), label, prob)
    idx = np.array([0, 3, 4, 20])  # subsets keep input order and every field
    sub = decode(encode(cloud.records[idx], {"label": label[idx], "moving_prob": prob[idx]},
                        msg.header, factory))
    assert_round_trip(cloud, sub, label, prob, idx)
