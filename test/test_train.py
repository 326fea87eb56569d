"""Training pipeline: targets, weights, augmentation, Lovasz loss, cache, the loop, resume, DDP."""

from __future__ import annotations

import contextlib
import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from helpers.scenes import street
from test_baseline import write_street_sequence

from motionbev_core.config import GridConfig, load_preset
from motionbev_core.errors import CheckpointError, ConfigError, DatasetError
from motionbev_core.grid import PolarGrid
from motionbev_core.io.semantickitti import MOS_IGNORE, MOS_MOVING, MOS_STATIC, write_sequence
from motionbev_core.model.modelfile import load_model
from motionbev_core.sim.classes import CAR, MOVING_CLASS, PERSON
from motionbev_core.training import data as data_module
from motionbev_core.training import load_train_config, train, train_config_from_dict
from motionbev_core.training.augment import RigidAugment, sample_augment
from motionbev_core.training.config import AugmentConfig
from motionbev_core.training.data import FrameData, FrameRef, MosDataset, compute_sequence
from motionbev_core.training.distributed import init_distributed
from motionbev_core.training.loop import lr_at
from motionbev_core.training.losses import MosLoss, lovasz_softmax
from motionbev_core.training.targets import IGNORE, inverse_sqrt_weights, voxel_targets

ROOT = Path(__file__).resolve().parents[1]
TINY_ARCH = {"preset": "motionbev-lite",
             "overrides": {"grid_size": [32, 32, 8], "width": 4, "pointnet_dims": [8, 16],
                           "compression": 8}}


def tiny_config(train_dirs: list[Path], val_dirs: list[Path], **extra) -> dict:
    cfg = {"data": {"train": [str(d) for d in train_dirs], "val": [str(d) for d in val_dirs]},
           "runtime": {"preset": "hdl64"}, "arch": TINY_ARCH,
           "optim": {"lr": 0.05, "warmup_iterations": 0}, "augment": {"enabled": False},
           "epochs": 1, "batch_size": 1, "num_threads": 1, "log_every": 1, "seed": 7,
           "output_dir": "run"}
    cfg.update(extra)
    return cfg


def load_train_config_default():
    """A config with the hdl64 runtime and the default architecture."""
    return train_config_from_dict({"data": {"train": ["x"]}, "runtime": {"preset": "hdl64"}},
                                  Path("/tmp"))


@pytest.fixture(scope="module")
def street_seq(tmp_path_factory) -> Path:
    return write_street_sequence(tmp_path_factory.mktemp("kitti") / "00", street(frames=10))


# ---------------------------------------------------------------- targets and weights


def test_voxel_majority_vote_ignores_unlabelled_and_ties_go_to_moving():
    s, m, i = MOS_STATIC, MOS_MOVING, MOS_IGNORE
    keys = np.array([5, 5, 5, 2, 2, 9, 7, 7, 7, 7, 3, 3])
    mos = np.array([m, m, s, s, i, i, m, s, i, i, s, s], dtype=np.uint8)
    vt = voxel_targets(keys, mos)
    # voxels in key order 2, 3, 5, 7, 9: static; static; 2 moving vs 1 static; tie; only ignored
    assert vt.target.tolist() == [0, 0, 1, 1, IGNORE]
    assert vt.representative.tolist() == [3, 10, 0, 6, 5]
    assert vt.point_target.tolist() == [1, 1, 1, 0, 0, IGNORE, 1, 1, 1, 1, 0, 0]
    assert vt.class_counts().tolist() == [2, 2]


def test_a_voxel_weighs_as_its_heaviest_point_of_the_class_it_is_voted():
    s, m, i = MOS_STATIC, MOS_MOVING, MOS_IGNORE
    keys = np.array([1, 1, 1, 4, 4, 4, 6, 6, 8, 9])
    mos = np.array([m, m, s, m, s, s, m, m, s, i], dtype=np.uint8)
    weight = np.array([3.0, 1.0, 9.0, 5.0, 2.0, 1.0, 0.5, 0.5, 7.0, 4.0])
    vt = voxel_targets(keys, mos, weight)
    # voxel 1 moving (3 over its moving points; the static point's 9 is not counted); voxel 4
    # static (2 over its static points; its moving minority's 5 is not counted); voxel 6 moving
    # at 0.5; voxel 8 static at 7; voxel 9 ignored, at 1
    assert vt.target.tolist() == [1, 0, 1, 0, IGNORE]
    assert vt.weight.tolist() == [3.0, 2.0, 0.5, 7.0, 1.0]
    assert voxel_targets(keys, mos).weight.tolist() == [1.0] * 5


def test_voxel_weights_scale_the_cross_entropy_and_ones_change_nothing():
    torch.manual_seed(0)
    logits, target = torch.randn(50, 2), torch.randint(0, 2, (50,))
    target[3] = IGNORE
    class_w = torch.tensor([0.5, 1.5])
    loss = MosLoss(class_w, ce_weight=1.0, lovasz_weight=0.0)
    plain = loss(logits, target).ce
    assert loss(logits, target, torch.ones(50)).ce.item() == pytest.approx(plain.item(), rel=1e-6)
    weight = torch.rand(50) + 0.5
    valid = target != IGNORE
    w = weight[valid] * class_w[target[valid]]
    nll = torch.nn.functional.cross_entropy(logits[valid], target[valid], reduction="none")
    assert loss(logits, target, weight).ce.item() == pytest.approx(
        float((nll * w).sum() / w.sum()), rel=1e-6)


def test_group_weights_reach_the_moving_voxels_of_that_group_only():
    rng = np.random.default_rng(4)
    m = 3000
    points = np.column_stack([rng.uniform(-30, 30, (m, 2)), rng.uniform(-2, 1, m),
                              rng.random(m)]).astype(np.float32)
    labels = rng.choice(np.array([40, MOVING_CLASS[PERSON], MOVING_CLASS[CAR]], np.uint32), m)
    frame = FrameRef("00", "000000", data=FrameData(points, labels, np.ones((m, 8), np.float32)))
    runtime = load_train_config_default().runtime_config()
    sample = MosDataset([frame], runtime, AugmentConfig(enabled=False),
                        group_weights={"person": 4.0})[0]
    rep_label = labels[np.flatnonzero(sample.keep)[sample.representative]]
    moving = sample.target == 1
    # a voxel's first point is a person and the voxel moving -> weight 4 (its heaviest point)
    assert set(sample.weight[moving & (rep_label == MOVING_CLASS[PERSON])].tolist()) == {4.0}
    assert set(sample.weight[~moving].tolist()) == {1.0}
    assert (sample.weight[moving & (rep_label == MOVING_CLASS[CAR])] >= 1.0).all()
    assert set(MosDataset([frame], runtime, AugmentConfig(enabled=False))[0].weight) == {1.0}


def test_standing_weights_reach_the_static_voxels_of_that_group_only():
    rng = np.random.default_rng(5)
    m = 3000
    points = np.column_stack([rng.uniform(-30, 30, (m, 2)), rng.uniform(-2, 1, m),
                              rng.random(m)]).astype(np.float32)
    # road, parked cars, standing and walking persons
    labels = rng.choice(np.array([40, CAR, PERSON, MOVING_CLASS[PERSON]], np.uint32), m)
    frame = FrameRef("00", "000000", data=FrameData(points, labels, np.ones((m, 8), np.float32)))
    runtime = load_train_config_default().runtime_config()
    sample = MosDataset([frame], runtime, AugmentConfig(enabled=False),
                        group_weights={"person": 2.0}, standing_weights={"car": 3.0})[0]
    rep_label = labels[np.flatnonzero(sample.keep)[sample.representative]]
    static, moving = sample.target == 0, sample.target == 1
    # a static voxel whose first point is a parked car weighs 3; a standing person's or the
    # road's 1 or 3 (3 only with a parked car's point in it); moving voxels the persons' 2
    assert set(sample.weight[static & (rep_label == CAR)].tolist()) == {3.0}
    assert set(sample.weight[static].tolist()) == {1.0, 3.0}
    assert set(sample.weight[moving].tolist()) == {2.0}


def test_class_weights_are_inverse_sqrt_frequency_with_mean_one():
    w = inverse_sqrt_weights(np.array([900, 100]))
    assert w[1] / w[0] == pytest.approx(3.0)
    assert w.mean() == pytest.approx(1.0)
    with pytest.raises(DatasetError, match="no moving"):
        inverse_sqrt_weights(np.array([10, 0]))


def test_learning_rate_warms_up_linearly_then_decays_per_epoch():
    cfg = train_config_from_dict(
        {"data": {"train": ["x"]}, "optim": {"lr": 0.1, "warmup_iterations": 10, "gamma": 0.5}},
        Path("/tmp")).optim
    assert lr_at(cfg, 0, 0) == pytest.approx(0.01)
    assert lr_at(cfg, 9, 0) == pytest.approx(0.1)
    assert lr_at(cfg, 40, 2) == pytest.approx(0.025)


# ---------------------------------------------------------------- Lovasz-softmax


def _jaccard_loss(mispredicted: set[int], fg: set[int]) -> float:
    return len(mispredicted) / len(fg | mispredicted) if mispredicted else 0.0


def _lovasz_by_definition(probs: np.ndarray, labels: np.ndarray) -> float:
    """Mean over present classes of the integral over t of Delta_J({i: m_i >= t})."""
    losses = []
    for c in range(probs.shape[1]):
        fg = set(np.flatnonzero(labels == c).tolist())
        if not fg:
            continue
        m = np.abs((labels == c) - probs[:, c])
        levels = np.sort(np.unique(m[m > 0]))[::-1]
        total, below = 0.0, np.append(levels[1:], 0.0)
        for v, lower in zip(levels, below, strict=True):
            total += (v - lower) * _jaccard_loss(set(np.flatnonzero(m >= v).tolist()), fg)
        losses.append(total)
    return float(np.mean(losses))


def test_lovasz_is_zero_for_a_perfect_prediction():
    labels = torch.tensor([0, 1, 1, 0, 1])
    probs = torch.nn.functional.one_hot(labels, 2).float()
    assert lovasz_softmax(probs, labels).item() == 0.0


def test_lovasz_of_hard_predictions_is_one_minus_mean_iou():
    labels = np.array([0, 0, 1, 1, 1, 0, 1])
    pred = np.array([0, 1, 1, 0, 1, 0, 0])
    ious = [((pred == c) & (labels == c)).sum() / ((pred == c) | (labels == c)).sum()
            for c in (0, 1)]
    probs = torch.nn.functional.one_hot(torch.from_numpy(pred), 2).float()
    loss = lovasz_softmax(probs, torch.from_numpy(labels)).item()
    assert loss == pytest.approx(1.0 - np.mean(ious))


def test_lovasz_matches_the_lovasz_extension_by_definition():
    rng = np.random.default_rng(0)
    for n in (1, 4, 9):
        labels = rng.integers(0, 2, n)
        p1 = rng.random(n)
        probs = np.stack([1 - p1, p1], axis=1)
        got = lovasz_softmax(torch.from_numpy(probs), torch.from_numpy(labels)).item()
        assert got == pytest.approx(_lovasz_by_definition(probs, labels), abs=1e-12)


def test_lovasz_gradient_matches_finite_differences():
    p = torch.tensor([[0.7, 0.3], [0.45, 0.6], [0.2, 0.85], [0.9, 0.15]], dtype=torch.float64,
                     requires_grad=True)
    labels = torch.tensor([0, 0, 1, 1])
    assert torch.autograd.gradcheck(lambda q: lovasz_softmax(q, labels), (p,))


# ---------------------------------------------------------------- augmentation


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize(("aug", "phi_of"), [
    (RigidAugment(theta=0.7), lambda phi: phi + 0.7),
    (RigidAugment(flip_y=True), lambda phi: -phi),
    (RigidAugment(flip_x=True), lambda phi: np.pi - phi),
    (RigidAugment(theta=-2.0, flip_x=True), lambda phi: np.pi - phi - 2.0),
])
def test_projection_of_augmented_points_gives_the_transformed_phi(aug, phi_of):
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-30, 30, (500, 3)).astype(np.float32)
    grid = PolarGrid(load_train_config_default().runtime_config().grid)
    before = grid.project(xyz).features
    after = grid.project(aug.apply(xyz)).features
    np.testing.assert_allclose(np.cos(after[:, 4] - _wrap(phi_of(before[:, 4]))), 1.0, atol=1e-6)
    np.testing.assert_allclose(after[:, 3], before[:, 3], rtol=1e-5)   # rho unchanged
    np.testing.assert_array_equal(after[:, 5], before[:, 5])           # z unchanged


def test_dataset_keeps_motion_and_labels_with_their_augmented_points():
    rng = np.random.default_rng(2)
    m = 4000
    points = np.column_stack([rng.uniform(-60, 60, (m, 2)), rng.uniform(-5, 3, m),
                              rng.random(m)]).astype(np.float32)
    labels = rng.choice(np.array([0, 40, 252], dtype=np.uint32), m)
    motion = np.zeros((m, 8), np.float32)
    motion[:, 0] = np.arange(m)             # each row says which point it belongs to
    motion[:, 1] = labels
    cfg = load_train_config_default()
    aug = AugmentConfig(translate_std_m=(0.5, 0.5, 0.1), scale_range=(0.9, 1.1))
    ds = MosDataset([FrameRef("00", "000000", data=FrameData(points, labels, motion))],
                    cfg.runtime_config(), aug, seed=3)
    ds.set_epoch(5)
    sample = ds[0]
    expected = sample_augment(aug, np.random.default_rng([3, 5, 0])).apply(points[:, :3])
    assert not np.allclose(expected, points[:, :3])
    rows = sample.motion[:, 0].astype(np.int64)
    np.testing.assert_array_equal(rows, np.flatnonzero(sample.keep))
    np.testing.assert_array_equal(sample.motion[:, 1], labels[rows])
    np.testing.assert_array_equal(sample.features[:, 6:8], expected[rows, :2])
    np.testing.assert_allclose(sample.features[:, 4],
                               np.arctan2(expected[rows, 1], expected[rows, 0]), atol=1e-6)
    np.testing.assert_array_equal(sample.features[:, 8], points[rows, 3])
    np.testing.assert_array_equal(sample.xyz, expected)
    assert 0 < len(rows) < m              # some augmented points leave the grid


def test_intensity_augmentation_scales_or_blanks_the_intensity_feature():
    rng = np.random.default_rng(4)
    m = 2000
    points = np.column_stack([rng.uniform(-30, 30, (m, 2)), rng.uniform(-2, 1, m),
                              rng.uniform(0.0, 0.9, m)]).astype(np.float32)
    frame = FrameRef("00", "000000", data=FrameData(points, np.full(m, 40, np.uint32),
                                                    np.zeros((m, 8), np.float32)))
    runtime = load_train_config_default().runtime_config()
    rigid_off = {"rotate": False, "flip_x": False, "flip_y": False,
                 "translate_std_m": (0.0, 0.0, 0.0)}
    half = MosDataset([frame], runtime, AugmentConfig(**rigid_off, intensity_gain=(0.5, 0.5)))[0]
    rows = np.flatnonzero(half.keep)
    np.testing.assert_allclose(half.features[:, 8], 0.5 * points[rows, 3], rtol=1e-6)
    loud = MosDataset([frame], runtime, AugmentConfig(**rigid_off, intensity_gain=(4.0, 4.0)))[0]
    assert loud.features[:, 8].max() == 1.0   # clipped to the trained range
    blank = MosDataset([frame], runtime, AugmentConfig(**rigid_off, intensity_zero=1.0))[0]
    assert not blank.features[:, 8].any()
    plain = MosDataset([frame], runtime, AugmentConfig(**rigid_off))[0]
    np.testing.assert_array_equal(plain.features[:, 8], points[rows, 3])


def test_blank_motion_zeroes_the_channels_and_trains_moving_points_as_static():
    rng = np.random.default_rng(5)
    m = 1000
    points = np.column_stack([rng.uniform(-20, 20, (m, 2)), rng.uniform(-2, 1, m),
                              rng.random(m)]).astype(np.float32)
    labels = np.where(np.arange(m) < m // 2, 252, 40).astype(np.uint32)
    frame = FrameRef("00", "000000", data=FrameData(points, labels, np.ones((m, 8), np.float32)))
    runtime = load_train_config_default().runtime_config()
    normal = MosDataset([frame], runtime, AugmentConfig(enabled=True))[0]
    assert normal.motion.all() and (normal.target == 1).any()   # 1 = moving voxel target
    blank = MosDataset([frame], runtime, AugmentConfig(enabled=True, blank_motion=1.0))[0]
    assert not blank.motion.any() and not (blank.target == 1).any()



def test_blank_sector_blanks_one_azimuth_sector_only():
    m = 3600
    phi = np.linspace(-np.pi, np.pi, m, endpoint=False)
    points = np.column_stack([10 * np.cos(phi), 10 * np.sin(phi), np.zeros(m),
                              np.full(m, 0.5)]).astype(np.float32)
    labels = np.full(m, 252, dtype=np.uint32)   # every point moving
    frame = FrameRef("00", "000000", data=FrameData(points, labels, np.ones((m, 8), np.float32)))
    runtime = load_train_config_default().runtime_config()
    aug = AugmentConfig(enabled=True, rotate=False, flip_x=False, flip_y=False,
                        translate_std_m=(0, 0, 0), blank_sector=1.0, blank_sector_deg=(90, 90))
    sample = MosDataset([frame], runtime, aug)[0]
    blanked = ~sample.motion.any(axis=1)
    assert blanked.mean() == pytest.approx(0.25, abs=0.01)        # 90 of 360 degrees
    kept_phi = np.arctan2(points[sample.keep, 1], points[sample.keep, 0])
    gaps = np.diff(np.sort(kept_phi[blanked]))
    assert np.sort(gaps)[-2] < 0.01                  # one contiguous sector (maybe wrapped)
    assert (sample.target == 1).any() and (sample.target == 0).any()
    with pytest.raises(ValueError, match="blank_sector_deg"):
        AugmentConfig(blank_sector_deg=(10, 400))


# ---------------------------------------------------------------- data and cache


def _same_frames(a: list[FrameRef], b: list[FrameRef]) -> None:
    assert [f.name for f in a] == [f.name for f in b]
    for fa, fb in zip(a, b, strict=True):
        da, db = fa.load(), fb.load()
        for field in ("points", "labels", "motion"):
            np.testing.assert_array_equal(getattr(da, field), getattr(db, field))


def test_cache_holds_the_same_frames_and_is_reused(street_seq, tmp_path, monkeypatch):
    runtime = load_train_config_default().runtime_config()
    memory = compute_sequence(street_seq, runtime)
    assert len(memory.frames) == 10 and memory.class_counts[1] > 0
    assert any(f.load().motion.any() for f in memory.frames)
    cached = compute_sequence(street_seq, runtime, tmp_path)
    _same_frames(memory.frames, cached.frames)

    def fail(*args, **kwargs):
        raise AssertionError("recomputed despite a complete cache entry")

    with monkeypatch.context() as patch:
        patch.setattr(data_module, "motion_frames", fail)
        again = compute_sequence(street_seq, runtime, tmp_path)
    _same_frames(memory.frames, again.frames)
    np.testing.assert_array_equal(again.class_counts, memory.class_counts)
    other = runtime.with_overrides(motion={"min_height": 0.5})
    compute_sequence(street_seq, other, tmp_path)
    assert len(list(tmp_path.iterdir())) == 2   # a new key for another motion config
    for folder in tmp_path.iterdir():            # an interrupted entry is recomputed
        (folder / "meta.json").unlink()
    _same_frames(memory.frames, compute_sequence(street_seq, runtime, tmp_path).frames)


def test_cache_refuses_to_fill_the_disk(street_seq, tmp_path, monkeypatch):
    runtime = load_train_config_default().runtime_config()
    scans = sum(p.stat().st_size for p in (street_seq / "velodyne").glob("*.bin"))
    need = int(data_module.CACHE_BYTES_PER_SCAN_BYTE * scans) + data_module.CACHE_RESERVE_BYTES
    usage = data_module.shutil.disk_usage(tmp_path)
    for free, fits in ((need - 1, False), (need, True)):
        monkeypatch.setattr(data_module.shutil, "disk_usage",
                            lambda path, free=free: usage._replace(free=free))
        cache = tmp_path / f"cache-{fits}"
        if fits:
            assert len(compute_sequence(street_seq, runtime, cache).frames) == 10
        else:
            with pytest.raises(DatasetError, match="GB free, caching .* needs about"):
                compute_sequence(street_seq, runtime, cache)
            assert not list(cache.glob("*/*.npz"))   # nothing written


def test_training_needs_labels(tmp_path):
    frames = street(frames=2)
    seq = write_sequence(tmp_path / "00", [(f.scan.xyz, None, f.scan.pose) for f in frames],
                         times=[0.0, 0.1])
    with pytest.raises(DatasetError, match="labels"):
        compute_sequence(seq, load_train_config_default().runtime_config())


# ---------------------------------------------------------------- config


def test_config_resolves_paths_against_the_yaml_folder(tmp_path):
    path = tmp_path / "cfg" / "train.yaml"
    path.parent.mkdir()
    path.write_text(yaml.safe_dump({"data": {"root": "../kitti", "train": ["00", "01"],
                                             "val": ["08"], "cache_dir": "cache"},
                                    "output_dir": "out"}))
    cfg = load_train_config(path)
    base = path.parent.resolve()
    assert cfg.data.train == [base.parent / "kitti" / "00", base.parent / "kitti" / "01"]
    assert cfg.data.val == [base.parent / "kitti" / "08"]
    assert cfg.data.cache_dir == base / "cache" and cfg.output_dir == base / "out"


def test_config_derives_the_runtime_from_the_arch_and_mode():
    cfg = train_config_from_dict({"data": {"train": ["x"]}, "arch": TINY_ARCH,
                                  "runtime": {"preset": "vlp16", "motion": {"mode": "no_delay"}}},
                                 Path("/tmp"))
    runtime, arch = cfg.runtime_config(), cfg.arch_config()
    assert runtime.grid.size == arch.grid_size == (32, 32, 8)
    # a preset holds sensor facts only: the grid bounds are the default (paper) ones
    assert runtime.grid.mask_out_of_grid and runtime.grid.rho_max == GridConfig().rho_max
    assert runtime.sensor.range_m == load_preset("vlp16").sensor.range_m
    assert arch.motion_channels == 1
    bad = {"data": {"train": ["x"]}, "runtime": {"motion": {"mode": "no_delay"}},
           "arch": {"preset": "motionbev", "overrides": {"motion_channels": 8}}}
    with pytest.raises(ConfigError, match="motion_channels"):
        train_config_from_dict(bad, Path("/tmp"))
    with pytest.raises(ConfigError, match="epochs"):
        train_config_from_dict({"data": {"train": ["x"]}, "epochs": 0}, Path("/tmp"))


# ---------------------------------------------------------------- the loop


def _read_metrics(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_training_learns_resumes_and_exports_a_loadable_model(street_seq, tmp_path):
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(tiny_config([street_seq], [street_seq])))
    first = train(cfg_path, progress=False)
    assert first.iterations == 10 and first.epochs == 1
    with pytest.raises(ConfigError, match="already holds"):
        train(cfg_path, progress=False)

    cfg_path.write_text(yaml.safe_dump(tiny_config([street_seq], [street_seq], epochs=3)))
    summary = train(cfg_path, resume=True, progress=False)
    assert summary.iterations == 30 and summary.epochs == 3

    rows = _read_metrics(summary.metrics_csv)
    steps = [r for r in rows if r["kind"] == "train"]
    assert [int(r["iteration"]) for r in steps] == list(range(1, 31))
    losses = [float(r["loss"]) for r in steps]
    assert np.mean(losses[-5:]) < np.mean(losses[:5])
    epochs = [r for r in rows if r["kind"] == "epoch"]
    assert [int(r["epoch"]) for r in epochs] == [1, 2, 3]
    val = [float(r["val_iou"]) for r in epochs]
    assert summary.best_val_iou == pytest.approx(max(val))
    assert summary.curve_png.stat().st_size > 0

    cfg = load_train_config(cfg_path)
    model = load_model(summary.model_path, runtime=cfg.runtime_config())
    assert model.provenance["epochs"] == 3 and model.provenance["seed"] == 7
    assert model.provenance["best_val_iou"] == pytest.approx(summary.best_val_iou)
    assert model.provenance["train_sequences"] == [str(street_seq)]
    batch = next(iter(torch.utils.data.DataLoader(
        MosDataset(compute_sequence(street_seq, cfg.runtime_config()).frames,
                   cfg.runtime_config()), collate_fn=data_module.collate)))
    with torch.no_grad():
        logits = model.module(batch.features, batch.motion, batch.index, batch.batch_index, 1)
    assert logits.shape == (len(batch.features), 2) and torch.isfinite(logits).all()

    changed = tiny_config([street_seq], [street_seq], epochs=4)
    changed["arch"] = {**TINY_ARCH, "overrides": {**TINY_ARCH["overrides"], "width": 6}}
    cfg_path.write_text(yaml.safe_dump(changed))
    with pytest.raises(ConfigError, match="different arch"):
        train(cfg_path, resume=True, progress=False)


def test_frames_per_epoch_trains_on_a_subset_each_epoch(street_seq, tmp_path):
    cfg = tiny_config([street_seq], [], epochs=2)
    cfg["data"]["frames_per_epoch"] = 3
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    summary = train(cfg_path, progress=False)
    assert summary.iterations == 6 and summary.epochs == 2


def test_stop_after_s_ends_the_run_early_and_still_exports(street_seq, tmp_path):
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(tiny_config([street_seq], [street_seq], epochs=5,
                                                   stop_after_s=1e-6)))
    summary = train(cfg_path, progress=False)
    assert summary.epochs == 1 and summary.iterations == 1
    assert summary.model_path.is_file() and summary.best_val_iou is not None
    summary.model_path.unlink()
    again = train(cfg_path, resume=True, progress=False)   # past the limit: exports, no training
    assert (again.epochs, again.iterations) == (1, 1) and again.model_path.is_file()
    assert again.best_val_iou == summary.best_val_iou


def test_a_stop_request_ends_the_run_after_the_current_step_and_still_exports(street_seq,
                                                                               tmp_path):
    asked = []

    class AfterFourSteps:   # a StopSwitch: true from its fourth look on (one per step)
        def __call__(self):
            asked.append(1)
            return len(asked) > 3

        def armed(self):
            return contextlib.nullcontext()

    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(tiny_config([street_seq], [street_seq], epochs=5)))
    summary = train(cfg_path, progress=False, stop=AfterFourSteps())
    assert summary.epochs == 1 and summary.iterations == 4
    assert summary.model_path.is_file() and summary.last_checkpoint.is_file()
    resumed = train(cfg_path, resume=True, progress=False)   # goes on from there
    assert resumed.epochs == 5 and resumed.iterations == 4 + 4 * 10


@pytest.mark.slow
def test_ctrl_c_stops_training_after_the_step_with_validation_and_export(street_seq, tmp_path):
    """`motionbev train`: the first SIGINT asks, the run validates, saves, exports, exits 130."""
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(tiny_config([street_seq], [street_seq], epochs=1000)))
    proc = subprocess.Popen([sys.executable, "-m", "motionbev_core.cli", "train", str(cfg_path),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, COLUMNS="200"))
    metrics = tmp_path / "run" / "metrics.csv"
    deadline = time.monotonic() + 120
    while not (metrics.exists() and len(_read_metrics(metrics)) >= 5):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "training never started"
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "SIGINT: stopping after this training step" in err and "Traceback" not in err, err
    assert "best val moving IoU" in out
    epochs = [r for r in _read_metrics(metrics) if r["kind"] == "epoch"]
    assert 1 <= len(epochs) < 1000 and epochs[-1]["val_iou"] != ""
    assert sorted(p.name for p in (tmp_path / "run").glob("*.pt")) == ["best.pt", "last.pt",
                                                                        "model.pt"]


def test_bn_recalibration_averages_the_statistics_before_validation(street_seq, tmp_path):
    """With bn_recalibration_batches the checkpointed BatchNorm statistics are the plain average
    over that many training batches, not the running average of the training steps."""
    from motionbev_core.training.checkpoint import load_checkpoint

    def run(name: str, batches: int) -> dict:
        cfg = tiny_config([street_seq], [street_seq], epochs=1, bn_recalibration_batches=batches)
        cfg["output_dir"] = str(tmp_path / name)
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(cfg))
        summary = train(path, progress=False)
        return load_checkpoint(summary.output_dir / "best.pt", {})["model"]

    plain, averaged = run("plain", 0), run("averaged", 3)
    tracked = [k for k in plain if k.endswith("num_batches_tracked")]
    assert tracked and all(int(averaged[k]) == 3 for k in tracked)   # counted from the reset
    assert all(int(plain[k]) == 10 for k in tracked)                 # one per training step
    means = [k for k in plain if k.endswith("running_mean")]
    assert any(not torch.equal(plain[k], averaged[k]) for k in means)


def test_init_from_starts_a_new_run_from_a_checkpoints_weights(street_seq, tmp_path):
    first_cfg = tmp_path / "first.yaml"
    first_cfg.write_text(yaml.safe_dump(tiny_config([street_seq], [street_seq])))
    first = train(first_cfg, progress=False)
    cfg = tiny_config([street_seq], [street_seq], stop_after_s=1e-6,
                      init_from=str(first.last_checkpoint))
    cfg["output_dir"] = str(tmp_path / "second")
    second_cfg = tmp_path / "second.yaml"
    second_cfg.write_text(yaml.safe_dump(cfg))
    scratch = tiny_config([street_seq], [street_seq], stop_after_s=1e-6)
    scratch["output_dir"] = str(tmp_path / "scratch")
    scratch_cfg = tmp_path / "scratch.yaml"
    scratch_cfg.write_text(yaml.safe_dump(scratch))
    # one step from the first run's weights starts where it ended, not from a fresh init
    second, fresh = train(second_cfg, progress=False), train(scratch_cfg, progress=False)
    loss = {name: [float(r["loss"]) for r in _read_metrics(s.metrics_csv) if r["kind"] == "train"]
            for name, s in (("second", second), ("fresh", fresh))}
    assert second.iterations == 1 and len(loss["second"]) == 1
    assert loss["second"][0] < loss["fresh"][0]
    wrong = tiny_config([street_seq], [], init_from=str(first.last_checkpoint))
    wrong["arch"] = {**TINY_ARCH, "overrides": {**TINY_ARCH["overrides"], "width": 6}}
    wrong["output_dir"] = str(tmp_path / "third")
    wrong_cfg = tmp_path / "wrong.yaml"
    wrong_cfg.write_text(yaml.safe_dump(wrong))
    with pytest.raises(ConfigError, match="different arch"):
        train(wrong_cfg, progress=False)


def test_resume_without_a_checkpoint_fails(street_seq, tmp_path):
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(tiny_config([street_seq], [])))
    with pytest.raises(CheckpointError, match="no training checkpoint"):
        train(cfg_path, resume=True, progress=False)


DDP_SCRIPT = """
import os, sys
from pathlib import Path
from motionbev_core.training import train
summary = train(Path(sys.argv[1]), progress=False)
print("RESULT", os.environ["RANK"], os.environ["WORLD_SIZE"], summary.iterations,
      summary.model_path, flush=True)
"""


@pytest.mark.slow
def test_two_process_gloo_training_with_torchrun(street_seq, tmp_path):
    val_seq = write_street_sequence(tmp_path / "kitti" / "01", street(frames=6, box_speed=1.5))
    cfg = tiny_config([street_seq], [val_seq], epochs=2)
    cfg["data"]["cache_dir"] = str(tmp_path / "cache")
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    script = tmp_path / "ddp_train.py"
    script.write_text(DDP_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                           "--nproc_per_node", "2", str(script), str(cfg_path)],
                          env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    results = sorted(line.split()[1:] for line in proc.stdout.splitlines()
                     if line.startswith("RESULT"))
    # 10 frames over 2 ranks at batch 1: 5 steps an epoch; only rank 0 exports
    assert results == [["0", "2", "10", str(tmp_path / "run" / "model.pt")],
                       ["1", "2", "10", "None"]]
    assert sorted(p.name.split("-")[0] for p in (tmp_path / "cache").iterdir()) == ["00", "01"]
    rows = _read_metrics(tmp_path / "run" / "metrics.csv")
    assert [int(r["iteration"]) for r in rows if r["kind"] == "train"] == list(range(1, 11))
    load_model(tmp_path / "run" / "model.pt")


def test_single_process_needs_no_process_group(monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "1")
    ctx = init_distributed("cpu")
    assert (ctx.rank, ctx.world_size, ctx.is_main) == (0, 1, True)
    assert not torch.distributed.is_initialized()
    counts = np.arange(6).reshape(2, 3)
    assert ctx.sum(counts) is counts


def test_weight_average_is_the_mean_of_the_chosen_snapshots():
    from motionbev_core.training.averaging import WeightAverage

    net = torch.nn.Linear(2, 1)
    average = WeightAverage(net, from_epoch=2, every=2)
    seen = []
    for epoch, iteration, value in [(0, 2, 5.0), (1, 3, 7.0), (1, 4, 1.0), (2, 6, 3.0)]:
        with torch.no_grad():
            net.weight.fill_(value)
        average.step(net, epoch, iteration)
        if epoch >= 1 and iteration % 2 == 0:
            seen.append(value)
    assert average.count == 2 and seen == [1.0, 3.0]
    assert torch.allclose(average.module.weight, torch.full((1, 2), 2.0))
    restored = WeightAverage(torch.nn.Linear(2, 1), from_epoch=2, every=2)
    restored.load_state_dict(average.state_dict())
    assert restored.count == 2 and torch.equal(restored.module.weight, average.module.weight)


def test_weight_averaging_validates_and_keeps_the_average_and_resumes_it(street_seq, tmp_path):
    from motionbev_core.training.checkpoint import load_checkpoint

    cfg = tiny_config([street_seq], [street_seq], epochs=1, bn_recalibration_batches=2,
                      weight_averaging_from_epoch=1, weight_averaging_every=2)
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    summary = train(cfg_path, progress=False)
    last = load_checkpoint(summary.last_checkpoint, {})
    best = load_checkpoint(summary.output_dir / "best.pt", {})["model"]
    assert int(last["averaged"]["n_averaged"]) == summary.iterations // 2 == 5
    weights = [k for k in best if k.endswith("weight")]
    # best.pt is the average (recalibrated), not the last weights
    assert any(not torch.equal(best[k], last["model"][k]) for k in weights)
    assert all(torch.equal(best[k], last["averaged"]["module." + k]) for k in weights)
    cfg["epochs"] = 2
    cfg_path.write_text(yaml.safe_dump(cfg))
    resumed = train(cfg_path, resume=True, progress=False)
    again = load_checkpoint(resumed.last_checkpoint, {})
    assert resumed.iterations == 20 and int(again["averaged"]["n_averaged"]) == 10


def test_weight_averaging_needs_batchnorm_recalibration():
    with pytest.raises(ConfigError, match="needs bn_recalibration_batches"):
        train_config_from_dict({"data": {"train": ["x"]}, "weight_averaging_from_epoch": 1},
                               Path("/tmp"))
