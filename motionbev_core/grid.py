"""PolarGrid: Cartesian points -> polar cell / voxel indices and the 9 per-point features.

Follows the authors' dataloader exactly: polar coordinates in float32, bin widths
``(max - min) / (bins - 1)``, binning and centre offsets in float64 from the float32
values, offsets taken from the *unclipped* coordinates, intensity last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.config import GridConfig
from motionbev_core.errors import ScanError

FEATURE_NAMES = ("off_rho", "off_phi", "off_z", "rho", "phi", "z", "x", "y", "intensity")
# Intensity range of the data the models are trained on (KITTI's and the simulator's scale).
INTENSITY_RANGE = (0.0, 1.0)


@dataclass
class PolarProjection:
    """Per-point result of projecting M finite points onto the grid."""

    index: np.ndarray      # int64 [M, 3]: (i_rho, i_phi, i_z)
    features: np.ndarray   # float32 [M, 9], see FEATURE_NAMES
    in_grid: np.ndarray    # bool [M]: inside the bounds (always True when clipping)
    cell_key: np.ndarray   # int64 [M]: i_rho * phi_bins + i_phi
    voxel_key: np.ndarray  # int64 [M]: cell_key * z_bins + i_z


def clean_intensity(values: np.ndarray) -> tuple[np.ndarray, int]:
    """Intensity as the network may see it, and how many values were not finite.

    Non-finite values become 0 (as for a cloud without intensity) and the rest is clipped to
    :data:`INTENSITY_RANGE`, value by value, so one bad point changes no other point's input.
    """
    values = np.asarray(values, dtype=np.float32)
    finite = np.isfinite(values)
    bad = int(len(values) - np.count_nonzero(finite))
    if bad == 0 and (len(values) == 0 or (values.min() >= INTENSITY_RANGE[0]
                                          and values.max() <= INTENSITY_RANGE[1])):
        return values, 0
    return np.clip(np.where(finite, values, 0.0), *INTENSITY_RANGE).astype(np.float32), bad


class PolarGrid:
    """The network's polar BEV grid (rho x phi x z)."""

    def __init__(self, cfg: GridConfig) -> None:
        self.cfg = cfg
        self.size = np.array(cfg.size, dtype=np.int64)
        self.min_bound = np.array([cfg.rho_min, cfg.phi_min, cfg.z_min], dtype=np.float64)
        self.max_bound = np.array([cfg.rho_max, cfg.phi_max, cfg.z_max], dtype=np.float64)
        self.interval = (self.max_bound - self.min_bound) / (self.size - 1)

    def project(self, xyz: np.ndarray, intensity: np.ndarray | None = None) -> PolarProjection:
        """Project finite float32 points [M, 3]; intensity [M] (zeros when None)."""
        xyz = np.asarray(xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ScanError(f"points must have shape [M, 3], got {xyz.shape}")
        xyz = xyz.astype(np.float32, copy=False)
        if not np.isfinite(xyz).all():
            raise ScanError("PolarGrid.project needs finite points; mask non-finite rows first")
        m = len(xyz)
        if intensity is None:
            intensity = np.zeros(m, dtype=np.float32)
        elif len(intensity) != m:
            raise ScanError(f"intensity has {len(intensity)} values for {m} points")
        features = np.empty((m, 9), dtype=np.float32)
        index = np.empty((m, 3), dtype=np.int64)
        in_grid = np.ones(m, dtype=bool)
        x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        rho = np.sqrt(x * x + y * y)    # float32 steps, as the reference rounds them
        phi = np.arctan2(y, x)
        # one contiguous 1-D pass per axis (strided [M, 3] float64 temporaries cost 4x more)
        for axis, value in enumerate((rho, phi, z)):
            lo, hi, width = self.min_bound[axis], self.max_bound[axis], self.interval[axis]
            v64 = value.astype(np.float64)
            i = np.floor((np.clip(v64, lo, hi) - lo) / width).astype(np.int64)
            index[:, axis] = i
            features[:, axis] = v64 - ((i + 0.5) * width + lo)
            features[:, 3 + axis] = value
            if self.cfg.mask_out_of_grid:
                in_grid &= (v64 >= lo) & (v64 <= hi)
        features[:, 6:8] = xyz[:, :2]
        features[:, 8] = intensity
        cell_key = index[:, 0] * self.size[1] + index[:, 1]
        voxel_key = cell_key * self.size[2] + index[:, 2]
        return PolarProjection(index, features, in_grid, cell_key, voxel_key)
