"""MOS metric: moving IoU under both conventions, range bands, folder evaluation."""

from pathlib import Path

import numpy as np
import pytest
from helpers.shared_data import SHARED  # noqa: E402

from motionbev_core.errors import ConfigError, DatasetError
from motionbev_core.evaluate import CONVENTIONS, TABLE_COLUMNS, MosConfusion, evaluate_dirs
from motionbev_core.io.semantickitti import (
    predictions_dir,
    read_labels,
    read_points,
    write_predictions,
    write_sequence,
)

SPVNAS = SHARED / "data" / "semantickitti-single-frame-spvnas"

S, M, U, OUT = 40, 252, 0, 1  # raw static (road), moving car, unlabeled, outlier
API, REF = CONVENTIONS


def _report(gt, pred, points=None):
    conf = MosConfusion()
    conf.add(np.array(gt, dtype=np.uint32), np.array(pred, dtype=np.uint8), points)
    return conf.result()


def test_hand_case_tp_fp_fn():
    # moving GT at 2, 3, 4; predicted moving at 1, 2, 4 -> TP 2, FP 1, FN 1 -> 2 / 4.
    report = _report([S, S, M, M, M], [0, 1, 1, 0, 1])
    for name in CONVENTIONS:
        sc = report.scores[name]
        assert sc.iou_moving == pytest.approx(0.5)
        assert sc.confusion.tolist() == [[1, 1], [1, 2]]
    assert report.iou_moving == pytest.approx(0.5)
    assert report.n_points == 5 and report.n_frames == 1


def test_hand_case_perfect_and_all_static():
    gt = [M, S, M, S, S, M]
    assert _report(gt, [1, 0, 1, 0, 0, 1]).iou_moving == 1.0
    assert _report(gt, [0, 0, 0, 0, 0, 0]).iou_moving == 0.0
    # all moving: TP 3, FP 3 -> 3 / 6
    assert _report(gt, [1] * 6).iou_moving == pytest.approx(0.5)


def test_unlabeled_and_outlier_gt_ignored_by_api_static_in_reference():
    # GT 0 and 1 predicted moving: api ignores them (TP 1, FN 1 -> 1/2);
    # reference counts them as static, so two extra FP (1 / 4).
    report = _report([U, OUT, M, M, S], [1, 1, 1, 0, 0])
    assert report.scores[API].iou_moving == pytest.approx(1 / 2)
    assert report.scores[REF].iou_moving == pytest.approx(1 / 4)
    assert report.scores[API].n_points == 3 and report.scores[REF].n_points == 5
    assert report.n_gt_ignored == 2
    assert report.scores[REF].confusion.tolist() == [[1, 2], [1, 1]]


def test_unknown_prediction_is_not_moving():
    # unknown on a moving point is a miss (FN); on a static point it is nothing.
    report = _report([M, M, S, S], [255, 1, 255, 0])
    for name in CONVENTIONS:
        assert report.scores[name].iou_moving == pytest.approx(1 / 2)
    assert report.n_pred_unknown == 2


def test_no_moving_anywhere_is_nan():
    report = _report([S, S, U], [0, 0, 1])
    assert np.isnan(report.scores[API].iou_moving)
    assert report.scores[REF].iou_moving == 0.0  # the unlabeled point is a FP there


def test_range_bands_use_3d_norm():
    points = np.array([
        [5.0, 0.0, 0.0],    # 5 m      -> 0-10: moving, predicted moving (TP)
        [6.0, 0.0, 8.0],    # 10 m 3-D -> 10-20 (horizontal 6 m would be 0-10): FN
        [0.0, 15.0, 0.0],   # 15 m     -> 10-20: TP
        [25.0, 0.0, 0.0],   # 25 m     -> 20-30: static predicted moving (FP)
        [0.0, -40.0, 0.0],  # 40 m     -> 30-50: TP
        [60.0, 0.0, 0.0],   # 60 m     -> >50: FN
        [np.nan, 0.0, 0.0],  # no range: TP, counted overall only
    ])
    report = _report([M, M, M, S, M, M, M], [1, 0, 1, 1, 1, 0, 1], points)
    assert report.band_names == ("0-10 m", "10-20 m", "20-30 m", "30-50 m", ">50 m")
    assert report.band_points.tolist() == [1, 2, 1, 1, 1]
    assert report.n_without_range == 1
    sc = report.scores[API]
    np.testing.assert_allclose(sc.band_iou_moving, [1.0, 0.5, 0.0, 1.0, 0.0])
    assert sc.iou_moving == pytest.approx(4 / 7)  # TP 4, FP 1, FN 2
    assert sc.band_confusion.sum(axis=0).sum() == 6


def test_without_points_no_band_counts():
    report = _report([M, S], [1, 0])
    assert report.n_without_range == 2 and report.band_points.sum() == 0
    assert np.isnan(report.scores[API].band_iou_moving).all()


def test_merge_equals_one_accumulator():
    rng = np.random.default_rng(0)
    frames = [(rng.choice([0, 1, 40, 252], 200).astype(np.uint32),
               rng.choice([0, 1, 255], 200).astype(np.uint8),
               rng.normal(scale=30.0, size=(200, 3))) for _ in range(4)]
    one, a, b = MosConfusion(), MosConfusion(), MosConfusion()
    for i, frame in enumerate(frames):
        one.add(*frame)
        (a if i % 2 else b).add(*frame)
    merged = a.merge(b).result()
    expected = one.result()
    assert merged.n_frames == 4
    for name in CONVENTIONS:
        np.testing.assert_array_equal(merged.scores[name].band_confusion,
                                      expected.scores[name].band_confusion)
        assert merged.scores[name].iou_moving == expected.scores[name].iou_moving
    with pytest.raises(DatasetError, match="different range bands"):
        a.merge(MosConfusion((0.0, 10.0)))


def test_to_rows():
    report = _report([S, M, M], [1, 1, 0], np.array([[1.0, 0, 0], [2.0, 0, 0], [70.0, 0, 0]]))
    header, *rows = report.to_rows()
    assert header == TABLE_COLUMNS
    assert len(rows) == len(CONVENTIONS) * 6
    assert all(len(row) == len(TABLE_COLUMNS) for row in rows)
    assert rows[0] == (API, "all", "3", "2", "2", "1", "1", "1", "33.33")
    assert rows[3] == (API, "20-30 m", "0", "0", "0", "0", "0", "0", "n/a")


def test_add_rejects_bad_input():
    conf = MosConfusion()
    with pytest.raises(DatasetError, match="2 predictions for 3 GT labels"):
        conf.add(np.array([S, S, M], np.uint32), np.array([0, 1], np.uint8))
    with pytest.raises(DatasetError, match="must be 0 .static., 1 .moving., 255"):
        conf.add(np.array([S, M], np.uint32), np.array([0, 2], np.uint8))
    with pytest.raises(DatasetError, match="must be 0 .static., 1 .moving., 255"):
        conf.add(np.array([S, M], np.uint32), np.array([0, -1], np.int32))
    with pytest.raises(DatasetError, match="points must have shape"):
        conf.add(np.array([S, M], np.uint32), np.array([0, 1], np.uint8), np.zeros((3, 3)))
    with pytest.raises(DatasetError, match="outside SemanticKITTI"):
        conf.add(np.array([S, 7], np.uint32), np.array([0, 1], np.uint8))
    assert conf.n_frames == 0 and conf.counts.sum() == 0
    with pytest.raises(ConfigError):
        MosConfusion((0.0, 10.0, 5.0))


# ---------------------------------------------------------------- folders


@pytest.fixture
def gt_seq(tmp_path: Path):
    rng = np.random.default_rng(1)
    frames = [(rng.normal(scale=20.0, size=(100, 4)).astype(np.float32),
               rng.choice([0, 1, 40, 70, 252, 254], 100).astype(np.uint32), np.eye(4))
              for _ in range(3)]
    seq_dir = write_sequence(tmp_path / "gt" / "sequences" / "08", frames, [0.0, 0.1, 0.2])
    preds = [rng.choice([0, 1, 255], 100).astype(np.uint8) for _ in frames]
    pred_root = tmp_path / "pred"
    for i, pred in enumerate(preds):
        write_predictions(pred_root, "08", i, pred)
    return seq_dir, predictions_dir(pred_root, "08"), frames, preds


def test_evaluate_dirs_matches_in_memory(gt_seq):
    seq_dir, pred_dir, frames, preds = gt_seq
    report = evaluate_dirs(seq_dir, pred_dir)
    conf = MosConfusion()
    for (points, labels, _), pred in zip(frames, preds, strict=True):
        conf.add(labels, pred, points[:, :3])
    expected = conf.result()
    assert report.n_frames == 3 and report.n_without_range == 0
    for name in CONVENTIONS:
        np.testing.assert_array_equal(report.scores[name].band_confusion,
                                      expected.scores[name].band_confusion)
        assert report.scores[name].iou_moving == expected.scores[name].iou_moving


def test_evaluate_dirs_accepts_benchmark_root(gt_seq):
    seq_dir, pred_dir, _, _ = gt_seq
    from_root = evaluate_dirs(seq_dir, pred_dir.parents[2])
    direct = evaluate_dirs(seq_dir, pred_dir)
    np.testing.assert_array_equal(from_root.scores[API].confusion, direct.scores[API].confusion)
    assert from_root.n_frames == 3


def test_evaluate_dirs_sums_several_sequences(gt_seq, tmp_path):
    seq_dir, pred_dir, frames, preds = gt_seq
    other = write_sequence(tmp_path / "gt" / "sequences" / "09", frames[:2], [0.0, 0.1])
    for i, pred in enumerate(preds[:2]):
        write_predictions(pred_dir.parents[2], "09", i, 1 - (pred == 1))   # flipped
    both = evaluate_dirs([seq_dir, other], pred_dir.parents[2])
    first = evaluate_dirs(seq_dir, pred_dir.parents[2])
    second = evaluate_dirs(other, pred_dir.parents[2])
    assert both.n_frames == 5
    np.testing.assert_array_equal(both.scores[API].confusion,
                                  first.scores[API].confusion + second.scores[API].confusion)
    assert both.iou_moving != first.iou_moving


def test_evaluate_dirs_missing_prediction(gt_seq):
    seq_dir, pred_dir, _, _ = gt_seq
    (pred_dir / "000001.label").unlink()
    with pytest.raises(DatasetError, match=r"missing 1 prediction files: \['000001.label'\]"):
        evaluate_dirs(seq_dir, pred_dir)


def test_evaluate_dirs_extra_prediction(gt_seq):
    seq_dir, pred_dir, _, _ = gt_seq
    write_predictions(pred_dir.parents[2], "08", 7, np.zeros(100, np.uint8))
    with pytest.raises(DatasetError, match="without GT.*000007.label"):
        evaluate_dirs(seq_dir, pred_dir)


def test_evaluate_dirs_length_mismatch(gt_seq):
    seq_dir, pred_dir, _, _ = gt_seq
    write_predictions(pred_dir.parents[2], "08", 2, np.zeros(99, np.uint8))
    with pytest.raises(DatasetError, match="000002.label: 99 predictions for 100 GT labels"):
        evaluate_dirs(seq_dir, pred_dir)


def test_evaluate_dirs_missing_folders(gt_seq, tmp_path: Path):
    seq_dir, pred_dir, _, _ = gt_seq
    with pytest.raises(DatasetError, match="prediction folder does not exist"):
        evaluate_dirs(seq_dir, tmp_path / "nowhere")
    with pytest.raises(DatasetError, match="no ground-truth .label files"):
        evaluate_dirs(tmp_path, pred_dir)


# ---------------------------------------------------------------- real frame


@pytest.mark.skipif(not SPVNAS.is_dir(), reason="shared SemanticKITTI frame not present")
def test_real_frame_iou(tmp_path: Path):
    points = read_points(SPVNAS / "velodyne" / "000000.bin")
    raw = read_labels(SPVNAS / "labels" / "000000.label", len(points))
    semantic = raw & 0xFFFF
    gt_moving = (semantic >= 251) & (semantic <= 259)
    exact = _report(raw, gt_moving.astype(np.uint8), points)
    for name in CONVENTIONS:
        assert exact.scores[name].iou_moving == 1.0
        assert exact.scores[name].confusion[1].sum() == gt_moving.sum() == 1128
    static = _report(raw, np.zeros(len(raw), np.uint8), points)
    assert static.iou_moving == 0.0
    # all moving: every non-ignored point (api) or every point (reference) is in the union.
    ignored = (semantic == 0) | (semantic == 1)
    every = _report(raw, np.ones(len(raw), np.uint8), points)
    assert every.scores[API].iou_moving == pytest.approx(1128 / (~ignored).sum())
    assert every.scores[REF].iou_moving == pytest.approx(1128 / len(raw))
    # the moving objects lie about 21-32 m away: only the 20-30 and 30-50 m bands see them.
    moving_per_band = exact.scores[API].band_confusion[:, 1].sum(axis=1)
    assert moving_per_band[[0, 1, 4]].tolist() == [0, 0, 0]
    assert moving_per_band.sum() == 1128

    write_predictions(tmp_path, "xx", 0, gt_moving.astype(np.uint8))
    report = evaluate_dirs(SPVNAS, predictions_dir(tmp_path, "xx"))
    assert report.iou_moving == 1.0 and report.n_without_range == 0
