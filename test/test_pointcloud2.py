"""PointCloud2 codec with rosbags messages: layouts, round trips, errors, real data (no ROS; the
rclpy side is test_pointcloud2_rclpy.py)."""

from __future__ import annotations

import re
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.clouds import (
    LIVOX,
    ROS1,
    ROS2,
    ROUND_TRIP_LAYOUTS,
    STAMP_NS,
    XYZI,
    assert_round_trip,
    bits,
    check_round_trip,
    labelled,
    layout,
    make_cloud,
    random_records,
    ros2_header,
)
from helpers.shared_data import OUSTER_MCAP

from motionbev_core.errors import CloudFormatError
from motionbev_core.io.pointcloud2 import (
    decode,
    encode,
    rosbags_factory,
    take_records,
    to_scan,
    valid_xyz,
)
from motionbev_core.outputs import label_rgb, result_clouds, split_records
from motionbev_core.scan import Result
from motionbev_core.stamps import stamp_to_ns

# --- decode -----------------------------------------------------------------------------------

def test_padding_between_fields_and_at_end_is_a_zero_copy_view():
    dtype = layout(XYZI, 32)
    rec = random_records(dtype, 50)
    msg = make_cloud(XYZI, rec.reshape(1, -1))
    cloud = decode(msg)
    assert cloud.records.dtype.names == ("x", "y", "z", "intensity", "ring")
    assert np.shares_memory(cloud.records, msg.data)
    for name in dtype.names:
        np.testing.assert_array_equal(cloud.records[name], rec[name])
    np.testing.assert_array_equal(cloud.xyz, np.stack([rec["x"], rec["y"], rec["z"]], axis=1))
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.flags.c_contiguous
    np.testing.assert_array_equal(cloud.intensity, rec["intensity"])
    assert cloud.time is None
    assert cloud.valid.all()


def test_row_padding_flattens_row_major_and_skips_pad_bytes():
    dtype = layout(XYZI, 24)
    rec = random_records(dtype, 12).reshape(3, 4)
    msg = make_cloud(XYZI, rec, row_step=4 * 24 + 8)
    cloud = decode(msg)
    assert len(cloud) == 12 and (cloud.height, cloud.width) == (3, 4)
    for name in dtype.names:
        np.testing.assert_array_equal(cloud.records[name], rec.reshape(-1)[name])


def test_organized_cloud_with_nan_and_zero_points():
    dtype = layout(XYZI, 24)
    rec = random_records(dtype, 2 * 6).reshape(2, 6)
    rec["x"][0, 1] = np.nan
    rec["z"][1, 2] = np.inf
    for axis in "xyz":
        rec[axis][1, 4] = 0.0                      # a driver's "no return"
    rec["x"][0, 5], rec["y"][0, 5], rec["z"][0, 5] = 0.0, 0.0, 1.0   # a real point on an axis
    msg = make_cloud(XYZI, rec)
    cloud = decode(msg)
    expected = np.ones(12, dtype=bool)
    expected[[1, 8, 10]] = False
    np.testing.assert_array_equal(cloud.valid, expected)
    scan = to_scan(msg)
    assert np.isnan(scan.xyz[~expected]).all() and np.isfinite(scan.xyz[expected]).all()
    assert scan.fields["x"][10] == 0.0             # the records keep the raw values
    assert scan.stamp_ns == STAMP_NS and scan.frame_id == "lidar" and scan.header is msg.header
    np.testing.assert_array_equal(scan.intensity, rec.reshape(-1)["intensity"])
    assert to_scan(msg, stamp_ns=5).stamp_ns == 5


def test_count_greater_than_one_is_a_subarray():
    spec = [("x", "f4", 0, 1), ("y", "f4", 4, 1), ("z", "f4", 8, 1), ("rgb", "u1", 12, 3),
            ("normal", "f4", 16, 3)]
    rec = random_records(layout(spec, 28), 9)
    cloud = decode(make_cloud(spec, rec.reshape(1, -1)))
    assert cloud.records["rgb"].shape == (9, 3) and cloud.records["normal"].shape == (9, 3)
    np.testing.assert_array_equal(cloud.records["normal"], rec["normal"])


def test_livox_packed_unaligned_float64_timestamp():
    dtype = layout(LIVOX, 26)
    assert dtype.fields["timestamp"][1] == 18
    rec = random_records(dtype, 40)
    start = 1.7e18
    rec["timestamp"] = start + np.linspace(0.0, 1e8, 40)   # absolute float64 ns, 0.1 s sweep
    cloud = decode(make_cloud(LIVOX, rec.reshape(1, -1)))
    np.testing.assert_array_equal(cloud.records["timestamp"], rec["timestamp"])
    np.testing.assert_allclose(cloud.time, np.linspace(0.0, 0.1, 40), atol=1e-6)


def test_float64_values_beyond_float32_are_inf_without_a_warning():
    spec = [("x", "f8", 0, 1), ("y", "f8", 8, 1), ("z", "f8", 16, 1), ("intensity", "f8", 24, 1)]
    rec = np.zeros(3, layout(spec, 32))
    rec["x"] = [1.0, 1e300, 2.0]
    rec["intensity"] = [5.0, 6.0, -1e300]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scan = to_scan(make_cloud(spec, rec.reshape(1, -1)))
    assert scan.finite.tolist() == [True, False, True]
    assert scan.intensity.tolist() == [5.0, 6.0, -np.inf]


def test_big_endian_cloud():
    dtype = layout(XYZI, 24, big=True)
    rec = random_records(dtype, 20)
    cloud = decode(make_cloud(XYZI, rec.reshape(1, -1), big=True))
    assert cloud.records.dtype["x"].byteorder == ">"
    np.testing.assert_array_equal(cloud.xyz[:, 2], rec["z"].astype(np.float32))
    np.testing.assert_array_equal(cloud.records["ring"], rec["ring"])


@pytest.mark.parametrize(
    ("code", "values", "expected"),
    [
        ("u4", np.array([5_000_000, 105_000_000, 55_000_000]), [0.0, 0.1, 0.05]),      # Ouster ns
        ("f4", np.array([-0.1, 0.0, -0.05]), [0.0, 0.1, 0.05]),                    # Velodyne s
        ("f8", 1.7e9 + np.array([0.0, 0.1, 0.05]), [0.0, 0.1, 0.05]),              # absolute s
    ],
)
def test_time_field_is_seconds_since_the_earliest_point(code, values, expected):
    spec = [("x", "f4", 0, 1), ("y", "f4", 4, 1), ("z", "f4", 8, 1), ("t", code, 12, 1)]
    rec = random_records(layout(spec, 20), 3)
    rec["t"] = values
    cloud = decode(make_cloud(spec, rec.reshape(1, -1)))
    assert cloud.time.dtype == np.float64
    np.testing.assert_allclose(cloud.time, expected, atol=1e-6)


@pytest.mark.parametrize("time_code", ["f4", "f8", "u4", "i4"])
@pytest.mark.parametrize("xyz_code", ["f4", "f8"])
def test_decode_does_not_depend_on_byte_order(xyz_code, time_code):
    """Native-order fields are read in place, big-endian ones through a native copy: the same
    values give the same xyz, validity and time, special values included."""
    size = np.dtype(xyz_code).itemsize
    spec = [("x", xyz_code, 0, 1), ("y", xyz_code, size, 1), ("z", xyz_code, 2 * size, 1),
            ("time", time_code, 3 * size, 1)]
    point_step = 3 * size + 8
    rng = np.random.default_rng(7)
    n = 600
    xyz = rng.uniform(-60, 60, (n, 3))
    xyz[:20] = 0.0                                                     # "no return"
    xyz[20:40, rng.integers(0, 3, 20)] = np.nan
    xyz[40:50, 0], xyz[50:60, 1] = np.inf, -np.inf
    xyz[60:70] = [0.0, 0.0, 1e-46]                      # (0, 0, 0) once in float32 (underflow)
    xyz[70:80, 2] = 1e39 if xyz_code == "f8" else 1.0                  # beyond float32
    xyz[80:90, :2] = 0.0
    times = {"f4": rng.uniform(-0.1, 0.0, n), "f8": 1.7e18 + rng.uniform(0, 1e8, n),
             "u4": rng.integers(0, 100_000_000, n), "i4": rng.integers(-50_000_000, 0, n)}
    t = times[time_code]
    if time_code[0] == "f":
        t[:5] = [np.nan, np.inf, -np.inf, np.nan, np.nan]
    decoded = []
    for big in (False, True):
        rec = np.zeros(n, dtype=layout(spec, point_step, big=big))
        for k, axis in enumerate("xyz"):
            rec[axis] = xyz[:, k]
        rec["time"] = t
        decoded.append(decode(make_cloud(spec, rec.reshape(1, -1), big=big)))
    native, swapped = decoded
    assert native.records.dtype["x"].isnative and not swapped.records.dtype["x"].isnative
    np.testing.assert_array_equal(native.xyz, swapped.xyz)
    np.testing.assert_array_equal(native.valid, swapped.valid)
    with np.errstate(over="ignore"):
        as32 = xyz.astype(np.float32)
    expected = np.isfinite(as32).all(axis=1) & (as32 != 0).any(axis=1)
    np.testing.assert_array_equal(native.valid, expected)
    assert expected.sum() == n - (80 if xyz_code == "f8" else 70)
    np.testing.assert_array_equal(native.time, swapped.time)
    assert native.time.dtype == np.float64 and np.nanmin(native.time[5:]) == 0.0


def test_time_field_without_a_finite_value_stays_as_is():
    spec = [("x", "f4", 0, 1), ("y", "f4", 4, 1), ("z", "f4", 8, 1), ("t", "f4", 12, 1)]
    rec = random_records(layout(spec, 16), 3)
    rec["t"] = [np.nan, np.inf, np.nan]
    np.testing.assert_array_equal(decode(make_cloud(spec, rec.reshape(1, -1))).time,
                                  [np.nan, np.inf, np.nan])


def test_data_as_bytes_and_list_are_accepted():
    dtype = layout(XYZI, 24)
    rec = random_records(dtype, 4)
    msg = make_cloud(XYZI, rec.reshape(1, -1))
    for data in (bytes(msg.data), list(bytes(msg.data))):
        other = SimpleNamespace(**{k: getattr(msg, k) for k in (
            "header", "height", "width", "fields", "is_bigendian", "point_step", "row_step")},
            data=data)
        np.testing.assert_array_equal(decode(other).records["x"], rec["x"])


def test_empty_cloud():
    msg = make_cloud(XYZI, np.zeros((0, 0), dtype=layout(XYZI, 24)))
    cloud = decode(msg)
    assert len(cloud) == 0 and cloud.xyz.shape == (0, 3) and cloud.valid.shape == (0,)
    out = decode(encode(cloud.records, {"label": np.zeros(0, np.uint8)}, msg.header,
                        rosbags_factory(ROS2)))
    assert len(out) == 0 and "label" in out.records.dtype.names


# --- errors -----------------------------------------------------------------------------------

def _broken(**changes):
    msg = make_cloud(XYZI, random_records(layout(XYZI, 24), 4).reshape(2, 2))
    base = {k: getattr(msg, k) for k in (
        "header", "height", "width", "fields", "is_bigendian", "point_step", "row_step", "data")}
    base.update(changes)
    return SimpleNamespace(**base)


def _field(name, offset, datatype, count=1):
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=count)


XYZ_FIELDS = [_field("x", 0, 7), _field("y", 4, 7), _field("z", 8, 7)]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"fields": XYZ_FIELDS[:2]}, "no 'z' field"),
        ({"fields": [*XYZ_FIELDS, _field("range", 22, 6)]}, "does not fit in point_step 24"),
        ({"fields": [*XYZ_FIELDS, _field("n", 12, 7, 4)]}, "does not fit in point_step 24"),
        ({"point_step": 0}, "point_step is 0"),
        ({"point_step": 2**32 - 1}, "point_step is 4294967295"),   # uint32 max: no dtype
        ({"point_step": 8}, "does not fit in point_step 8"),
        ({"data": np.zeros(95, np.uint8)}, "data has 95 bytes"),
        ({"data": np.zeros(97, np.uint8)}, "data has 97 bytes"),
        ({"width": 3}, "row_step 48 < width * point_step"),
        ({"height": 3}, "expected row_step * height"),
        ({"fields": [*XYZ_FIELDS, _field("q", 12, 9)]}, "unknown datatype 9"),
        ({"fields": [*XYZ_FIELDS, _field("x", 12, 7)]}, "duplicate field name 'x'"),
        ({"fields": [*XYZ_FIELDS, _field("q", 12, 7, 0)]}, "count 0"),
        ({"fields": [_field("x", 0, 3), *XYZ_FIELDS[1:]]}, "x, y, z must be FLOAT32 or FLOAT64"),
    ],
)
def test_malformed_clouds_raise_one_clear_error(changes, message):
    with pytest.raises(CloudFormatError, match=re.escape(message)):
        decode(_broken(**changes))


def test_not_a_cloud():
    with pytest.raises(CloudFormatError, match="no 'point_step'"):
        decode(SimpleNamespace(height=1, width=1))


# --- encode -----------------------------------------------------------------------------------

@pytest.mark.parametrize(("spec", "point_step", "big", "row_pad"), ROUND_TRIP_LAYOUTS)
def test_round_trip_is_bit_exact(spec, point_step, big, row_pad):
    check_round_trip(rosbags_factory(ROS2), spec, point_step, big, row_pad)


def test_appended_field_offsets_and_point_step():
    for spec, point_step, label_at, prob_at, out_step in (
        (XYZI, 32, 32, 36, 40), (LIVOX, 26, 26, 28, 32), (XYZI, 23, 23, 24, 28),
    ):
        cloud = decode(make_cloud(spec, random_records(layout(spec, point_step), 5)[None]))
        label, prob = labelled(5)
        out = encode(cloud.records, {"label": label, "moving_prob": prob}, ros2_header(),
                     rosbags_factory(ROS2))
        offsets = {f.name: (f.offset, f.datatype, f.count) for f in out.fields}
        assert offsets["label"] == (label_at, 2, 1) and offsets["moving_prob"] == (prob_at, 7, 1)
        assert out.point_step == out_step and out.row_step == 5 * out_step
        assert len(out.data) == 5 * out_step


def test_is_dense_and_count_extra():
    rec = random_records(layout(XYZI, 24), 6)
    out = encode(rec, {"feat": np.ones((6, 2), np.float64)}, ros2_header(), rosbags_factory(ROS2))
    assert out.is_dense is True
    assert [(f.name, f.offset, f.datatype, f.count) for f in out.fields][-1] == ("feat", 24, 8, 2)
    np.testing.assert_array_equal(decode(out).records["feat"], np.ones((6, 2)))
    rec["y"][3] = np.inf
    assert encode(rec, {}, ros2_header(), rosbags_factory(ROS2)).is_dense is False


@pytest.mark.parametrize(("point_step", "big", "with_extra"),
                         [(24, False, False), (24, False, True), (24, True, False)])
def test_encode_of_rows_is_encode_of_the_gathered_records(point_step, big, with_extra):
    """``rows``: gathered straight into the output (padding bytes too), or through a copy when
    extra fields or a byte swap make the layouts differ; the same bytes as encoding the rows."""
    rec = random_records(layout(XYZI, point_step, big), 50, seed=3)
    rows = np.array([49, 0, 7, 7, 31])
    extra = {"label": np.arange(5, dtype=np.uint8)} if with_extra else {}
    want = encode(take_records(rec, rows), extra, ros2_header(), rosbags_factory(ROS2))
    got = encode(rec, extra, ros2_header(), rosbags_factory(ROS2), rows=rows)
    assert bytes(got.data) == bytes(want.data) and got.width == 5
    assert [f.offset for f in got.fields] == [f.offset for f in want.fields]
    if not big and not with_extra:   # every byte of each row, the 0xAB padding too
        assert bytes(got.data) == rec.view(np.uint8).reshape(50, point_step)[rows].tobytes()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"ring": np.zeros(6, np.uint8)}, "already exists"),
        ({"label": np.zeros(5, np.uint8)}, "has shape"),
        ({"label": np.zeros(6, np.int64)}, "cannot carry"),
        ({"label": np.zeros(6, bool)}, "cannot carry"),
    ],
)
def test_encode_errors(extra, message):
    rec = random_records(layout(XYZI, 24), 6)
    with pytest.raises(CloudFormatError, match=message):
        encode(rec, extra, ros2_header(), rosbags_factory(ROS2))


def test_rosbags_ros1_factory_and_header_conversion():
    ros1_header = ros2_header(store=ROS1)
    cloud = decode(make_cloud(XYZI, random_records(layout(XYZI, 24), 3)[None],
                              header=ros1_header))
    ros1_msg = encode(cloud.records, {}, ros1_header, rosbags_factory(ROS1))
    assert ros1_msg.header.seq == 7
    raw = ROS1.serialize_ros1(ros1_msg, "sensor_msgs/msg/PointCloud2")
    back = ROS1.deserialize_ros1(raw, "sensor_msgs/msg/PointCloud2")
    np.testing.assert_array_equal(bits(decode(back).records["x"]), bits(cloud.records["x"]))
    ros2_msg = encode(cloud.records, {}, ros1_header, rosbags_factory(ROS2))  # ROS 1 -> ROS 2
    assert stamp_to_ns(ros2_msg.header.stamp) == STAMP_NS
    assert not hasattr(ros2_msg.header, "seq")


def test_stamp_to_ns_ros1_style():
    assert stamp_to_ns(SimpleNamespace(secs=3, nsecs=4)) == 3_000_000_004
    assert stamp_to_ns(SimpleNamespace(sec=3, nanosec=4)) == 3_000_000_004
    with pytest.raises(CloudFormatError):
        stamp_to_ns(SimpleNamespace(seconds=3))


# --- split ------------------------------------------------------------------------------------

@pytest.mark.parametrize("include", [True, False])
def test_split_records_follows_the_label_conventions(include):
    rec = random_records(layout(XYZI, 24), 300, seed=3)
    rec["x"][::7] = np.nan
    for axis in "xyz":
        rec[axis][::11] = 0.0
    label, _ = labelled(300, seed=4)
    valid = valid_xyz(np.stack([rec["x"], rec["y"], rec["z"]], 1))
    moving, static = split_records(rec, label, include)
    assert np.intersect1d(moving, static).size == 0
    assert np.all(np.diff(moving) > 0) and np.all(np.diff(static) > 0)
    assert valid[moving].all() and valid[static].all()
    np.testing.assert_array_equal(moving, np.flatnonzero(valid & (label == 1)))
    expected_static = (label == 0) | (include & (label == 255))
    np.testing.assert_array_equal(static, np.flatnonzero(valid & expected_static))
    if include:  # no valid point is missing from both
        assert len(moving) + len(static) == valid.sum()


def test_split_records_rejects_bad_labels():
    rec = random_records(layout(XYZI, 24), 4)
    with pytest.raises(CloudFormatError, match="outside"):
        split_records(rec, np.array([0, 1, 2, 255], np.uint8))
    with pytest.raises(CloudFormatError, match="shape"):
        split_records(rec, np.zeros(3, np.uint8))


# --- real data --------------------------------------------------------------------------------

@pytest.mark.skipif(not OUSTER_MCAP.exists(), reason="shared Ouster MCAP not present")
def test_real_ouster_mcap_ros1_clouds():
    from mcap.reader import make_reader

    with OUSTER_MCAP.open("rb") as f:
        raws = [m.data for _, _, m in make_reader(f).iter_messages(
            topics=["/os1_cloud_node/points"])]
    assert len(raws) == 2
    names = ("x", "y", "z", "intensity", "t", "reflectivity", "ring", "noise", "range")
    for raw in raws:
        msg = ROS1.deserialize_ros1(raw, "sensor_msgs/msg/PointCloud2")
        cloud = decode(msg)
        assert len(cloud) == 131072 and cloud.records.dtype.names == names
        assert np.shares_memory(cloud.records, msg.data)
        assert 0 < cloud.valid.sum() < len(cloud)          # zeros/NaNs are no-returns
        assert np.isfinite(cloud.xyz[cloud.valid]).all()
        assert 0.0 <= cloud.time.min() and cloud.time.max() < 0.2   # a 10 Hz sweep, in s
        np.testing.assert_array_equal(cloud.intensity, cloud.records["intensity"])
        label, prob = labelled(len(cloud))
        label[~cloud.valid] = 255
        out_msg = encode(cloud.records, {"label": label, "moving_prob": prob}, msg.header,
                         rosbags_factory(ROS2))
        assert out_msg.header.frame_id == "os1_lidar"
        assert out_msg.is_dense == bool(np.isfinite(cloud.xyz).all())
        assert_round_trip(cloud, decode(out_msg), label, prob)
        scan = to_scan(msg)
        assert scan.stamp_ns == stamp_to_ns(msg.header.stamp)
        assert scan.finite.sum() == cloud.valid.sum()


def test_a_labelled_cloud_is_labelled_again():
    """A cloud with our output fields (one node's ~/labeled into another) once made every
    publish fail; now its label / moving_prob are replaced by the new ones."""
    factory = rosbags_factory(ROS2)
    old_label, old_prob = labelled(50, seed=2)
    fed_back = encode(random_records(layout(XYZI, 24), 50, seed=1),
                      {"label": old_label, "moving_prob": old_prob, "rgb": label_rgb(old_label)},
                      ros2_header(), factory)
    scan = to_scan(fed_back)
    label, prob = labelled(50, seed=3)
    clouds = result_clouds(Result(scan=scan, label=label, moving_prob=prob), factory)
    out = decode(clouds["labeled"])
    names = tuple(n for n, *_ in XYZI)
    assert out.records.dtype.names == (*names, "label", "moving_prob", "rgb")
    np.testing.assert_array_equal(out.records["label"], label)
    np.testing.assert_array_equal(bits(out.records["rgb"]), bits(label_rgb(label)))
    np.testing.assert_array_equal(bits(out.records["moving_prob"]), bits(prob))
    for name in ("moving", "static"):
        assert decode(clouds[name]).records.dtype.names == names
