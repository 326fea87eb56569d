"""``motionbev play``: publish a bag onto ROS 2 in real time, for machines without rosbag2.

Every message goes out as the ROS 2 CDR bytes :class:`BagReader` yields (a rosbag2's stored
bytes; ROS 1 bags converted), on one publisher per topic with the bag's type. A message with
bag time ``t`` is published at ``start + (t - t_first) / rate`` (monotonic wall clock); with
``loop`` the bag starts over right after its last message.

QoS per topic: the reliability and the durability the bag recorded (rosbag2
``offered_qos_profiles``; a latched ROS 1 topic reads as transient local) when every recorded
profile agrees on them, otherwise reliable and volatile; history keep last
``max(10, recorded depth)``. So a bag without QoS records (``kitti_to_bag`` output, for one)
plays reliable, depth 10.

With ``clock``, ``/clock`` (rosgraph_msgs/Clock, reliable) carries the bag time for nodes with
``use_sim_time``: before each message, and at ``clock_hz`` while waiting for the next one.

rclpy needs a Python message package for each type: a topic whose type is not installed is
skipped with a warning (an error when it was asked for by name).
"""

from __future__ import annotations

import importlib
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from builtin_interfaces.msg import Time
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock

from motionbev_core.errors import BagError, ConfigError, MotionBEVError
from motionbev_core.io.bag_reader import BagReader, InputTopic
from motionbev_core.stamps import split_stamp
from motionbev_ros.spin import spin_in_thread

DEFAULT_DEPTH = 10
CLOCK_TOPIC = "/clock"
ACK_TIMEOUT_S = 5.0
_POLL_S = 0.05

# (topic, bag time ns, monotonic wall time of the publish)
PublishHook = Callable[[str, int, float], None]


class PlayError(MotionBEVError):
    """Playback cannot start (no subscribers in time, nothing to play)."""


@dataclass(frozen=True)
class PlayOptions:
    """How to play: speed, looping, /clock, topic selection, start conditions."""

    rate: float = 1.0
    loop: bool = False
    clock: bool = False
    clock_hz: float = 40.0
    topics: tuple[str, ...] = ()        # empty: every topic that can be published
    start_delay_s: float = 0.0
    wait_for_subscribers: int = 0       # before playing: at least this many on every topic
    wait_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("rate", "clock_hz", "wait_timeout_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.start_delay_s >= 0:
            raise ConfigError(f"start delay must be >= 0 s, got {self.start_delay_s}")
        if self.wait_for_subscribers < 0:
            raise ConfigError(f"wait_for_subscribers must be >= 0, got "
                              f"{self.wait_for_subscribers}")


@dataclass
class PlaySummary:
    """What a playback published."""

    bag: Path
    topics: list[str] = field(default_factory=list)
    messages: Counter[str] = field(default_factory=Counter)
    clock_messages: int = 0
    passes: int = 0
    wall_s: float = 0.0
    interrupted: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def total(self) -> int:
        return sum(self.messages.values())


def message_class(msgtype: str) -> type | None:
    """The rclpy message class of ``pkg/msg/Name``; None when its package is not installed."""
    pkg, _, name = msgtype.rpartition("/")
    try:
        return getattr(importlib.import_module(pkg.replace("/", ".")), name)
    except (ImportError, AttributeError, ValueError):
        return None


def playback_qos(topic: InputTopic) -> QoSProfile:
    """The publisher QoS of one bag topic (see the module doc)."""
    profiles = topic.spec.offered_qos_profiles if topic.spec is not None else ()
    reliability, durability = ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE
    if profiles and all(p.reliability == QosReliability.BEST_EFFORT for p in profiles):
        reliability = ReliabilityPolicy.BEST_EFFORT
    if profiles and all(p.durability == QosDurability.TRANSIENT_LOCAL for p in profiles):
        durability = DurabilityPolicy.TRANSIENT_LOCAL
    depth = max([DEFAULT_DEPTH, *(int(p.depth) for p in profiles)])
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


def _select(reader: BagReader, wanted: Sequence[str]
            ) -> tuple[dict[str, tuple[InputTopic, type]], list[str]]:
    """Topics to publish (topic -> input connection, message class) and warnings about the
    skipped ones."""
    by_topic: dict[str, InputTopic] = {}
    for t in reader.topics:
        other = by_topic.setdefault(t.topic, t)
        if other.msgtype != t.msgtype:
            raise BagError(f"{reader.path}: topic {t.topic} carries two types, "
                           f"{other.msgtype} and {t.msgtype}")
    missing = [name for name in wanted if name not in by_topic]
    if missing:
        raise BagError(f"{reader.path}: no topic {', '.join(missing)}; topics in the bag: "
                       f"{', '.join(by_topic) or 'none'}")
    chosen = {name: (by_topic[name], message_class(by_topic[name].msgtype))
              for name in (wanted or by_topic)}
    unpublishable = [f"{name} ({t.msgtype})" for name, (t, cls) in chosen.items() if cls is None]
    if unpublishable and wanted:
        raise BagError(f"cannot publish {', '.join(unpublishable)}: the Python message "
                       "package is not installed")
    warnings = [f"skipped {', '.join(unpublishable)}: the Python message package is not "
                "installed"] if unpublishable else []
    playable = {name: (t, cls) for name, (t, cls) in chosen.items() if cls is not None}
    if not playable:
        raise PlayError(f"{reader.path}: nothing to play")
    return playable, warnings


class BagPlayer:
    """Publishes the messages of an open :class:`BagReader` through ``node``."""

    def __init__(self, reader: BagReader, node: Node, options: PlayOptions = PlayOptions(),
                 on_publish: PublishHook | None = None) -> None:
        self.reader, self.node, self.options = reader, node, options
        self.on_publish = on_publish
        topics, warnings = _select(reader, options.topics)
        self.summary = PlaySummary(reader.path, list(topics), warnings=warnings)
        self._pubs = {name: node.create_publisher(cls, name, playback_qos(t))
                      for name, (t, cls) in topics.items()}
        self._clock = (node.create_publisher(Clock, CLOCK_TOPIC, DEFAULT_DEPTH)
                       if options.clock else None)

    def wait_for_subscribers(self, stop: threading.Event | None = None,
                             abort: Callable[[], str | None] | None = None) -> bool:
        """Until every played topic has ``wait_for_subscribers`` subscribers.

        False when ``stop`` was set meanwhile. PlayError on timeout, or as soon as ``abort``
        returns a reason (e.g. the node that should subscribe exited).
        """
        need = self.options.wait_for_subscribers
        deadline = time.monotonic() + self.options.wait_timeout_s
        stop = stop or threading.Event()
        while not stop.is_set():
            counts = {name: pub.get_subscription_count() for name, pub in self._pubs.items()}
            short = {name: n for name, n in counts.items() if n < need}
            if not short:
                return True
            reason = abort() if abort is not None else None
            if reason:
                raise PlayError(reason)
            if time.monotonic() > deadline:
                listing = ", ".join(f"{name} ({n})" for name, n in short.items())
                raise PlayError(f"fewer than {need} subscribers after "
                                f"{self.options.wait_timeout_s:g} s on: {listing}; start the "
                                "subscribers first, or restrict --topics")
            stop.wait(_POLL_S)
        return False

    def play(self, stop: threading.Event | None = None) -> PlaySummary:
        """Publish the bag (again and again with ``loop``) until done or ``stop`` is set."""
        stop = stop or threading.Event()
        summary = self.summary
        start = time.monotonic()
        if self.options.start_delay_s and stop.wait(self.options.start_delay_s):
            summary.interrupted = True
        while not summary.interrupted:
            summary.passes += 1
            published = summary.total
            summary.interrupted = not self._one_pass(stop)
            if not self.options.loop or summary.total == published:
                break
        summary.wall_s = time.monotonic() - start
        return summary

    def _one_pass(self, stop: threading.Event) -> bool:
        """One pass over the bag; False when stopped."""
        origin: tuple[int, float] | None = None  # (first bag time, its wall time)
        for msg in self.reader.messages(list(self._pubs)):
            if origin is None:
                origin = (msg.timestamp, time.monotonic())
            if not self._wait_until(msg.timestamp, origin, stop):
                return False
            self._publish_clock(msg.timestamp)
            topic = msg.source.topic
            self._pubs[topic].publish(bytes(msg.data))
            self.summary.messages[topic] += 1
            if self.on_publish is not None:
                self.on_publish(topic, msg.timestamp, time.monotonic())
        return not stop.is_set()

    def _wait_until(self, bag_ns: int, origin: tuple[int, float],
                    stop: threading.Event) -> bool:
        first_ns, first_wall = origin
        rate = self.options.rate
        due = first_wall + (bag_ns - first_ns) * 1e-9 / rate
        tick = 1.0 / self.options.clock_hz if self._clock is not None else float("inf")
        while (left := due - time.monotonic()) > 0:
            if stop.wait(min(left, tick)):
                return False
            if self._clock is not None:
                now_ns = first_ns + int((time.monotonic() - first_wall) * rate * 1e9)
                self._publish_clock(min(now_ns, bag_ns))
        return not stop.is_set()

    def _publish_clock(self, bag_ns: int) -> None:
        if self._clock is None:
            return
        sec, nanosec = split_stamp(bag_ns)
        self._clock.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
        self.summary.clock_messages += 1

    def close(self) -> None:
        """Let reliable subscribers acknowledge what was sent, then remove the publishers."""
        pubs = [*self._pubs.values(), *([self._clock] if self._clock is not None else [])]
        for pub in pubs:
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
            self.node.destroy_publisher(pub)
        self._pubs, self._clock = {}, None


# ---------------------------------------------------------------- sessions for the tools


@contextmanager
def ros_node(name: str, spin: bool = False) -> Iterator[Node]:
    """A node in its own rclpy context (ROS_DOMAIN_ID and the RMW from the environment), with
    an executor thread when ``spin``; no rclpy signal handlers (see :func:`stop_on_signals`)."""
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    thread = None
    if spin:
        executor.add_node(node)
        thread = spin_in_thread(executor, context)
    try:
        yield node
    finally:
        rclpy.try_shutdown(context=context)
        if thread is not None:
            thread.join(5.0)
        executor.shutdown()
        node.destroy_node()


@contextmanager
def stop_on_signals(signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)
                    ) -> Iterator[threading.Event]:
    """An event that SIGINT / SIGTERM set (instead of raising), so tools can stop cleanly."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in signals}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def play_bag(path: Path | str, options: PlayOptions = PlayOptions()) -> PlaySummary:
    """``motionbev play``: wait for subscribers, play, stop on Ctrl-C / SIGTERM."""
    with stop_on_signals() as stop, ros_node("motionbev_player") as node, \
            BagReader(path) as reader:
        player = BagPlayer(reader, node, options)
        try:
            if player.wait_for_subscribers(stop):
                player.play(stop)
            else:
                player.summary.interrupted = True
        finally:
            player.close()
        return player.summary

