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
        xyz, intensity = self._checked(xyz, intensity)
        rho, phi = _polar(xyz)
        return self._project(xyz, intensity, rho, phi, self._in_grid(rho, phi, xyz[:, 2]))

    def project_in_grid(self, xyz: np.ndarray, intensity: np.ndarray | None = None,
                        ) -> tuple[np.ndarray, PolarProjection]:
        """(indices of the points ``project`` marks in_grid, their projection) - the same
        values, without computing the points outside the grid."""
        xyz, intensity = self._checked(xyz, intensity)
        rho, phi = _polar(xyz)
        inside = self._in_grid(rho, phi, xyz[:, 2])
        if inside is None:
            return np.arange(len(xyz)), self._project(xyz, intensity, rho, phi, None)
        sel = np.flatnonzero(inside)
        return sel, self._project(xyz[sel], intensity[sel], rho[sel], phi[sel], None)

    def _checked(self, xyz: np.ndarray, intensity: np.ndarray | None,
                 ) -> tuple[np.ndarray, np.ndarray]:
        xyz = np.asarray(xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ScanError(f"points must have shape [M, 3], got {xyz.shape}")
        xyz = xyz.astype(np.float32, copy=False)
        if not np.isfinite(xyz).all():
            raise ScanError("PolarGrid.project needs finite points; mask non-finite rows first")
        m = len(xyz)
        if intensity is None:
            return xyz, np.zeros(m, dtype=np.float32)
        if len(intensity) != m:
            raise ScanError(f"intensity has {len(intensity)} values for {m} points")
        return xyz, np.asarray(intensity)

    def _in_grid(self, rho: np.ndarray, phi: np.ndarray, z: np.ndarray) -> np.ndarray | None:
        """Inside the closed bounds (float32 tests equal to the float64 ones); None when the
        grid clips instead of masking."""
        if not self.cfg.mask_out_of_grid:
            return None
        inside = np.ones(len(rho), dtype=bool)
        # a full circle holds every azimuth (float32 atan2 can give -3.1415927 < -pi)
        full_circle = self.cfg.phi_max - self.cfg.phi_min >= 2 * np.pi - 1e-6
        for axis, value in enumerate((rho, phi, z)):
            if axis == 1 and full_circle:
                continue
            lo, hi = self.min_bound[axis], self.max_bound[axis]
            inside &= value >= float32_bound(lo, lower=True)
            inside &= value <= float32_bound(hi, lower=False)
        return inside

    def _project(self, xyz: np.ndarray, intensity: np.ndarray, rho: np.ndarray,
                 phi: np.ndarray, in_grid: np.ndarray | None) -> PolarProjection:
        m = len(xyz)
        features = np.empty((m, 9), dtype=np.float32)
        index = np.empty((m, 3), dtype=np.int64)
        v64 = np.empty(m, dtype=np.float64)
        centre = np.empty(m, dtype=np.float64)
        # one contiguous 1-D pass per axis, in place (strided [M, 3] float64 temporaries cost
        # 4x more); the float64 steps are the reference's: floor((clip(v) - lo) / width), then
        # the offset v - ((i + 0.5) * width + lo)
        for axis, value in enumerate((rho, phi, xyz[:, 2])):
            lo, hi, width = self.min_bound[axis], self.max_bound[axis], self.interval[axis]
            v64[:] = value
            np.clip(v64, lo, hi, out=centre)
            centre -= lo
            centre /= width
            np.floor(centre, out=centre)
            index[:, axis] = centre
            centre += 0.5
            centre *= width
            centre += lo
            np.subtract(v64, centre, out=features[:, axis], casting="same_kind")
            features[:, 3 + axis] = value
        features[:, 6:8] = xyz[:, :2]
        features[:, 8] = intensity
        cell_key = index[:, 0] * self.size[1] + index[:, 1]
        voxel_key = cell_key * self.size[2] + index[:, 2]
        return PolarProjection(index, features, np.ones(m, dtype=bool) if in_grid is None
                               else in_grid, cell_key, voxel_key)


def _polar(xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float32 rho and phi, in the reference's float32 steps."""
    x, y = xyz[:, 0], xyz[:, 1]
    return np.sqrt(x * x + y * y), np.arctan2(y, x)


def float32_bound(bound: float, lower: bool) -> np.float32:
    """The float32 b32 with ``v >= b32 <=> v >= bound`` (lower) or ``v <= b32 <=> v <= bound``
    for every float32 v."""
    b32 = np.float32(bound)
    if lower and float(b32) < bound:
        return np.nextafter(b32, np.float32(np.inf))
    if not lower and float(b32) > bound:
        return np.nextafter(b32, np.float32(-np.inf))
    return b32
