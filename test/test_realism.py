"""Realism statistics (motionbev_core.tools.realism) on scenes with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from motionbev_core.config import load_preset
from motionbev_core.io.recordings import Recording, point_records
from motionbev_core.scan import Scan
from motionbev_core.tools.realism import Frame, ground_roughness, measure, recording_frames


def rough_ground(sigma: float, slope: float = 0.0, n: int = 60000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r, a = 25 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(-np.pi, np.pi, n)
    xy = np.c_[r * np.cos(a), r * np.sin(a)]
    z = -1.7 + slope * xy[:, 0] + rng.normal(0, sigma, n)
    return np.c_[xy, z].astype(np.float32)


@pytest.mark.parametrize("slope", [0.0, 0.05])
def test_ground_roughness_recovers_the_height_noise(slope: float):
    for sigma in (0.01, 0.05):
        spread, share = ground_roughness(rough_ground(sigma, slope))
        assert np.median(spread) == pytest.approx(sigma, rel=0.15)
        assert share > 0.99
    # a wall is not ground, except its foot within the 0.3 m band
    wall = np.c_[np.full(20000, 10.0), np.linspace(-20, 20, 20000), np.linspace(-1.7, 3, 20000)]
    _, share = ground_roughness(np.concatenate([rough_ground(0.01), wall]).astype(np.float32))
    assert share == pytest.approx((60000 + 20000 * 0.3 / 4.7) / 80000, abs=0.005)


def _frame(xyz: np.ndarray, pose: np.ndarray, static: np.ndarray | None = None) -> Frame:
    n = len(xyz)
    return Frame(xyz.astype(np.float32), np.full(n, 0.5, np.float32), np.arange(n) % 16, None,
                 np.ones(n, bool) if static is None else static, pose)


def test_static_world_has_no_residual_and_a_moving_box_has():
    cfg = load_preset("hdl64").with_overrides(motion={"n_last": 2, "n_prev": 2})
    rng = np.random.default_rng(1)
    ground = rough_ground(0.0, n=30000)
    wall = np.c_[np.full(3000, 30.0), rng.uniform(-20, 20, 3000), rng.uniform(-1.7, 2, 3000)]
    still = [_frame(np.concatenate([ground, wall]), np.eye(4)) for _ in range(4)]
    quiet = measure("still", [still], cfg)
    assert quiet.summary()["cells with residual %"] == 0
    assert quiet.summary()["static pts with motion %"] == 0
    frames = []
    for t in range(4):
        box = np.c_[rng.uniform(10, 12, 2000), rng.uniform(t - 1, t + 1, 2000),
                    rng.uniform(-1.7, 0, 2000)]
        frames.append(_frame(np.concatenate([ground, wall, box]), np.eye(4)))
    busy = measure("box", [frames], cfg).summary()
    assert busy["cells with residual %"] > 0 and busy["static pts with motion %"] > 0
    # the same box labelled moving: only the ground it uncovered stays hot (vanished)
    for f in frames:
        f.static = np.arange(len(f.xyz)) < len(ground) + len(wall)
    stats = measure("box", [frames], cfg)
    assert 0 < stats.summary()["cells with residual %"] < busy["cells with residual %"]
    for f, values in zip(frames, stats.motion_static, strict=True):
        hot = f.xyz[f.static][values > 0]
        assert ((hot[:, 0] > 9.5) & (hot[:, 0] < 12.5) & (hot[:, 2] < -1.6)).all()


def test_recording_frames_scale_intensity_and_use_labels():
    xyz = rough_ground(0.01, n=1000)
    ring = np.arange(1000) % 8
    xyz[0] = np.nan
    scan = Scan(xyz=xyz, stamp_ns=0, intensity=np.full(1000, 51.0),
                fields=point_records(xyz, np.full(1000, 51.0), ring, None))
    labels = np.where(np.arange(1000) < 100, 252, 40).astype(np.uint32)
    rec = Recording("r", "hdl64", [scan], [labels], intensity_scale=255.0)
    (frame,) = recording_frames(rec)
    assert len(frame.xyz) == 999 and np.allclose(frame.intensity, 0.2)
    assert frame.static.sum() == 900 and frame.pose is None
    rec.intensity_scale = None     # no full scale: the 99th percentile
    assert np.allclose(recording_frames(rec)[0].intensity, 1.0)
