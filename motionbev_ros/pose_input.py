"""The node's pose source (core :mod:`motionbev_core.poses.source`, built from the node's
parameters) and the nav_msgs/Odometry it publishes with KISS-ICP."""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseWithCovariance, Quaternion
from nav_msgs.msg import Odometry

from motionbev_core.poses.interpolate import PoseInterpolator
from motionbev_core.poses.source import KissIcpPoses, OdometryPoses, PoseSource
from motionbev_core.transforms import quat_from_matrix
from motionbev_ros.frames import Extrinsics, MountedPoses
from motionbev_ros.params import NodeParams


def node_pose_source(params: NodeParams, num_threads: int, extrinsics: Extrinsics) -> PoseSource:
    """pose_source=odometry: odometry (T_world_base) interpolated at the cloud stamp, times
    T_base_lidar (TF, else ``lidar_to_base``: :class:`Extrinsics`), waiting up to
    ``pose_wait_s`` for a newer message; kiss_icp: KISS-ICP in-process."""
    if params.pose_source == "odometry":
        interpolator = PoseInterpolator(tolerance_s=params.pose_tolerance_s)
        return MountedPoses(OdometryPoses(interpolator, wait_s=params.pose_wait_s), extrinsics)
    return KissIcpPoses(num_threads)


def odometry_msg(pose: np.ndarray, header: Any, frame_id: str, child_frame_id: str,
                 covariance: list[float] | None = None) -> Odometry:
    """nav_msgs/Odometry of T_frame_child with the stamp of ``header`` and the row-major 6x6
    pose ``covariance`` (zero when None); the twist is not estimated (zero)."""
    msg = Odometry()
    msg.header.stamp = header.stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    q = quat_from_matrix(pose[:3, :3])
    x, y, z = (float(v) for v in pose[:3, 3])
    msg.pose = PoseWithCovariance(pose=Pose(
        position=Point(x=x, y=y, z=z),
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))),
        covariance=covariance or [0.0] * 36)
    return msg
