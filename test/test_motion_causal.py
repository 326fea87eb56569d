"""The causal motion mode: shapes, D0 agreement, causality, image indexing, a moving box."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from helpers.scenes import street

from motionbev_core.config import GridConfig, MotionConfig
from motionbev_core.motion import MotionWindow

N = 8


def stream(frames: list[tuple[np.ndarray, np.ndarray]], mode: str,
           feature_grid: str = "reference") -> list[np.ndarray]:
    """Channels returned by each push (causal and no_delay return one output per push)."""
    window = MotionWindow(MotionConfig(mode=mode, feature_grid=feature_grid), GridConfig())
    outs = []
    for i, (xyz, pose) in enumerate(frames):
        (out,) = window.push(xyz, pose, i)
        assert out.token == i
        outs.append(out.channels.copy())
    assert window.flush() == []
    return outs


def street_frames(**kw: object) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(f.scan.xyz, f.scan.pose) for f in street(**kw)]


def test_config_channels_and_delay():
    cfg = MotionConfig(mode="causal")
    assert cfg.channels == N and cfg.delay_frames == 0
    assert MotionConfig(mode="causal", n_last=3, n_prev=2).channels == 5


@pytest.mark.parametrize("feature_grid", ["reference", "network"])
def test_shapes_start_up_and_channel0_is_d0(feature_grid: str):
    frames = street_frames(frames=14)
    causal = stream(frames, "causal", feature_grid)
    d0 = stream(frames, "no_delay", feature_grid)
    for i, (c, d) in enumerate(zip(causal, d0, strict=True)):
        assert c.shape == (len(frames[i][0]), N) and c.dtype == np.float32
        if i == 0:
            assert not c.any()
        np.testing.assert_array_equal(c[:, 0], d[:, 0])
    # windows start at the second scan: at scan i, the window that ended k scans ago exists
    # only for k < i
    for i in range(4):
        for k in range(i, 4):
            assert not causal[i][:, k].any() and not causal[i][:, 4 + k].any()
    assert causal[-1][:, 1:4].any() and causal[-1][:, 4:].any()


def test_a_future_scan_does_not_change_the_current_features():
    frames = street_frames(frames=12)
    base = stream(frames, "causal")
    # the same stream up to scan 9, then different future scans (shifted and thinned)
    changed = frames[:10] + [(xyz[::3] + 0.7, pose) for xyz, pose in frames[10:]]
    other = stream(changed, "causal")
    for i in range(10):
        np.testing.assert_array_equal(base[i], other[i])
    assert any((a.shape != b.shape) or (a != b).any()
               for a, b in zip(base[10:], other[10:], strict=True))


def test_outputs_are_not_changed_by_later_pushes():
    frames = street_frames(frames=12)
    window = MotionWindow(MotionConfig(mode="causal"), GridConfig())
    returned, copies = [], []
    for i, (xyz, pose) in enumerate(frames):
        (out,) = window.push(xyz, pose, i)
        returned.append(out.channels)
        copies.append(out.channels.copy())
    for got, want in zip(returned, copies, strict=True):
        np.testing.assert_array_equal(got, want)


def test_channel_k_samples_the_image_of_k_scans_ago_in_its_frame():
    """A fixed world cloud seen from a moving, turning sensor: scan t's points brought into the
    frame of scan t - k are scan t - k's points, so channel k of scan t equals channel 0 of
    scan t - k (appeared) and channel 4 + k of t equals channel 4 of t - k (vanished)."""
    rng = np.random.default_rng(3)
    world = np.concatenate([rng.uniform([-30, -30, -1.7], [30, 30, -1.6], (4000, 3)),
                            rng.uniform([-30, -30, -1.7], [30, 30, 1.5], (3000, 3))])
    frames = []
    for t in range(13):
        pose = np.eye(4)
        yaw = 0.02 * t
        pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        pose[:3, 3] = [0.6 * t, 0.1 * t, 0.0]
        # each scan also sees a few points of its own (so windows differ and images are non-zero)
        own = rng.uniform([-20, -20, -1.7], [20, 20, 1.0], (300, 3))
        cloud = np.concatenate([world, own + pose[:3, 3]])
        local = (cloud - pose[:3, 3]) @ pose[:3, :3]
        frames.append((local, pose))
    out = stream(frames, "causal")
    n_world = len(world)
    compared = 0
    for t in range(N - 1 + 3, 13):
        for k in range(1, 4):
            now, then = out[t][:n_world], out[t - k][:n_world]
            # float32 round trips can move a handful of points across a cell edge
            assert (now[:, k] != then[:, 0]).mean() < 0.002
            assert (now[:, 4 + k] != then[:, 4]).mean() < 0.002
            compared += int((then[:, 0] != 0).sum() + (then[:, 4] != 0).sum())
    assert compared > 100


def box_scene(t: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scan t of a still sensor 1.7 m above slightly rough ground, a wall 40 m ahead and a
    2 x 2 x 1.5 m box sliding along +y at x = 15 m, 1 m a scan (box at y = t - 6 .. t - 4).
    Returns the points and which are on the box."""
    g = rng.uniform([-30, -30], [38, 30], (40000, 2))
    y0 = t - 6.0
    under = (np.abs(g[:, 0] - 15) < 1) & (g[:, 1] > y0) & (g[:, 1] < y0 + 2)
    ground = np.c_[g[~under], rng.uniform(-1.72, -1.68, (~under).sum())]
    wall = np.c_[np.full(3000, 40.0), rng.uniform(-30, 30, 3000), rng.uniform(-1.7, 2.0, 3000)]
    box = np.c_[rng.uniform(14, 16, 2500), rng.uniform(y0, y0 + 2, 2500),
                rng.uniform(-1.7, -0.2, 2500)]
    xyz = np.concatenate([ground, wall, box])
    return xyz, np.arange(len(xyz)) >= len(ground) + len(wall)


def test_moving_box_gives_appeared_and_vanished_signals():
    rng = np.random.default_rng(0)
    scans = [box_scene(t, rng) for t in range(12)]
    out = stream([(xyz, np.eye(4)) for xyz, _ in scans], "causal")
    (xyz, on_box), ch = scans[-1], out[-1]
    assert (ch[on_box, 0] > 1.0).mean() > 0.5      # the box appeared where it is now (y 5..7)
    # ground where the box was in the older half of the window (y 0..3 at t = 7..10), now empty
    left = (~on_box) & (np.abs(xyz[:, 0] - 15) < 0.8) & (xyz[:, 1] > 0.3) & (xyz[:, 1] < 2.7)
    assert left.sum() > 20
    assert (ch[left, 4] > 1.0).mean() > 0.5        # vanished, in the newest window
    assert not ch[left, 0].any()                   # nothing appears there now,
    assert (ch[left, 1:4] > 1.0).any(axis=1).mean() > 0.5   # but the box did in older windows
    # static ground and wall away from the box's path stay quiet in every channel
    quiet = (~on_box) & ((np.abs(xyz[:, 0] - 15) > 3) | (xyz[:, 1] < -6))
    assert (ch[quiet] != 0).any(axis=1).mean() < 0.002


def test_training_data_trains_and_the_segmenter_runs_a_causal_model(tmp_path):
    """The training path produces causal channels, and a model trained on them runs at once."""
    from test_baseline import write_street_sequence
    from test_train import tiny_config

    from motionbev_core.segmenter import Segmenter
    from motionbev_core.training import load_train_config, train
    from motionbev_core.training.data import compute_sequence

    scene = street(frames=10)
    seq = write_street_sequence(tmp_path / "00", scene)
    cfg = tiny_config([seq], [seq], runtime={"preset": "hdl64", "motion": {"mode": "causal"}})
    cfg_path = tmp_path / "train.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    runtime = load_train_config(cfg_path).runtime_config()
    frames = compute_sequence(seq, runtime).frames
    assert len(frames) == 10
    d0 = compute_sequence(seq, runtime.with_overrides(motion={"mode": "no_delay"})).frames
    for causal, nd in zip(frames, d0, strict=True):
        assert causal.data.motion.shape == (len(causal.data.points), N)
        np.testing.assert_array_equal(causal.data.motion[:, 0], nd.data.motion[:, 0])
    assert frames[-1].data.motion[:, 1:].any()

    summary = train(cfg_path, progress=False)
    seg = Segmenter(runtime, model_path=summary.model_path)
    assert seg.delay_frames == 0
    results = seg.push(scene[0].scan)
    assert len(results) == 1 and results[0].scan is scene[0].scan
