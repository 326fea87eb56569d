"""The threshold sweep gives, at each threshold, what the Segmenter labels with it."""

from __future__ import annotations

import json

import pytest

from motionbev_core.io.semantickitti import KittiSequence
from motionbev_core.segmenter import Segmenter
from motionbev_core.sim.sequence import write_simulated_sequence
from motionbev_core.training.heldout import Tally, runtime_for
from motionbev_core.training.simdata import MANIFEST
from motionbev_core.training.threshold import main, sweep


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    root = tmp_path_factory.mktemp("split")
    write_simulated_sequence(root / "sequences", "00", 10, "hdl64", seed=3)
    (root / MANIFEST).write_text(json.dumps([{"name": "00"}]))
    return root


@pytest.fixture(scope="module")
def two_sequences(tmp_path_factory, split):
    """``split``'s sequence and a second one, in one split."""
    root = tmp_path_factory.mktemp("split2")
    (root / "sequences").mkdir()
    (root / "sequences" / "00").symlink_to(split / "sequences" / "00")
    write_simulated_sequence(root / "sequences", "01", 10, "hdl64", seed=4)
    (root / MANIFEST).write_text(json.dumps([{"name": "00"}, {"name": "01"}]))
    return root


def _segmenter_counts(split, mode, model, threshold, names=("00",)):
    """Counts of a fresh Segmenter per sequence with ``model.threshold`` at ``threshold``."""
    cfg = runtime_for(mode).with_overrides(model={"path": str(model), "num_threads": 1,
                                                  "threshold": threshold})
    tally = Tally()
    for name in names:
        seg = Segmenter(cfg)
        frames = list(KittiSequence(split / "sequences" / name))
        results = [r for f in frames for r in seg.push(f.to_scan())] + seg.flush()
        for frame, result in zip(frames, results, strict=True):
            tally.add(frame.labels, result.label, frame.points[:, :3], ["all"])
    return tally.counts["all"].tolist()


@pytest.mark.parametrize("mode", ["delayed", "no_delay"])
def test_each_threshold_scores_what_the_segmenter_labels_with_it(split, tiny_model, mode):
    model = tiny_model(mode)
    tallies = sweep([split], mode, model, (0.3, 0.5, 0.7))
    for t, tally in tallies.items():
        assert tally.frames == 10
        assert tally.counts["all"].tolist() == _segmenter_counts(split, mode, model, t), t
    moving = [int(tallies[t].counts["all"][[0, 1]].sum()) for t in (0.3, 0.5, 0.7)]
    assert moving == sorted(moving, reverse=True) and moving[0] > moving[-1]


def test_one_segmenter_serves_every_sequence_of_the_sweep(two_sequences, tiny_model):
    model = tiny_model("delayed")
    tallies = sweep([two_sequences], "delayed", model, (0.4,))
    assert tallies[0.4].frames == 20
    assert tallies[0.4].counts["all"].tolist() == _segmenter_counts(
        two_sequences, "delayed", model, 0.4, names=("00", "01"))


def test_main_reports_every_threshold_and_the_best(split, tiny_model, tmp_path, capsys):
    out = tmp_path / "sweep.json"
    main([f"delayed={tiny_model('delayed')}", str(split), "--thresholds", "0.4", "0.6",
          "--out", str(out)])
    report = json.loads(out.read_text())
    assert set(report["thresholds"]) == {"0.4", "0.6"}
    best = max(report["thresholds"], key=lambda t: report["thresholds"][t]["iou"])
    assert report["best"] == float(best)
    assert f"best: {best}" in capsys.readouterr().out
