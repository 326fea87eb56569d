"""MotionWindow: MotionBEV's streaming BEV motion features (height-difference residuals).

At time t the window holds the N = n_prev + n_last newest scans, all brought into the frame of
scan t. Per BEV cell, the height span (max z - min z) of the older n_prev scans (P) and of the
newer n_last scans (L) is compared:

- "vanished" R_v = P - L: height that was there and is gone (written to the older scans);
- "appeared" R_a = L - P: height that is new (written to the newer scans).

A residual is kept only where the minuend is in [min_height, max_height], is more than
1 / ratio times the subtrahend, and (with occlusion on) the subtrahend's cell is not beyond the
farthest occupied cell of its angular row. Channel k of scan j holds the residual computed when
scan j + k was the newest: 0..n_last-1 "appeared", n_last..N-1 "vanished" (the authors' layout).

Two image geometries share this logic: ``reference`` (the authors' generator: 3-D range, far range
first, open bounds; reproduces its output bit for bit) and ``network`` (the network's polar grid,
so that a point's motion cell is its BEV column ``PolarGrid.project().cell_key``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .config import GridConfig, MotionConfig, MotionImageConfig
from .errors import ConfigError, ScanError
from .grid import PolarGrid
from .scan import check_pose


@dataclass
class MotionOutput:
    """Motion channels of one pushed scan."""

    token: Any              # the token given to push() with this scan
    channels: np.ndarray    # float32 [M, C], C = MotionConfig.channels


class ImageGeometry(Protocol):
    """Maps points (in the frame of the newest scan) to 1-D cell keys of a 2-D height image."""

    shape: tuple[int, int]

    @property
    def num_cells(self) -> int: ...

    def cell_keys(self, xyz: np.ndarray) -> np.ndarray:
        """int64 [M] keys of float32 points [3, M]; ``num_cells`` for points outside the image."""
        ...

    def rows_far_first(self, image: np.ndarray) -> np.ndarray:
        """View of an image of ``shape`` as [angle, range] with the far range end first."""
        ...


class ReferenceImage:
    """The authors' generator image: yaw rows x range columns, column 0 = far range.

    Float32 arithmetic in the generator's order: 3-D range, ``atan2(y, x)``, open bounds.
    """

    def __init__(self, cfg: MotionImageConfig) -> None:
        self.cfg = cfg
        self.shape = (cfg.phi_bins, cfg.rho_bins)
        self._span = cfg.range_max - cfg.range_min
        self._limit_yaw = cfg.yaw_limit < math.pi

    @property
    def num_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    def cell_keys(self, xyz: np.ndarray) -> np.ndarray:
        cfg, (rows, cols) = self.cfg, self.shape
        x, y, z = xyz
        rho = np.sqrt(x * x + y * y + z * z)
        yaw = np.arctan2(y, x)
        valid = (rho > cfg.range_min) & (rho < cfg.range_max) & (z < cfg.z_max) & (z > cfg.z_min)
        if self._limit_yaw:
            valid &= (yaw < cfg.yaw_limit) & (yaw > -cfg.yaw_limit)
        # clamp-then-truncate equals the generator's floor-then-clamp for every value
        col = (1.0 - (rho - cfg.range_min) / self._span) * cols
        row = 0.5 * (yaw / cfg.yaw_limit + 1.0) * rows
        np.clip(col, 0, cols - 1, out=col)
        np.clip(row, 0, rows - 1, out=row)
        keys = row.astype(np.intp)
        keys *= cols
        keys += col.astype(np.intp)
        keys[~valid] = self.num_cells
        return keys

    def rows_far_first(self, image: np.ndarray) -> np.ndarray:
        return image


class NetworkImage:
    """The network's polar grid: keys are ``PolarGrid`` cell keys (i_rho * phi_bins + i_phi).

    Same binning as :class:`PolarGrid` (float32 2-D rho and phi, float64 bins); a point counts
    when rho and z lie inside the grid bounds (closed, like ``PolarProjection.in_grid``) and,
    for a grid narrower than the full circle, phi too.
    """

    def __init__(self, cfg: GridConfig) -> None:
        self.cfg = cfg
        self._grid = PolarGrid(cfg)
        self.shape = (cfg.rho_bins, cfg.phi_bins)
        self._limit_phi = cfg.phi_max - cfg.phi_min < 2 * math.pi - 1e-6

    @property
    def num_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    def cell_keys(self, xyz: np.ndarray) -> np.ndarray:
        cfg, grid = self.cfg, self._grid
        x, y, z = xyz
        rho = np.sqrt(x * x + y * y).astype(np.float64)
        phi = np.arctan2(y, x).astype(np.float64)
        z64 = z.astype(np.float64)
        valid = (rho >= cfg.rho_min) & (rho <= cfg.rho_max) & (z64 >= cfg.z_min)
        valid &= z64 <= cfg.z_max
        if self._limit_phi:
            valid &= (phi >= cfg.phi_min) & (phi <= cfg.phi_max)
        np.clip(phi, cfg.phi_min, cfg.phi_max, out=phi)
        i_rho = np.floor((rho - cfg.rho_min) / grid.interval[0])
        i_phi = np.floor((phi - cfg.phi_min) / grid.interval[1])
        i_rho *= cfg.phi_bins
        i_rho += i_phi
        keys = i_rho.astype(np.intp)
        keys[~valid] = self.num_cells
        return keys

    def rows_far_first(self, image: np.ndarray) -> np.ndarray:
        return image[::-1].T


@dataclass
class _Frame:
    """One buffered scan: points stored once as float32 [3, M], its pose and its channels."""

    token: Any
    xyz: np.ndarray
    pose: np.ndarray
    channels: np.ndarray    # float32 [C, M], filled column by column as windows pass

    def output(self) -> MotionOutput:
        return MotionOutput(self.token, np.ascontiguousarray(self.channels.T))


class MotionWindow:
    """Streaming motion features over a sliding window of N pose-aligned scans.

    ``delayed``: push() returns nothing until N scans are held, then the output of scan t-(N-1)
    with all N channels; flush() returns the rest. ``no_delay``: push() returns this scan's
    "appeared" channel D0 at once (zeros while fewer than N scans are held).
    """

    def __init__(self, motion: MotionConfig, grid: GridConfig | None = None) -> None:
        self.cfg = motion
        self.geometry: ImageGeometry
        if motion.feature_grid == "network":
            if grid is None:
                raise ConfigError("motion.feature_grid 'network' needs the grid config")
            self.geometry = NetworkImage(grid)
        else:
            self.geometry = ReferenceImage(motion.image)
        self._delayed = motion.mode == "delayed"
        self._frames: deque[_Frame] = deque()

    @property
    def fill(self) -> int:
        """Scans currently held."""
        return len(self._frames)

    def push(self, xyz: np.ndarray, pose: np.ndarray, token: Any = None) -> list[MotionOutput]:
        """Add a scan (finite float [M, 3] sensor-frame points, T_world_sensor [4, 4])."""
        points = _check_points(xyz)
        frame = _Frame(token, points, check_pose(pose),
                       np.zeros((self.cfg.channels, points.shape[1]), dtype=np.float32))
        self._frames.append(frame)
        if len(self._frames) == self.cfg.window:
            self._update()
            oldest = self._frames.popleft()
            if self._delayed:
                return [oldest.output()]
        return [] if self._delayed else [frame.output()]

    def flush(self) -> list[MotionOutput]:
        """End of sequence: every pending scan (with the channels it has), then empty."""
        out = [f.output() for f in self._frames] if self._delayed else []
        self._frames.clear()
        return out

    def reset(self) -> list[MotionOutput]:
        """Time jump or pose loss: like flush (nothing is lost); the next push starts afresh."""
        return self.flush()

    def _update(self) -> None:
        """Compute the window whose newest scan is the last one pushed."""
        cfg, frames = self.cfg, self._frames
        newest = frames[-1]
        world_to_newest = np.linalg.inv(newest.pose)
        keys, heights = [], []
        for frame in frames:
            xyz = frame.xyz if frame is newest else _transform(world_to_newest @ frame.pose,
                                                                frame.xyz)
            keys.append(self.geometry.cell_keys(xyz))
            heights.append(xyz[2])
        prev = self._height_span(keys[:cfg.n_prev], heights[:cfg.n_prev])
        last = self._height_span(keys[cfg.n_prev:], heights[cfg.n_prev:])
        appeared = self._residual(last, prev)
        if not self._delayed:
            np.take(appeared, keys[-1], out=newest.channels[0])
            return
        vanished = self._residual(prev, last)
        for k in range(cfg.window):
            image = appeared if k < cfg.n_last else vanished
            np.take(image, keys[-1 - k], out=frames[-1 - k].channels[k])

    def _height_span(self, keys: list[np.ndarray], heights: list[np.ndarray]) -> np.ndarray:
        """float32 [cells + 1]: max z - min z per cell (0 where empty); the extra cell is 0."""
        size = self.geometry.num_cells + 1
        top = np.full(size, -np.inf, dtype=np.float32)
        bottom = np.full(size, np.inf, dtype=np.float32)
        for key, z in zip(keys, heights, strict=True):
            np.maximum.at(top, key, z)
            np.minimum.at(bottom, key, z)
        span = top - bottom
        span[span < 0] = 0
        span[-1] = 0
        return span

    def _residual(self, minuend: np.ndarray, subtrahend: np.ndarray) -> np.ndarray:
        """``minuend - subtrahend`` where the minuend is a significant height, else 0."""
        cfg = self.cfg
        out = minuend - subtrahend
        drop = cfg.ratio * minuend < subtrahend
        drop |= minuend < cfg.min_height
        drop |= minuend > cfg.max_height
        if cfg.occlusion:
            drop |= self._occluded(subtrahend)
        out[drop] = 0
        return out

    def _occluded(self, span: np.ndarray) -> np.ndarray:
        """bool [cells + 1]: cells farther than the farthest non-empty span of their row."""
        shape = self.geometry.shape
        rows = self.geometry.rows_far_first(span[:-1].reshape(shape))
        occupied = rows != 0
        first = np.where(occupied.any(axis=1), occupied.argmax(axis=1), rows.shape[1])
        mask = np.zeros(span.shape, dtype=bool)
        view = self.geometry.rows_far_first(mask[:-1].reshape(shape))
        view[...] = np.arange(rows.shape[1]) < first[:, None]
        return mask


def _transform(transform: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Apply a float64 [4, 4] transform to float32 points [3, M], in float32."""
    t32 = transform.astype(np.float32)
    out = t32[:3, :3] @ xyz
    out += t32[:3, 3:]
    return out


def _check_points(xyz: np.ndarray) -> np.ndarray:
    """Validate finite float [M, 3] points; return them as contiguous float32 [3, M]."""
    arr = np.asarray(xyz)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ScanError(f"motion points must have shape [M, 3], got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise ScanError(f"motion points must be floating point, got {arr.dtype}")
    arr = arr.astype(np.float32, copy=False)
    if not np.isfinite(arr).all():
        raise ScanError("motion points must be finite; remove non-finite rows first")
    return np.ascontiguousarray(arr.T)
