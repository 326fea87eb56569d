"""Offline bag -> bag segmentation (``motionbev bag``): the same Segmenter as the live node.

The output is a new rosbag2 that holds every input message (rosbag2 input: byte-identical, same
topic, type, serialization, QoS and bag time; ROS 1 input: the same content converted to ROS 2
CDR, see ``datasets.rosbag``) plus, per labelled scan:

- ``/mos/labeled``: every input point in input order with all input fields + ``label`` (uint8)
  + ``moving_prob`` (float32, NaN where unknown) + ``rgb`` (label colour, see ``outputs``);
- ``/mos/moving`` and ``/mos/static``: the input fields of the moving / static points
  (static optionally includes the finite points outside the grid);
- ``/mos/odometry`` (with KISS-ICP only): the pose used for the scan.

A bag that already has these topics (a segmented bag segmented again) loses its old ones: they
are replaced by this run's, with a warning. Input clouds with ``label`` / ``moving_prob`` fields
are labelled again, the old fields replaced (``outputs.without_output_fields``).

Each is stamped with the scan's own header stamp, as bag time and header. Poses come from an
odometry topic (nav_msgs/Odometry or geometry_msgs/PoseStamped, interpolated at the cloud stamp
by :class:`PoseInterpolator`; the odometry child frame is moved to the cloud frame with
``/tf_static`` when the two differ) or from in-process KISS-ICP (deskewed with the per-point time
field when there is one). Scans go through the core's :class:`~motionbev_core.stream.StreamRunner`
as in the node: a frame that cannot be decoded, has no valid point or has no pose is counted,
never fatal, and a stamp going back or jumping restarts the motion window and KISS-ICP.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import BagError, PoseError
from motionbev_core.io.bag_messages import (
    ODOMETRY,
    POINTCLOUD2,
    TopicSpec,
    jazzy_typestore,
    odometry_msg,
)
from motionbev_core.io.bag_reader import BagMessage, BagReader
from motionbev_core.io.bag_writer import (
    BagWriter,
    check_output_path,
    copy_connections,
    uncopyable_warning,
)
from motionbev_core.io.cloud_kernels import warm_up as warm_up_decoder
from motionbev_core.io.pointcloud2 import rosbags_factory, to_scan
from motionbev_core.outputs import MOS_ODOM_TOPIC, MOS_TOPICS, result_clouds
from motionbev_core.poses.interpolate import PoseInterpolator
from motionbev_core.poses.source import KissIcpPoses, OdometryPoses, PoseSource
from motionbev_core.scan import LABEL_MOVING, LABEL_UNKNOWN, Result, Scan, check_pose
from motionbev_core.segmenter import Segmenter
from motionbev_core.stream import BAD_INPUT, EMPTY_SCAN, NO_POSE, StreamEvent, StreamRunner
from motionbev_core.transforms import pose_from_odometry_fields

KISS_ODOM_FRAME = "odom"
POSE_TYPES = (ODOMETRY, "geometry_msgs/msg/PoseStamped")
TF_STATIC_TOPIC = "/tf_static"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
# Offline, every pose is read up front: nothing is trimmed, no clock restart is assumed.
_KEEP_ALL_S = 1e9

Progress = Callable[[int, int], None]


@dataclass
class BagSummary:
    """What a run did; ``stage_ms`` holds one value per frame (or result) per stage."""

    input: Path
    output: Path
    kind: str = ""
    cloud_topic: str = ""
    pose_source: str = ""
    model: str = ""
    mode: str = ""
    frames_in: int = 0
    frames_out: int = 0
    dropped_no_pose: int = 0
    failed: int = 0
    points: int = 0
    moving: int = 0
    unknown: int = 0
    messages_copied: int = 0
    segmenter_resets: int = 0
    bad_intensity: int = 0   # points with a NaN / Inf intensity (fed to the network as 0)
    gate_rejected: int = 0   # points the motion-evidence gate turned from moving to static
    partial_windows: int = 0  # frames labelled with channels from partial windows (Result)
    replaced_topics: tuple[str, ...] = ()  # input topics named like our outputs: not copied
    wall_s: float = 0.0
    stage_ms: dict[str, list[float]] = field(default_factory=dict)
    reasons: Counter[str] = field(default_factory=Counter)
    warnings: list[str] = field(default_factory=list)

    @property
    def moving_pct(self) -> float:
        return 100.0 * self.moving / self.points if self.points else 0.0

    @property
    def unknown_pct(self) -> float:
        return 100.0 * self.unknown / self.points if self.points else 0.0

    def add_time(self, stage: str, ms: float) -> None:
        self.stage_ms.setdefault(stage, []).append(ms)

    def count_problem(self, event: StreamEvent) -> None:
        """Count a frame that produced no output; keep its reason (numbers stripped)."""
        if event.kind not in _REASONS:
            return  # a restart: counted by the Segmenter (segmenter_resets)
        if event.kind == NO_POSE:
            self.dropped_no_pose += 1
        else:
            self.failed += 1
        why = event.text if event.error is None else str(event.error)
        self.reasons[f"{_REASONS[event.kind]}: {_generic(why)}"] += 1


_REASONS = {NO_POSE: "no pose", BAD_INPUT: "bad cloud", EMPTY_SCAN: "empty cloud"}


def _generic(text: str) -> str:
    """The message with digits collapsed, so that per-frame numbers do not split the counts."""
    words = ["#" if any(c.isdigit() for c in w) and not w.isalpha() else w for w in text.split()]
    return " ".join(words)


# ---------------------------------------------------------------- topic selection


def _select(reader: BagReader, candidates: list[str], topic: str | None, what: str,
            option: str, none_found: str) -> str:
    """``topic`` if it is a candidate, else the only candidate; BagError listing them."""
    if topic is not None:
        if topic not in candidates:
            raise BagError(f"{reader.path}: no {what} topic {topic!r}; candidates: "
                           f"{_listing(candidates)}")
        return topic
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise BagError(f"{reader.path}: {none_found}")
    raise BagError(f"{reader.path}: {len(candidates)} {what} topics, pick one with {option}: "
                   f"{_listing(candidates)}")


def select_cloud_topic(reader: BagReader, topic: str | None) -> str:
    """The PointCloud2 topic to segment: ``topic`` if given (one of ours too: a segmented
    bag's ``/mos/labeled``), else the only one in the bag that is not one of our outputs."""
    candidates = [t for t in reader.topics_of_type(POINTCLOUD2)
                  if topic is not None or t not in MOS_TOPICS.values()]
    topics = _listing(list(dict.fromkeys(t.topic for t in reader.topics)))
    return _select(reader, candidates, topic, "PointCloud2", "--topic",
                   f"no sensor_msgs/msg/PointCloud2 topic in the bag (topics: {topics})")


def select_pose_topic(reader: BagReader, topic: str | None) -> str:
    """The odometry topic: ``topic`` if given, else the only Odometry/PoseStamped topic."""
    candidates = [t for name in POSE_TYPES for t in reader.topics_of_type(name)]
    return _select(reader, candidates, topic, "odometry", "--odom-topic",
                   "no pose source: the bag has no nav_msgs/msg/Odometry topic; pass "
                   "--odom-topic TOPIC or --kiss-icp")


def _listing(names: list[str]) -> str:
    return ", ".join(names) if names else "none"


# ---------------------------------------------------------------- pose sources


def static_transforms(reader: BagReader) -> dict[str, list[tuple[str, np.ndarray]]]:
    """Edges of the /tf_static tree in both directions: frame -> [(other, T_frame_other)]."""
    edges: dict[str, list[tuple[str, np.ndarray]]] = {}
    if TF_STATIC_TOPIC not in reader.topics_of_type(TF_MESSAGE):
        return edges
    for msg in reader.messages([TF_STATIC_TOPIC]):
        for tf in reader.deserialize(msg.data, TF_MESSAGE).transforms:
            t, q = tf.transform.translation, tf.transform.rotation
            try:
                pose = pose_from_odometry_fields((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))
            except PoseError:
                continue
            parent, child = _frame(tf.header.frame_id), _frame(tf.child_frame_id)
            edges.setdefault(parent, []).append((child, pose))
            edges.setdefault(child, []).append((parent, np.linalg.inv(pose)))
    return edges


def chain_transform(edges: dict[str, list[tuple[str, np.ndarray]]], target: str,
                    source: str) -> np.ndarray | None:
    """T_target_source through the static tree (breadth first), None when not connected."""
    target, source = _frame(target), _frame(source)
    found = {target: np.eye(4)}
    queue = deque([target])
    while queue:
        frame = queue.popleft()
        if frame == source:
            return found[frame]
        for other, t_frame_other in edges.get(frame, []):
            if other not in found:
                found[other] = found[frame] @ t_frame_other
                queue.append(other)
    return None


def _frame(name: str) -> str:
    return str(name).lstrip("/")


class BagOdometryPoses(OdometryPoses):
    """The poses of an odometry topic, all read up front, interpolated at each cloud stamp; the
    odometry child frame is moved to the cloud frame through /tf_static."""

    def __init__(self, reader: BagReader, topic: str, summary: BagSummary,
                 tolerance_s: float, max_gap_s: float) -> None:
        super().__init__(PoseInterpolator(max_age_s=_KEEP_ALL_S, max_gap_s=max_gap_s,
                                          tolerance_s=tolerance_s, max_backwards_s=_KEEP_ALL_S),
                         name=f"odometry {topic}")
        self.summary = summary
        self._edges = static_transforms(reader)
        self._child = ""
        rejected = 0
        for msg in reader.messages([topic]):
            odom = reader.deserialize(msg.data, msg.source.msgtype)
            try:
                self.add_msg(odom)
            except PoseError:
                rejected += 1
                continue
            self._child = self._child or _frame(getattr(odom, "child_frame_id", ""))
        if rejected:
            summary.warnings.append(f"{rejected} odometry messages on {topic} had an invalid pose "
                                    "and were ignored")
        if not len(self.interpolator):
            raise BagError(f"{reader.path}: odometry topic {topic} has no valid pose")
        self._extrinsic_for: str | None = None

    def pose(self, scan: Scan) -> np.ndarray:
        if self._extrinsic_for != scan.frame_id:
            self._extrinsic_for = scan.frame_id
            self.interpolator.base_to_sensor = self._extrinsic(_frame(scan.frame_id))
        return super().pose(scan)

    def _extrinsic(self, sensor: str) -> np.ndarray | None:
        """T_child_sensor from /tf_static when the odometry child is not the cloud frame."""
        if not self._child or not sensor or self._child == sensor:
            return None
        chain = chain_transform(self._edges, self._child, sensor)
        if chain is None:
            self.summary.warnings.append(
                f"odometry child frame {self._child!r} is not the cloud frame {sensor!r} and "
                "/tf_static does not connect them: the odometry pose is used as the sensor pose")
            return None
        return check_pose(chain)


# ---------------------------------------------------------------- the job


@dataclass
class BagSegmentJob:
    """Segment one PointCloud2 topic of ``input`` into a new rosbag2 ``output``."""

    input: Path
    output: Path
    cfg: MotionBEVConfig = field(default_factory=MotionBEVConfig)
    model_path: Path | str | None = None
    topic: str | None = None
    odom_topic: str | None = None
    kiss_icp: bool = False
    storage: str = "mcap"
    overwrite: bool = False
    static_includes_out_of_range: bool = True
    pose_tolerance_s: float = 0.02
    pose_max_gap_s: float = 0.5

    def __post_init__(self) -> None:
        self.input, self.output = Path(self.input), Path(self.output)
        if self.kiss_icp and self.odom_topic:
            raise BagError("choose one pose source: --odom-topic or --kiss-icp, not both")

    def run(self, progress: Progress | None = None) -> BagSummary:
        """Read, segment and write; ``progress(frames_done, frames_total)`` per cloud."""
        start = time.perf_counter()
        check_output_path(self.output, self.overwrite, inputs=[self.input])
        summary = BagSummary(self.input, self.output, mode=self.cfg.motion.mode)
        with BagReader(self.input) as reader:
            summary.kind = reader.kind
            summary.cloud_topic = select_cloud_topic(reader, self.topic)
            summary.replaced_topics = tuple(sorted({t.topic for t in reader.topics}
                                                   & self._output_topics()))
            if summary.replaced_topics:  # a segmented bag segmented again
                summary.warnings.append(f"{', '.join(summary.replaced_topics)} of the input "
                                        "are replaced by this run's output (not copied)")
            if warning := uncopyable_warning(reader):
                summary.warnings.append(warning)
            poses = self._pose_source(reader, summary)
            summary.pose_source = poses.name
            segmenter = Segmenter(self.cfg, self.model_path)
            segmenter.warmup()   # compile before any output exists (a Ctrl-C then leaves none)
            warm_up_decoder()
            summary.model = segmenter.model_name
            with BagWriter(self.output, self.storage, self.overwrite,
                           custom_data=self._custom_data(summary)) as writer:
                _Run(self, reader, writer, segmenter, poses, summary, progress).all()
            summary.segmenter_resets = segmenter.resets
            summary.bad_intensity = segmenter.bad_intensity
            summary.gate_rejected = segmenter.gate_rejected
        summary.wall_s = time.perf_counter() - start
        return summary

    def _output_topics(self) -> set[str]:
        return set(MOS_TOPICS.values()) | ({MOS_ODOM_TOPIC} if self.kiss_icp else set())

    def _pose_source(self, reader: BagReader, summary: BagSummary) -> PoseSource:
        if self.kiss_icp:
            return KissIcpPoses(self.cfg.model.num_threads)
        topic = select_pose_topic(reader, self.odom_topic)
        return BagOdometryPoses(reader, topic, summary, self.pose_tolerance_s,
                                self.pose_max_gap_s)

    def _custom_data(self, summary: BagSummary) -> dict[str, str]:
        return {"motionbev.cloud_topic": summary.cloud_topic, "motionbev.model": summary.model,
                "motionbev.mode": summary.mode, "motionbev.pose_source": summary.pose_source}


class _Run:
    """One pass over the bag: copy every message, segment the clouds, write the results."""

    def __init__(self, job: BagSegmentJob, reader: BagReader, writer: BagWriter,
                 segmenter: Segmenter, poses: PoseSource, summary: BagSummary,
                 progress: Progress | None) -> None:
        self.job, self.reader, self.writer = job, reader, writer
        self.summary = summary
        self.progress = progress
        self.stream = StreamRunner(segmenter, poses, self._decode, summary.count_problem)
        self.store = jazzy_typestore()
        self.factory = rosbags_factory(self.store)
        self.copies = copy_connections(reader, writer, skip=summary.replaced_topics)
        self.mos = {key: writer.connection(TopicSpec.from_typestore(topic, POINTCLOUD2,
                                                                    self.store))
                    for key, topic in MOS_TOPICS.items()}
        self.odom = (writer.connection(TopicSpec.from_typestore(MOS_ODOM_TOPIC, ODOMETRY,
                                                                self.store))
                     if job.kiss_icp else None)
        self.total = reader.message_count(summary.cloud_topic)

    def all(self) -> None:
        for msg in self.reader.messages():
            out = self.copies.get(msg.source.conn_id)
            if out is not None:
                self.writer.write(out, msg.timestamp, msg.data)
                self.summary.messages_copied += 1
            if msg.source.topic == self.summary.cloud_topic:
                self._frame(msg)
                if self.progress is not None:
                    self.progress(self.summary.frames_in, self.total)
        self._write(self.stream.flush())

    def _decode(self, msg: BagMessage) -> Scan:
        return to_scan(self.reader.deserialize(msg.data, POINTCLOUD2))

    def _frame(self, msg: BagMessage) -> None:
        self.summary.frames_in += 1
        step = self.stream.push(msg)
        scan = step.scan
        if self.odom is not None and scan is not None and scan.pose is not None:
            odom = odometry_msg(self.store, scan.stamp_ns, scan.pose, KISS_ODOM_FRAME,
                                scan.frame_id)
            self.writer.write(self.odom, scan.stamp_ns, self.store.serialize_cdr(odom, ODOMETRY))
        self._write(step.results)

    def _write(self, results: list[Result]) -> None:
        summary = self.summary
        for result in results:
            t0 = time.perf_counter()
            clouds = result_clouds(result, self.factory, self.job.static_includes_out_of_range)
            data = {key: self.store.serialize_cdr(msg, POINTCLOUD2) for key, msg in clouds.items()}
            t1 = time.perf_counter()
            stamp = result.scan.stamp_ns
            for key, raw in data.items():
                self.writer.write(self.mos[key], stamp, raw)
            t2 = time.perf_counter()
            for stage, ms in result.timings_ms.items():
                if stage != "total":
                    summary.add_time(stage, ms)
            summary.add_time("encode", (t1 - t0) * 1e3)
            summary.add_time("write", (t2 - t1) * 1e3)
            summary.frames_out += 1
            summary.partial_windows += not result.motion_complete
            summary.points += len(result.label)
            summary.moving += int(np.count_nonzero(result.label == LABEL_MOVING))
            summary.unknown += int(np.count_nonzero(result.label == LABEL_UNKNOWN))
