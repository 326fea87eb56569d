"""Pose-jittered copies of labelled sequences: same scans and labels, perturbed poses."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.scenes import street
from test_baseline import write_street_sequence

from motionbev_core.io.semantickitti import KittiSequence
from motionbev_core.training.posejitter import PoseJitter, jitter_sequence, main
from motionbev_core.transforms import pose_from_xyzrpy


def _track(n: int) -> np.ndarray:
    return np.array([pose_from_xyzrpy(1.0 * k, 0.1 * k, 0.0, 0.0, 0.0, 0.02 * k)
                     for k in range(n)])


def _steps(poses: np.ndarray) -> np.ndarray:
    return np.array([np.linalg.inv(a) @ b for a, b in zip(poses[:-1], poses[1:], strict=True)])


def test_no_noise_keeps_the_poses_and_a_scale_error_scales_every_step():
    poses = _track(6)
    rng = np.random.default_rng(0)
    still = PoseJitter(0.0, 0.0, 0.0, 0.0).apply(poses, rng)
    np.testing.assert_allclose(still, poses, atol=1e-12)
    scaled = PoseJitter(0.1, 0.0, 0.0, 0.0).apply(poses, rng)
    np.testing.assert_allclose(_steps(scaled)[:, :3, :3], _steps(poses)[:, :3, :3], atol=1e-9)
    ratio = _steps(scaled)[:, :2, 3] / _steps(poses)[:, :2, 3]   # (the track has no z step)
    np.testing.assert_allclose(ratio, ratio[0, 0], rtol=1e-9)   # one scale error for all steps
    assert abs(ratio[0, 0] - 1) > 1e-4
    noisy = PoseJitter().apply(poses, np.random.default_rng(1))
    err = np.linalg.norm(_steps(noisy)[:, :3, 3] - _steps(poses)[:, :3, 3], axis=1)
    assert (err > 0).all() and (err < 0.3).all()          # a few cm per 1 m step
    np.testing.assert_array_equal(noisy[0], poses[0])


def test_a_scale_bias_alone_shortens_every_step_by_it(tmp_path):
    poses = _track(6)
    short = PoseJitter(0.0, 0.0, 0.0, 0.0, scale_bias=-0.1).apply(poses, np.random.default_rng(0))
    np.testing.assert_allclose(_steps(short)[:, :3, 3], 0.9 * _steps(poses)[:, :3, 3], atol=1e-9)
    np.testing.assert_allclose(_steps(short)[:, :3, :3], _steps(poses)[:, :3, :3], atol=1e-9)
    # the CLI: --no-odometry keeps the bias, --scale-std adds a spread to it
    src = write_street_sequence(tmp_path / "src" / "sequences" / "00", street(frames=4))
    main([str(tmp_path / "src"), str(tmp_path / "long"), "--no-odometry", "--scale-bias=0.2"])
    main([str(tmp_path / "src"), str(tmp_path / "wide"), "--no-odometry", "--scale-bias=0.2",
          "--scale-std", "0.3", "--seed", "1"])
    a = KittiSequence(src).poses
    for name, exact in (("long", True), ("wide", False)):
        b = KittiSequence(tmp_path / name / "sequences" / "00").poses
        ratio = np.linalg.norm(_steps(b)[:, :3, 3], axis=1) / np.linalg.norm(
            _steps(a)[:, :3, 3], axis=1)
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-6)
        assert (ratio[0] == pytest.approx(1.2)) == exact


def test_a_calibration_error_conjugates_every_relative_pose():
    poses = _track(6)
    jitter = PoseJitter(0.0, 0.0, 0.0, 0.0, extrinsic_deg=2.0, extrinsic_m=0.05)
    wrong = jitter.apply(poses, np.random.default_rng(4))
    delta = np.linalg.inv(poses[0]) @ wrong[0]   # no odometry noise: every pose is P_i D
    np.testing.assert_allclose(delta[:3, :3] @ delta[:3, :3].T, np.eye(3), atol=1e-12)
    angle = np.degrees(np.arccos((np.trace(delta[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(2.0) and np.linalg.norm(delta[:3, 3]) == pytest.approx(0.05)
    for a, b, wa, wb in zip(poses[:-1], poses[1:], wrong[:-1], wrong[1:], strict=True):
        np.testing.assert_allclose(np.linalg.inv(wa) @ wb,
                                   np.linalg.inv(delta) @ np.linalg.inv(a) @ b @ delta, atol=1e-9)
    # a 1 m step forward is seen askew: its direction turns by up to the error's angle
    step = (np.linalg.inv(wrong[0]) @ wrong[1])[:3, 3]
    true = (np.linalg.inv(poses[0]) @ poses[1])[:3, 3]
    turn = np.degrees(np.arccos(step @ true / np.linalg.norm(step) / np.linalg.norm(true)))
    assert 0 < turn <= 2.0 + 1e-6
    # odometry noise draws come first: the same seed gives the same noise with an error added
    noisy = PoseJitter().apply(poses, np.random.default_rng(5))
    both = PoseJitter(extrinsic_deg=1.0).apply(poses, np.random.default_rng(5))
    d = np.linalg.inv(noisy[0]) @ both[0]
    np.testing.assert_allclose(both, noisy @ d, atol=1e-9)


def test_a_copy_links_scans_and_labels_and_only_the_poses_differ(tmp_path, capsys):
    src = write_street_sequence(tmp_path / "src" / "sequences" / "00", street(frames=5))
    jitter_sequence(src, tmp_path / "copy", PoseJitter(), seed=3)
    a, b = KittiSequence(src), KittiSequence(tmp_path / "copy")
    assert (tmp_path / "copy" / "velodyne").is_symlink()
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa.points, fb.points)
        np.testing.assert_array_equal(fa.labels, fb.labels)
    assert not np.allclose(a.poses[1:], b.poses[1:])
    np.testing.assert_allclose(a.poses[0], b.poses[0], atol=1e-9)
    (tmp_path / "src" / "manifest.json").write_text('{"00": {"family": "cruise"}}')
    main([str(tmp_path / "src"), str(tmp_path / "out"), "--seed", "2"])
    assert (tmp_path / "out" / "manifest.json").read_text() == '{"00": {"family": "cruise"}}'
    first = (tmp_path / "out" / "sequences" / "00" / "poses.txt").read_text()
    main([str(tmp_path / "src"), str(tmp_path / "out"), "--seed", "2"])   # kept, not redone
    assert (tmp_path / "out" / "sequences" / "00" / "poses.txt").read_text() == first
    # one line, for the first run (the tmp path itself may hold "00": count lines, not names)
    assert capsys.readouterr().out.splitlines() == [str(tmp_path / "out" / "sequences" / "00")]
    main([str(tmp_path / "src"), str(tmp_path / "cal"), "--no-odometry", "--extrinsic-deg", "1"])
    cal = KittiSequence(tmp_path / "cal" / "sequences" / "00")
    # calibration error alone: the same rotation between consecutive poses, conjugated
    for pa, pb, ca, cb in zip(a.poses[:-1], a.poses[1:], cal.poses[:-1], cal.poses[1:],
                              strict=True):
        ra, rc = (np.linalg.inv(x) @ y for x, y in ((pa, pb), (ca, cb)))
        assert np.trace(ra[:3, :3]) == pytest.approx(np.trace(rc[:3, :3]), abs=1e-9)
    with pytest.raises(FileNotFoundError):
        jitter_sequence(tmp_path / "missing", tmp_path / "x", PoseJitter(), seed=0)
    assert not list(tmp_path.glob(".x*")) and not (tmp_path / "x").exists()
