"""In-process KISS-ICP LiDAR odometry."""

from __future__ import annotations

import numpy as np

from motionbev_core.errors import ConfigError, ScanError
from motionbev_core.io.pointcloud2 import valid_xyz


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
        if not keep.any():
            raise ScanError("KISS-ICP got a scan without a single valid point")
        times = np.empty(0)
        if timestamps is not None:
            times = np.asarray(timestamps, dtype=np.float64).reshape(-1)
            if len(times) != len(xyz):
                raise ScanError(f"{len(times)} timestamps for {len(xyz)} points")
            valid = int(keep.sum())
            keep &= np.isfinite(times)
            if not keep.any():
                raise ScanError(f"KISS-ICP got no valid point with a finite time: the scan's "
                                f"{valid} valid points all have a NaN or Inf time")
            times = times[keep]
        points = np.ascontiguousarray(xyz[keep], dtype=np.float64)
        # kiss-icp aborts the process on a zero time span (0/0 in its normalisation).
        if not self.config.data.deskew or len(times) == 0 or np.ptp(times) <= 0:
            times = np.empty(0)
        self._icp.register_frame(points, times)
        return self.pose
