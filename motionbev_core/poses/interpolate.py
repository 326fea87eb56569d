"""Time-stamped poses interpolated at a scan stamp (SLERP + linear), from odometry messages.

Every pose is T_world_sensor (4x4 float64).
"""

from __future__ import annotations

import bisect
from typing import Any

import numpy as np

from motionbev_core.errors import ConfigError, PoseUnavailable
from motionbev_core.scan import check_pose
from motionbev_core.stamps import NS_PER_S, stamp_to_ns
from motionbev_core.transforms import (
    matrix_from_quat,
    pose_from_odometry_fields,
    quat_from_matrix,
    slerp,
)


class PoseNotYetAvailable(PoseUnavailable):
    """No bracketing pose *yet*: hold the cloud and retry once a newer pose has arrived."""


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
        self.max_age_ns = int(max_age_s * NS_PER_S)
        self.max_gap_ns = int(max_gap_s * NS_PER_S)
        self.tolerance_ns = int(tolerance_s * NS_PER_S)
        self.max_backwards_ns = int(max_backwards_s * NS_PER_S)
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
                    f"cloud is older than the buffer: {ahead / NS_PER_S:.3f} s before the oldest "
                    "pose"
                )
            return self._extrapolate(0, 1, stamp_ns)
        if i == len(stamps):
            behind = stamp_ns - stamps[-1]
            if behind > tol:
                raise PoseNotYetAvailable(
                    f"waiting for a newer pose: cloud is {behind / NS_PER_S:.3f} s after the "
                    "newest pose"
                )
            return self._extrapolate(len(stamps) - 1, len(stamps) - 2, stamp_ns)
        gap = stamps[i] - stamps[i - 1]
        if gap > self.max_gap_ns:
            raise PoseUnavailable(
                f"gap of {gap / NS_PER_S:.3f} s between poses exceeds max_gap "
                f"{self.max_gap_ns / NS_PER_S} s"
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
