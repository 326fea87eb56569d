"""PointCloud2 codec with rclpy messages: decoding never writes them, round trips, and CDR that
agrees with rosbags'. The rest of the codec is tested without ROS in test_pointcloud2.py."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from helpers.clouds import (
    LIVOX,
    ROS2,
    ROUND_TRIP_LAYOUTS,
    STAMP_NS,
    XYZI,
    assert_round_trip,
    check_round_trip,
    labelled,
    layout,
    make_cloud,
    random_records,
    ros2_header,
)

from motionbev_core.io.pointcloud2 import decode, encode, rosbags_factory, to_scan
from motionbev_core.stamps import stamp_to_ns
from motionbev_ros.cloud_factory import rclpy_cloud

pytestmark = pytest.mark.ros


def test_rclpy_message_decodes_and_is_never_written():
    dtype = layout(XYZI, 24)
    rec = random_records(dtype, 30)
    msg = make_cloud(XYZI, rec.reshape(1, -1), factory=rclpy_cloud)
    before = bytes(msg.data)
    cloud = decode(msg)
    np.testing.assert_array_equal(cloud.records["ring"], rec["ring"])
    assert not cloud.records.flags.writeable
    with pytest.raises(ValueError):
        cloud.records["x"][0] = 1.0
    to_scan(msg).xyz[:] = 0.0
    encode(cloud.records, {"label": np.zeros(30, np.uint8)}, msg.header, rosbags_factory(ROS2))
    assert bytes(msg.data) == before


@pytest.mark.parametrize(("spec", "point_step", "big", "row_pad"), ROUND_TRIP_LAYOUTS)
def test_round_trip_is_bit_exact(spec, point_step, big, row_pad):
    check_round_trip(rclpy_cloud, spec, point_step, big, row_pad)


def test_serialized_messages_round_trip_and_agree_across_libraries():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    cloud = decode(make_cloud(LIVOX, random_records(layout(LIVOX, 26), 11)[None]))
    label, prob = labelled(11)
    extra = {"label": label, "moving_prob": prob}
    bag_msg = encode(cloud.records, extra, ros2_header(), rosbags_factory(ROS2))
    ros_msg = encode(cloud.records, extra, ros2_header(), rclpy_cloud)
    bag_cdr = bytes(ROS2.serialize_cdr(bag_msg, "sensor_msgs/msg/PointCloud2"))
    ros_cdr = bytes(serialize_message(ros_msg))
    assert len(bag_cdr) == len(ros_cdr)  # CDR alignment padding bytes may differ
    for msg in (ROS2.deserialize_cdr(ros_cdr, "sensor_msgs/msg/PointCloud2"),
                deserialize_message(bag_cdr, PointCloud2)):
        assert stamp_to_ns(msg.header.stamp) == STAMP_NS and msg.is_dense == bag_msg.is_dense
        assert_round_trip(cloud, decode(msg), label, prob)


def test_the_factorys_buffer_becomes_the_message_data_without_a_copy():
    from motionbev_ros.cloud_factory import array_bytes, byte_array

    view = array_bytes(12)
    view[:] = np.arange(12, dtype=np.uint8)
    assert byte_array(view) is view.base.obj            # handed over, not copied
    part = byte_array(view[4:])                          # a partial view is copied
    assert part is not view.base.obj and list(part) == list(range(4, 12))
    assert list(byte_array(np.arange(3, dtype=np.uint8))) == [0, 1, 2]
