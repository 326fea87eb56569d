"""Rigid transforms: rotation matrices, quaternions (x, y, z, w, as in ROS), SLERP, 4x4 poses."""

from __future__ import annotations

from typing import Any

import numpy as np

from motionbev_core.errors import PoseError
from motionbev_core.scan import check_pose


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
