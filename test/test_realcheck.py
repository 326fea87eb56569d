"""The reality check (motionbev_core.tools.realcheck and ``motionbev realcheck``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.models import TINY_FILE
from helpers.scenes import street
from test_baseline import _raw_labels
from typer.testing import CliRunner

from motionbev_core.cli.main import app
from motionbev_core.config import GateConfig, ModelConfig, load_preset
from motionbev_core.io.recordings import Recording, default_data_root
from motionbev_core.model.modelfile import config_for_arch, export_model, load_model
from motionbev_core.model.network import MotionBEVNet
from motionbev_core.scan import Scan
from motionbev_core.segmenter import BUNDLED_MODELS
from motionbev_core.tools.realcheck import (
    baseline_candidate,
    check,
    labels_from_folder,
    model_candidate,
)


@pytest.fixture(scope="module")
def street_recording() -> tuple[Recording, list[np.ndarray]]:
    frames = street(frames=12)
    labels = [_raw_labels(f) if i % 2 else None for i, f in enumerate(frames)]
    scans = [f.scan for f in frames]
    return Recording("street", "hdl64", scans, labels), [s.pose for s in scans]


def test_baseline_finds_the_moving_box_and_draws_the_last_labelled_scan(street_recording,
                                                                        tmp_path: Path):
    rec, poses = street_recording
    cand = baseline_candidate(load_preset("hdl64"))
    res = check(rec, poses, cand, rec.labels, tmp_path)
    assert len(res.moving) == len(rec.scans) and res.labelled_frames == 6
    assert res.iou is not None and res.iou > 0.3
    tp, fp, fn = res.counts()
    assert tp > 0 and tp + fn == sum(int((lab == 252).sum()) for lab in rec.labels
                                     if lab is not None)
    assert res.picture == tmp_path / "street--baseline.png" and res.picture.stat().st_size > 0
    row = res.row()
    assert row["frames"] == 12 and row["IoU %"] == round(100 * res.iou, 2)
    assert row["window fills"] == "yes"
    # delayed: a scan needs 7 scans before and 7 after it for all 8 channels (15 in a row)
    assert row["complete windows"] == "0 of 12" and row["moving/frame complete"] == ""


def test_the_table_counts_the_scans_whose_motion_window_was_full(street_recording):
    rec, poses = street_recording
    cfg = load_preset("hdl64").with_overrides(motion={"mode": "no_delay"})
    res = check(rec, poses, baseline_candidate(cfg), rec.labels)
    assert res.complete == [i >= 7 for i in range(12)]
    row = res.row()
    assert row["complete windows"] == "5 of 12"
    assert row["moving/frame complete"] == round(float(np.mean(res.moving[7:])), 1)


def test_labels_from_folder_fills_only_the_scans_that_have_a_file(street_recording,
                                                                  tmp_path: Path):
    rec, _ = street_recording
    empty = Recording("r", "hdl64", rec.scans, [None] * len(rec.scans))
    np.full(len(rec.scans[3]), 40, np.uint32).tofile(tmp_path / "000003.label")
    labels = labels_from_folder(empty, tmp_path)
    assert [i for i, lab in enumerate(labels) if lab is not None] == [3]
    assert labels_from_folder(empty, None) == empty.labels


def test_cli_runs_the_single_labelled_frame(tmp_path: Path):
    if not default_data_root().is_dir():
        pytest.skip("shared/data is absent")
    result = CliRunner(env={"COLUMNS": "200"}).invoke(
        app, ["realcheck", "--recording", "kitti-single", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "table.json").read_text())
    bundled = Path(BUNDLED_MODELS["delayed"]).stem
    assert {r["model"] for r in rows} >= {bundled, "baseline (delayed)"}
    assert all(r["labelled"] == 1 and r["points/frame"] == 123389 for r in rows)
    # one frame: no motion channel can be non-zero, so the baseline finds nothing
    assert next(r for r in rows if r["model"] == "baseline (delayed)")["moving/frame"] == 0
    assert rows[0]["window fills"].startswith("no (1 < 8 scans")
    assert (tmp_path / "table.md").read_text().count("\n") == len(rows) + 2
    assert all(Path(r["picture"]).is_file() for r in rows)


def test_kitti_tool_takes_kiss_icp_poses():
    """``motionbev kitti --poses kiss-icp``: the Segmenter sees KISS-ICP poses, not poses.txt
    (on KITTI 00 frames 0-9 the scans move ~0.7-0.8 m a frame by ICP, poses.txt says 0.86)."""
    from motionbev_core.baseline import baseline_segmenter
    from motionbev_core.config import load_preset
    from motionbev_core.io.semantickitti import KittiSequence
    from motionbev_core.tools.run import kitti_pose_source, segment_sequence

    seq_dir = default_data_root() / "semantickitti-seq00-frames000-009" / "sequences" / "00"
    if not seq_dir.is_dir():
        pytest.skip("shared/data is absent")

    seg = baseline_segmenter(load_preset("hdl64"))
    poses: list[np.ndarray] = []
    prepare = seg.prepare

    def record(scan):
        poses.append(scan.pose)
        return prepare(scan)

    seg.prepare = record
    seq = KittiSequence(seq_dir)
    segment_sequence(seq, seg, poses=kitti_pose_source("kiss-icp"))
    steps = np.linalg.norm(np.diff([p[:3, 3] for p in poses], axis=0), axis=1)
    given = np.linalg.norm(np.diff(seq.poses[:, :3, 3], axis=0), axis=1)
    assert np.allclose(poses[0], np.eye(4)) and len(poses) == 10
    assert np.all((steps > 0.55) & (steps < 0.9)) and np.all(np.abs(given - 0.86) < 0.03)
    assert np.abs(steps - given).max() > 0.03


def test_recording_poses_are_the_scans_own_or_one_clear_error(street_recording):
    from motionbev_core.errors import DatasetError
    from motionbev_core.tools.realcheck import recording_poses

    rec, poses = street_recording
    assert all(np.array_equal(a, b) for a, b in zip(recording_poses(rec), poses, strict=True))
    bare = Recording("bare", "hdl64", [Scan(s.xyz, s.stamp_ns) for s in rec.scans], rec.labels)
    with pytest.raises(DatasetError, match="have no pose"):
        recording_poses(bare)


def test_a_model_runs_with_the_node_defaults_for_gate_and_precision(tmp_path: Path):
    """A file trained under other settings (float32, another gate) is checked as the node runs
    it: the current default gate and precision, the file's grid and motion."""
    base = load_preset("hdl64").with_overrides(model={"precision": "float32"},
                                               gate={"min_share": 0.9})
    arch = TINY_FILE.replace(motion_channels=base.motion.channels)
    path = export_model(MotionBEVNet(arch).eval(), arch, config_for_arch(arch, base),
                        tmp_path / "m.pt", provenance={"test": "untrained"})
    cfg = model_candidate(path).cfg
    assert cfg.model.precision == ModelConfig().precision == "auto"
    assert cfg.gate == GateConfig()
    assert cfg.grid == load_model(path).cfg.grid
