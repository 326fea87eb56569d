"""Pose sources of the node: odometry paired by stamp, or KISS-ICP in-process.

Pairing logic lives in the core (:class:`~motionbev_core.poses.interpolate.PoseInterpolator`);
this module only adds the thread hand-over: the odometry callback adds poses, the worker
waits (bounded) for a bracketing one.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseWithCovariance, Quaternion
from nav_msgs.msg import Odometry

from motionbev_core.poses.interpolate import PoseInterpolator, PoseNotYetAvailable, pose_from_msg
from motionbev_core.poses.kiss_icp import KissIcpOdometry
from motionbev_core.transforms import quat_from_matrix

_NS = 1_000_000_000


class OdometryPoses:
    """T_world_lidar at a cloud stamp from buffered nav_msgs/Odometry (T_world_base).

    ``base_to_lidar`` is T_base_lidar (the ``lidar_to_base`` parameter: the lidar's pose in
    the base frame), so the result is T_world_base(t) @ T_base_lidar.
    """

    def __init__(self, base_to_lidar: np.ndarray, tolerance_s: float) -> None:
        self._interp = PoseInterpolator(tolerance_s=tolerance_s, base_to_sensor=base_to_lidar)
        self._cond = threading.Condition()
        self._closed = False

    def add(self, msg: Any) -> bool:
        """Buffer one Odometry message; True when its stamp went back and the buffer restarted.

        Raises PoseError for a non-finite or degenerate pose.
        """
        stamp_ns, pose = pose_from_msg(msg)
        with self._cond:
            restarted = self._interp.add(stamp_ns, pose)
            self._cond.notify_all()
        return restarted

    def wait(self, stamp_ns: int, tolerance_s: float, deadline: float) -> np.ndarray:
        """The pose at ``stamp_ns``, waiting until ``deadline`` (time.monotonic()) for a newer
        odometry message when the buffer cannot bracket the stamp yet.

        Raises PoseUnavailable (or its PoseNotYetAvailable) when there is no pose by then.
        """
        tolerance_ns = int(tolerance_s * _NS)
        with self._cond:
            while True:
                try:
                    return self._interp.at(stamp_ns, tolerance_ns)
                except PoseNotYetAvailable:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or self._closed:
                        raise
                    self._cond.wait(remaining)

    def close(self) -> None:
        """Wake a waiting worker so that it can stop."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class KissIcpPoses:
    """T_odom_lidar from KISS-ICP, deskewed with the per-point time field when present."""

    def __init__(self, num_threads: int) -> None:
        self._odometry = KissIcpOdometry(max_threads=num_threads)

    def register(self, xyz: np.ndarray, times: np.ndarray | None) -> np.ndarray:
        return self._odometry.register(xyz, times)

    def reset(self) -> None:
        self._odometry.reset()


def odometry_msg(pose: np.ndarray, header: Any, frame_id: str, child_frame_id: str) -> Odometry:
    """nav_msgs/Odometry of T_frame_child with the stamp of ``header`` (twist left at zero)."""
    msg = Odometry()
    msg.header.stamp = header.stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    q = quat_from_matrix(pose[:3, :3])
    x, y, z = (float(v) for v in pose[:3, 3])
    msg.pose = PoseWithCovariance(pose=Pose(
        position=Point(x=x, y=y, z=z),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))))
    return msg
