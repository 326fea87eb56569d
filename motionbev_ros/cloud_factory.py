"""rclpy PointCloud2 factory for :func:`motionbev_core.io.pointcloud2.encode`."""

from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from motionbev_core.io.pointcloud2 import message_factory


def byte_array(data: np.ndarray) -> array.array:
    """``array.array('B')`` filled from the buffer: assigning a numpy array to an rclpy
    message field is orders of magnitude slower."""
    buf = array.array("B")
    # an ndarray is a buffer; numpy's stubs declare it only for Python >= 3.12
    buf.frombytes(memoryview(np.ascontiguousarray(data)).cast("B"))  # type: ignore[arg-type]
    return buf


rclpy_cloud = message_factory(PointCloud2, PointField, Header, Time, data_type=byte_array)
