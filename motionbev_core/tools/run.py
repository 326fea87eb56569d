"""Run a segmenter over a SemanticKITTI sequence: predictions in the benchmark layout, IoU."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np

from motionbev_core.evaluate import MosConfusion
from motionbev_core.io.semantickitti import KittiSequence, write_predictions
from motionbev_core.poses.kiss_icp import KissIcpOdometry
from motionbev_core.scan import Result
from motionbev_core.segmenter import Segmenter


def segment_sequence(seq: KittiSequence, segmenter: Segmenter, pred_root: Path | None = None,
                     confusion: MosConfusion | None = None,
                     on_frame: Callable[[int, int], None] | None = None,
                     kiss_icp: bool = False) -> dict[str, list[float]]:
    """Push every frame, flush, write/score each result; return ms per stage per frame.

    Results come back in input order, so a FIFO pairs each with its frame's name and labels.
    ``kiss_icp``: poses from KISS-ICP on the scans (the node's ``pose_source: kiss_icp``)
    instead of the sequence's poses.txt.
    """
    stage_ms: dict[str, list[float]] = {}
    pending: deque[tuple[str, np.ndarray | None]] = deque()

    def consume(results: list[Result]) -> None:
        for result in results:
            name, labels = pending.popleft()
            if pred_root is not None:
                write_predictions(pred_root, seq.name, name, result.label)
            if confusion is not None and labels is not None:
                confusion.add(labels, result.label, result.scan.xyz, where=f"{seq.name}/{name}")
            for stage, ms in result.timings_ms.items():
                stage_ms.setdefault(stage, []).append(ms)

    odom = KissIcpOdometry() if kiss_icp else None
    for frame in seq:
        pending.append((frame.name, frame.labels))
        scan = frame.to_scan()
        if odom is not None:
            scan.pose = odom.register(scan.xyz[scan.finite])
        consume(segmenter.push(scan))
        if on_frame is not None:
            on_frame(frame.index + 1, len(seq))
    consume(segmenter.flush())
    return stage_ms
