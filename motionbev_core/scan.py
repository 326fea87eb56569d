"""The two records that travel through the pipeline: Scan in, Result out."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from motionbev_core.errors import PoseError, ScanError

LABEL_STATIC = 0
LABEL_MOVING = 1
LABEL_UNKNOWN = 255


@dataclass
class Scan:
    """One LiDAR sweep as it arrived, in its sensor frame.

    ``xyz`` may contain non-finite rows; they become 'unknown'. ``fields`` is the full
    input record array (every input field, input order), carried to the outputs.
    ``header`` is an opaque object (e.g. a ROS header) that outputs copy. ``time`` holds
    per-point seconds since the start of the sweep when the driver provides them (deskewing).
    ``timings_ms``: ms of the stages before the Segmenter (the stream runner's decode and pose),
    carried to the scan's Result.
    ``shape`` is (height, width) when the input was an organised cloud (rows row-major in xyz).
    """

    xyz: np.ndarray
    stamp_ns: int
    frame_id: str = ""
    intensity: np.ndarray | None = None
    fields: np.ndarray | None = None
    pose: np.ndarray | None = None
    header: Any = None
    time: np.ndarray | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)
    shape: tuple[int, int] | None = None  # (height, width) of an organised input cloud

    def __post_init__(self) -> None:
        self.xyz = np.asarray(self.xyz)
        if self.xyz.ndim != 2 or self.xyz.shape[1] < 3:
            raise ScanError(f"scan xyz must have shape [N, 3], got {self.xyz.shape}")
        if self.xyz.shape[1] > 3:
            if self.intensity is None and self.xyz.shape[1] >= 4:
                self.intensity = self.xyz[:, 3]
            self.xyz = self.xyz[:, :3]
        if not np.issubdtype(self.xyz.dtype, np.floating):
            raise ScanError(f"scan xyz must be floating point, got {self.xyz.dtype}")
        n = len(self.xyz)
        with np.errstate(over="ignore"):  # beyond float32's range: inf (an xyz row: unknown)
            self.xyz = self.xyz.astype(np.float32, copy=False)
            if self.intensity is not None:
                self.intensity = np.asarray(self.intensity, dtype=np.float32).reshape(-1)
        if self.intensity is not None and len(self.intensity) != n:
            raise ScanError(f"intensity has {len(self.intensity)} values for {n} points")
        if self.time is not None and len(self.time) != n:
            raise ScanError(f"time has {len(self.time)} values for {n} points")
        if self.fields is not None and len(self.fields) != n:
            raise ScanError(f"fields has {len(self.fields)} records for {n} points")
        if self.shape is not None and self.shape[0] * self.shape[1] != n:
            raise ScanError(f"shape {self.shape} does not hold {n} points")
        if self.pose is not None:
            self.pose = check_pose(self.pose)
        self.stamp_ns = int(self.stamp_ns)

    def __len__(self) -> int:
        return len(self.xyz)

    @cached_property
    def finite(self) -> np.ndarray:
        """Bool mask [N] of points whose x, y and z are all finite (computed once per scan: the
        runner, the Segmenter and the output split all use it; do not edit ``xyz`` after)."""
        return finite_rows(self.xyz)


@dataclass
class Result:
    """Labels for one scan: 0 static, 1 moving, 255 unknown (non-finite or outside the grid)."""

    scan: Scan
    label: np.ndarray
    moving_prob: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)
    motion_bev: np.ndarray | None = None  # float32 [rho_bins, phi_bins] max motion, on request
    # every motion channel came from a full window of N scans (False near the start and, in
    # delayed mode, the end of a stream or a reset: MotionWindow)
    motion_complete: bool = False



def finite_rows(xyz: np.ndarray) -> np.ndarray:
    """Bool [N]: rows of an [N, 3] array whose three values are finite (column by column:
    20x faster than ``np.isfinite(xyz).all(axis=1)`` on a 120k-point scan)."""
    return np.isfinite(xyz[:, 0]) & np.isfinite(xyz[:, 1]) & np.isfinite(xyz[:, 2])


def rows_of(array: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``array[idx]`` for a 2-D array and 1-D indices (``np.take`` along axis 0: 2-3x faster
    than fancy indexing on [M, C] rows)."""
    return np.take(array, idx, axis=0)


# No map frame is this large (ECEF coordinates are within the Earth's 6.4e6 m): a pose beyond it
# is broken odometry (and beyond 3.4e38 m it would overflow the motion window's float32).
MAX_TRANSLATION_M = 1e9


def check_pose(pose: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Return ``pose`` as float64 [4, 4] after checking it is a finite rigid transform with a
    translation within MAX_TRANSLATION_M."""
    arr = np.asarray(pose, dtype=np.float64)
    if arr.shape != (4, 4):
        raise PoseError(f"pose must be a 4x4 matrix, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise PoseError("pose contains NaN or Inf")
    if (far := np.abs(arr[:3, 3]).max()) > MAX_TRANSLATION_M:
        raise PoseError(f"pose translation of {far:.3g} m is beyond {MAX_TRANSLATION_M:.0e} m")
    rot = arr[:3, :3]
    if not _close(arr[3], _LAST_ROW, tol):
        raise PoseError(f"pose last row must be [0 0 0 1], got {arr[3].tolist()}")
    if not _close(rot @ rot.T, _EYE3, tol) or np.linalg.det(rot) < 0:
        raise PoseError("pose rotation is not orthonormal with det +1 (non-rigid pose)")
    return arr


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """``np.allclose(a, b, atol=tol)`` for finite ``a`` and non-negative ``b`` (its rule,
    |a - b| <= tol + 1e-5 b, at a tenth of its cost: check_pose runs several times a scan)."""
    return not (np.abs(a - b) > tol + 1e-5 * b).any()
