"""Run a segmenter over a SemanticKITTI sequence: predictions in the benchmark layout, IoU."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from motionbev_core.errors import ConfigError
from motionbev_core.evaluate import MosConfusion
from motionbev_core.io.semantickitti import KittiFrame, KittiSequence, write_predictions
from motionbev_core.poses.source import GroundTruthPoses, KissIcpPoses, PoseSource
from motionbev_core.scan import Result, Scan
from motionbev_core.segmenter import Segmenter
from motionbev_core.stream import StreamRunner

POSE_SOURCES = ("gt", "kiss-icp")


def kitti_pose_source(name: str, num_threads: int = 0) -> PoseSource:
    """``gt``: the sequence's poses.txt; ``kiss-icp``: KISS-ICP, as in the node and bag tool."""
    if name == "gt":
        return GroundTruthPoses()
    if name == "kiss-icp":
        return KissIcpPoses(num_threads)
    raise ConfigError(f"pose source {name!r} is not one of {', '.join(POSE_SOURCES)}")


def segment_sequence(seq: KittiSequence, segmenter: Segmenter, pred_root: Path | None = None,
                     confusion: MosConfusion | None = None,
                     on_frame: Callable[[int, int], None] | None = None,
                     poses: PoseSource | None = None) -> dict[str, list[float]]:
    """Push every frame through the stream runner (poses: ground truth unless given), write and
    score each result; return ms per stage per labelled frame ("decode" reads the files)."""
    stage_ms: dict[str, list[float]] = {}

    def consume(results: list[Result]) -> None:
        for result in results:
            frame: KittiFrame = result.scan.header
            if pred_root is not None:
                write_predictions(pred_root, seq.name, frame.name, result.label)
            if confusion is not None and frame.labels is not None:
                confusion.add(frame.labels, result.label, result.scan.xyz,
                              where=f"{seq.name}/{frame.name}")
            for stage, ms in result.timings_ms.items():
                stage_ms.setdefault(stage, []).append(ms)

    runner: StreamRunner[int] = StreamRunner(segmenter, poses or GroundTruthPoses(),
                                             lambda i: _scan(seq.frame(i)))
    for i in range(len(seq)):
        consume(runner.push(i).results)
        if on_frame is not None:
            on_frame(i + 1, len(seq))
    consume(runner.flush())
    return stage_ms


def _scan(frame: KittiFrame) -> Scan:
    """The frame's Scan; its header is the frame (name and labels, for the result)."""
    scan = frame.to_scan()
    scan.header = frame
    return scan
