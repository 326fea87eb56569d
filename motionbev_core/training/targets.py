"""Training targets: per-voxel majority vote of moving vs static, and class weights.

Raw SemanticKITTI labels map to MOS classes (``mos_classes``): 0 ignore (raw 0 / 1), 1 static,
2 moving. A voxel's target is the majority of its static and moving points; ignored points do
not vote. **Ties go to moving** (a voxel with as much moving as static evidence lies on a moving
object). A voxel with only ignored points gets ``IGNORE``. A point's target is its voxel's.
A voxel's loss weight is the largest weight among its points of the class it is voted (1 by
default): a moving voxel's among its moving points, a static voxel's among its static points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.errors import DatasetError
from motionbev_core.io.semantickitti import MOS_MOVING, MOS_STATIC

STATIC = 0
MOVING = 1
IGNORE = 255
NUM_CLASSES = 2


@dataclass
class VoxelTargets:
    """Occupied voxels of one scan: a representative point each, and the voted target."""

    representative: np.ndarray  # int64 [V]: index of the voxel's first point
    target: np.ndarray          # int64 [V]: STATIC, MOVING or IGNORE
    inverse: np.ndarray         # int64 [M]: voxel of each point
    weight: np.ndarray          # float32 [V]: the loss weight (1 but on weighted voxels)

    @property
    def point_target(self) -> np.ndarray:
        """int64 [M]: each point's voxel target."""
        return self.target[self.inverse]

    def class_counts(self) -> np.ndarray:
        """int64 [2]: voxels voted static and moving."""
        return np.bincount(self.target[self.target != IGNORE], minlength=NUM_CLASSES)


def voxel_targets(voxel_key: np.ndarray, mos: np.ndarray,
                  point_weight: np.ndarray | None = None) -> VoxelTargets:
    """Majority vote per voxel; ``voxel_key`` int [M], ``mos`` MOS classes uint8 [M],
    ``point_weight`` float [M] (None: every weight 1)."""
    if len(voxel_key) != len(mos) or (point_weight is not None and len(point_weight) != len(mos)):
        raise DatasetError(f"{len(mos)} labels for {len(voxel_key)} points")
    _, first, inverse = np.unique(voxel_key, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1).astype(np.int64)
    n = len(first)
    is_moving = mos == MOS_MOVING
    moving = np.bincount(inverse, weights=is_moving, minlength=n)
    static = np.bincount(inverse, weights=mos == MOS_STATIC, minlength=n)
    target = np.where(moving >= static, MOVING, STATIC)
    target[moving + static == 0] = IGNORE
    weight = np.ones(n, np.float32)
    if point_weight is not None:
        voted = np.where(target[inverse] == MOVING, is_moving, mos == MOS_STATIC)
        weight = np.zeros(n, np.float32)
        np.maximum.at(weight, inverse[voted], point_weight[voted].astype(np.float32))
        weight[target == IGNORE] = 1.0
    return VoxelTargets(first.astype(np.int64), target.astype(np.int64), inverse, weight)


def inverse_sqrt_weights(counts: np.ndarray) -> np.ndarray:
    """Class weights 1/sqrt(frequency), normalised to mean 1; float32 [2]."""
    counts = np.asarray(counts, dtype=np.float64)
    if (counts <= 0).any():
        names = [n for n, c in zip(("static", "moving"), counts, strict=True) if c <= 0]
        raise DatasetError(f"the training set has no {' or '.join(names)} voxels; "
                           "cannot weight the loss (check the labels)")
    weights = 1.0 / np.sqrt(counts / counts.sum())
    return (weights / weights.mean()).astype(np.float32)
