"""The motionbev CLI end to end on a small simulated sequence: simulate, export, kitti, eval,
baseline, features, import-checkpoint errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from motionbev_core.cli.main import app
from motionbev_core.config import preset_names
from motionbev_core.io.semantickitti import KittiSequence, read_predictions
from motionbev_core.model.arch import ARCH_PRESETS
from motionbev_core.model.modelfile import load_model

runner = CliRunner(env={"COLUMNS": "200"})


def invoke(*args: str, columns: int = 200) -> str:
    """Output of a successful command; a wide ``columns`` keeps rich from wrapping long lines."""
    result = runner.invoke(app, [str(a) for a in args], env={"COLUMNS": str(columns)})
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    invoke("simulate", root, "--sequences", "1", "--frames", "10", "--sensor", "hdl64",
           "--seed", "5")
    return root / "sequences" / "00"


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "lite.pt"
    out = invoke("export", path, "--arch", "motionbev-lite", "--mode", "delayed")
    assert "motionbev-lite" in out
    loaded = load_model(path)
    assert loaded.provenance["source"].startswith("untrained")
    return path


def test_upgrade_model_writes_the_same_weights(model, tmp_path):
    out = invoke("upgrade-model", model, tmp_path / "up.pt")
    assert "same weights" in out
    old, new = load_model(model), load_model(tmp_path / "up.pt")
    assert new.arch == old.arch and hasattr(new.module, "column_logits")
    assert all(torch.equal(a, b) for a, b in zip(old.module.state_dict().values(),
                                                 new.module.state_dict().values(), strict=True))


def test_set_threshold_writes_the_cut_into_the_file(model, tmp_path):
    out = invoke("set-threshold", model, "0.42", tmp_path / "cut.pt", "--note", "val sweep")
    assert "threshold 0.42" in out
    loaded = load_model(tmp_path / "cut.pt")
    assert loaded.threshold == 0.42 and loaded.provenance["threshold_note"] == "val sweep"


def test_average_models_writes_the_mean(model, tmp_path):
    out = invoke("average-models", model, model, "--out", tmp_path / "mean.pt",
                 "--weight", "3", "--weight", "1")
    assert "lite.pt x0.75, lite.pt x0.25" in out
    old, new = load_model(model), load_model(tmp_path / "mean.pt")
    assert new.arch == old.arch
    assert [a["weight"] for a in new.provenance["averaged"]] == [0.75, 0.25]
    assert all(torch.allclose(a.double(), b.double(), rtol=0, atol=1e-6) for a, b in zip(
        old.module.state_dict().values(), new.module.state_dict().values(), strict=True))


def test_simulate_writes_a_labelled_sequence(sim):
    seq = KittiSequence(sim)
    assert len(seq) == 10 and seq.has_labels


def test_kitti_writes_one_prediction_per_scan_and_scores_it(sim, model, tmp_path):
    out = invoke("kitti", sim, "--out", tmp_path, "--model", model)
    assert "moving IoU" in out and "network" in out
    seq = KittiSequence(sim)
    for i, name in enumerate(seq.frame_ids()):
        pred = read_predictions(tmp_path, "00", name)
        assert len(pred) == len(seq.frame(i).points)
        assert set(np.unique(pred)) <= {0, 1, 255}
    assert "semantic-kitti-api" in invoke("eval", "--gt", sim, "--pred", tmp_path)


def test_kitti_with_kiss_icp_poses(sim, model, tmp_path, monkeypatch):
    """--poses kiss-icp: the node's KISS-ICP pose source instead of poses.txt (the default)."""
    from motionbev_core.poses.source import KissIcpPoses

    registered = []
    pose = KissIcpPoses.pose
    monkeypatch.setattr(KissIcpPoses, "pose",
                        lambda self, scan: registered.append(scan.stamp_ns) or pose(self, scan))
    out = invoke("kitti", sim, "--out", tmp_path, "--model", model, "--poses", "kiss-icp")
    assert "poses kiss-icp" in out and "moving IoU" in out
    seq = KittiSequence(sim)
    assert registered == [int(s) for s in seq.stamps_ns]
    for i, name in enumerate(seq.frame_ids()):
        assert len(read_predictions(tmp_path, "00", name)) == len(seq.frame(i).points)
    assert "poses gt" in invoke("kitti", sim, "--out", tmp_path / "gt", "--model", model)
    assert len(registered) == len(seq)  # the default is the ground truth


def test_baseline_and_eval_agree_on_frame_count(sim, tmp_path):
    invoke("baseline", sim, "--out", tmp_path)
    assert "10 frames" in invoke("eval", "--gt", sim, "--pred", tmp_path)


def test_existing_predictions_are_refused_or_replaced_cleanly(sim, tmp_path):
    """kitti/baseline once overwrote old predictions silently and left stale files behind."""
    invoke("baseline", sim, "--out", tmp_path)
    folder = tmp_path / "sequences" / "00" / "predictions"
    stale = folder / "999999.label"
    stale.write_bytes(b"")
    first = sorted(folder.iterdir())
    result = runner.invoke(app, ["baseline", str(sim), "--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == (f"error: {folder} already holds predictions; pass --force "
                                     "to replace them")
    assert sorted(folder.iterdir()) == first
    invoke("baseline", sim, "--out", tmp_path, "--force")
    assert sorted(p.name for p in folder.iterdir()) == [f"{n}.label"
                                                        for n in KittiSequence(sim).frame_ids()]
    assert sorted(p.name for p in folder.parent.iterdir()) == ["predictions"]
    assert "10 frames" in invoke("eval", "--gt", sim, "--pred", tmp_path)


def test_non_increasing_times_warn_and_fall_back_to_nominal_spacing(sim, tmp_path):
    """All-zero times.txt once restarted the motion window at every frame, silently."""
    seq = tmp_path / "seq" / "sequences" / "00"
    shutil.copytree(sim, seq)
    (seq / "times.txt").write_text("0.0\n" * 10)
    invoke("baseline", sim, "--out", tmp_path / "good")
    result = runner.invoke(app, ["baseline", str(seq), "--out", str(tmp_path / "zeros")])
    assert result.exit_code == 0, result.output
    assert "stamps do not increase (9 times, first at scan 1" in result.stderr
    assert "assuming 0.1 s between scans" in result.stderr
    assert "motion window restarted" not in result.stderr
    for name in KittiSequence(sim).frame_ids():
        np.testing.assert_array_equal(read_predictions(tmp_path / "zeros", "00", name),
                                      read_predictions(tmp_path / "good", "00", name))


def test_window_restarts_are_reported(sim, tmp_path):
    seq = tmp_path / "seq" / "sequences" / "00"
    shutil.copytree(sim, seq)
    times = [0.1 * i + (5.0 if i >= 5 else 0.0) for i in range(10)]  # one 5 s gap
    (seq / "times.txt").write_text("".join(f"{t}\n" for t in times))
    result = runner.invoke(app, ["baseline", str(seq), "--out", str(tmp_path / "pred")])
    assert result.exit_code == 0, result.output
    assert "warning: the motion window restarted 1 times" in result.stderr


def test_features_draws_a_picture(sim, tmp_path):
    png = tmp_path / "motion.png"
    out = invoke("features", sim, "--png", png, "--frame", "3")
    assert png.stat().st_size > 10_000 and "non-zero motion" in out


@pytest.mark.parametrize("args", [
    ("kitti", "/nonexistent/seq", "--out", "/tmp/x"),
    ("import-checkpoint", "/nonexistent.pt", "/tmp/out.pt"),
    ("upgrade-model", "/nonexistent.pt", "/tmp/out.pt"),
    ("set-threshold", "/nonexistent.pt", "0.4", "/tmp/out.pt"),
    ("average-models", "/nonexistent.pt", "/nonexistent.pt", "--out", "/tmp/out.pt"),
    ("kitti", "/tmp", "--out", "/tmp/x", "--preset", "hdl64", "--config", "/tmp/c.yaml"),
])
def test_errors_are_one_line_exit_2(args):
    result = runner.invoke(app, list(args))
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output


def test_a_config_files_values_are_not_overwritten_by_option_defaults(sim, tmp_path):
    """Only the options given override a --config file (mode and feature grid here)."""
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("preset: vlp16\nmotion:\n  mode: no_delay\n  feature_grid: network\n")
    png = tmp_path / "motion.png"

    def flat(*args) -> str:    # a wide console: rich crops the line at the console's width
        return " ".join(invoke(*args, columns=400).split())

    assert "motion features (no_delay, network grid)" in flat(
        "features", sim, "--config", cfg, "--png", png)
    assert "motion features (delayed, network grid)" in flat(
        "features", sim, "--config", cfg, "--mode", "delayed", "--png", png)
    assert "motion features (delayed, reference grid)" in flat(
        "features", sim, "--png", png)


@pytest.mark.parametrize("option, choices", [
    ("--mode", "delayed|no_delay|causal"),
    ("--preset", "|".join(preset_names())),
    ("--arch", "|".join(ARCH_PRESETS)),
    ("--storage", "mcap|sqlite3"),
])
def test_help_lists_the_choices_of_the_schema_and_rejects_others(option, choices):
    command = {"--arch": ["export", "m.pt"], "--storage": ["bag", "in", "out"]}.get(
        option, ["kitti", "seq", "--out", "x"])
    assert choices in invoke(command[0], "--help", columns=400)   # rich wraps long choice lists
    result = runner.invoke(app, [*command, option, "no-such-choice"])
    assert result.exit_code == 2 and "'no-such-choice' is not one of" in result.output
