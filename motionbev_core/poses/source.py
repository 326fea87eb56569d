"""Pose sources: where the stream runner gets each scan's T_world_sensor.

One protocol, three implementations: odometry interpolated at the scan stamp
(:class:`OdometryPoses`, fed with messages, optionally waiting a bounded time for a newer one),
in-process KISS-ICP (:class:`KissIcpPoses`) and a dataset's ground truth
(:class:`GroundTruthPoses`, the pose a reader attached to the scan).
"""

from __future__ import annotations

import threading
import time
from typing import Any, Protocol

import numpy as np

from motionbev_core.errors import PoseUnavailable
from motionbev_core.poses.interpolate import PoseInterpolator, PoseNotYetAvailable, pose_from_msg
from motionbev_core.poses.kiss_icp import KissIcpOdometry
from motionbev_core.scan import Scan, check_pose
from motionbev_core.stamps import NS_PER_S


class PoseSource(Protocol):
    """T_world_sensor for each scan of one stream."""

    name: str

    def pose(self, scan: Scan) -> np.ndarray:
        """The pose of ``scan``, a checked rigid transform (:func:`~motionbev_core.scan.check_pose`
        or built from checked ones); PoseUnavailable, PoseError or ScanError when there is none."""
        ...

    def reset(self) -> None:
        """The stream restarted (stamp went back or jumped): forget what depends on continuity."""
        ...


class OdometryPoses:
    """Odometry poses (T_world_base) interpolated at the scan stamp, times ``base_to_sensor``.

    Thread-safe: one thread may :meth:`add` while another calls :meth:`pose`, which waits up to
    ``wait_s`` (wall clock) for a newer pose when the buffer cannot bracket the stamp yet.
    :meth:`reset` keeps the buffer: it restarts by itself when the odometry stamps go back, and
    the poses of the new stream may already be buffered.
    """

    def __init__(self, interpolator: PoseInterpolator, wait_s: float = 0.0,
                 name: str = "odometry") -> None:
        self.interpolator = interpolator
        self.wait_s = wait_s
        self.name = name
        self._cond = threading.Condition()
        self._closed = False

    @property
    def tolerance_s(self) -> float:
        return self.interpolator.tolerance_ns / NS_PER_S

    @tolerance_s.setter
    def tolerance_s(self, value: float) -> None:
        self.interpolator.tolerance_ns = int(value * NS_PER_S)

    def add(self, stamp_ns: int, pose: np.ndarray) -> bool:
        """Buffer one pose; True when its stamp went back and the buffer restarted."""
        with self._cond:
            restarted = self.interpolator.add(stamp_ns, pose)
            self._cond.notify_all()
        return restarted

    def add_msg(self, msg: Any) -> bool:
        """:meth:`add` of a nav_msgs/Odometry or PoseStamped; PoseError for a bad pose."""
        return self.add(*pose_from_msg(msg))

    def pose(self, scan: Scan) -> np.ndarray:
        deadline = time.monotonic() + self.wait_s
        with self._cond:
            while True:
                try:
                    return self.interpolator.at(scan.stamp_ns)
                except PoseNotYetAvailable:
                    remaining = deadline - time.monotonic()
                    if remaining <= 0 or self._closed:
                        raise
                    self._cond.wait(remaining)

    def reset(self) -> None:
        """Nothing to do (see the class docstring)."""

    def close(self) -> None:
        """Wake a waiting :meth:`pose` so that its thread can stop."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class KissIcpPoses:
    """In-process KISS-ICP, deskewed with the scan's per-point times when present; the world
    frame is the first scan's sensor frame (after a :meth:`reset`, the next scan's)."""

    name = "kiss-icp"

    def __init__(self, num_threads: int = 0) -> None:
        self.odometry = KissIcpOdometry(max_threads=num_threads)

    def pose(self, scan: Scan) -> np.ndarray:
        return check_pose(self.odometry.register(scan.xyz, scan.time))

    def reset(self) -> None:
        self.odometry.reset()


class GroundTruthPoses:
    """The pose the reader attached to the scan (a dataset's ground truth, e.g. KITTI
    poses.txt)."""

    name = "gt"

    def pose(self, scan: Scan) -> np.ndarray:
        """``scan.pose`` (checked when the Scan was built)."""
        if scan.pose is None:
            raise PoseUnavailable(f"scan at stamp {scan.stamp_ns} ns has no ground-truth pose")
        return scan.pose

    def reset(self) -> None:
        """Ground truth does not depend on continuity."""
