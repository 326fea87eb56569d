"""The reality check: every real recording through the bundled models and the geometric baseline.

Poses come from KISS-ICP run on the recording's own scans (deskewed with per-point times where
the sensor gives them), the node's ``pose_source: kiss_icp``. Each model runs under the
configuration embedded in its file, so every recording runs whatever the sensor (a model trained
on one preset's grid sees the others through that grid). For each recording and model it
reports the predicted moving points per frame (also over the scans whose motion channels all
came from full windows: ``Result.motion_complete``) and, where labels exist, the moving IoU
(semantic-kitti-api convention), and draws one bird's-eye picture.

These recordings are the check: never train or select models on them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from motionbev_core.baseline import baseline_segmenter
from motionbev_core.config import GateConfig, ModelConfig, MotionBEVConfig
from motionbev_core.errors import DatasetError
from motionbev_core.evaluate import MosConfusion
from motionbev_core.io.recordings import Recording
from motionbev_core.io.semantickitti import MOS_MOVING, mos_classes, read_labels
from motionbev_core.model.modelfile import load_model
from motionbev_core.poses.source import GroundTruthPoses, KissIcpPoses
from motionbev_core.render import render_labels
from motionbev_core.scan import LABEL_MOVING, Result, Scan
from motionbev_core.segmenter import BUNDLED_MODELS, WEIGHTS_DIR, Segmenter
from motionbev_core.stream import StreamRunner


@dataclass(frozen=True)
class Candidate:
    """A labeller under test: a model file, or the baseline under a model's runtime config."""

    name: str
    cfg: MotionBEVConfig
    build: Callable[[], Segmenter]


def model_candidate(path: Path, name: str | None = None) -> Candidate:
    """A model file, run under its embedded config; the motion-evidence gate and the precision
    are the pipeline's (the current defaults, as the node runs it), not the file's."""
    cfg = load_model(path).cfg.with_overrides(gate=GateConfig().model_dump(),
                                              model={"precision": ModelConfig().precision})
    return Candidate(name or path.stem, cfg, lambda: Segmenter(cfg, model_path=path))


def baseline_candidate(cfg: MotionBEVConfig, name: str = "baseline") -> Candidate:
    """The geometric baseline with the motion window and grid of ``cfg``."""
    cfg = cfg.with_overrides(grid={"mask_out_of_grid": True})
    return Candidate(name, cfg, lambda: baseline_segmenter(cfg))


def default_candidates() -> list[Candidate]:
    """The bundled models that are installed, then the baseline under each one's config."""
    models = [model_candidate(WEIGHTS_DIR / f) for f in BUNDLED_MODELS.values()
              if (WEIGHTS_DIR / f).is_file()]
    return models + [baseline_candidate(m.cfg, f"baseline ({m.cfg.motion.mode})")
                     for m in models]


def kiss_icp_poses(rec: Recording) -> list[np.ndarray]:
    """T_world_sensor of each scan by KISS-ICP over the recording."""
    source = KissIcpPoses()
    return [source.pose(scan) for scan in rec.scans]


def recording_poses(rec: Recording) -> list[np.ndarray]:
    """The recording's own poses (DatasetError when a scan has none)."""
    poses = [s.pose for s in rec.scans]
    missing = [i for i, p in enumerate(poses) if p is None]
    if missing:
        raise DatasetError(f"{rec.name}: scans {missing[:5]} have no pose")
    return [p for p in poses if p is not None]


def labels_from_folder(rec: Recording, folder: Path | None) -> list[np.ndarray | None]:
    """The recording's labels, plus ``folder/NNNNNN.label`` for scan NNNNNN where it exists."""
    labels = list(rec.labels)
    if folder is None:
        return labels
    for i, scan in enumerate(rec.scans):
        path = Path(folder) / f"{i:06d}.label"
        if path.is_file():
            labels[i] = read_labels(path, len(scan))
    return labels


@dataclass
class CheckResult:
    """One candidate on one recording."""

    recording: str
    candidate: str
    mode: str
    moving: list[int]                 # predicted moving points per frame
    points: list[int]                 # finite points per frame
    window: int = 1                   # scans the motion window needs before channels are non-zero
    labelled_frames: int = 0
    confusion: MosConfusion = field(default_factory=MosConfusion)
    picture: Path | None = None
    complete: list[bool] = field(default_factory=list)  # per frame: all channels from full windows

    @property
    def iou(self) -> float | None:
        return self.confusion.result().iou_moving if self.labelled_frames else None

    def counts(self) -> tuple[int, int, int] | None:
        """(TP, FP, FN) over the labelled frames."""
        if not self.labelled_frames:
            return None
        conf = self.confusion.result().scores["semantic-kitti-api"].confusion
        return int(conf[1, 1]), int(conf[0, 1]), int(conf[1, 0])

    def row(self) -> dict[str, object]:
        counts = self.counts()
        iou = self.iou
        return {"recording": self.recording, "model": self.candidate, "mode": self.mode,
                "frames": len(self.moving),
                "window fills": "yes" if len(self.moving) >= self.window else
                f"no ({len(self.moving)} < {self.window} scans: motion all zero)",
                "points/frame": round(float(np.mean(self.points))),
                "moving/frame": round(float(np.mean(self.moving)), 1),
                "moving max": int(max(self.moving)),
                "complete windows": f"{sum(self.complete)} of {len(self.complete)}",
                "moving/frame complete": "" if not any(self.complete) else round(float(
                    np.mean(np.array(self.moving)[np.array(self.complete)])), 1),
                "labelled": self.labelled_frames,
                "TP FP FN": "" if counts is None else " ".join(map(str, counts)),
                "IoU %": "" if iou is None or np.isnan(iou) else round(100 * iou, 2),
                "picture": "" if self.picture is None else str(self.picture)}


def check(rec: Recording, poses: list[np.ndarray], candidate: Candidate,
          labels: list[np.ndarray | None], out: Path | None = None,
          picture_frame: int | None = None, pose_source: str = "KISS-ICP") -> CheckResult:
    """Run ``candidate`` over the recording with ``poses`` (from ``pose_source``); score and draw
    one frame."""
    if len(poses) != len(rec.scans):
        raise DatasetError(f"{rec.name}: {len(poses)} poses for {len(rec.scans)} scans")
    runner: StreamRunner[int] = StreamRunner(candidate.build(), GroundTruthPoses(),
                                             lambda i: replace(rec.scans[i], pose=poses[i]))
    results: list[Result] = []
    for i in range(len(rec.scans)):
        results += runner.push(i).results
    results += runner.flush()
    by_stamp = {r.scan.stamp_ns: r for r in results}
    motion = candidate.cfg.motion   # no_delay and causal start from the second scan
    res = CheckResult(rec.name, candidate.name, motion.mode, [], [],
                      motion.window if motion.mode == "delayed" else 2)
    frame = picture_frame if picture_frame is not None else _picture_frame(labels)
    for i, scan in enumerate(rec.scans):
        result = by_stamp.get(scan.stamp_ns)
        if result is None:    # skipped by the stream runner (no valid point), and reported
            continue
        res.moving.append(int((result.label == LABEL_MOVING).sum()))
        res.complete.append(result.motion_complete)
        res.points.append(int(scan.finite.sum()))
        frame_labels = labels[i]
        if frame_labels is not None:
            res.confusion.add(frame_labels, result.label, scan.xyz, where=f"{rec.name} scan {i}")
            res.labelled_frames += 1
        if out is not None and i == frame:
            res.picture = _draw(rec, i, scan, result, labels[i], candidate, out, pose_source)
    return res


def _picture_frame(labels: list[np.ndarray | None]) -> int:
    """The last labelled scan, else the middle one."""
    labelled = [i for i, lab in enumerate(labels) if lab is not None]
    return labelled[-1] if labelled else len(labels) // 2


def _draw(rec: Recording, i: int, scan: Scan, result: Result, labels: np.ndarray | None,
          candidate: Candidate, out: Path, pose_source: str) -> Path:
    finite = scan.xyz[scan.finite]
    extent = float(min(50.0, max(10.0, np.percentile(np.hypot(finite[:, 0], finite[:, 1]), 95))))
    gt = None if labels is None else mos_classes(labels) == MOS_MOVING
    slug = candidate.name.replace(" ", "-").replace("(", "").replace(")", "")
    n_moving = int((result.label == LABEL_MOVING).sum())
    return render_labels(scan.xyz, result.label, Path(out) / f"{rec.name}--{slug}.png",
                         gt_moving=gt, extent=extent,
                         title=f"{rec.name} scan {i}: {candidate.name}, {n_moving} moving "
                               f"({pose_source} poses)")
