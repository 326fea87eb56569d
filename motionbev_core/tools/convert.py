"""Converters to rosbag2: any readable bag (ROS 1 ``.bag``, ROS1-profile MCAP, rosbag2), and a
SemanticKITTI sequence folder.

``convert_bag`` goes through :class:`~motionbev_core.io.bag_reader.BagReader`, so every input
kind takes the same path. (rosbags' own ``rosbags-convert`` handles ROS 1 ``.bag`` files but
refuses ROS1-profile MCAP, which is why it is not wrapped.)

``recover_mcap`` saves what a killed writer (``motionbev record`` after SIGKILL, say) left in
its hidden ``.OUT.tmp-*/OUT/OUT.mcap``: every complete chunk, read in file order; the
incomplete tail is dropped.

``kitti_to_bag`` writes ``/points`` (sensor_msgs/PointCloud2, frame ``velodyne``, fields x y z
intensity float32) and ``/odom`` (nav_msgs/Odometry, frame ``odom``, child ``velodyne``, the
LiDAR pose relative to the first scan from poses.txt + calib.txt). KITTI's times.txt counts
seconds from the start of the sequence, so :data:`KITTI_EPOCH_NS` is added: stamps are never
zero, and header stamp and bag time are equal.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Connection
from rosbags.typesys.store import Typestore
from zstandard import ZstdError

from motionbev_core.errors import BagError
from motionbev_core.io.bag_messages import (
    ODOMETRY,
    POINTCLOUD2,
    TopicSpec,
    header_msg,
    jazzy_typestore,
    odometry_msg,
)
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.bag_writer import (
    BagWriter,
    check_output_path,
    copy_connections,
    uncopyable_warning,
)
from motionbev_core.io.pointcloud2 import encode, rosbags_factory
from motionbev_core.io.semantickitti import KittiSequence

# 2011-10-03 00:00:00 UTC, the day KITTI odometry sequences 00-02 were recorded.
KITTI_EPOCH_NS = 1_317_600_000 * 1_000_000_000
KITTI_CLOUD_TOPIC = "/points"
KITTI_ODOM_TOPIC = "/odom"
KITTI_LIDAR_FRAME = "velodyne"
KITTI_ODOM_FRAME = "odom"
KITTI_DTYPE = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": ["<f4"] * 4})

Progress = Callable[[int, int], None]


@dataclass
class ConvertSummary:
    """What a conversion wrote: messages per topic."""

    source: Path
    output: Path
    kind: str
    messages: Counter[str] = field(default_factory=Counter)
    warning: str | None = None

    @property
    def total(self) -> int:
        return sum(self.messages.values())


def convert_bag(src: Path | str, dst: Path | str, storage: str = "mcap",
                overwrite: bool = False, progress: Progress | None = None) -> ConvertSummary:
    """Copy every message of ``src`` into a new rosbag2 ``dst`` as ROS 2 CDR.

    rosbag2 input is copied byte for byte; ROS 1 input is converted (see ``datasets.rosbag``).
    Bag times are kept. ``progress(done, total)`` is called per message.
    """
    src, dst = Path(src), Path(dst)
    check_output_path(dst, overwrite, inputs=[src])
    with BagReader(src) as reader:
        summary = ConvertSummary(src, dst, reader.kind)
        total = sum(t.msgcount for t in reader.topics if t.spec is not None)
        with BagWriter(dst, storage, overwrite,
                       custom_data={"motionbev.converted_from": reader.kind}) as writer:
            out = copy_connections(reader, writer)
            for msg in reader.messages():
                if msg.source.conn_id not in out:
                    continue
                writer.write(out[msg.source.conn_id], msg.timestamp, msg.data)
                summary.messages[msg.source.topic] += 1
                if progress is not None:
                    progress(summary.total, total)
        summary.warning = uncopyable_warning(reader)
    return summary


def recover_mcap(src: Path | str, dst: Path | str, storage: str = "mcap",
                 overwrite: bool = False, progress: Progress | None = None) -> ConvertSummary:
    """Copy the complete messages of a ROS 2 MCAP file that was never closed into ``dst``.

    The file is read as a stream (no summary or footer needed) until its first incomplete or
    damaged record. ``progress(done, 0)`` is called per message (the total is unknown).
    """
    src, dst = Path(src), Path(dst)
    check_output_path(dst, overwrite, inputs=[src])
    summary = ConvertSummary(src, dst, "mcap (recovered)")
    store = jazzy_typestore()
    schemas: dict[int, Schema] = {}
    conns: dict[int, Connection] = {}
    channel_topics: dict[int, str] = {}
    try:
        stream = src.open("rb")
    except OSError as exc:
        raise BagError(f"{src}: cannot open: {exc}") from exc
    with stream, BagWriter(dst, storage, overwrite,
                           custom_data={"motionbev.recovered_from": src.name}) as writer:
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    conns[record.id] = writer.connection(_recovered_spec(record, schemas, store))
                    channel_topics[record.id] = record.topic
                elif isinstance(record, Message) and record.channel_id in conns:
                    writer.write(conns[record.channel_id], record.log_time, record.data)
                    summary.messages[channel_topics[record.channel_id]] += 1
                    if progress is not None:
                        progress(summary.total, 0)
        except (McapError, EOFError, ZstdError, RuntimeError, ValueError) as exc:
            summary.warning = ("the file ends in an incomplete or damaged record "
                               f"({str(exc) or type(exc).__name__}); everything before it was "
                               "recovered")
        if not conns:
            raise BagError(f"{src}: no complete MCAP channel record: nothing to recover")
    return summary


def _recovered_spec(channel: Channel, schemas: dict[int, Schema], store: Typestore) -> TopicSpec:
    schema = schemas.get(channel.schema_id)
    if channel.message_encoding != "cdr" or schema is None:
        raise BagError(f"channel {channel.topic} is not ROS 2 CDR with a schema; only ROS 2 MCAP "
                       "files can be recovered")
    if schema.name in store.fielddefs:
        return TopicSpec.from_typestore(channel.topic, schema.name, store)
    return TopicSpec(channel.topic, schema.name, schema.data.decode(), "")


def kitti_to_bag(seq_dir: Path | str, dst: Path | str, storage: str = "mcap",
                 overwrite: bool = False, progress: Progress | None = None,
                 epoch_ns: int = KITTI_EPOCH_NS) -> ConvertSummary:
    """Write a SemanticKITTI sequence folder as a rosbag2 with ``/points`` and ``/odom``."""
    dst = Path(dst)
    check_output_path(dst, overwrite, inputs=[Path(seq_dir)])
    seq = KittiSequence(seq_dir)
    summary = ConvertSummary(Path(seq_dir), dst, "semantickitti")
    store = jazzy_typestore()
    factory = rosbags_factory(store)
    with BagWriter(dst, storage, overwrite,
                   custom_data={"motionbev.converted_from": "semantickitti",
                                "motionbev.epoch_ns": str(epoch_ns)}) as writer:
        clouds = writer.connection(TopicSpec.from_typestore(KITTI_CLOUD_TOPIC, POINTCLOUD2, store))
        odom = writer.connection(TopicSpec.from_typestore(KITTI_ODOM_TOPIC, ODOMETRY, store))
        for frame in seq:
            stamp = epoch_ns + frame.stamp_ns
            records = np.ascontiguousarray(frame.points, dtype="<f4").view(KITTI_DTYPE)[:, 0]
            cloud = encode(records, {}, header_msg(store, stamp, KITTI_LIDAR_FRAME), factory)
            writer.write(clouds, stamp, store.serialize_cdr(cloud, POINTCLOUD2))
            pose = odometry_msg(store, stamp, frame.pose, KITTI_ODOM_FRAME, KITTI_LIDAR_FRAME)
            writer.write(odom, stamp, store.serialize_cdr(pose, ODOMETRY))
            summary.messages[KITTI_CLOUD_TOPIC] += 1
            summary.messages[KITTI_ODOM_TOPIC] += 1
            if progress is not None:
                progress(frame.index + 1, len(seq))
    return summary
