"""PolarGrid: the reference's float64 binning, and project_in_grid == project()[in_grid]."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motionbev_core.config import GridConfig
from motionbev_core.grid import PolarGrid


def _cloud(n: int = 20000, seed: int = 0) -> np.ndarray:
    """Points inside, outside and exactly on the bounds (rho 1.85 / 50.15, z -4 / 2, phi +-pi)."""
    rng = np.random.default_rng(seed)
    rho = rng.uniform(0.0, 70.0, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    xyz = np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(-6.0, 4.0, n)], 1)
    edges = [[1.85, 0, 0], [50.15, 0, 0], [-10.0, 0.0, 1.0], [-10.0, -0.0, 1.0],
             [-10.0, -1e-7, 0.0], [5.0, 0, -4.0], [5.0, 0, 2.0], [0, 0, 0]]
    return np.vstack([xyz, edges]).astype(np.float32)


def _reference(grid: PolarGrid, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The authors' dataloader steps: float32 polar values, float64 clip/floor/offset."""
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    pol = np.stack([np.sqrt(x * x + y * y), np.arctan2(y, x), z], 1).astype(np.float64)
    clipped = np.clip(pol, grid.min_bound, grid.max_bound)
    index = np.floor((clipped - grid.min_bound) / grid.interval).astype(np.int64)
    offset = (pol - ((index + 0.5) * grid.interval + grid.min_bound)).astype(np.float32)
    inside = ((pol >= grid.min_bound) & (pol <= grid.max_bound))[:, [0, 2]].all(1)
    return index, offset, inside     # a full-circle grid holds every azimuth


@pytest.mark.parametrize("mask", [True, False])
def test_project_matches_the_reference_steps(mask):
    grid = PolarGrid(GridConfig(rho_bins=160, phi_bins=128, z_bins=16, mask_out_of_grid=mask))
    xyz = _cloud()
    proj = grid.project(xyz, np.linspace(0, 1, len(xyz), dtype=np.float32))
    index, offset, inside = _reference(grid, xyz)
    assert np.array_equal(proj.index, index)
    assert np.array_equal(proj.features[:, :3], offset)
    assert np.array_equal(proj.in_grid, inside if mask else np.ones(len(xyz), dtype=bool))
    assert 0 < inside.sum() < len(xyz) and inside[-6]   # phi = pi (float32) > pi is inside


@pytest.mark.parametrize("mask", [True, False])
@pytest.mark.parametrize("phi_max", [math.pi, 0.6])
def test_project_in_grid_is_the_in_grid_part_of_project(mask, phi_max):
    grid = PolarGrid(GridConfig(mask_out_of_grid=mask, phi_min=-0.6 if phi_max < 1 else -math.pi,
                                phi_max=phi_max))
    xyz = _cloud(seed=1)
    intensity = np.random.default_rng(2).random(len(xyz)).astype(np.float32)
    full = grid.project(xyz, intensity)
    sel, part = grid.project_in_grid(xyz, intensity)
    assert np.array_equal(sel, np.flatnonzero(full.in_grid))
    for name in ("index", "features", "cell_key", "voxel_key"):
        assert np.array_equal(getattr(part, name), getattr(full, name)[sel]), name
    assert part.in_grid.all()


def test_intensity_feature_off_gives_zero_intensity_and_the_same_geometry():
    rng = np.random.default_rng(4)
    xyz = rng.uniform(-30, 30, (500, 3)).astype(np.float32)
    intensity = rng.random(500).astype(np.float32)
    on = PolarGrid(GridConfig()).project(xyz, intensity)
    off = PolarGrid(GridConfig(intensity_feature=False)).project(xyz, intensity)
    np.testing.assert_array_equal(on.features[:, 8], intensity)
    assert not off.features[:, 8].any()
    np.testing.assert_array_equal(on.features[:, :8], off.features[:, :8])
    np.testing.assert_array_equal(on.voxel_key, off.voxel_key)
