"""Pose sources: time-stamped poses interpolated at a scan stamp, and in-process KISS-ICP.

Every pose is T_world_sensor (4x4 float64). Quaternions are (x, y, z, w), as in ROS.
"""

from __future__ import annotations

import bisect
from typing import Any

import numpy as np

from .errors import ConfigError, PoseError, PoseUnavailable, ScanError
from .pointcloud2 import stamp_to_ns, valid_xyz
from .scan import check_pose

_NS = 1_000_000_000


class PoseNotYetAvailable(PoseUnavailable):
    """No bracketing pose *yet*: hold the cloud and retry once a newer pose has arrived."""


# --- small rotation helpers -------------------------------------------------------------------

def quat_from_matrix(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix (Shepperd's method)."""
    r = np.asarray(rot, dtype=np.float64)
    trace = np.trace(r)
    diag = np.diag(r)
    k = int(np.argmax(diag))
    if trace >= diag[k]:
        w = np.sqrt(1.0 + trace) / 2.0
        q = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1], 4.0 * w * w])
        q /= 4.0 * w
    else:
        i, j = k, (k + 1) % 3
        m = (k + 2) % 3
        s = np.sqrt(1.0 + r[i, i] - r[j, j] - r[m, m]) * 2.0
        q = np.empty(4)
        q[i] = s / 4.0
        q[j] = (r[j, i] + r[i, j]) / s
        q[m] = (r[m, i] + r[i, m]) / s
        q[3] = (r[m, j] - r[j, m]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quat(quat: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = quat
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """Spherical interpolation along the shorter arc; u outside [0, 1] extrapolates."""
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    theta = np.arccos(min(dot, 1.0))
    if theta < 1e-6:
        q = (1.0 - u) * q0 + u * q1
    else:
        q = (np.sin((1.0 - u) * theta) * q0 + np.sin(u * theta) * q1) / np.sin(theta)
    return q / np.linalg.norm(q)


def pose_from_xyzrpy(
    x: float, y: float, z: float, roll: float, pitch: float, yaw: float
) -> np.ndarray:
    """4x4 transform from a translation and fixed-axis roll, pitch, yaw (R = Rz Ry Rx, as tf2)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    pose[:3, 3] = (x, y, z)
    return pose


def pose_from_odometry_fields(position: Any, orientation_xyzw: Any) -> np.ndarray:
    """4x4 transform from a position (x, y, z) and a quaternion (x, y, z, w), normalised."""
    q = np.asarray(orientation_xyzw, dtype=np.float64).reshape(4)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-6:
        raise PoseError(f"orientation quaternion {q.tolist()} is not finite and non-zero")
    pose = np.eye(4)
    pose[:3, :3] = matrix_from_quat(q / norm)
    pose[:3, 3] = np.asarray(position, dtype=np.float64).reshape(3)
    return check_pose(pose)


def pose_from_msg(msg: Any) -> tuple[int, np.ndarray]:
    """(stamp_ns, 4x4) of a nav_msgs/Odometry or geometry_msgs/PoseStamped (duck-typed)."""
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    p, q = pose.position, pose.orientation
    return stamp_to_ns(msg.header.stamp), pose_from_odometry_fields(
        (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)
    )


# --- interpolation ----------------------------------------------------------------------------

class PoseInterpolator:
    """Buffer of time-stamped poses, sampled at arbitrary stamps.

    Poses are T_world_base; :meth:`at` returns T_world_base(t) @ ``base_to_sensor`` (identity by
    default), i.e. T_world_sensor when odometry is given for a base frame.

    Between two buffered poses: linear translation and quaternion SLERP, provided the two are
    at most ``max_gap_s`` apart. Outside the buffer: extrapolation only within ``tolerance`` of
    the nearest pose, at constant velocity along the nearest segment (or holding the single pose
    when only one is buffered, or when that segment's gap exceeds ``max_gap_s``).

    Failures raise :class:`PoseUnavailable` ("cloud is older than the buffer", "gap of X s ...")
    or, when a later pose may still resolve them, :class:`PoseNotYetAvailable` ("no pose yet",
    "waiting for a newer pose").

    Poses older than ``max_age_s`` before the newest are trimmed (the last one at or before
    that horizon is kept, so stamps at the horizon still interpolate). An add more than
    ``max_backwards_s`` older than the newest pose is taken as a clock restart (bag loop,
    simulator reset): the buffer is cleared first and :meth:`add` returns True.
    """

    def __init__(
        self,
        max_age_s: float = 2.0,
        max_gap_s: float = 0.5,
        tolerance_s: float = 0.02,
        max_backwards_s: float = 1.0,
        base_to_sensor: np.ndarray | None = None,
    ) -> None:
        for name, value in (("max_age_s", max_age_s), ("max_gap_s", max_gap_s),
                            ("tolerance_s", tolerance_s), ("max_backwards_s", max_backwards_s)):
            if not value >= 0:
                raise ConfigError(f"PoseInterpolator {name} must be >= 0, got {value}")
        self.max_age_ns = int(max_age_s * _NS)
        self.max_gap_ns = int(max_gap_s * _NS)
        self.tolerance_ns = int(tolerance_s * _NS)
        self.max_backwards_ns = int(max_backwards_s * _NS)
        self.base_to_sensor = None if base_to_sensor is None else check_pose(base_to_sensor)
        self._stamps: list[int] = []
        self._trans: list[np.ndarray] = []
        self._quats: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def stamps_ns(self) -> list[int]:
        """Buffered stamps, ascending (a copy)."""
        return list(self._stamps)

    def clear(self) -> None:
        self._stamps.clear()
        self._trans.clear()
        self._quats.clear()

    def add(self, stamp_ns: int, pose: np.ndarray) -> bool:
        """Insert a pose (sorted; a repeated stamp replaces). True if the buffer was reset."""
        stamp_ns = int(stamp_ns)
        pose = check_pose(pose)
        reset = bool(self._stamps) and stamp_ns < self._stamps[-1] - self.max_backwards_ns
        if reset:
            self.clear()
        i = bisect.bisect_left(self._stamps, stamp_ns)
        entry = (pose[:3, 3].copy(), quat_from_matrix(pose[:3, :3]))
        if i < len(self._stamps) and self._stamps[i] == stamp_ns:
            self._trans[i], self._quats[i] = entry
        else:
            self._stamps.insert(i, stamp_ns)
            self._trans.insert(i, entry[0])
            self._quats.insert(i, entry[1])
        self._trim()
        return reset

    def at(self, stamp_ns: int, tolerance_ns: int | None = None) -> np.ndarray:
        """T_world_sensor at ``stamp_ns``; see the class docstring for the rules."""
        stamp_ns = int(stamp_ns)
        tol = self.tolerance_ns if tolerance_ns is None else int(tolerance_ns)
        stamps = self._stamps
        if not stamps:
            raise PoseNotYetAvailable("no pose yet")
        i = bisect.bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            return self._output(self._trans[i], self._quats[i])
        if i == 0:
            ahead = stamps[0] - stamp_ns
            if ahead > tol:
                raise PoseUnavailable(
                    f"cloud is older than the buffer: {ahead / _NS:.3f} s before the oldest pose"
                )
            return self._extrapolate(0, 1, stamp_ns)
        if i == len(stamps):
            behind = stamp_ns - stamps[-1]
            if behind > tol:
                raise PoseNotYetAvailable(
                    f"waiting for a newer pose: cloud is {behind / _NS:.3f} s after the newest pose"
                )
            return self._extrapolate(len(stamps) - 1, len(stamps) - 2, stamp_ns)
        gap = stamps[i] - stamps[i - 1]
        if gap > self.max_gap_ns:
            raise PoseUnavailable(
                f"gap of {gap / _NS:.3f} s between poses exceeds max_gap {self.max_gap_ns / _NS} s"
            )
        return self._interpolate(i - 1, i, stamp_ns)

    def _interpolate(self, i: int, j: int, stamp_ns: int) -> np.ndarray:
        u = (stamp_ns - self._stamps[i]) / (self._stamps[j] - self._stamps[i])
        trans = self._trans[i] + u * (self._trans[j] - self._trans[i])
        return self._output(trans, slerp(self._quats[i], self._quats[j], u))

    def _extrapolate(self, nearest: int, other: int, stamp_ns: int) -> np.ndarray:
        if 0 <= other < len(self._stamps) and (
            abs(self._stamps[nearest] - self._stamps[other]) <= self.max_gap_ns
        ):
            i, j = sorted((nearest, other))
            return self._interpolate(i, j, stamp_ns)
        return self._output(self._trans[nearest], self._quats[nearest])

    def _output(self, trans: np.ndarray, quat: np.ndarray) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = matrix_from_quat(quat)
        pose[:3, 3] = trans
        return pose if self.base_to_sensor is None else pose @ self.base_to_sensor

    def _trim(self) -> None:
        horizon = self._stamps[-1] - self.max_age_ns
        k = bisect.bisect_right(self._stamps, horizon) - 1
        if k > 0:
            del self._stamps[:k], self._trans[:k], self._quats[:k]


# --- KISS-ICP ---------------------------------------------------------------------------------

class KissIcpOdometry:
    """In-process LiDAR odometry with kiss-icp 1.3; :meth:`register` returns T_world_sensor.

    The world frame is the first scan's sensor frame. Per-point times (any unit, any origin:
    kiss-icp 1.3 min-max normalises them to [0, 1] itself) enable deskewing; kiss-icp deskews
    to the time of the *latest* point, so with times the pose refers to the end of the sweep,
    without them to the scan as a whole. Relative poses between scans, which is what motion
    compensation uses, are unaffected by that constant offset.
    """

    def __init__(
        self,
        max_range: float = 100.0,
        min_range: float = 0.5,
        deskew: bool = True,
        voxel_size: float | None = None,
        max_threads: int = 0,
    ) -> None:
        if not 0 <= min_range < max_range:
            raise ConfigError(f"KISS-ICP needs 0 <= min_range < max_range, got {min_range}, "
                              f"{max_range}")
        if voxel_size is not None and not voxel_size > 0:
            raise ConfigError(f"KISS-ICP voxel_size must be > 0, got {voxel_size}")
        # Imported here: kiss_icp takes ~0.2 s to import and only this class needs it.
        from kiss_icp.config import load_config

        config = load_config(None)
        config.data.max_range = float(max_range)
        config.data.min_range = float(min_range)
        config.data.deskew = bool(deskew)
        config.mapping.voxel_size = float(voxel_size or max_range / 100.0)
        config.registration.max_num_threads = int(max_threads)
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the map and the trajectory; the next scan defines the world frame again."""
        from kiss_icp.kiss_icp import KissICP

        self._icp = KissICP(self.config)

    @property
    def pose(self) -> np.ndarray:
        """The latest T_world_sensor (a copy)."""
        return np.array(self._icp.last_pose, dtype=np.float64)

    def register(self, xyz: np.ndarray, timestamps: np.ndarray | None = None) -> np.ndarray:
        """Register one scan; returns T_world_sensor (identity for the first scan).

        Invalid points (non-finite or exactly zero) are dropped together with their timestamps;
        so are points whose timestamp is not finite.
        """
        xyz = np.asarray(xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ScanError(f"KISS-ICP input must have shape [N, 3], got {xyz.shape}")
        keep = valid_xyz(xyz)
        times = np.empty(0)
        if timestamps is not None:
            times = np.asarray(timestamps, dtype=np.float64).reshape(-1)
            if len(times) != len(xyz):
                raise ScanError(f"{len(times)} timestamps for {len(xyz)} points")
            keep &= np.isfinite(times)
            times = times[keep]
        points = np.ascontiguousarray(xyz[keep], dtype=np.float64)
        if len(points) == 0:
            raise ScanError("KISS-ICP got a scan without a single valid point")
        # kiss-icp aborts the process on a zero time span (0/0 in its normalisation).
        if not self.config.data.deskew or len(times) == 0 or np.ptp(times) <= 0:
            times = np.empty(0)
        self._icp.register_frame(points, times)
        return self.pose
