"""Realism statistics: the distributions in which simulated scans can differ from real ones.

For a set of sequences (a real recording, or simulated sequences of the same sensor) it measures,
per point or per cell: range, intensity (divided by the sensor's full scale), points per BEV
cell of the network grid, returns per ring against the ring's elevation, ground roughness (the
spread of ground heights per 1 m cell), and the motion channels of :class:`MotionWindow` on
*static* structure (simulated: the labels; real: every point, the recordings being nearly
static) with poses from KISS-ICP, like the node's. The share of occupied BEV cells with a
non-zero residual is the headline number: a simulator whose static world is residual-free
teaches the network that any residual means motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import DatasetError
from motionbev_core.grid import PolarGrid
from motionbev_core.io.recordings import Recording
from motionbev_core.io.semantickitti import MOS_MOVING, mos_classes
from motionbev_core.motion import MotionWindow
from motionbev_core.poses.source import KissIcpPoses
from motionbev_core.scan import Scan

GROUND_CELL_M = 1.0
GROUND_RANGE_M = 30.0
GROUND_BAND_M = 0.3


@dataclass
class Frame:
    """One scan's finite points and what the statistics need of them."""

    xyz: np.ndarray            # float32 [M, 3], sensor frame
    intensity: np.ndarray      # float32 [M], divided by the sensor's full scale
    ring: np.ndarray           # int [M]
    time: np.ndarray | None    # float [M] seconds in the sweep, for KISS-ICP deskewing
    static: np.ndarray         # bool [M]: static structure
    pose: np.ndarray | None = None


def _intensity_and_ring(scan: Scan) -> tuple[np.ndarray, np.ndarray]:
    """Every recording reader gives its scans an intensity and a ``ring`` field."""
    if scan.intensity is None or scan.fields is None:
        raise DatasetError(f"scan at {scan.stamp_ns} ns has no intensity or no ring field")
    return scan.intensity, scan.fields["ring"]


def recording_frames(rec: Recording) -> list[Frame]:
    """The recording as one sequence of frames (finite points; unknown labels count static)."""
    scale = rec.intensity_scale
    if scale is None:   # no fixed full scale (e.g. photon counts): the recording's 99th percentile
        scale = float(np.percentile(np.concatenate(
            [_intensity_and_ring(s)[0][s.finite] for s in rec.scans]), 99)) or 1.0
    frames = []
    for scan, labels in zip(rec.scans, rec.labels, strict=True):
        ok = scan.finite
        static = np.ones(int(ok.sum()), bool) if labels is None else \
            mos_classes(labels[ok]) != MOS_MOVING
        intensity, ring = _intensity_and_ring(scan)
        frames.append(Frame(scan.xyz[ok], intensity[ok] / scale, ring[ok].astype(np.int64),
                            None if scan.time is None else scan.time[ok], static, scan.pose))
    return frames


def simulated_frames(sensor: str, frames: int, seed: int) -> list[Frame]:
    """A simulated sequence (``motionbev_core.sim``); intensity is already in [0, 1]."""
    from motionbev_core.sim.sequence import simulate_sequence

    out = []
    for f in simulate_sequence(frames, sensor, seed):
        static = mos_classes(f.labels) != MOS_MOVING
        out.append(Frame(f.points[:, :3], f.points[:, 3], f.ring.astype(np.int64),
                         f.time.astype(np.float64), static, f.pose))
    return out


def kiss_icp_poses(frames: list[Frame]) -> None:
    """Replace each frame's pose by KISS-ICP's (one odometry run over the sequence)."""
    source = KissIcpPoses()
    for f in frames:
        f.pose = source.pose(Scan(f.xyz, stamp_ns=0, time=f.time))


def ground_roughness(xyz: np.ndarray) -> tuple[np.ndarray, float]:
    """(height spread per 1 m ground cell within 30 m [m], share of points on the ground).

    The ground is a plane fitted (twice, to points within 0.3 m of the first fit) to the lowest
    point of each cell; ground points lie within 0.3 m of it; a cell's spread is the standard
    deviation of its ground points' heights about the plane (cells with 5 or more)."""
    near = np.hypot(xyz[:, 0], xyz[:, 1]) < GROUND_RANGE_M
    pts = xyz[near].astype(np.float64)
    if len(pts) < 50:
        return np.empty(0), 0.0
    cell = np.floor(pts[:, :2] / GROUND_CELL_M).astype(np.int64)
    _, key = np.unique(cell, axis=0, return_inverse=True)
    key = key.reshape(-1)
    lowest = np.full(key.max() + 1, np.inf)
    np.minimum.at(lowest, key, pts[:, 2])
    first = np.zeros(key.max() + 1, dtype=np.int64)
    first[key[::-1]] = np.arange(len(key))[::-1]
    low = pts[first]
    low[:, 2] = lowest
    keep = np.abs(low[:, 2] - np.median(low[:, 2])) < 1.0
    plane = np.zeros(3)
    for _ in range(2):
        a = np.c_[low[keep, :2], np.ones(int(keep.sum()))]
        if len(a) < 3:
            return np.empty(0), 0.0
        plane = np.linalg.lstsq(a, low[keep, 2], rcond=None)[0]
        keep = np.abs(low[:, :2] @ plane[:2] + plane[2] - low[:, 2]) < GROUND_BAND_M
    resid = pts[:, 2] - (pts[:, :2] @ plane[:2] + plane[2])
    on = np.abs(resid) < GROUND_BAND_M
    counts = np.bincount(key[on], minlength=len(lowest))
    sums = np.bincount(key[on], resid[on], minlength=len(lowest))
    squares = np.bincount(key[on], resid[on] ** 2, minlength=len(lowest))
    ok = counts >= 5
    spread = np.sqrt(np.maximum(squares[ok] / counts[ok] - (sums[ok] / counts[ok]) ** 2, 0.0))
    return spread, float(on.sum()) / len(xyz)


def motion_channels(frames: list[Frame], cfg: MotionBEVConfig) -> list[np.ndarray]:
    """Per frame, the largest motion channel of each point (the frames' poses; delayed mode)."""
    window = MotionWindow(cfg.motion, cfg.grid)
    outs = []
    for i, f in enumerate(frames):
        if f.pose is None:
            raise DatasetError(f"frame {i} has no pose: motion channels need one per frame")
        outs += window.push(f.xyz, f.pose, i)
    outs += window.flush()
    return [o.channels.max(axis=1) for o in sorted(outs, key=lambda o: o.token)]


@dataclass
class Stats:
    """Pooled distributions of one source (see the module doc)."""

    name: str
    points_per_scan: list[int] = field(default_factory=list)
    range: list[np.ndarray] = field(default_factory=list)
    intensity: list[np.ndarray] = field(default_factory=list)
    cell_points: list[np.ndarray] = field(default_factory=list)
    ring_elevation: list[np.ndarray] = field(default_factory=list)  # deg, one per ring and scan
    ring_points: list[np.ndarray] = field(default_factory=list)
    roughness: list[np.ndarray] = field(default_factory=list)
    ground_share: list[float] = field(default_factory=list)
    motion_static: list[np.ndarray] = field(default_factory=list)   # max channel, static points
    residual_cell_share: list[float] = field(default_factory=list)

    def cat(self, name: str) -> np.ndarray:
        parts = getattr(self, name)
        return np.concatenate(parts) if parts else np.empty(0)

    def summary(self) -> dict[str, float]:
        """The scalars of the comparison table."""
        motion = self.cat("motion_static")
        hot = motion[motion > 0]
        rough = self.cat("roughness")
        rng = self.cat("range")
        return {
            "scans": len(self.points_per_scan),
            "points/scan": float(np.mean(self.points_per_scan)),
            "range median m": float(np.median(rng)),
            "range p95 m": float(np.percentile(rng, 95)),
            "intensity median": float(np.median(self.cat("intensity"))),
            "points/cell median": float(np.median(self.cat("cell_points"))),
            "ground share": float(np.mean(self.ground_share)),
            "ground spread median cm": 100 * float(np.median(rough)) if len(rough) else np.nan,
            "static pts with motion %": 100 * float((motion > 0).mean()) if len(motion) else np.nan,
            "motion value median m": float(np.median(hot)) if len(hot) else 0.0,
            "cells with residual %": 100 * float(np.mean(self.residual_cell_share)),
        }


def measure(name: str, sequences: list[list[Frame]], cfg: MotionBEVConfig) -> Stats:
    """Every statistic over the frames of ``sequences`` (each with poses)."""
    grid = PolarGrid(cfg.grid)
    stats = Stats(name)
    for frames in sequences:
        motion = motion_channels(frames, cfg)
        for f, values in zip(frames, motion, strict=True):
            stats.points_per_scan.append(len(f.xyz))
            rng = np.linalg.norm(f.xyz, axis=1)
            stats.range.append(rng)
            stats.intensity.append(f.intensity)
            proj = grid.project(f.xyz)
            cells, inverse, counts = np.unique(proj.cell_key[proj.in_grid], return_inverse=True,
                                               return_counts=True)
            stats.cell_points.append(counts)
            hot_cells = np.zeros(len(cells), bool)
            hot_cells[inverse[(values[proj.in_grid] > 0) & f.static[proj.in_grid]]] = True
            stats.residual_cell_share.append(float(hot_cells.mean()) if len(cells) else 0.0)
            elevation = np.degrees(np.arcsin(np.clip(f.xyz[:, 2] / np.maximum(rng, 1e-6), -1, 1)))
            _, ring_idx = np.unique(f.ring, return_inverse=True)
            stats.ring_points.append(np.bincount(ring_idx).astype(np.float64))
            stats.ring_elevation.append(np.bincount(ring_idx, elevation) /
                                        np.bincount(ring_idx))
            spread, share = ground_roughness(f.xyz)
            stats.roughness.append(spread)
            stats.ground_share.append(share)
            stats.motion_static.append(values[f.static])
    return stats
