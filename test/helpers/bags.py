"""Tmp-bag builders for the bag tests, independent of the production bag code.

A few small street clouds (a box drives past a moving sensor, see ``scenes.street``) with
fields x y z intensity t ring (+ padding, some NaN rows), nav_msgs/Odometry at twice the cloud
rate (offset, so poses must be interpolated), a std_msgs/String topic and a latched /tf_static,
written as rosbag2 (mcap or sqlite3), ROS 1 ``.bag`` or ROS1-profile MCAP.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from helpers.scenes import SceneFrame, street

CLOUD_TOPIC = "/points"
ODOM_TOPIC = "/odom"
CHATTER_TOPIC = "/chatter"
TF_STATIC_TOPIC = "/tf_static"
CLOUD_FRAME = "lidar"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
RECEIVE_DELAY_NS = 5_000_000      # bag time of a cloud = its header stamp + this
ODOM_PERIOD_NS = 50_000_000
NAN_EVERY = 97                    # every 97th point of a cloud is NaN
KINDS = ("mcap", "sqlite3", "ros1", "mcap-ros1")

CLOUD_DTYPE = np.dtype({
    "names": ["x", "y", "z", "intensity", "t", "ring"],
    "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2"],
    "offsets": [0, 4, 8, 16, 20, 24],
    "itemsize": 32,
})
_POINTFIELD_TYPES = {"f4": 7, "u4": 6, "u2": 4}

TRANSIENT_LOCAL = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE,
                      QosDurability.TRANSIENT_LOCAL, QosTime(0, 0), QosTime(0, 0),
                      QosLiveliness.AUTOMATIC, QosTime(0, 0), False)


def ros1_store():
    """ROS 1 Noetic types plus tf2_msgs/TFMessage, which rosbags' Noetic store lacks."""
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                      "tf2_msgs/msg/TFMessage"))
    return store


def ros2_store():
    return get_typestore(Stores.ROS2_JAZZY)


def street_frames(n: int = 10) -> list[SceneFrame]:
    """Small clouds (16 beams x 360 azimuths) so that the bag tests stay fast."""
    return street(frames=n, beams=16, azimuths=360)


def cloud_records(frame: SceneFrame) -> np.ndarray:
    """The frame's points as padded records; every NAN_EVERY-th point is NaN."""
    n = len(frame.scan)
    rec = np.zeros(n, dtype=CLOUD_DTYPE)
    for i, axis in enumerate("xyz"):
        rec[axis] = frame.scan.xyz[:, i]
    rec["intensity"] = np.linspace(0.0, 1.0, n, dtype=np.float32)
    rec["t"] = np.arange(n, dtype=np.uint32) * 1000
    rec["ring"] = np.arange(n) % 16
    nan = np.arange(0, n, NAN_EVERY)
    for axis in "xyz":
        rec[axis][nan] = np.nan
    return rec


@dataclass
class Planned:
    """One message to write: topic, type, bag time, message object of the plan's typestore."""

    topic: str
    msgtype: str
    timestamp: int
    msg: object


def _header(store, stamp_ns: int, frame_id: str):
    types = store.types
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    head = {"stamp": types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
            "frame_id": frame_id}
    if "seq" in types["std_msgs/msg/Header"].__dataclass_fields__:
        head["seq"] = 0
    return types["std_msgs/msg/Header"](**head)


def cloud_msg(store, records: np.ndarray, stamp_ns: int, frame_id: str = CLOUD_FRAME):
    types = store.types
    dtype = records.dtype
    fields = [types["sensor_msgs/msg/PointField"](
        name=name, offset=dtype.fields[name][1], count=1,
        datatype=_POINTFIELD_TYPES[dtype.fields[name][0].str[1:]]) for name in dtype.names]
    data = np.frombuffer(records.tobytes(), dtype=np.uint8)
    return types[POINTCLOUD2](header=_header(store, stamp_ns, frame_id), height=1,
                              width=len(records), fields=fields, is_bigendian=False,
                              point_step=dtype.itemsize, row_step=dtype.itemsize * len(records),
                              data=data, is_dense=False)


def _yaw(pose: np.ndarray) -> float:
    return float(np.arctan2(pose[1, 0], pose[0, 0]))


def pose_at(frames: Sequence[SceneFrame], stamp_ns: int) -> tuple[np.ndarray, float]:
    """(translation, yaw) of the sensor at ``stamp_ns``, linear through the frames' poses."""
    stamps = np.array([f.scan.stamp_ns for f in frames], dtype=np.float64)
    trans = np.array([f.scan.pose[:3, 3] for f in frames])
    yaws = np.unwrap([_yaw(f.scan.pose) for f in frames])
    u = np.interp(stamp_ns, stamps, np.arange(len(frames)), left=np.nan, right=np.nan)
    if np.isnan(u):  # extrapolate along the first / last segment
        k = 0 if stamp_ns < stamps[0] else len(frames) - 2
        u = k + (stamp_ns - stamps[k]) / (stamps[k + 1] - stamps[k])
    k = int(np.clip(np.floor(u), 0, len(frames) - 2))
    w = u - k
    return trans[k] + w * (trans[k + 1] - trans[k]), float(yaws[k] + w * (yaws[k + 1] - yaws[k]))


def odom_msg(store, stamp_ns: int, trans: np.ndarray, yaw: float, child: str = CLOUD_FRAME):
    t = store.types
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(trans[0]), y=float(trans[1]),
                                             z=float(trans[2])),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(yaw / 2)),
                                                     w=float(np.cos(yaw / 2))))
    vec = t["geometry_msgs/msg/Vector3"]
    twist = t["geometry_msgs/msg/Twist"](linear=vec(x=0.0, y=0.0, z=0.0),
                                         angular=vec(x=0.0, y=0.0, z=0.0))
    return t[ODOMETRY](
        header=_header(store, stamp_ns, "odom"), child_frame_id=child,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def tf_static_msg(store, stamp_ns: int, parent: str, child: str, xyz: Sequence[float]):
    t = store.types
    transform = t["geometry_msgs/msg/Transform"](
        translation=t["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
        rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    stamped = t["geometry_msgs/msg/TransformStamped"](
        header=_header(store, stamp_ns, parent), child_frame_id=child, transform=transform)
    return t["tf2_msgs/msg/TFMessage"](transforms=[stamped])


def plan_messages(store, frames: Sequence[SceneFrame], *, cloud_topics: Sequence[str] =
                  (CLOUD_TOPIC,), odom: bool = True, odom_from_ns: int | None = None,
                  odom_child: str = CLOUD_FRAME, chatter: bool = True) -> list[Planned]:
    """All messages of a test bag, in bag-time order.

    Odometry runs at 20 Hz from 25 ms before the first cloud to 25 ms after the last (or from
    ``odom_from_ns`` on), so each cloud stamp falls between two poses.
    """
    first, last = frames[0].scan.stamp_ns, frames[-1].scan.stamp_ns
    plan: list[Planned] = []
    for frame in frames:
        stamp = frame.scan.stamp_ns
        records = cloud_records(frame)
        for topic in cloud_topics:
            plan.append(Planned(topic, POINTCLOUD2, stamp + RECEIVE_DELAY_NS,
                                cloud_msg(store, records, stamp)))
    if odom:
        start = first - ODOM_PERIOD_NS // 2 if odom_from_ns is None else odom_from_ns
        for stamp in range(start, last + ODOM_PERIOD_NS, ODOM_PERIOD_NS):
            trans, yaw = pose_at(frames, stamp)
            plan.append(Planned(ODOM_TOPIC, ODOMETRY, stamp + 1_000_000,
                                odom_msg(store, stamp, trans, yaw, odom_child)))
    if chatter:
        for i in range(3):
            plan.append(Planned(CHATTER_TOPIC, "std_msgs/msg/String", first + i * 7_000_000,
                                store.types["std_msgs/msg/String"](data=f"hello {i}")))
        plan.append(Planned(TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", first - 1,
                            tf_static_msg(store, first, "base_link", CLOUD_FRAME,
                                          (0.5, 0.0, 1.0))))
    return sorted(plan, key=lambda p: p.timestamp)


def write_rosbag2(path: Path, plan: Sequence[Planned], storage: str = "mcap") -> Path:
    store = ros2_store()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer2(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for p in plan:
            if p.topic not in conns:
                qos = [TRANSIENT_LOCAL] if p.topic == TF_STATIC_TOPIC else []
                conns[p.topic] = writer.add_connection(p.topic, p.msgtype, typestore=store,
                                                       offered_qos_profiles=qos)
            writer.write(conns[p.topic], p.timestamp, store.serialize_cdr(p.msg, p.msgtype))
    return path


def write_rosbag1(path: Path, plan: Sequence[Planned]) -> Path:
    store = ros1_store()
    with Writer1(path) as writer:
        conns = {}
        for p in plan:
            if p.topic not in conns:
                latched = int(p.topic == TF_STATIC_TOPIC)
                conns[p.topic] = writer.add_connection(p.topic, p.msgtype, typestore=store,
                                                       latching=latched)
            writer.write(conns[p.topic], p.timestamp, store.serialize_ros1(p.msg, p.msgtype))
    return path


def write_mcap_ros1(path: Path, plan: Sequence[Planned]) -> Path:
    store = ros1_store()
    with path.open("wb") as f:
        writer = McapWriter(f)
        writer.start(profile="ros1", library="motionbev-tests")
        channels: dict[str, int] = {}
        for p in plan:
            if p.topic not in channels:
                msgdef, md5 = store.generate_msgdef(p.msgtype, ros_version=1)
                ros1_name = p.msgtype.replace("/msg/", "/")
                schema = writer.register_schema(ros1_name, "ros1msg", msgdef.encode())
                latched = "1" if p.topic == TF_STATIC_TOPIC else "0"
                channels[p.topic] = writer.register_channel(
                    p.topic, "ros1", schema, {"md5sum": md5, "latching": latched})
            data = bytes(store.serialize_ros1(p.msg, p.msgtype))
            writer.add_message(channels[p.topic], p.timestamp, data, p.timestamp)
        writer.finish()
    return path


def write_bag(tmp_path: Path, kind: str, plan: Sequence[Planned], name: str = "in") -> Path:
    """Write ``plan`` (made with the matching store, see :func:`store_for`) as ``kind``."""
    if kind in ("mcap", "sqlite3"):
        return write_rosbag2(tmp_path / name, plan, kind)
    if kind == "ros1":
        return write_rosbag1(tmp_path / f"{name}.bag", plan)
    if kind == "mcap-ros1":
        return write_mcap_ros1(tmp_path / f"{name}.mcap", plan)
    raise ValueError(f"unknown bag kind {kind!r}")


def store_for(kind: str):
    return ros2_store() if kind in ("mcap", "sqlite3") else ros1_store()


def make_bag(tmp_path: Path, kind: str, frames: Sequence[SceneFrame], name: str = "in",
             **plan_kw) -> Path:
    """A test bag of ``kind`` with the clouds of ``frames`` (options: see plan_messages)."""
    return write_bag(tmp_path, kind, plan_messages(store_for(kind), frames, **plan_kw), name)


def truncate(bag: Path, keep: float) -> None:
    """Cut the bag's storage file (the .mcap/.db3 inside a rosbag2 folder) to ``keep`` of it."""
    files = [bag] if bag.is_file() else [p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")]
    for f in files:
        data = f.read_bytes()
        f.write_bytes(data[: int(len(data) * keep)])


def list_messages(path: Path) -> list[tuple[str, str, int]]:
    """(topic, ROS 2 type name, bag time) of every message of any test bag, bag-time order."""
    if path.suffix == ".mcap":
        from mcap.reader import make_reader

        with path.open("rb") as f:
            return [(c.topic, s.name.replace("/", "/msg/", 1), m.log_time)
                    for s, c, m in make_reader(f).iter_messages(log_time_order=True)]
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        return [(c.topic, c.msgtype, t) for c, t, _ in reader.messages()]


def read_raw(path: Path) -> list[tuple[str, str, int, bytes]]:
    """(topic, type, bag time, raw bytes) of every message of a rosbag2, in bag-time order."""
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        return [(c.topic, c.msgtype, t, bytes(d)) for c, t, d in reader.messages()]
