"""Scan augmentation: rotation about z, flips, translation, scale (xyz), intensity gain, and
blanked motion evidence (the whole scan or one azimuth sector).

Rows are never reordered or dropped, so a point's label and motion channels (computed on the
original sequence) stay in its row. The grid projection runs after this.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motionbev_core.training.config import AugmentConfig


@dataclass(frozen=True)
class RigidAugment:
    """x' = scale * R_z(theta) @ flip(x) + shift; flip_x negates x, flip_y negates y."""

    theta: float = 0.0
    flip_x: bool = False
    flip_y: bool = False
    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0

    def matrix(self) -> np.ndarray:
        """float64 [3, 3] linear part."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        flip = np.diag([-1.0 if self.flip_x else 1.0, -1.0 if self.flip_y else 1.0, 1.0])
        return self.scale * rot @ flip

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        """Transformed float32 [M, 3] copy of ``xyz`` (same row order)."""
        out = xyz.astype(np.float64) @ self.matrix().T + np.asarray(self.shift)
        return out.astype(np.float32)


def sample_augment(cfg: AugmentConfig, rng: np.random.Generator) -> RigidAugment:
    """Draw one augmentation; the identity when augmentation is disabled."""
    if not cfg.enabled:
        return RigidAugment()
    theta = rng.uniform(-np.pi, np.pi) if cfg.rotate else 0.0
    flip_x = bool(cfg.flip_x and rng.random() < 0.5)
    flip_y = bool(cfg.flip_y and rng.random() < 0.5)
    sx, sy, sz = (float(v) for v in rng.normal(0.0, 1.0, 3) * np.asarray(cfg.translate_std_m))
    scale = float(rng.uniform(*cfg.scale_range)) if cfg.scale_range is not None else 1.0
    return RigidAugment(theta, flip_x, flip_y, (sx, sy, sz), scale)


def sample_intensity(cfg: AugmentConfig, rng: np.random.Generator) -> float | None:
    """Draw an intensity gain (0 blanks the intensity); None leaves it as it is."""
    if not cfg.enabled:
        return None
    if cfg.intensity_zero > 0 and rng.random() < cfg.intensity_zero:
        return 0.0
    if cfg.intensity_gain is None:
        return None
    lo, hi = np.log(cfg.intensity_gain)
    return float(np.exp(rng.uniform(lo, hi)))


def sample_blank_mask(cfg: AugmentConfig, xyz: np.ndarray, rng: np.random.Generator
                      ) -> np.ndarray | None:
    """The rows whose motion evidence is blanked (bool [M]), or None for none: all of them
    with probability ``blank_motion``, else those in one random azimuth sector with
    probability ``blank_sector``."""
    if not cfg.enabled:
        return None
    if rng.random() < cfg.blank_motion:
        return np.ones(len(xyz), dtype=bool)
    if rng.random() >= cfg.blank_sector:
        return None
    start = rng.uniform(-np.pi, np.pi)
    width = np.deg2rad(rng.uniform(*cfg.blank_sector_deg))
    phi = np.arctan2(xyz[:, 1], xyz[:, 0])
    return np.mod(phi - start, 2 * np.pi) < width
