"""rclpy PointCloud2 factory for :func:`motionbev_core.io.pointcloud2.encode`.

The data of a 120k-point cloud is several MB, so it is allocated once, as the ``array.array``
the message keeps (:func:`array_bytes`), and handed over without the two copies that the
generated constructor and an unchecked setter would each make.
"""

from __future__ import annotations

import array
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from motionbev_core.io.pointcloud2 import MessageFactory


def array_bytes(nbytes: int) -> np.ndarray:
    """A zeroed uint8 numpy view of a new ``array.array('B')`` (:func:`byte_array` of the view
    is that array)."""
    return np.frombuffer(array.array("B", b"\0") * nbytes, dtype=np.uint8)


def byte_array(data: np.ndarray) -> array.array:
    """The ``array.array('B')`` that ``data`` views whole (from :func:`array_bytes`), else one
    filled from the buffer: assigning a numpy array to an rclpy message field is orders of
    magnitude slower."""
    base = data.base
    if isinstance(base, memoryview) and isinstance(base.obj, array.array) \
            and base.obj.typecode == "B" and data.nbytes == base.nbytes and data.flags.c_contiguous:
        return base.obj
    buf = array.array("B")
    # an ndarray is a buffer; numpy's stubs declare it only for Python >= 3.12
    buf.frombytes(memoryview(np.ascontiguousarray(data)).cast("B"))  # type: ignore[arg-type]
    return buf


def _point_cloud2(*, data: array.array, **fields: Any) -> PointCloud2:
    """A PointCloud2 holding ``data`` itself: with checked fields the setter keeps an
    ``array.array`` as given (the constructor and the unchecked setter copy it)."""
    msg = PointCloud2(check_fields=True, **fields)
    msg.data = data
    return msg


rclpy_cloud = MessageFactory(_point_cloud2, PointField, Header, Time, data_type=byte_array,
                             buffer=array_bytes)
