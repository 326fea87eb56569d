"""``motionbev render``: a bird's-eye view of one labelled frame, from a bag or a sequence.

- A bag: a labeled-cloud topic (``/mos/labeled`` of ``motionbev bag``, ``/motionbev/labeled``
  recorded from the node): every input point with its ``label`` field (0 static, 1 moving,
  255 unknown). Ground truth, when given a SemanticKITTI sequence (the one the bag was
  converted from with ``kitti_to_bag``), is the frame whose stamp, plus the conversion's
  epoch, equals the cloud's header stamp.
- A SemanticKITTI sequence plus a predictions root (benchmark layout), ground truth from the
  sequence's ``labels/`` when present.

With ground truth, points are drawn TP red / FP orange / FN blue, else static grey / moving red.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionbev_core.errors import CloudFormatError, DatasetError
from motionbev_core.io.bag_messages import POINTCLOUD2
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.pointcloud2 import decode
from motionbev_core.io.semantickitti import MOS_MOVING, KittiSequence, mos_classes, read_predictions
from motionbev_core.render import render_labels
from motionbev_core.scan import LABEL_MOVING
from motionbev_core.stamps import stamp_to_ns
from motionbev_core.tools.convert import KITTI_EPOCH_NS

LABELED_SUFFIX = "/labeled"


@dataclass
class LabeledFrame:
    """One labelled scan: xyz (NaN where invalid), labels, optional GT moving mask."""

    index: int
    stamp_ns: int
    xyz: np.ndarray
    label: np.ndarray
    gt_moving: np.ndarray | None = None

    @property
    def moving(self) -> int:
        return int(np.count_nonzero(self.label == LABEL_MOVING))


def labeled_topic(reader: BagReader, topic: str | None) -> str:
    """``topic``, or the bag's only PointCloud2 topic whose name ends in ``/labeled``."""
    clouds = reader.topics_of_type(POINTCLOUD2)
    if topic is not None:
        if topic not in clouds:
            raise DatasetError(f"{reader.path}: no PointCloud2 topic {topic!r}; PointCloud2 "
                               f"topics: {', '.join(clouds) or 'none'}")
        return topic
    labeled = [t for t in clouds if t.endswith(LABELED_SUFFIX)]
    if len(labeled) != 1:
        raise DatasetError(f"{reader.path}: {len(labeled)} labeled-cloud topics "
                           f"({', '.join(labeled) or 'none'}); pick one with --topic")
    return labeled[0]


def labeled_frames(reader: BagReader, topic: str) -> Iterator[LabeledFrame]:
    """The labelled clouds of ``topic`` in bag order."""
    for index, msg in enumerate(reader.messages([topic])):
        yield _labeled(reader, topic, index, msg.data)


def _labeled(reader: BagReader, topic: str, index: int, data: bytes | memoryview
             ) -> LabeledFrame:
    cloud = reader.deserialize(data, POINTCLOUD2)
    decoded = decode(cloud)
    if "label" not in (decoded.records.dtype.names or ()):
        raise CloudFormatError(f"{topic} has no 'label' field: not a labeled cloud")
    xyz = decoded.xyz
    xyz[~decoded.valid] = np.nan
    return LabeledFrame(index, stamp_to_ns(cloud.header.stamp), xyz,
                        np.asarray(decoded.records["label"], dtype=np.uint8))


def gt_frame_index(seq: KittiSequence, stamp_ns: int, epoch_ns: int = KITTI_EPOCH_NS) -> int:
    """The sequence frame that ``kitti_to_bag`` stamped ``stamp_ns``."""
    hits = np.flatnonzero(seq.stamps_ns + epoch_ns == stamp_ns)
    if not len(hits):
        raise DatasetError(f"{seq.seq_dir}: no frame at stamp {stamp_ns} ns (epoch "
                           f"{epoch_ns} ns): not the sequence this bag was made from?")
    return int(hits[0])


def gt_moving(seq: KittiSequence, index: int, n_points: int) -> np.ndarray | None:
    """GT moving mask of frame ``index`` (None without labels); DatasetError on a size
    mismatch."""
    frame = seq.frame(index)
    if frame.labels is None:
        return None
    if len(frame.labels) != n_points:
        raise DatasetError(f"{seq.seq_dir} frame {frame.name}: {len(frame.labels)} labels for "
                           f"{n_points} points in the cloud")
    return mos_classes(frame.labels, where=f"{seq.seq_dir} frame {frame.name}") == MOS_MOVING


def bag_frame(bag: Path | str, frame: int, topic: str | None = None,
              gt_seq: Path | str | None = None) -> LabeledFrame:
    """Frame ``frame`` (message index on the topic; negative counts from the end)."""
    with BagReader(bag) as reader:
        topic = labeled_topic(reader, topic)
        count = reader.message_count(topic)
        index = frame + count if frame < 0 else frame
        if not 0 <= index < count:
            raise DatasetError(f"{bag}: frame {frame} out of range: {topic} has {count} "
                               "messages")
        msg = next(m for i, m in enumerate(reader.messages([topic])) if i == index)
        found = _labeled(reader, topic, index, msg.data)
    if gt_seq is not None:
        seq = KittiSequence(gt_seq)
        found.gt_moving = gt_moving(seq, gt_frame_index(seq, found.stamp_ns), len(found.label))
    return found


def sequence_frame(seq_dir: Path | str, pred_root: Path | str, frame: int) -> LabeledFrame:
    """Frame ``frame`` of a sequence with its predictions (and GT when labelled)."""
    seq = KittiSequence(seq_dir)
    index = frame + len(seq) if frame < 0 else frame
    if not 0 <= index < len(seq):
        raise DatasetError(f"{seq_dir}: frame {frame} out of range: {len(seq)} scans")
    scan = seq.frame(index)
    label = read_predictions(pred_root, seq.name, scan.name)
    if len(label) != len(scan.points):
        raise DatasetError(f"{pred_root}: {len(label)} predictions for {len(scan.points)} "
                           f"points in frame {scan.name}")
    result = LabeledFrame(index, int(seq.stamps_ns[index]), scan.points[:, :3].copy(), label)
    result.gt_moving = gt_moving(seq, index, len(label))
    return result


def render_frame(frame: LabeledFrame, out: Path | str, title: str, extent: float = 50.0
                 ) -> Path:
    """Draw ``frame`` with :func:`render.render_labels`."""
    return render_labels(frame.xyz, frame.label, out, gt_moving=frame.gt_moving, extent=extent,
                         title=title)


def is_sequence(path: Path) -> bool:
    return path.is_dir() and (path / "velodyne").is_dir()
