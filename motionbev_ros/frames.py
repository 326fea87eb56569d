"""Frames: base <- sensor from TF (when tf2_ros is importable) or ``lidar_to_base``, and the
KISS-ICP odom -> base transform broadcast.

tf2_ros comes with a full ROS install, not with the PyPI wheels; without it the node uses
``lidar_to_base`` and publishes ``~/odometry`` only. Tests inject a :class:`TransformSource` and
a :class:`TransformSink` in place of the tf2 ones.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from motionbev_core.poses.source import OdometryPoses
from motionbev_core.scan import Scan
from motionbev_core.transforms import pose_from_odometry_fields, quat_from_matrix


class TransformSource(Protocol):
    def lookup(self, target: str, source: str) -> np.ndarray | None:
        """The latest T_target_source (4x4), or None when it is not known (yet)."""
        ...


class TransformSink(Protocol):
    def send(self, stamp: Any, parent: str, child: str, transform: np.ndarray) -> None:
        """Broadcast T_parent_child at ``stamp`` (a builtin_interfaces/Time)."""
        ...


def tf2_available() -> bool:
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        return False
    return True


class Tf2Transforms:
    """A tf2_ros Buffer filled by a TransformListener on ``node``."""

    def __init__(self, node: Any) -> None:
        import tf2_ros

        self._tf2 = tf2_ros
        self.buffer = tf2_ros.Buffer()
        self.listener = tf2_ros.TransformListener(self.buffer, node)

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        from rclpy.time import Time

        try:
            msg = self.buffer.lookup_transform(target, source, Time())
        except (self._tf2.LookupException, self._tf2.ConnectivityException,
                self._tf2.ExtrapolationException):
            return None
        t, q = msg.transform.translation, msg.transform.rotation
        return pose_from_odometry_fields((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))


class Tf2Broadcaster:
    """A tf2_ros TransformBroadcaster on ``node`` (publishes /tf)."""

    def __init__(self, node: Any) -> None:
        import tf2_ros

        self._broadcaster = tf2_ros.TransformBroadcaster(node)

    def send(self, stamp: Any, parent: str, child: str, transform: np.ndarray) -> None:
        from geometry_msgs.msg import TransformStamped

        msg = TransformStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = parent
        msg.child_frame_id = child
        tr, q = msg.transform.translation, msg.transform.rotation
        tr.x, tr.y, tr.z = (float(v) for v in transform[:3, 3])
        q.x, q.y, q.z, q.w = (float(v) for v in quat_from_matrix(transform[:3, :3]))
        self._broadcaster.sendTransform(msg)


class Extrinsics:
    """T_base_sensor for a (base frame, cloud frame) pair.

    TF first (found transforms are kept: extrinsics are static), ``fallback`` (the
    ``lidar_to_base`` parameter) otherwise. When the frames differ, TF has nothing and
    ``fallback_given`` is False, ``warn`` is called once per pair, naming both frames.
    """

    def __init__(self, fallback: np.ndarray, fallback_given: bool,
                 transforms: TransformSource | None, warn: Callable[[str], None]) -> None:
        self.fallback = fallback
        self.fallback_given = fallback_given
        self.transforms = transforms
        self._warn = warn
        self._found: dict[tuple[str, str], np.ndarray] = {}
        self._warned: set[tuple[str, str]] = set()

    def base_to_sensor(self, base: str, sensor: str) -> np.ndarray:
        key = (base, sensor)
        if key in self._found:
            return self._found[key]
        if not base or not sensor or base == sensor:
            return self.fallback
        found = self.transforms.lookup(base, sensor) if self.transforms is not None else None
        if found is not None:
            self._found[key] = found
            return found
        if not self.fallback_given and key not in self._warned:
            self._warned.add(key)
            source = "TF has no transform between them (yet)" if self.transforms is not None \
                else "tf2_ros is not importable"
            self._warn(f"the base frame '{base}' differs from the cloud frame '{sensor}', "
                       f"{source} and lidar_to_base is not set: using identity (set lidar_to_base "
                       "or publish the transform)")
        return self.fallback


class MountedPoses:
    """PoseSource: the odometry's T_world_base at the scan stamp times T_base_sensor, for the
    odometry's ``child_frame_id`` and the scan's frame (:class:`Extrinsics`)."""

    name = "odometry"

    def __init__(self, odometry: OdometryPoses, extrinsics: Extrinsics) -> None:
        self.odometry = odometry
        self.extrinsics = extrinsics
        self.base_frame = ""  # the child_frame_id of the newest odometry message

    def add_msg(self, msg: Any) -> bool:
        """:meth:`OdometryPoses.add_msg`, noting the message's child frame."""
        self.base_frame = str(msg.child_frame_id)
        return self.odometry.add_msg(msg)

    def pose(self, scan: Scan) -> np.ndarray:
        # odometry first: it may wait for the message, whose child frame names the base
        world_to_base = self.odometry.pose(scan)
        return world_to_base @ self.extrinsics.base_to_sensor(self.base_frame, scan.frame_id)

    def reset(self) -> None:
        self.odometry.reset()


def odom_to_base(world_to_sensor: np.ndarray, base_to_sensor: np.ndarray) -> np.ndarray:
    """REP-105 T_odom_base from a KISS-ICP pose (world = the first scan's sensor frame): the
    odom frame is where the base was at that scan."""
    return base_to_sensor @ world_to_sensor @ np.linalg.inv(base_to_sensor)


def pose_covariance(position_std: float, rotation_std: float) -> list[float]:
    """Row-major 6x6 covariance (x y z roll pitch yaw), diagonal."""
    cov = np.diag([position_std ** 2] * 3 + [rotation_std ** 2] * 3)
    return [float(v) for v in cov.reshape(-1)]
