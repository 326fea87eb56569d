"""Converters to rosbag2: any readable bag (ROS 1 ``.bag``, ROS1-profile MCAP, rosbag2), and a
SemanticKITTI sequence folder.

``convert_bag`` goes through :class:`~motionbev_core.io.bag_reader.BagReader`, so every input
kind takes the same path. (rosbags' own ``rosbags-convert`` handles ROS 1 ``.bag`` files but
refuses ROS1-profile MCAP, which is why it is not wrapped.)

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
