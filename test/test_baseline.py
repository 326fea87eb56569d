"""Geometric baseline: connected components, the moving box of the test street, the interface."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.scenes import street

from motionbev_core.baseline import (
    BaselineConfig,
    baseline_segmenter,
    connected_components,
    moving_points,
    run_baseline,
)
from motionbev_core.config import load_preset
from motionbev_core.errors import PoseError
from motionbev_core.grid import PolarGrid
from motionbev_core.io.semantickitti import read_predictions, write_sequence
from motionbev_core.scan import LABEL_MOVING, LABEL_UNKNOWN, Scan

RAW_ROAD, RAW_BUILDING, RAW_MOVING_CAR = 40, 50, 252


@pytest.fixture(scope="module")
def frames():
    return street(frames=14)


def _wall_mask(frame) -> np.ndarray:
    """Points on the two walls of the street (world y = 8 and y = -9)."""
    pose = frame.scan.pose
    world_y = (frame.scan.xyz @ pose[:3, :3].T + pose[:3, 3])[:, 1]
    return (np.abs(world_y - 8.0) < 0.05) | (np.abs(world_y + 9.0) < 0.05)


def _raw_labels(frame) -> np.ndarray:
    labels = np.where(_wall_mask(frame), RAW_BUILDING, RAW_ROAD)
    return np.where(frame.on_box, RAW_MOVING_CAR, labels).astype(np.uint32)


def write_street_sequence(seq_dir: Path, frames: list) -> Path:
    """The street as a labelled SemanticKITTI sequence (box: moving car; walls; road)."""
    t0 = frames[0].scan.stamp_ns
    return write_sequence(seq_dir, [(f.scan.xyz, _raw_labels(f), f.scan.pose) for f in frames],
                          times=[(f.scan.stamp_ns - t0) * 1e-9 for f in frames])


def test_connected_components_groups_chains_and_isolated_nodes():
    # 0-1-2 chain given out of order, 3 alone, 4-5 and 6-4 (a chain through its largest id)
    u = np.array([2, 1, 5, 6])
    v = np.array([1, 0, 4, 4])
    comp = connected_components(7, u, v)
    assert comp.tolist() == [0, 0, 0, 1, 2, 2, 2]
    assert connected_components(3, np.array([], int), np.array([], int)).tolist() == [0, 1, 2]


def test_long_chain_in_random_order_is_one_component():
    rng = np.random.default_rng(3)
    order = rng.permutation(200)
    u, v = order[:-1], order[1:]
    comp = connected_components(201, u, v)
    assert (comp[:200] == 0).all() and comp[200] == 1


def test_moving_points_needs_enough_clustered_votes():
    # a 2 m x 2 m block of points 1 m above a ground plane, with 4 channels of motion
    g = np.stack(np.meshgrid(np.arange(-10, 10, 0.25), np.arange(-10, 10, 0.25)), -1)
    ground = np.column_stack([g.reshape(-1, 2), np.zeros(g.size // 2)])
    b = np.stack(np.meshgrid(np.arange(3, 5, 0.2), np.arange(3, 5, 0.2)), -1).reshape(-1, 2)
    block = np.column_stack([b, np.ones(len(b))])
    xyz = np.vstack([ground, block]).astype(np.float32)
    channels = np.zeros((len(xyz), 4), np.float32)
    channels[len(ground):] = 1.0
    moving = moving_points(xyz, channels, BaselineConfig(min_votes=3, min_cluster_points=25))
    assert moving[len(ground):].all() and not moving[:len(ground)].any()
    channels[len(ground):, :2] = 0.0     # 2 votes: enough only while no other channel fires
    assert moving_points(xyz, channels, BaselineConfig(min_votes=3))[len(ground):].all()
    channels[0] = 1.0                     # a lone ground point fires all 4 channels
    assert not moving_points(xyz, channels, BaselineConfig(min_votes=3)).any()
    few = BaselineConfig(min_votes=1, min_cluster_points=len(b) + 1)
    assert not moving_points(xyz, channels, few).any()


@pytest.mark.parametrize("mode", ["delayed", "no_delay"])
def test_baseline_marks_the_box_and_not_the_walls(frames, mode):
    cfg = load_preset("hdl64").with_overrides(motion={"mode": mode})
    seg = baseline_segmenter(cfg)
    results = [r for f in frames for r in seg.push(f.scan)] + seg.flush()
    assert [r.scan.stamp_ns for r in results] == [f.scan.stamp_ns for f in frames]
    # no-delay mode has no motion until the window is full
    first = cfg.motion.window - 1 if mode == "no_delay" else 0
    box = wall = box_hit = wall_hit = 0
    for frame, result in zip(frames[first:], results[first:], strict=True):
        moving = result.label == LABEL_MOVING
        walls = _wall_mask(frame)
        box += frame.on_box.sum()
        box_hit += (moving & frame.on_box).sum()
        wall += walls.sum()
        wall_hit += (moving & walls).sum()
    assert box_hit / box > 0.6
    assert wall_hit / wall < 0.02


def test_run_baseline_scores_and_writes_a_sequence(frames, tmp_path):
    seq_dir = write_street_sequence(tmp_path / "sequences" / "00", frames)
    cfg = load_preset("hdl64")
    report = run_baseline([seq_dir], cfg, pred_root=tmp_path / "pred")
    assert report.n_frames == len(frames)
    assert report.iou_moving > 0.5
    labels = read_predictions(tmp_path / "pred", "00", 3)
    assert labels.shape == (len(frames[3].scan),)
    assert (labels[frames[3].on_box] == LABEL_MOVING).mean() > 0.5


def test_unknown_points_and_missing_pose(frames):
    cfg = load_preset("hdl64").with_overrides(grid={"mask_out_of_grid": True})
    seg = baseline_segmenter(cfg)
    scan = frames[0].scan
    xyz = scan.xyz.copy()
    xyz[0] = np.nan
    xyz[1] = (200.0, 0.0, 0.0)              # beyond rho_max
    result = seg.push(Scan(xyz=xyz, stamp_ns=scan.stamp_ns, pose=scan.pose))
    result += seg.flush()
    assert result[0].label[:2].tolist() == [LABEL_UNKNOWN, LABEL_UNKNOWN]
    assert np.isnan(result[0].moving_prob[:2]).all()
    seen = PolarGrid(cfg.grid).project(xyz[1:]).in_grid
    assert ((result[0].label[1:] == LABEL_UNKNOWN) == ~seen).all()
    with pytest.raises(PoseError):
        seg.push(Scan(xyz=xyz, stamp_ns=scan.stamp_ns))
