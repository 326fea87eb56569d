"""The motionbev CLI end to end on a small simulated sequence: simulate, export, kitti, eval,
baseline, features, import-checkpoint errors."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from motionbev_core.cli.main import app
from motionbev_core.io.semantickitti import KittiSequence, read_predictions
from motionbev_core.model.modelfile import load_model

runner = CliRunner(env={"COLUMNS": "200"})


def invoke(*args: str) -> str:
    result = runner.invoke(app, [str(a) for a in args])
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


def test_baseline_and_eval_agree_on_frame_count(sim, tmp_path):
    invoke("baseline", sim, "--out", tmp_path)
    assert "10 frames" in invoke("eval", "--gt", sim, "--pred", tmp_path)


def test_features_draws_a_picture(sim, tmp_path):
    png = tmp_path / "motion.png"
    out = invoke("features", sim, "--png", png, "--frame", "3")
    assert png.stat().st_size > 10_000 and "non-zero motion" in out


@pytest.mark.parametrize("args", [
    ("kitti", "/nonexistent/seq", "--out", "/tmp/x"),
    ("import-checkpoint", "/nonexistent.pt", "/tmp/out.pt"),
    ("export", "/tmp/out.pt", "--arch", "no-such-arch"),
    ("kitti", "/tmp", "--out", "/tmp/x", "--preset", "no-such-preset"),
])
def test_errors_are_one_line_exit_2(args):
    result = runner.invoke(app, list(args))
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
