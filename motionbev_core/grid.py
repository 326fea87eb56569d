"""PolarGrid: Cartesian points -> polar cell / voxel indices and the 9 per-point features.

Follows the authors' dataloader exactly: polar coordinates in float32, bin widths
``(max - min) / (bins - 1)``, binning and centre offsets in float64 from the float32
values, offsets taken from the *unclipped* coordinates, intensity last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from motionbev_core.config import GridConfig
from motionbev_core.errors import ScanError
from motionbev_core.motion_kernels import JIT_OPTIONS

FEATURE_NAMES = ("off_rho", "off_phi", "off_z", "rho", "phi", "z", "x", "y", "intensity")
_XYZ_COLUMNS = [FEATURE_NAMES.index(name) for name in ("x", "y", "z")]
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

    @property
    def xyz(self) -> np.ndarray:
        """float32 [M, 3]: the projected points themselves (their x, y, z features)."""
        return self.features[:, _XYZ_COLUMNS]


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
        # the closed bounds as float32 tests, equal to the float64 ones (none when clipping); a
        # full circle holds every azimuth (float32 atan2 can give -3.1415927 < -pi)
        masked = cfg.mask_out_of_grid
        self._lo32 = np.array([float32_bound(v, lower=True) if masked else -np.inf
                               for v in self.min_bound], dtype=np.float32)
        self._hi32 = np.array([float32_bound(v, lower=False) if masked else np.inf
                               for v in self.max_bound], dtype=np.float32)
        self._check_phi = masked and cfg.phi_max - cfg.phi_min < 2 * np.pi - 1e-6

    def project(self, xyz: np.ndarray, intensity: np.ndarray | None = None) -> PolarProjection:
        """Project finite float32 points [M, 3]; intensity [M] (zeros when None or when the
        grid's ``intensity_feature`` is off)."""
        xyz, intensity = self._checked(xyz, intensity)
        rho, phi, rows = self._polar_rows(xyz)
        in_grid = None
        if self.cfg.mask_out_of_grid:
            in_grid = np.zeros(len(xyz), dtype=bool)
            in_grid[rows] = True
        return self._project(xyz, intensity, rho, phi, np.arange(len(xyz)), in_grid)

    def project_in_grid(self, xyz: np.ndarray, intensity: np.ndarray | None = None,
                        ) -> tuple[np.ndarray, PolarProjection]:
        """(indices of the points ``project`` marks in_grid, their projection) - the same
        values, without computing (or copying) the points outside the grid."""
        xyz, intensity = self._checked(xyz, intensity)
        rho, phi, rows = self._polar_rows(xyz)
        return rows, self._project(xyz, intensity, rho, phi, rows, None)

    def _polar_rows(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """float32 rho and phi of every point (the reference's float32 steps) and the indices
        of the points inside the bounds (all of them when the grid clips)."""
        phi = np.arctan2(xyz[:, 1], xyz[:, 0])
        rho = np.empty_like(phi)
        rows = np.empty(len(xyz), dtype=np.intp)
        n = _inside_rows(xyz[:, 0], xyz[:, 1], xyz[:, 2], phi, self._lo32, self._hi32,
                         self._check_phi, rho, rows)
        return rho, phi, rows[:n]

    def _checked(self, xyz: np.ndarray, intensity: np.ndarray | None,
                 ) -> tuple[np.ndarray, np.ndarray]:
        xyz = np.asarray(xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ScanError(f"points must have shape [M, 3], got {xyz.shape}")
        xyz = xyz.astype(np.float32, copy=False)
        if not np.isfinite(xyz).all():
            raise ScanError("PolarGrid.project needs finite points; mask non-finite rows first")
        m = len(xyz)
        if intensity is None or not self.cfg.intensity_feature:
            return xyz, np.zeros(m, dtype=np.float32)
        if len(intensity) != m:
            raise ScanError(f"intensity has {len(intensity)} values for {m} points")
        return xyz, np.asarray(intensity, dtype=np.float32)

    def _project(self, xyz: np.ndarray, intensity: np.ndarray, rho: np.ndarray,
                 phi: np.ndarray, rows: np.ndarray, in_grid: np.ndarray | None,
                 ) -> PolarProjection:
        """The projection of the points ``rows`` (rho and phi given for every point)."""
        m = len(rows)
        features = np.empty((m, 9), dtype=np.float32)
        index = np.empty((m, 3), dtype=np.int64)
        cell_key = np.empty(m, dtype=np.int64)
        voxel_key = np.empty(m, dtype=np.int64)
        _project_points(rows, xyz[:, 0], xyz[:, 1], xyz[:, 2], rho, phi, intensity,
                        self.min_bound, self.max_bound, self.interval, int(self.size[1]),
                        int(self.size[2]), index, features, cell_key, voxel_key)
        return PolarProjection(index, features, np.ones(m, dtype=bool) if in_grid is None
                               else in_grid, cell_key, voxel_key)


@numba.njit(**JIT_OPTIONS)
def _inside_rows(x: np.ndarray, y: np.ndarray, z: np.ndarray, phi: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, check_phi: bool, rho: np.ndarray, rows: np.ndarray) -> int:
    """rho = float32 sqrt(x * x + y * y) (numpy's steps) for every point; the indices of the
    points inside the closed float32 bounds ``lo`` / ``hi`` (rho, phi, z) into ``rows``, in
    order; returns how many."""
    n = 0
    for i in range(len(x)):
        r = np.sqrt(x[i] * x[i] + y[i] * y[i])
        rho[i] = r
        inside = lo[0] <= r <= hi[0] and lo[2] <= z[i] <= hi[2]
        if inside and (not check_phi or lo[1] <= phi[i] <= hi[1]):
            rows[n] = i
            n += 1
    return n


@numba.njit(**JIT_OPTIONS)
def _project_points(rows: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                    rho: np.ndarray, phi: np.ndarray, intensity: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray, width: np.ndarray, phi_bins: int, z_bins: int,
                    index: np.ndarray, features: np.ndarray, cell_key: np.ndarray,
                    voxel_key: np.ndarray) -> None:
    """Output j for point ``rows[j]``, in the reference's float64 steps:
    i = floor((clip(v) - lo) / width), offset = v - ((i + 0.5) * width + lo), from the
    *unclipped* v; features as FEATURE_NAMES."""
    for j in range(len(rows)):
        i = rows[j]
        for axis in range(3):
            v = np.float64(rho[i] if axis == 0 else phi[i] if axis == 1 else z[i])
            c = min(max(v, lo[axis]), hi[axis])
            c = np.floor((c - lo[axis]) / width[axis])
            index[j, axis] = np.int64(c)
            features[j, axis] = np.float32(v - ((c + 0.5) * width[axis] + lo[axis]))
        features[j, 3], features[j, 4], features[j, 5] = rho[i], phi[i], z[i]
        features[j, 6], features[j, 7], features[j, 8] = x[i], y[i], intensity[i]
        cell_key[j] = index[j, 0] * phi_bins + index[j, 1]
        voxel_key[j] = cell_key[j] * z_bins + index[j, 2]


def float32_bound(bound: float, lower: bool) -> np.float32:
    """The float32 b32 with ``v >= b32 <=> v >= bound`` (lower) or ``v <= b32 <=> v <= bound``
    for every float32 v."""
    b32 = np.float32(bound)
    if lower and float(b32) < bound:
        return np.nextafter(b32, np.float32(np.inf))
    if not lower and float(b32) > bound:
        return np.nextafter(b32, np.float32(-np.inf))
    return b32
