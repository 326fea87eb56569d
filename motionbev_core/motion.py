"""MotionWindow: MotionBEV's streaming BEV motion features (height-difference residuals).

At time t the window holds the N = n_prev + n_last newest scans, all brought into the frame of
scan t. Per BEV cell, the height span (max z - min z) of the older n_prev scans (P) and of the
newer n_last scans (L) is compared:

- "vanished" R_v = P - L: height that was there and is gone (written to the older scans);
- "appeared" R_a = L - P: height that is new (written to the newer scans).

A residual is kept only where the minuend is in [min_height, max_height], is at least
1 / ratio times the subtrahend, and (with occlusion on) the subtrahend's cell is not beyond the
farthest occupied cell of its angular row. Channel k of scan j holds the residual computed when
scan j + k was the newest: 0..n_last-1 "appeared", n_last..N-1 "vanished" (the authors' layout).

Two image geometries share this logic: ``reference`` (the authors' generator: 3-D range, far range
first, open bounds; reproduces its output bit for bit) and ``network`` (the network's polar grid,
so that a point's motion cell is its BEV column ``PolarGrid.project().cell_key``).
"""

from __future__ import annotations

import math
import weakref
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import numpy as np

from motionbev_core.config import GridConfig, MotionConfig, MotionImageConfig
from motionbev_core.errors import ConfigError, ScanError
from motionbev_core.grid import PolarGrid, float32_bound
from motionbev_core.motion_causal import CausalChannels
from motionbev_core.motion_kernels import (
    azimuth_binned,
    gather_into,
    network_keys,
    point_major_into,
    reference_keys,
    residual_into,
    span_into,
    spans_of,
    transform_points,
)
from motionbev_core.scan import check_pose

T = TypeVar("T")
R = TypeVar("R")


def time_jump(last_stamp_ns: int | None, stamp_ns: int, max_gap_s: float) -> str | None:
    """Why the window restarts at ``stamp_ns`` (a stamp going back, as a looping bag's; one
    repeating the last, as a stopped clock's; a gap above ``max_gap_s``), or None."""
    if last_stamp_ns is None:
        return None
    step = stamp_ns - last_stamp_ns
    if step < 0:
        return f"went back by {-step * 1e-9:.3f} s"
    if step == 0:
        return "repeated the previous scan's (is the clock running?)"
    return f"jumped by {step * 1e-9:.3f} s (> max_gap_s {max_gap_s:g} s)" \
        if step > max_gap_s * 1e9 else None


def is_time_jump(last_stamp_ns: int | None, stamp_ns: int, max_gap_s: float) -> bool:
    """Whether the window restarts at ``stamp_ns`` (:func:`time_jump`)."""
    return time_jump(last_stamp_ns, stamp_ns, max_gap_s) is not None

@dataclass
class MotionOutput:
    """Motion channels of one pushed scan."""

    token: Any              # the token given to push() with this scan
    channels: np.ndarray    # float32 [M, C], C = MotionConfig.channels
    filled: int = 0         # channels computed (the rest stayed zero: too few scans so far)
    complete: bool = False  # every channel came from a full window of N scans


class ImageGeometry(Protocol):
    """Maps points (in the frame of the newest scan) to 1-D cell keys of a 2-D height image."""

    shape: tuple[int, int]   # the image, in key order (key = row * shape[1] + column)
    range_axis: int          # the axis along which range varies
    far_first: bool          # whether index 0 on that axis is the far end

    @property
    def num_cells(self) -> int: ...

    def cell_keys(self, xyz: np.ndarray) -> np.ndarray:
        """int32 [M] keys of float32 points [3, M]; ``num_cells`` for points outside the image."""
        ...


class ReferenceImage:
    """The authors' generator image: yaw rows x range columns, column 0 = far range.

    Float32 arithmetic in the generator's order: 3-D range, ``atan2(y, x)``, open bounds.
    A ``yaw_limit`` below pi also bounds the yaw, like the generator's Livox variant.
    """

    range_axis = 1
    far_first = True

    def __init__(self, cfg: MotionImageConfig) -> None:
        self.cfg = cfg
        self.shape = (cfg.phi_bins, cfg.rho_bins)
        self._limit_yaw = cfg.yaw_limit < math.pi
        # the generator's constants as numpy's scalar rules make them in its float32 steps
        self._consts = np.array([cfg.range_min, cfg.range_max, cfg.z_min, cfg.z_max,
                                 cfg.yaw_limit, cfg.range_max - cfg.range_min], dtype=np.float32)

    @property
    def num_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    def cell_keys(self, xyz: np.ndarray) -> np.ndarray:
        x, y, z = xyz
        return azimuth_binned(x, y, z, self._bin_at)

    def _bin_at(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, yaw: np.ndarray,
                out: np.ndarray) -> None:
        reference_keys(x, y, z, yaw, self._consts, self.shape[0], self.shape[1],
                       self._limit_yaw, out)


class NetworkImage:
    """The network's polar grid: keys are ``PolarGrid`` cell keys (i_rho * phi_bins + i_phi).

    Bins equal :class:`PolarGrid`'s (float32 2-D rho and phi, binned in float64): they are
    computed in float32 and the few points within float32 error of a bin edge are re-binned
    in float64. A point counts when rho and z lie inside the grid bounds (closed, like
    ``PolarProjection.in_grid``) and, for a grid narrower than the full circle, phi too.
    """

    range_axis = 0
    far_first = False

    def __init__(self, cfg: GridConfig) -> None:
        self.cfg = cfg
        self.shape = (cfg.rho_bins, cfg.phi_bins)
        interval = PolarGrid(cfg).interval
        names = ("rho_min", "rho_max", "z_min", "z_max", "phi_min", "phi_max")
        self._bounds32 = np.array([float32_bound(getattr(cfg, n), n.endswith("min"))
                                   for n in names], dtype=np.float32)
        if cfg.phi_max - cfg.phi_min >= 2 * math.pi - 1e-6:   # the full circle: no phi test
            self._bounds32[4:] = -np.inf, np.inf
        # float32 bin coordinates (in bins) are off by less than 4 * 2**-24 * extent, with
        # extent bounding the magnitudes involved; points within 4x that of an edge are
        # binned in float64: the coordinates are shifted up by edge_eps, and a fraction below
        # 2 * edge_eps means within float32 error of a bin edge or a grid end
        mins = np.array([cfg.rho_min, cfg.phi_min])
        extent = np.array([cfg.rho_bins, cfg.phi_bins]) + np.abs(mins) / interval[:2]
        edge_eps = 16 * 2.0**-24 * float(extent.max())
        self._fast32 = np.concatenate([mins - edge_eps * interval[:2], 1.0 / interval[:2],
                                       [2 * edge_eps]]).astype(np.float32)
        self._exact64 = np.array([cfg.rho_min, cfg.phi_min, cfg.phi_max, *interval[:2]])

    @property
    def num_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    def cell_keys(self, xyz: np.ndarray) -> np.ndarray:
        x, y, z = xyz
        return azimuth_binned(x, y, z, self._bin_at)

    def _bin_at(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, phi: np.ndarray,
                out: np.ndarray) -> None:
        network_keys(x, y, z, phi, self._bounds32, self._fast32, self._exact64,
                     self.cfg.phi_bins, self.num_cells, out)


@dataclass
class _Frame:
    """One buffered scan: points stored once as float32 [3, M], its pose and its channels."""

    token: Any
    xyz: np.ndarray
    pose: np.ndarray
    channels: np.ndarray    # float32 [C, M] (channel-major), one row per window that passes
    filled: int = 0         # rows computed so far
    complete: bool = False  # every row came from a full window

    def output(self) -> MotionOutput:
        """The channels as the [M, C] rows of MotionOutput."""
        c, m = self.channels.shape
        if c == 1:
            return MotionOutput(self.token, self.channels.reshape(m, 1), self.filled,
                                self.complete)
        rows = np.empty((m, c), dtype=np.float32)
        point_major_into(self.channels, rows)
        return MotionOutput(self.token, rows, self.filled, self.complete)


class MotionWindow:
    """Streaming motion features over a sliding window of N pose-aligned scans.

    ``delayed``: push() returns nothing until N scans are held, then the output of scan t-(N-1)
    with all N channels; flush() returns the rest. ``no_delay``: push() returns this scan's
    "appeared" channel D0 at once; while fewer than N scans are held (start-up, after a reset)
    it compares the newest min(n_last, held - 1) scans with the older ones (zeros for the
    first scan only). ``causal``: push() returns this scan's N channels at once, from the last
    windows' images (``motion_causal``; start-up windows as in no_delay, so channel 0 is D0).
    An output is ``complete`` when all its channels come from full windows: delayed needs N - 1
    scans before and after it (2N - 1 in a row), no_delay N - 1 before, causal
    N - 2 + max(n_last, n_prev) before (10 with the defaults).

    ``threads`` 2 or more: the older and the newer half of each window (transform, keys, height
    span) and the channel gathers run on two threads; the compiled loops and numpy release the
    GIL, and the results are the same as on one.
    """

    def __init__(self, motion: MotionConfig, grid: GridConfig | None = None,
                 threads: int = 1) -> None:
        self.cfg = motion
        self.geometry: ImageGeometry
        if motion.feature_grid == "network":
            if grid is None:
                raise ConfigError("motion.feature_grid 'network' needs the grid config")
            self.geometry = NetworkImage(grid)
        else:
            self.geometry = ReferenceImage(motion.image)
        geo = self.geometry
        if geo.num_cells >= 2**31 - 1:
            raise ConfigError(f"motion image of {geo.num_cells} cells: the keys are int32")
        # the residual's thresholds in float32, as numpy's scalar rules compare them
        self._limits = np.array([motion.min_height, motion.max_height, motion.ratio],
                                dtype=np.float32)
        self._delayed = motion.mode == "delayed"
        self._causal = CausalChannels(motion.n_last, motion.n_prev) \
            if motion.mode == "causal" else None
        # per-cell (max z, min z) before any point: what each window's height span starts from
        self._no_bounds = np.empty((geo.num_cells + 1, 2), dtype=np.float32)
        self._no_bounds[:, 0], self._no_bounds[:, 1] = -np.inf, np.inf
        self._frames: deque[_Frame] = deque()
        # full windows (N scans) computed in a row since the start or the last reset, and how
        # many a no_delay / causal scan's channels span (delayed: see _update)
        self._full_windows = 0
        self._span = max(motion.n_last, motion.n_prev) if self._causal is not None else 1
        self._pool: ThreadPoolExecutor | None = None
        if threads > 1:
            self._pool = ThreadPoolExecutor(2, thread_name_prefix="motionbev-motion")
            weakref.finalize(self, self._pool.shutdown, wait=False)

    @property
    def fill(self) -> int:
        """Scans currently held."""
        return len(self._frames)

    @property
    def unlabelled(self) -> int:
        """Scans held whose output is still to come (delayed mode: all of them)."""
        return len(self._frames) if self._delayed else 0

    def push(self, xyz: np.ndarray, pose: np.ndarray, token: Any = None) -> list[MotionOutput]:
        """Add a scan (finite float [M, 3] sensor-frame points, T_world_sensor [4, 4])."""
        points = _check_points(xyz)
        frame = _Frame(token, points, check_pose(pose),
                       np.zeros((self.cfg.channels, points.shape[1]), dtype=np.float32))
        self._frames.append(frame)
        held = len(self._frames)
        if held == self.cfg.window:
            self._update(self.cfg.n_prev)
            self._full_windows += 1
            oldest = self._frames.popleft()
            if self._delayed:
                return [oldest.output()]
            frame.complete = self._full_windows >= self._span
        elif held >= 2 and not self._delayed:
            # start-up: the window of the scans held so far (newest up to n_last vs the older)
            self._update(max(1, held - self.cfg.n_last))
        return [] if self._delayed else [frame.output()]

    def flush(self) -> list[MotionOutput]:
        """End of sequence: every pending scan (with the channels it has), then empty."""
        out = [f.output() for f in self._frames] if self._delayed else []
        self._frames.clear()
        self._full_windows = 0
        if self._causal is not None:
            self._causal.clear()
        return out

    def reset(self) -> list[MotionOutput]:
        """Time jump or pose loss: like flush (nothing is lost); the next push starts afresh."""
        return self.flush()

    def _update(self, n_prev: int) -> None:
        """Compute the window whose newest scan is the last one pushed; its oldest ``n_prev``
        scans are the "previous" group (``cfg.n_prev`` once the window is full)."""
        cfg, frames = self.cfg, list(self._frames)
        newest = frames[-1]
        world_to_newest = np.linalg.inv(newest.pose)
        (keys_prev, prev), (keys_last, last) = self._map(
            lambda group: self._keys_and_span(group, newest, world_to_newest),
            (frames[:n_prev], frames[n_prev:]))
        keys = keys_prev + keys_last
        appeared = self._residual(last, prev)
        if self._causal is not None:
            newest.filled = self._causal.update(
                appeared, self._residual(prev, last), newest.pose, keys[-1],
                lambda t: self.geometry.cell_keys(_transform(t, newest.xyz)), newest.channels)
            return
        if not self._delayed:
            gather_into(appeared, keys[-1], newest.channels[0])
            newest.filled = 1
            return
        vanished = self._residual(prev, last)
        # channel k of the k-th newest scan: "appeared" for the newest n_last, else "vanished"
        jobs = [(appeared if k < cfg.n_last else vanished, keys[-1 - k], frames[-1 - k].channels[k])
                for k in range(cfg.window)]
        half = len(jobs) // 2
        self._map(lambda part: [gather_into(*job) for job in part], (jobs[:half], jobs[half:]))
        for frame in frames:   # delayed computes full windows only
            frame.filled += 1
            frame.complete = frame.filled == cfg.window

    def _map(self, fn: Callable[[T], R], items: Sequence[T]) -> list[R]:
        """``fn`` over ``items``, on the pool's threads when there is one."""
        if self._pool is None:
            return [fn(item) for item in items]
        return list(self._pool.map(fn, items))

    def _keys_and_span(self, frames: Sequence[_Frame], newest: _Frame,
                     world_to_newest: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """The cell keys of ``frames`` in the newest scan's frame, and their height span:
        float32 [cells + 1], max z - min z per cell (0 where empty; the extra cell is 0)."""
        bounds = self._no_bounds.copy()
        keys = []
        for frame in frames:
            xyz = frame.xyz if frame is newest else _transform(world_to_newest @ frame.pose,
                                                                frame.xyz)
            keys.append(self.geometry.cell_keys(xyz))
            span_into(keys[-1], xyz[2], bounds)
        span = np.empty(len(bounds), dtype=np.float32)
        spans_of(bounds, span)
        return keys, span

    def _residual(self, minuend: np.ndarray, subtrahend: np.ndarray) -> np.ndarray:
        """``minuend - subtrahend`` where the minuend is a significant height, else 0."""
        geo, out = self.geometry, np.empty_like(minuend)
        residual_into(minuend, subtrahend, geo.shape[0], geo.shape[1], geo.range_axis,
                      geo.far_first, self._limits, self.cfg.occlusion, out)
        return out


def _transform(transform: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Apply a float64 [4, 4] transform to float32 points [3, M], in float32 (one compiled
    single-threaded pass: a threaded BLAS call costs more than it computes for this shape)."""
    out = np.empty_like(xyz)
    transform_points(transform[:3].astype(np.float32), xyz, out)
    return out


def _check_points(xyz: np.ndarray) -> np.ndarray:
    """Validate finite float [M, 3] points; return them as contiguous float32 [3, M]."""
    arr = np.asarray(xyz)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ScanError(f"motion points must have shape [M, 3], got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        raise ScanError(f"motion points must be floating point, got {arr.dtype}")
    with np.errstate(over="ignore"):           # beyond float32 range: inf, rejected below
        points = np.array(arr.T, dtype=np.float32, order="C")   # always a copy
    if not np.isfinite(points).all():
        raise ScanError("motion points must be finite; remove non-finite rows first")
    return points
