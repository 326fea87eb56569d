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
from motionbev_ros.params import NodeParams, lidar_to_base_matrix


def node_pose_source(params: NodeParams, num_threads: int) -> PoseSource:
    """pose_source=odometry: odometry (T_world_base) interpolated at the cloud stamp, times
    T_base_lidar (``lidar_to_base``), waiting up to ``pose_wait_s`` for a newer message;
    kiss_icp: KISS-ICP in-process."""
    if params.pose_source == "odometry":
        interpolator = PoseInterpolator(tolerance_s=params.pose_tolerance_s,
                                        base_to_sensor=lidar_to_base_matrix(params))
        return OdometryPoses(interpolator, wait_s=params.pose_wait_s)
    return KissIcpPoses(num_threads)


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
