"""Geometric baseline: thresholded motion channels + BEV connected components, no network.

Per scan (its motion channels from the same ``MotionWindow`` as the network pipeline):

1. ground height per Cartesian BEV cell (``cell_size_m``): the lowest point within
   ``ground_radius_cells`` cells; a point is *above ground* when it is more than
   ``ground_clearance_m`` above that;
2. a point is a *candidate* when it is above ground and at least ``min_votes`` of its motion
   channels exceed ``threshold`` (capped at the number of channels that exceed it anywhere in
   the scan: no-delay mode has only D0, and the first / last scans of a sequence have fewer);
3. cells holding candidates are grouped into 8-connected components; a component with fewer than
   ``min_cluster_points`` candidates is dropped;
4. every above-ground point in a kept component's cells is moving; all else is static.

Points the pipeline cannot see (non-finite, or outside the grid when ``grid.mask_out_of_grid``)
are unknown. ``baseline_segmenter`` is a ``Segmenter`` with this rule as its predictor.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import DatasetError
from motionbev_core.evaluate import MosConfusion, MosReport
from motionbev_core.grid import PolarProjection
from motionbev_core.io.semantickitti import KittiSequence
from motionbev_core.segmenter import Segmenter
from motionbev_core.tools.run import segment_sequence

NEIGHBOURS = ((0, 1), (1, -1), (1, 0), (1, 1))   # half of the 8-neighbourhood


class BaselineConfig(BaseModel):
    """The rule's parameters. Defaults were picked by a small grid search on two simulated
    HDL-64 sequences (``simulate(..., sequences=2, frames=40, seed=11)``), delayed mode."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    threshold: float = Field(0.0, ge=0)
    min_votes: int = Field(4, ge=1)
    cell_size_m: float = Field(0.5, gt=0)
    min_cluster_points: int = Field(30, ge=1)
    ground_radius_cells: int = Field(2, ge=0)
    ground_clearance_m: float = Field(0.15, ge=0)


def connected_components(n: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Component id (0..k-1, ordered by smallest member) of each of ``n`` nodes, given edges
    (u, v): union-find with hooking of the larger root onto the smaller and pointer jumping."""
    parent = np.arange(n)
    while True:
        pu, pv = parent[u], parent[v]
        differ = pu != pv
        if not differ.any():
            break
        np.minimum.at(parent, np.maximum(pu, pv)[differ], np.minimum(pu, pv)[differ])
        while True:
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped
    return np.unique(parent, return_inverse=True)[1].reshape(-1)


def _lookup(keys: np.ndarray, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position of each query in the sorted unique ``keys`` and whether it is there."""
    pos = np.minimum(np.searchsorted(keys, query), len(keys) - 1)
    return pos, keys[pos] == query


def moving_points(xyz: np.ndarray, channels: np.ndarray, params: BaselineConfig) -> np.ndarray:
    """bool [M]: the baseline's moving points among finite points [M, 3] with channels [M, C]."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=bool)
    r = params.ground_radius_cells
    ij = np.floor(xyz[:, :2] / params.cell_size_m).astype(np.int64)
    ij -= ij.min(axis=0) - (r + 1)            # margin: neighbour keys never wrap across rows
    width = int(ij[:, 1].max()) + r + 2
    keys, cell = np.unique(ij[:, 0] * width + ij[:, 1], return_inverse=True)
    cell = cell.reshape(-1)
    lowest = np.full(len(keys), np.inf, dtype=np.float32)
    np.minimum.at(lowest, cell, xyz[:, 2])
    ground = lowest.copy()
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            pos, hit = _lookup(keys, keys + di * width + dj)
            ground[hit] = np.minimum(ground[hit], lowest[pos[hit]])
    above = xyz[:, 2] > ground[cell] + params.ground_clearance_m
    above_threshold = channels > params.threshold
    needed = min(params.min_votes, max(int(above_threshold.any(axis=0).sum()), 1))
    votes = above_threshold.sum(axis=1) >= needed
    cand = np.bincount(cell[above & votes], minlength=len(keys))
    nodes = np.flatnonzero(cand)             # candidate cells, as indices into keys
    if len(nodes) == 0:
        return np.zeros(len(xyz), dtype=bool)
    u, v = [], []
    for di, dj in NEIGHBOURS:
        pos, hit = _lookup(keys[nodes], keys[nodes] + di * width + dj)
        u.append(np.flatnonzero(hit))
        v.append(pos[hit])
    comp = connected_components(len(nodes), np.concatenate(u), np.concatenate(v))
    keep = np.bincount(comp, weights=cand[nodes]) >= params.min_cluster_points
    moving_cell = np.zeros(len(keys), dtype=bool)
    moving_cell[nodes[keep[comp]]] = True
    return above & moving_cell[cell]


class BaselinePredictor:
    """The rule as a ``segmenter.Predictor``: moving = 1, static = 0, probability 0 or 1."""

    name = "geometric-baseline"
    device = "cpu"

    def __init__(self, cfg: MotionBEVConfig, params: BaselineConfig | None = None) -> None:
        self.cfg = cfg
        self.params = params or BaselineConfig()

    def predict(self, proj: PolarProjection,
                channels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        moving = moving_points(proj.xyz, channels, self.params)
        return moving.astype(np.uint8), moving.astype(np.float32)


def baseline_segmenter(cfg: MotionBEVConfig, params: BaselineConfig | None = None) -> Segmenter:
    """A ``Segmenter`` that labels with the geometric rule instead of the network (no
    motion-evidence gate: the rule's moving points are motion evidence already)."""
    cfg = cfg.with_overrides(gate={"enabled": False})
    return Segmenter(cfg, predictor=BaselinePredictor(cfg, params))


def run_baseline(sequences: list[Path], cfg: MotionBEVConfig,
                 params: BaselineConfig | None = None, pred_root: Path | None = None,
                 on_frame: Callable[[int, int], None] | None = None) -> MosReport:
    """Label labelled SemanticKITTI sequences with the baseline and score them (MosConfusion);
    with ``pred_root`` also write the predictions in the benchmark layout."""
    confusion = MosConfusion()
    for seq_dir in sequences:
        seq = KittiSequence(seq_dir)
        if not seq.has_labels:
            raise DatasetError(f"{seq.seq_dir}: the baseline is scored against labels/ "
                               "(none found)")
        segment_sequence(seq, baseline_segmenter(cfg, params), pred_root, confusion, on_frame)
    return confusion.result()
