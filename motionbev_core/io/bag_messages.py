"""ROS 2 Jazzy message types for bags: the type store, topic specs, header and odometry messages."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, get_args

import numpy as np
from rosbags.interfaces import (
    Qos,
)
from rosbags.rosbag2 import StoragePlugin
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from motionbev_core.io import StorageName
from motionbev_core.stamps import split_stamp
from motionbev_core.transforms import quat_from_matrix

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
STORAGES: dict[str, StoragePlugin] = {name: StoragePlugin[name.upper()]
                                      for name in get_args(StorageName)}
HEADER = "std_msgs/msg/Header"


def jazzy_typestore() -> Typestore:
    """The ROS 2 Jazzy type store (rosbags' ``LATEST`` is a newer distro)."""
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class TopicSpec:
    """Everything a rosbag2 writer needs to recreate a connection."""

    topic: str
    msgtype: str
    msgdef: str
    rihs01: str
    serialization_format: str = "cdr"
    offered_qos_profiles: tuple[Qos, ...] = ()

    @classmethod
    def from_typestore(cls, topic: str, msgtype: str, typestore: Typestore,
                       qos: Sequence[Qos] = ()) -> TopicSpec:
        """A spec for a type the store knows (definition and hash generated from it)."""
        msgdef, _ = typestore.generate_msgdef(msgtype, ros_version=2)
        return cls(topic, msgtype, msgdef, typestore.hash_rihs01(msgtype),
                   offered_qos_profiles=tuple(qos))


# ---------------------------------------------------------------- message builders


def header_msg(typestore: Typestore, stamp_ns: int, frame_id: str) -> Any:
    """A std_msgs/Header of ``typestore`` (ROS 2 layout)."""
    sec, nanosec = split_stamp(stamp_ns)
    time_cls = typestore.types["builtin_interfaces/msg/Time"]
    return typestore.types[HEADER](stamp=time_cls(sec=sec, nanosec=nanosec), frame_id=frame_id)


def odometry_msg(typestore: Typestore, stamp_ns: int, pose: np.ndarray, frame_id: str,
                 child_frame_id: str) -> Any:
    """A nav_msgs/Odometry carrying ``pose`` (T_frame_child), zero twist and covariances."""
    types = typestore.types
    qx, qy, qz, qw = quat_from_matrix(pose[:3, :3])
    px, py, pz = (float(v) for v in pose[:3, 3])
    geometry = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=px, y=py, z=pz),
        orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    vec = types["geometry_msgs/msg/Vector3"]
    twist = types["geometry_msgs/msg/Twist"](linear=vec(x=0.0, y=0.0, z=0.0),
                                              angular=vec(x=0.0, y=0.0, z=0.0))
    cov = np.zeros(36, dtype=np.float64)
    return types[ODOMETRY](
        header=header_msg(typestore, stamp_ns, frame_id), child_frame_id=child_frame_id,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=geometry, covariance=cov),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov.copy()))
