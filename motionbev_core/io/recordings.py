"""Readers for the real LiDAR recordings of ``shared/data`` (sources and licences: each folder's
README). Never train or select models on them: they are the reality check.

Every reader returns a :class:`Recording`: its scans as pipeline :class:`Scan` objects (sensor
frame, stamp, intensity, per-point ``time``), and in ``Scan.fields`` one record per point with
``x y z intensity ring time`` (``ring`` is the beam index; for KITTI, which stores no ring, it is
counted from the azimuth wrap-arounds of the scan order). Raw SemanticKITTI labels come where
they exist, the recording's own poses in ``Scan.pose`` (relative to the first scan) where it
has them. Points without a return are not points: the packet decoders leave them out.

| name | reader | sensor | scans | labels | poses |
|---|---|---|---|---|---|
| ``kitti-00`` | :func:`read_kitti_sequence` | HDL-64E | 10 | none | KITTI GT |
| ``kitti-single`` | :func:`read_kitti_sequence` | HDL-64E | 1 | SemanticKITTI | none |
| ``ouster-os1-128`` | :func:`read_ouster_pcap` | OS-1-128 | 3 | none | 3 (KITTI format) |
| ``velodyne-vlp16`` | :func:`read_velodyne_bag` | VLP-16 (dual return) | 4 | none | none |
| ``velodyne-vls128`` | :func:`read_velodyne_bag` | VLS-128 | 4 (1st partial) | none | none |
| ``ouster-os1-64-mcap`` | :func:`read_pointcloud2_bag` | OS1-64 | 2 | none | none |
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motionbev_core.errors import DatasetError
from motionbev_core.io.bag_messages import POINTCLOUD2, jazzy_typestore
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.pointcloud2 import to_scan
from motionbev_core.io.semantickitti import (
    KittiSequence,
    read_labels,
    read_points,
    read_poses_file,
)
from motionbev_core.scan import Scan

POINT_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"),
                        ("ring", "<u2"), ("time", "<f4")])
VELODYNE_MSGS = {
    "velodyne_msgs/msg/VelodynePacket": "builtin_interfaces/Time stamp\nuint8[1206] data",
    "velodyne_msgs/msg/VelodyneScan":
        "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets",
}


@dataclass
class Recording:
    """The scans of one real recording, in order."""

    name: str
    sensor: str                           # the closest sensor preset of motionbev_core/sensors
    scans: list[Scan]
    labels: list[np.ndarray | None]       # raw SemanticKITTI uint32 [N] per scan, or None
    description: str = ""
    intensity_scale: float | None = 1.0   # the intensity's full scale (None: no fixed scale)

    @property
    def has_poses(self) -> bool:
        return all(s.pose is not None for s in self.scans)

    @property
    def has_labels(self) -> bool:
        return any(lab is not None for lab in self.labels)


def point_records(xyz: np.ndarray, intensity: np.ndarray, ring: np.ndarray,
                  time: np.ndarray | None) -> np.ndarray:
    """The ``POINT_DTYPE`` records of N points (time 0 when unknown)."""
    out = np.empty(len(xyz), dtype=POINT_DTYPE)
    for i, axis in enumerate("xyz"):
        out[axis] = xyz[:, i]
    out["intensity"], out["ring"] = intensity, ring
    out["time"] = 0.0 if time is None else time
    return out


def _scan(xyz: np.ndarray, intensity: np.ndarray, ring: np.ndarray, time: np.ndarray | None,
          stamp_ns: int, frame_id: str, pose: np.ndarray | None = None) -> Scan:
    xyz = np.ascontiguousarray(xyz, dtype=np.float32)
    return Scan(xyz=xyz, stamp_ns=stamp_ns, frame_id=frame_id, intensity=intensity, pose=pose,
                time=None if time is None else np.asarray(time, dtype=np.float64),
                fields=point_records(xyz, intensity, ring, time))


def azimuth_rings(xyz: np.ndarray, min_points: int = 100) -> np.ndarray:
    """uint16 [N] approximate beam index of a scan stored ring after ring, turning
    counter-clockwise (KITTI ``.bin``): a new ring starts where the azimuth wraps from +pi to -pi,
    at least ``min_points`` after the previous start (noise at the seam is not a new ring)."""
    phi = np.arctan2(xyz[:, 1], xyz[:, 0])
    starts = np.zeros(len(xyz), dtype=np.uint16)
    last = -min_points
    for i in (np.flatnonzero(np.diff(phi) < -np.pi) + 1).tolist():
        if i - last >= min_points:
            starts[i] = 1
            last = i
    return np.cumsum(starts, dtype=np.uint16)


# ---------------------------------------------------------------- readers


def read_kitti_sequence(seq_dir: Path | str, name: str = "kitti", sensor: str = "hdl64",
                        period_s: float = 0.1) -> Recording:
    """A SemanticKITTI-layout folder (``velodyne/`` and optional ``labels/``); with poses.txt and
    calib.txt its poses (LiDAR frame), without them a folder of single frames (no poses)."""
    seq_dir = Path(seq_dir)
    frames: list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None, int]]
    if (seq_dir / "poses.txt").is_file():
        seq = KittiSequence(seq_dir)
        frames = [(f.points, f.labels, f.pose, f.stamp_ns) for f in seq]
    else:
        files = sorted((seq_dir / "velodyne").glob("*.bin"))
        if not files:
            raise DatasetError(f"{seq_dir}: no velodyne/*.bin scans")
        frames = []
        for i, path in enumerate(files):
            points = read_points(path)
            label_path = seq_dir / "labels" / f"{path.stem}.label"
            frame_labels = read_labels(label_path, len(points)) if label_path.is_file() else None
            frames.append((points, frame_labels, None, int(i * period_s * 1e9)))
    scans: list[Scan] = []
    labels: list[np.ndarray | None] = []
    for points, frame_labels, pose, stamp_ns in frames:
        xyz = points[:, :3]   # KITTI stores no per-point time
        scans.append(_scan(xyz, points[:, 3], azimuth_rings(xyz), None, stamp_ns, "velodyne",
                           pose))
        labels.append(frame_labels)
    return Recording(name, sensor, scans, labels, f"SemanticKITTI layout {seq_dir}")


def read_ouster_pcap(pcap: Path | str, meta: Path | str, poses: Path | str | None = None,
                     name: str = "ouster", sensor: str = "os1-128") -> Recording:
    """An Ouster pcap + metadata json, decoded with ouster-sdk; ``poses`` is a KITTI-format
    file with one pose per scan (sensor frame). Intensity is the reflectivity channel."""
    from ouster.sdk import core, open_source

    source = open_source(str(pcap), meta=[str(meta)], index=False)
    info = source.sensor_info[0]
    lut = core.XYZLut(info, use_extrinsics=False)
    pose_list = _relative(read_poses_file(Path(poses))) if poses is not None else None
    scans = []
    for i, frames in enumerate(source):
        frame = frames[0]
        if frame is None:
            raise DatasetError(f"{pcap}: scan {i} is empty")
        rng = frame.field(core.ChanField.RANGE)
        valid = rng > 0
        xyz = lut(rng)[valid]
        stamps = frame.timestamp.astype(np.int64)          # ns, one per column
        live = stamps[stamps > 0]
        if not len(live):
            raise DatasetError(f"{pcap}: scan {i} has no column timestamps")
        start = int(live.min())
        column_time = (stamps - start) * 1e-9
        ring = np.broadcast_to(np.arange(frame.h, dtype=np.uint16)[:, None], rng.shape)[valid]
        time = np.broadcast_to(column_time[None, :], rng.shape)[valid]
        intensity = frame.field(core.ChanField.REFLECTIVITY)[valid].astype(np.float32)
        pose = None
        if pose_list is not None:
            if i >= len(pose_list):
                raise DatasetError(f"{poses}: {len(pose_list)} poses for more scans")
            pose = pose_list[i]
        scans.append(_scan(xyz, intensity, ring, time, start, "os_sensor", pose))
    source.close()
    if pose_list is not None and len(pose_list) != len(scans):
        raise DatasetError(f"{poses}: {len(pose_list)} poses for {len(scans)} scans")
    return Recording(name, sensor, scans, [None] * len(scans), f"Ouster pcap {Path(pcap).name}",
                     intensity_scale=255.0)


def read_velodyne_bag(bag_dir: Path | str, model: str, name: str = "velodyne",
                      sensor: str = "vlp16") -> Recording:
    """A rosbag2 (sqlite3) folder of raw ``velodyne_msgs/VelodyneScan`` packets, decoded with
    velodyne-decoder (``model``: a ``velodyne_decoder.Model`` name such as ``VLP16``).

    The ``messages`` table is read directly: these bags' metadata leave the serialization format
    empty, which rosbags refuses. The stamp is the scan's first point."""
    import velodyne_decoder as vd
    from rosbags.typesys import get_types_from_msg

    bag_dir = Path(bag_dir)
    files = sorted(bag_dir.glob("*.db3"))
    if not files:
        raise DatasetError(f"{bag_dir}: no .db3 file")
    store = jazzy_typestore()
    for msgtype, text in VELODYNE_MSGS.items():
        store.register(get_types_from_msg(text, msgtype))
    try:
        decoder = vd.ScanDecoder(vd.Config(model=getattr(vd.Model, model)))
    except AttributeError:
        raise DatasetError(f"unknown Velodyne model {model!r}") from None
    scans = []
    for raw in _sqlite_messages(files[0], "velodyne_msgs/msg/VelodyneScan"):
        msg: Any = store.deserialize_cdr(raw, "velodyne_msgs/msg/VelodyneScan")
        packets = vd.PacketVector([vd.VelodynePacket(p.stamp.sec + p.stamp.nanosec * 1e-9, p.data)
                                   for p in msg.packets])
        stamp, cloud = decoder.decode(packets)
        f = vd.PointField
        rel = cloud[:, f.time].astype(np.float64)
        start = float(rel.min()) if len(rel) else 0.0
        scans.append(_scan(cloud[:, :3], cloud[:, f.intensity], cloud[:, f.ring].astype(np.uint16),
                           rel - start, int(round((stamp.host + start) * 1e9)),
                           str(msg.header.frame_id)))
    if not scans:
        raise DatasetError(f"{bag_dir}: no VelodyneScan messages")
    return Recording(name, sensor, scans, [None] * len(scans), f"Velodyne {model} packets",
                     intensity_scale=255.0)


def _sqlite_messages(db3: Path, msgtype: str) -> list[bytes]:
    """The CDR payloads of every ``msgtype`` message of a rosbag2 sqlite3 file, in time order."""
    con = sqlite3.connect(f"file:{db3}?mode=ro", uri=True)
    try:
        return [bytes(row[0]) for row in con.execute(
            "SELECT m.data FROM messages m JOIN topics t ON m.topic_id = t.id "
            "WHERE t.type = ? ORDER BY m.timestamp", (msgtype,))]
    except sqlite3.Error as exc:
        raise DatasetError(f"{db3}: cannot read messages: {exc}") from None
    finally:
        con.close()


def read_pointcloud2_bag(path: Path | str, topic: str | None = None, name: str = "bag",
                         sensor: str = "os1-128", intensity_scale: float | None = None
                         ) -> Recording:
    """The PointCloud2 messages of any bag the project reads (rosbag2, ROS 1, ROS1-profile MCAP).
    "No return" points stay as NaN rows (as the node sees them); ``ring`` is the cloud's ring
    field when it has one, else the row of an organised cloud."""
    scans = []
    with BagReader(path) as bag:
        topics = [topic] if topic else bag.topics_of_type(POINTCLOUD2)[:1]
        if not topics:
            raise DatasetError(f"{path}: no {POINTCLOUD2} topic")
        for msg in bag.messages(topics):
            cloud = bag.deserialize(msg.data, POINTCLOUD2)
            scan = to_scan(cloud)
            fields = scan.fields
            ring = fields["ring"] if fields is not None and "ring" in (fields.dtype.names or ()) \
                else np.repeat(np.arange(cloud.height), cloud.width)
            intensity = scan.intensity if scan.intensity is not None else np.zeros(len(scan))
            time = scan.time if scan.time is not None else np.zeros(len(scan))
            scans.append(_scan(scan.xyz, intensity, ring, time, scan.stamp_ns, scan.frame_id))
    return Recording(name, sensor, scans, [None] * len(scans), f"PointCloud2 bag {Path(path).name}",
                     intensity_scale=intensity_scale)


def _relative(poses: np.ndarray) -> np.ndarray:
    """Poses relative to the first one."""
    return np.linalg.inv(poses[0]) @ poses


# ---------------------------------------------------------------- the shared recordings


def default_data_root() -> Path:
    """``$MOTIONBEV_DATA``, else ``shared/data`` beside the repository checkout."""
    env = os.environ.get("MOTIONBEV_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[3] / "shared" / "data"


def _kitti00(root: Path) -> Recording:
    return read_kitti_sequence(root / "semantickitti-seq00-frames000-009/sequences/00",
                               "kitti-00", "hdl64")


def _kitti_single(root: Path) -> Recording:
    return read_kitti_sequence(root / "semantickitti-single-frame-spvnas", "kitti-single", "hdl64")


def _ouster_pcap(root: Path) -> Recording:
    folder, stem = root / "ouster-os1-128-pcap", "OS-1-128_v2.3.0_1024x10"
    return read_ouster_pcap(folder / f"{stem}_lb_n3.pcap", folder / f"{stem}.json",
                            folder / f"{stem}_lb_n3_poses_kitti.txt", "ouster-os1-128", "os1-128")


def _velodyne(model: str, folder: str, sensor: str) -> Callable[[Path], Recording]:
    def load(root: Path) -> Recording:
        base = root / "nebula-velodyne-rosbag2" / folder
        bags = [p for p in sorted(base.iterdir()) if p.is_dir()] if base.is_dir() else []
        if not bags:
            raise DatasetError(f"{base}: no bag folder")
        return read_velodyne_bag(bags[0], model, f"velodyne-{folder}", sensor)
    return load


def _ouster_mcap(root: Path) -> Recording:
    return read_pointcloud2_bag(root / "pointcloudset-ouster-os1-mcap/test.mcap",
                                "/os1_cloud_node/points", "ouster-os1-64-mcap", "os1-128")


RECORDINGS: dict[str, Callable[[Path], Recording]] = {
    "kitti-00": _kitti00,
    "kitti-single": _kitti_single,
    "ouster-os1-128": _ouster_pcap,
    "velodyne-vlp16": _velodyne("VLP16", "vlp16", "vlp16"),
    "velodyne-vls128": _velodyne("VLS128", "vls128", "hdl64"),
    "ouster-os1-64-mcap": _ouster_mcap,
}


def load_recording(name: str, data_root: Path | str | None = None) -> Recording:
    """One of :data:`RECORDINGS` from ``data_root`` (default :func:`default_data_root`)."""
    if name not in RECORDINGS:
        raise DatasetError(f"unknown recording {name!r}; known: {', '.join(RECORDINGS)}")
    root = Path(data_root) if data_root is not None else default_data_root()
    if not root.is_dir():
        raise DatasetError(f"{root}: no shared data folder (set MOTIONBEV_DATA)")
    return RECORDINGS[name](root)
