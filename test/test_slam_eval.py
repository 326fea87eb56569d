"""slam-eval: trajectory errors, and the command end to end on a small simulated sequence."""

from __future__ import annotations

import re

import numpy as np
import pytest
from typer.testing import CliRunner

from motionbev_core.cli.main import app
from motionbev_core.errors import DatasetError
from motionbev_core.tools.slam_eval import rigid_alignment, trajectory_errors
from motionbev_core.transforms import pose_from_xyzrpy

runner = CliRunner(env={"COLUMNS": "200"})


def _drive(k: int = 20) -> np.ndarray:
    """A curving ground-truth drive, 1 m and 0.02 rad per frame."""
    return np.stack([pose_from_xyzrpy(np.sin(0.02 * i) * 50, 50 - np.cos(0.02 * i) * 50, 0.0,
                                      0.0, 0.0, 0.02 * i) for i in range(k)])


def test_a_rigidly_moved_copy_has_no_error():
    gt = _drive()
    moved = pose_from_xyzrpy(3.0, -2.0, 0.5, 0.0, 0.0, 0.7) @ gt
    err = trajectory_errors(moved, gt)
    assert err.ate_m < 1e-9 and err.rpe_m < 1e-9 and err.rpe_deg < 1e-5
    np.testing.assert_allclose(rigid_alignment(moved[:, :3, 3], gt[:, :3, 3]) @ moved, gt,
                               atol=1e-9)


def test_per_frame_drift_gives_the_expected_rpe():
    gt = _drive()
    step = pose_from_xyzrpy(0.1, 0.0, 0.0, 0.0, 0.0, np.radians(0.5))
    est = gt.copy()
    for i in range(1, len(gt)):  # each relative motion off by the same 0.1 m and 0.5 deg
        est[i] = est[i - 1] @ (np.linalg.inv(gt[i - 1]) @ gt[i]) @ step
    err = trajectory_errors(est, gt)
    assert err.rpe_m == pytest.approx(0.1, rel=1e-6) and err.rpe_deg == pytest.approx(0.5)
    assert err.ate_m > 0.1


def test_too_short_trajectories_are_refused():
    with pytest.raises(DatasetError, match=">= 2 poses"):
        trajectory_errors(_drive(1), _drive(1))


@pytest.mark.slow
def test_slam_eval_prints_both_runs_and_the_summary_line(tmp_path):
    sim = runner.invoke(app, ["simulate", str(tmp_path), "--sequences", "1", "--frames", "12",
                              "--seed", "7"])
    assert sim.exit_code == 0, sim.output
    plot = tmp_path / "traj.png"
    result = runner.invoke(app, ["slam-eval", str(tmp_path / "sequences" / "00"), "--mode",
                                 "no_delay", "--plot", str(plot)])
    assert result.exit_code == 0, result.output
    lines = result.output.strip().splitlines()
    match = re.fullmatch(r"ate_raw_m=(\S+) ate_static_m=(\S+)", lines[-1])
    assert match, lines[-1]
    ate_raw, ate_static = (float(v) for v in match.groups())
    assert 0 <= ate_raw < 1.0 and 0 <= ate_static < 1.0, "12 frames of KISS-ICP stay within 1 m"
    table = "\n".join(lines[:-1])
    assert re.search(r"raw\s.*12\s", table) and re.search(r"static\s.*12\s", table)
    assert f"{ate_raw:.4f}" in table and f"{ate_static:.4f}" in table
    assert plot.is_file() and plot.stat().st_size > 10_000


def test_slam_eval_bad_option_is_one_line(tmp_path):
    result = runner.invoke(app, ["slam-eval", str(tmp_path), "--seg-poses", "imu"])
    assert result.exit_code == 2 and "imu" in result.output
