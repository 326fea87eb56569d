"""Moving-object-segmentation metrics: IoU of the moving class, overall and by range band.

Two conventions are computed from the same counts:

``semantic-kitti-api`` (the official benchmark, semantic-kitti-api ``evaluate_mos.py`` with
``config/semantic-kitti-mos.yaml``): GT raw 0 (unlabeled) and 1 (outlier) map to class 0,
which is ignored; ignoring is done by GT only. A prediction of raw 0 (our 255, unknown) maps
to class 0 and so is simply "not moving": a miss on a moving point, nothing on a static one.

``reference`` (xieKKKi/MotionBEV ``utils/evaluate_mos.py``): the same script, but run with
the repo's ``config/semantic-kitti-MOS.yaml``, whose ``learning_map`` sends raw 0 and 1 to
class 0 "static" and whose ``learning_ignore`` ignores nothing. So GT 0/1 count as static
and a prediction of raw 0 (unknown) counts as static.

In both, moving IoU = TP / (TP + FP + FN) of the moving class, and an unknown prediction
is "not moving", so the 2x2 confusion below folds unknown into the static column.
Range is the 3-D norm ``|xyz|`` of the point in the sensor frame; bands are
[0, 10), [10, 20), [20, 30), [30, 50), [50, inf) m. Points with no range (no xyz given,
or non-finite xyz) count in the overall numbers and in no band.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionbev_core.errors import ConfigError, DatasetError
from motionbev_core.io.semantickitti import (
    MOS_IGNORE,
    MOS_MOVING,
    MOS_STATIC,
    mos_classes,
    predictions_dir,
    read_labels,
    read_points,
    read_prediction_file,
)
from motionbev_core.scan import LABEL_MOVING, LABEL_STATIC, LABEL_UNKNOWN

CONVENTIONS = ("semantic-kitti-api", "reference")
RANGE_BAND_EDGES_M = (0.0, 10.0, 20.0, 30.0, 50.0, np.inf)
TABLE_COLUMNS = ("convention", "range", "points", "gt moving", "pred moving",
                 "TP", "FP", "FN", "IoU moving")

# Raw count axes: [slot (bands..., no range), gt (ignore, static, moving), pred (static,
# moving, unknown)].
_PRED_INDEX = np.full(256, -1, dtype=np.int64)
_PRED_INDEX[[LABEL_STATIC, LABEL_MOVING, LABEL_UNKNOWN]] = [0, 1, 2]


def _band_names(edges: tuple[float, ...]) -> list[str]:
    return [f">{lo:g} m" if np.isinf(hi) else f"{lo:g}-{hi:g} m"
            for lo, hi in zip(edges[:-1], edges[1:], strict=True)]


def _iou(tp: np.ndarray, fp: np.ndarray, fn: np.ndarray) -> np.ndarray:
    denom = tp + fp + fn
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denom > 0, tp / np.maximum(denom, 1), np.nan)


@dataclass(frozen=True)
class MosScores:
    """Scores under one convention. ``confusion`` is int64 [2, 2] with rows GT
    (static, moving) and columns prediction (not moving, moving); ``band_*`` per range band."""

    convention: str
    confusion: np.ndarray
    iou_moving: float
    band_confusion: np.ndarray
    band_iou_moving: np.ndarray

    @property
    def n_points(self) -> int:
        """Points that entered the metric (not ignored)."""
        return int(self.confusion.sum())


@dataclass(frozen=True)
class MosReport:
    """Result of MosConfusion: both conventions, range bands, point counts."""

    n_frames: int
    n_points: int
    n_gt_ignored: int
    n_pred_unknown: int
    n_without_range: int
    band_names: tuple[str, ...]
    band_points: np.ndarray
    scores: dict[str, MosScores]

    @property
    def iou_moving(self) -> float:
        """Moving IoU under the official semantic-kitti-api convention."""
        return self.scores["semantic-kitti-api"].iou_moving

    def to_rows(self) -> list[tuple[str, ...]]:
        """Table rows, header (TABLE_COLUMNS) first: per convention, overall then each band."""
        rows: list[tuple[str, ...]] = [TABLE_COLUMNS]
        for name, sc in self.scores.items():
            confs = [sc.confusion, *sc.band_confusion]
            ious = [sc.iou_moving, *sc.band_iou_moving]
            for band, conf, iou in zip(("all", *self.band_names), confs, ious, strict=True):
                tp, fp, fn = conf[1, 1], conf[0, 1], conf[1, 0]
                iou_text = "n/a" if np.isnan(iou) else f"{100 * iou:.2f}"
                rows.append((name, band, str(conf.sum()), str(conf[1].sum()),
                             str(conf[:, 1].sum()), str(tp), str(fp), str(fn), iou_text))
        return rows


class MosConfusion:
    """Accumulates static/moving confusion counts over frames, by range band."""

    def __init__(self, band_edges_m: tuple[float, ...] = RANGE_BAND_EDGES_M) -> None:
        edges = tuple(float(e) for e in band_edges_m)
        if len(edges) < 2 or edges[0] < 0 or not np.all(np.diff(edges) > 0):
            raise ConfigError(f"range band edges must be increasing and >= 0, got {edges}")
        self.band_edges_m = edges
        self.n_frames = 0
        self.counts = np.zeros((len(edges), 3, 3), dtype=np.int64)

    @property
    def n_bands(self) -> int:
        return len(self.band_edges_m) - 1

    def add(self, gt_raw: np.ndarray, pred: np.ndarray, points: np.ndarray | None = None,
            where: str = "frame") -> None:
        """Add one frame: raw SemanticKITTI GT [N], our labels [N] (0/1/255), optional xyz."""
        gt = mos_classes(gt_raw, where=where)
        pred = np.asarray(pred).reshape(-1)
        if len(pred) != len(gt):
            raise DatasetError(f"{where}: {len(pred)} predictions for {len(gt)} GT labels")
        if not np.issubdtype(pred.dtype, np.integer):
            raise DatasetError(f"{where}: predictions must be integers, got {pred.dtype}")
        in_range = (pred >= 0) & (pred <= 255)
        pred_idx = _PRED_INDEX[np.where(in_range, pred, 0).astype(np.int64)]
        if not in_range.all() or (pred_idx < 0).any():
            raise DatasetError(f"{where}: predictions must be 0 (static), 1 (moving), 255")
        slot = self._slots(points, len(gt), where)
        key = (slot * 3 + gt.astype(np.int64)) * 3 + pred_idx
        self.counts += np.bincount(key, minlength=self.counts.size).reshape(self.counts.shape)
        self.n_frames += 1

    def _slots(self, points: np.ndarray | None, n: int, where: str) -> np.ndarray:
        no_range = self.n_bands
        if points is None:
            return np.full(n, no_range, dtype=np.int64)
        xyz = np.asarray(points)
        if xyz.ndim != 2 or xyz.shape[0] != n or xyz.shape[1] < 3:
            raise DatasetError(f"{where}: points must have shape [{n}, 3+], got {xyz.shape}")
        rng = np.linalg.norm(xyz[:, :3].astype(np.float64), axis=1)
        band = np.searchsorted(np.asarray(self.band_edges_m), rng, side="right") - 1
        ok = np.isfinite(rng) & (band >= 0) & (band < self.n_bands)
        return np.where(ok, band, no_range).astype(np.int64)

    def merge(self, other: MosConfusion) -> MosConfusion:
        """Add another accumulator's counts into this one (same bands); returns self."""
        if other.band_edges_m != self.band_edges_m:
            raise DatasetError("cannot merge MosConfusion with different range bands")
        self.counts += other.counts
        self.n_frames += other.n_frames
        return self

    def _scores(self, convention: str) -> MosScores:
        c = self.counts
        not_moving = c[:, :, 0] + c[:, :, 2]
        per_gt = np.stack([not_moving, c[:, :, 1]], axis=-1)  # [slot, gt(3), pred(2)]
        static_rows = per_gt[:, MOS_STATIC]
        if convention == "reference":
            static_rows = static_rows + per_gt[:, MOS_IGNORE]
        conf = np.stack([static_rows, per_gt[:, MOS_MOVING]], axis=1)  # [slot, 2, 2]
        iou = _iou(conf[:, 1, 1], conf[:, 0, 1], conf[:, 1, 0])
        total = conf.sum(axis=0)
        overall = _iou(total[1, 1], total[0, 1], total[1, 0])
        return MosScores(convention=convention, confusion=total, iou_moving=float(overall),
                         band_confusion=conf[: self.n_bands],
                         band_iou_moving=iou[: self.n_bands])

    def result(self) -> MosReport:
        c = self.counts
        return MosReport(
            n_frames=self.n_frames,
            n_points=int(c.sum()),
            n_gt_ignored=int(c[:, MOS_IGNORE].sum()),
            n_pred_unknown=int(c[:, :, 2].sum()),
            n_without_range=int(c[self.n_bands].sum()),
            band_names=tuple(_band_names(self.band_edges_m)),
            band_points=c[: self.n_bands].sum(axis=(1, 2)),
            scores={name: self._scores(name) for name in CONVENTIONS},
        )


def evaluate_dirs(gt_seq_dirs: Path | str | list[Path], pred_dir: Path | str,
                  band_edges_m: tuple[float, ...] = RANGE_BAND_EDGES_M) -> MosReport:
    """Score prediction ``.label`` files against the ``labels/`` of one or more sequences.

    ``pred_dir`` is the folder of ``.label`` files (one sequence), or a benchmark root holding
    ``sequences/<seq>/predictions`` (``<seq>`` = each GT folder's name). Frames are paired by
    file name; a missing or extra prediction file, or one whose length differs from the GT,
    raises DatasetError naming it. If a sequence has ``velodyne/``, its scans give the
    range bands (each must be present and match the GT length).
    """
    dirs = [gt_seq_dirs] if isinstance(gt_seq_dirs, (str, Path)) else list(gt_seq_dirs)
    confusion = MosConfusion(band_edges_m)
    for gt_seq_dir in dirs:
        _score_sequence(Path(gt_seq_dir), Path(pred_dir), confusion)
    return confusion.result()


def _score_sequence(gt_seq_dir: Path, pred_dir: Path, confusion: MosConfusion) -> None:
    if (pred_dir / "sequences").is_dir():
        pred_dir = predictions_dir(pred_dir, gt_seq_dir.name)
    gt_files = sorted((gt_seq_dir / "labels").glob("*.label"))
    if not gt_files:
        raise DatasetError(f"{gt_seq_dir / 'labels'}: no ground-truth .label files")
    if not pred_dir.is_dir():
        raise DatasetError(f"{pred_dir}: prediction folder does not exist")
    pred_names = {p.name for p in pred_dir.glob("*.label")}
    gt_names = {p.name for p in gt_files}
    missing, extra = sorted(gt_names - pred_names), sorted(pred_names - gt_names)
    if missing:
        raise DatasetError(f"{pred_dir}: missing {len(missing)} prediction files: {missing[:5]}")
    if extra:
        raise DatasetError(f"{pred_dir}: {len(extra)} prediction files without GT: {extra[:5]}")

    velodyne = gt_seq_dir / "velodyne"
    for gt_file in gt_files:
        gt = read_labels(gt_file)
        pred_file = pred_dir / gt_file.name
        pred = read_prediction_file(pred_file)
        if len(pred) != len(gt):
            raise DatasetError(f"{pred_file}: {len(pred)} predictions for {len(gt)} GT labels")
        points = None
        if velodyne.is_dir():
            scan_file = velodyne / f"{gt_file.stem}.bin"
            if not scan_file.is_file():
                raise DatasetError(f"{scan_file}: missing scan for {gt_file.name}")
            points = read_points(scan_file)
            if len(points) != len(gt):
                raise DatasetError(f"{gt_file}: {len(gt)} labels for {len(points)} points")
        confusion.add(gt, pred, points, where=str(gt_file))
