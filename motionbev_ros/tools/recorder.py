"""``motionbev record``: subscribe raw to topics and write what arrives into a rosbag2.

Messages are stored as the CDR bytes that arrived (nothing is deserialized). Bag time, with
``stamp="header"`` (default): the header stamp for types whose first field is a
std_msgs/Header (PointCloud2, Odometry, ...; read straight from the CDR bytes), so a labeled
cloud lands at the time of the scan it labels, as ``motionbev bag`` writes it; the receipt time
(system clock) for types without a header. ``stamp="receipt"``: the receipt time for all.

Subscriptions are reliable, keep last ``depth`` (100) by default: they match reliable
publishers (motionbev_node's outputs) and lose nothing while the writer keeps up; use
``best_effort`` for sensor-data publishers. The bag records no offered QoS profiles (players
fall back to their defaults). The bag is written through :class:`BagWriter`: it appears only
when the recording is closed, complete.
"""

from __future__ import annotations

import struct
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from types import TracebackType

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Connection
from rosbags.typesys import TypesysError

from motionbev_core.errors import BagError, ConfigError, MotionBEVError
from motionbev_core.io.bag_messages import TopicSpec, jazzy_typestore
from motionbev_core.io.bag_writer import BagWriter
from motionbev_ros.tools.player import message_class, ros_node, stop_on_signals

HEADER_TYPE = "std_msgs/msg/Header"
STAMP_MODES = ("header", "receipt")
RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE,
               "best_effort": ReliabilityPolicy.BEST_EFFORT}
_ENCAPSULATION = 4  # CDR encapsulation header: 2 bytes kind (odd: little endian), 2 options

# (topic, bag time ns, CDR bytes, monotonic wall time of receipt)
MessageHook = Callable[[str, int, bytes, float], None]


def header_stamp_ns(data: bytes) -> int:
    """The stamp of a CDR message whose first field is a std_msgs/Header."""
    if len(data) < _ENCAPSULATION + 8:
        raise BagError(f"a {len(data)}-byte message cannot hold a header stamp")
    order = "<" if data[1] & 1 else ">"
    sec, nanosec = struct.unpack_from(order + "iI", data, _ENCAPSULATION)
    return sec * 1_000_000_000 + nanosec


def starts_with_header(msgtype: str) -> bool:
    fielddefs = jazzy_typestore().fielddefs
    if msgtype not in fielddefs:
        return False
    fields = fielddefs[msgtype][1]
    return bool(fields) and fields[0][1][1] == HEADER_TYPE


@dataclass
class RecordSummary:
    out: Path
    messages: Counter[str] = field(default_factory=Counter)
    wall_s: float = 0.0

    @property
    def total(self) -> int:
        return sum(self.messages.values())


class BagRecorder:
    """Records ``topics`` (name -> ``pkg/msg/Type``) through ``node`` into the rosbag2 ``out``.

    Use as a context manager: entering creates the subscriptions, leaving writes the bag (or
    discards it when an exception left the block, or a message could not be written). The
    node must be spun by an executor.
    """

    def __init__(self, node: Node, out: Path | str, topics: Mapping[str, str], *,
                 storage: str = "mcap", overwrite: bool = False, stamp: str = "header",
                 reliability: str = "reliable", depth: int = 100,
                 on_message: MessageHook | None = None) -> None:
        if stamp not in STAMP_MODES:
            raise ConfigError(f"stamp must be one of {', '.join(STAMP_MODES)}, got {stamp!r}")
        if reliability not in RELIABILITY:
            raise ConfigError(f"reliability must be one of {', '.join(RELIABILITY)}, got "
                              f"{reliability!r}")
        if not topics:
            raise ConfigError("nothing to record: no topics given")
        self.node, self.out, self.storage, self.overwrite = node, Path(out), storage, overwrite
        self.topics = dict(topics)
        self.on_message = on_message
        self.summary = RecordSummary(self.out)
        self._classes = {t: self._message_class(t, ty) for t, ty in self.topics.items()}
        self._specs = {t: self._spec(t, ty) for t, ty in self.topics.items()}
        self._header = {t for t, ty in self.topics.items()
                        if stamp == "header" and starts_with_header(ty)}
        self._qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                               reliability=RELIABILITY[reliability],
                               durability=DurabilityPolicy.VOLATILE)
        self._lock = threading.Lock()
        self._stack = ExitStack()
        self._writer: BagWriter | None = None
        self._conns: dict[str, Connection] = {}
        self._subs: list = []
        self._error: Exception | None = None
        self._started = 0.0

    @staticmethod
    def _message_class(topic: str, msgtype: str) -> type:
        cls = message_class(msgtype)
        if cls is None:
            raise BagError(f"cannot record {topic}: the Python message package of {msgtype} "
                           "is not installed")
        return cls

    @staticmethod
    def _spec(topic: str, msgtype: str) -> TopicSpec:
        try:
            return TopicSpec.from_typestore(topic, msgtype, jazzy_typestore())
        except (TypesysError, KeyError) as exc:
            raise BagError(f"cannot record {topic}: no definition of {msgtype} in the ROS 2 "
                           "Jazzy type store") from exc

    def __enter__(self) -> BagRecorder:
        custom = {"motionbev.recorded_by": "motionbev_ros.tools.recorder",
                  "motionbev.bag_time": "header stamp" if self._header else "receipt"}
        self._writer = self._stack.enter_context(BagWriter(self.out, self.storage,
                                                           self.overwrite, custom))
        self._conns = {t: self._writer.connection(spec) for t, spec in self._specs.items()}
        self._started = time.monotonic()
        self._subs = [self.node.create_subscription(cls, topic, partial(self._on_message, topic),
                                                    self._qos, raw=True)
                      for topic, cls in self._classes.items()]
        return self

    def _on_message(self, topic: str, data: bytes) -> None:
        wall = time.monotonic()
        with self._lock:
            if self._writer is None or self._error is not None:
                return
            try:
                stamp = header_stamp_ns(data) if topic in self._header else time.time_ns()
                self._writer.write(self._conns[topic], stamp, data)
            except MotionBEVError as exc:
                self._error = exc
                return
            self.summary.messages[topic] += 1
        if self.on_message is not None:
            self.on_message(topic, stamp, data, wall)

    def publisher_counts(self) -> dict[str, int]:
        """Matched publishers per recorded topic."""
        return {topic: sub.get_publisher_count()
                for topic, sub in zip(self._classes, self._subs, strict=True)}

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs = []
        with self._lock:
            self._writer = None
            error = self._error
        self.summary.wall_s = time.monotonic() - self._started
        if exc_type is None and error is not None:
            failed = BagError(f"{self.out}: recording failed: {error}")
            self._stack.__exit__(BagError, failed, None)  # discards the partial bag
            raise failed from error
        self._stack.__exit__(exc_type, exc, tb)


def record_topics(out: Path | str, topics: Sequence[str], duration_s: float | None = None,
                  storage: str = "mcap", overwrite: bool = False, stamp: str = "header",
                  reliability: str = "reliable", wait_timeout_s: float = 30.0) -> RecordSummary:
    """``motionbev record``: find the topics' types on the graph, record until Ctrl-C /
    SIGTERM or ``duration_s``."""
    if not topics:
        raise ConfigError("nothing to record: pass --topics")
    with stop_on_signals() as stop, ros_node("motionbev_recorder", spin=True) as node:
        types = _discover_types(node, topics, wait_timeout_s, stop)
        if types is None:
            return RecordSummary(Path(out))
        with BagRecorder(node, out, types, storage=storage, overwrite=overwrite, stamp=stamp,
                         reliability=reliability) as recorder:
            stop.wait(duration_s)
        return recorder.summary


def _discover_types(node: Node, topics: Sequence[str], timeout_s: float,
                    stop: threading.Event) -> dict[str, str] | None:
    """Topic -> type from the graph, waiting up to ``timeout_s``; None when stopped."""
    names = [node.resolve_topic_name(t) for t in topics]
    deadline = time.monotonic() + timeout_s
    while True:
        graph = dict(node.get_topic_names_and_types())
        missing = [t for t in names if t not in graph]
        if not missing:
            break
        if time.monotonic() > deadline:
            raise BagError(f"no publisher of {', '.join(missing)} after {timeout_s:g} s")
        if stop.wait(0.1):
            return None
    several = [f"{t} ({', '.join(graph[t])})" for t in names if len(graph[t]) > 1]
    if several:
        raise BagError(f"topics with more than one type cannot be recorded: {', '.join(several)}")
    return {t: graph[t][0] for t in names}
