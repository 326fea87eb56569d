"""Motion-evidence gate: a moving object must show motion somewhere in the motion channels.

The network sees shape as well as motion, and a model trained on a simulator can label a
static wall or a parked car "moving" from its shape alone. The gate checks the network's
moving labels per object: the predicted-moving BEV columns of the network grid are grouped
into 8-connected clusters (the azimuth axis wrapping when the grid is circular), and a cluster
keeps its label only if at least ``min_share`` of its columns (and ``min_cells`` of them) lie
within ``dilate`` columns of a column with a motion residual (a point with at least
``min_channels`` non-zero channels). A passing bus keeps the columns of its body, whose own
heights do not change, as long as its front and back show residual. Points of rejected
clusters get label 0 and a moving probability of at most 0.5 (the network's, capped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from motionbev_core.config import GateConfig, GridConfig
from motionbev_core.motion_kernels import JIT_OPTIONS


@dataclass
class GateResult:
    """What the gate did to one scan."""

    label: np.ndarray        # uint8 [M]: the gated labels
    prob: np.ndarray         # float32 [M]: moving probability, capped at 0.5 where rejected
    rejected: int            # clusters without enough motion evidence
    rejected_points: int     # points whose label went from moving to static


class EvidenceGate:
    """Applies :class:`GateConfig` on the network grid's BEV columns."""

    def __init__(self, cfg: GateConfig, grid: GridConfig) -> None:
        self.cfg = cfg
        self.rows, self.cols, self.circular = grid.rho_bins, grid.phi_bins, grid.circular

    def apply(self, cell_key: np.ndarray, label: np.ndarray, prob: np.ndarray,
              channels: np.ndarray, filled: int | None = None) -> GateResult:
        """Gate the labels (0/1/255) of M in-grid points with their cell keys and channels;
        ``filled``: how many channels were computed (default: all), which caps min_channels
        (the first scans after a start have one or a few)."""
        if not self.cfg.enabled or not (label == 1).any():
            return GateResult(label, prob, 0, 0)
        cells = self.rows * self.cols
        computed = channels.shape[1] if filled is None else min(filled, channels.shape[1])
        need = min(self.cfg.min_channels, max(computed, 1))
        moving_cell, evidence_cell = _cell_masks(cell_key, label, channels, cells, need)
        comp, keep = _clusters(moving_cell.reshape(self.rows, self.cols),
                                  evidence_cell.reshape(self.rows, self.cols), self.circular,
                                  self.cfg.dilate, self.cfg.min_share, self.cfg.min_cells)
        if keep.all():
            return GateResult(label, prob, 0, 0)
        label, prob = label.copy(), prob.astype(np.float32)   # (copies: inputs stay as given)
        rejected = _reject(cell_key, label, prob, comp.reshape(-1), keep)
        return GateResult(label, prob, int((~keep).sum()), rejected)


@numba.njit(**JIT_OPTIONS)
def _cell_masks(cell_key: np.ndarray, label: np.ndarray, channels: np.ndarray,
                cells: int, need: int) -> tuple[np.ndarray, np.ndarray]:
    """(cells holding a moving label, cells holding a point with ``need`` non-zero channels)."""
    moving = np.zeros(cells, dtype=np.bool_)
    evidence = np.zeros(cells, dtype=np.bool_)
    for i in range(len(cell_key)):
        k = cell_key[i]
        if label[i] == 1:
            moving[k] = True
        if not evidence[k]:
            count = 0
            for c in range(channels.shape[1]):
                count += channels[i, c] != 0
            evidence[k] = count >= need
    return moving, evidence


@numba.njit(**JIT_OPTIONS)
def _reject(cell_key: np.ndarray, label: np.ndarray, prob: np.ndarray, comp: np.ndarray,
            keep: np.ndarray) -> int:
    """In place: moving points of failed clusters -> label 0, prob <= 0.5; how many."""
    count = 0
    for i in range(len(cell_key)):
        if label[i] == 1 and not keep[comp[cell_key[i]]]:
            label[i] = 0
            prob[i] = min(prob[i], np.float32(0.5))
            count += 1
    return count


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels, so the first scan does not wait."""
    keys, label = np.zeros(1, np.int64), np.ones(1, np.uint8)
    moving, evidence = _cell_masks(keys, label, np.zeros((1, 1), np.float32), 4, 1)
    comp, keep = _clusters(moving.reshape(2, 2), evidence.reshape(2, 2), True, 1, 0.5, 1)
    _reject(keys, label, np.ones(1, np.float32), comp.reshape(-1), keep)


@numba.njit(**JIT_OPTIONS)
def _clusters(moving: np.ndarray, evidence: np.ndarray, circular: bool, dilate: int,
              min_share: float, min_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(cluster id per cell, -1 where not moving; keep flag per cluster)."""
    rows, cols = moving.shape
    comp = np.full((rows, cols), -1, dtype=np.int64)
    stack = np.empty(rows * cols, dtype=np.int64)
    near = _dilated(evidence, dilate, circular)
    size = np.zeros(rows * cols, dtype=np.int64)
    backed = np.zeros(rows * cols, dtype=np.int64)
    n = 0
    for r0 in range(rows):
        for c0 in range(cols):
            if not moving[r0, c0] or comp[r0, c0] >= 0:
                continue
            comp[r0, c0] = n
            top = 0
            stack[top] = r0 * cols + c0
            top += 1
            while top > 0:
                top -= 1
                r, c = stack[top] // cols, stack[top] % cols
                size[n] += 1
                backed[n] += near[r, c]
                for dr in (-1, 0, 1):
                    rr = r + dr
                    if rr < 0 or rr >= rows:
                        continue
                    for dc in (-1, 0, 1):
                        cc = c + dc
                        if circular:
                            cc %= cols
                        elif cc < 0 or cc >= cols:
                            continue
                        if moving[rr, cc] and comp[rr, cc] < 0:
                            comp[rr, cc] = n
                            stack[top] = rr * cols + cc
                            top += 1
            n += 1
    keep = np.empty(n, dtype=np.bool_)
    for k in range(n):
        keep[k] = backed[k] >= min_cells and backed[k] >= min_share * size[k]
    return comp, keep


@numba.njit(**JIT_OPTIONS)
def _dilated(mask: np.ndarray, radius: int, circular: bool) -> np.ndarray:
    """``mask`` grown by ``radius`` cells in both axes (a square), wrapping the columns."""
    rows, cols = mask.shape
    out = np.zeros((rows, cols), dtype=np.bool_)
    for r in range(rows):
        for c in range(cols):
            if not mask[r, c]:
                continue
            for rr in range(max(r - radius, 0), min(r + radius + 1, rows)):
                for dc in range(-radius, radius + 1):
                    cc = c + dc
                    if circular:
                        cc %= cols
                    elif cc < 0 or cc >= cols:
                        continue
                    out[rr, cc] = True
    return out
