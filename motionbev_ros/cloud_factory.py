"""rclpy PointCloud2 factory for :func:`motionbev_core.pointcloud2.encode`."""

from __future__ import annotations

import array
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from motionbev_core.pointcloud2 import FieldSpec, split_stamp, stamp_to_ns


def rclpy_cloud(
    *, header: Any, height: int, width: int, fields: list[FieldSpec], is_bigendian: bool,
    point_step: int, row_step: int, data: np.ndarray, is_dense: bool,
) -> PointCloud2:
    """Build a ``sensor_msgs.msg.PointCloud2``; the header is copied into a new ``Header``.

    ``data`` goes in as ``array.array('B')`` filled from the buffer: assigning a numpy array
    to an rclpy message field is orders of magnitude slower.
    """
    sec, nanosec = split_stamp(stamp_to_ns(header.stamp))
    buf = array.array("B")
    buf.frombytes(memoryview(np.ascontiguousarray(data, dtype=np.uint8)))
    return PointCloud2(
        header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=str(header.frame_id)),
        height=height,
        width=width,
        fields=[PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                for f in fields],
        is_bigendian=is_bigendian,
        point_step=point_step,
        row_step=row_step,
        data=buf,
        is_dense=is_dense,
    )
