"""motionbev_node: online moving-object segmentation of a PointCloud2 stream.

A thin rclpy adapter over the core's :class:`~motionbev_core.stream.StreamRunner`. Callbacks
only enqueue; a worker thread prepares each cloud (decode; pose: odometry interpolated at the
cloud stamp, or KISS-ICP; projection and motion features) and, with ``pipeline`` (the default),
hands it to a second one that runs the network and the gate and publishes, while the first
prepares the next cloud. Every output copies the
header of the scan it labels: in delayed mode that is the scan N-1 frames back; the last N-1
scans of a stream, which no later scan completes, are labelled and published once no cloud has
arrived for ``flush_after_s`` (with the channels they have; the next cloud starts a new window).

Topics (relative to the node namespace): in ``points`` (PointCloud2), ``odom`` (Odometry, with
pose_source=odometry); out ``~/labeled``, ``~/moving``, ``~/static`` (PointCloud2),
``~/odometry`` (Odometry, pose_source=kiss_icp) and ``/diagnostics``.
"""

from __future__ import annotations

import queue
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, PointCloud2

from motionbev_core.config import grid_coverage
from motionbev_core.errors import MotionBEVError
from motionbev_core.io.cloud_kernels import warm_up as warm_up_decoder
from motionbev_core.io.pointcloud2 import to_scan
from motionbev_core.outputs import result_clouds
from motionbev_core.scan import Result
from motionbev_core.segmenter import Segmenter
from motionbev_core.stamps import stamp_to_ns
from motionbev_core.stream import (
    BAD_INPUT,
    EMPTY_SCAN,
    NO_POSE,
    RESTART,
    Step,
    StreamEvent,
    StreamRunner,
)
from motionbev_ros.cloud_factory import byte_array, rclpy_cloud
from motionbev_ros.diagnostics import NodeStats, ThrottledLog, diagnostic_array
from motionbev_ros.frames import (
    Extrinsics,
    MountedPoses,
    Tf2Broadcaster,
    Tf2Transforms,
    TransformSink,
    TransformSource,
    odom_to_base,
    pose_covariance,
    tf2_available,
)
from motionbev_ros.params import PARAM_FIELDS, build_config, declare, lidar_to_base_matrix
from motionbev_ros.pose_input import node_pose_source, odometry_msg
from motionbev_ros.qos import diagnostics_qos, odom_qos, output_qos, points_qos

NODE_NAME = "motionbev"
EXIT_WORKER_FAILED = 1
EXIT_STARTUP_ERROR = 2
WORKER_JOIN_S = 10.0
# The worker gives up (and the process exits with EXIT_WORKER_FAILED, for respawn / systemd to
# restart it) after this many scans in a row failed with an unexpected error.
WORKER_MAX_FAILURES_IN_A_ROW = 10
# The diagnostics counter of each StreamEvent kind.
EVENT_COUNTERS = {BAD_INPUT: "bad_messages", EMPTY_SCAN: "empty_scans", NO_POSE: "pose_failures",
                  RESTART: "window_resets"}


class LatestQueue:
    """Bounded FIFO for the worker; when full, :meth:`put` drops the oldest (newest wins)."""

    def __init__(self, depth: int) -> None:
        self._items: deque[Any] = deque()
        self._depth = depth
        self._cond = threading.Condition()

    def put(self, item: Any) -> bool:
        """Enqueue; True when an older item had to be dropped."""
        with self._cond:
            dropped = len(self._items) >= self._depth
            if dropped:
                self._items.popleft()
            self._items.append(item)
            self._cond.notify()
        return dropped

    def get(self, timeout: float) -> Any | None:
        with self._cond:
            if not self._items:
                self._cond.wait(timeout)
            return self._items.popleft() if self._items else None

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()


@dataclass
class Prepared:
    """A scan between the two halves of the worker."""

    step: Step          # from StreamRunner.prepare
    received: float     # time.monotonic() when its cloud was received


class MotionBEVNode(Node):
    """Parameters -> Segmenter; subscriptions enqueue; worker threads segment and publish.

    Raises ConfigError / ModelConfigError / rclpy ParameterException at construction when the
    parameters or the model are unusable.
    """

    def __init__(self, transforms: TransformSource | None = None,
                 tf_sink: TransformSink | None = None, **node_kwargs: Any) -> None:
        """``transforms`` / ``tf_sink``: TF lookup and broadcast (default: tf2_ros when it is
        importable, else none)."""
        super().__init__(NODE_NAME, **node_kwargs)
        self.params = declare(self)
        p = self.params
        self.segmenter = Segmenter(build_config(p), motion_bev=p.publish_motion_bev)
        self.segmenter.warmup()
        warm_up_decoder()
        self.stats = NodeStats()
        self._log = ThrottledLog(self.get_logger(), active=self.context.ok)
        self._queue = LatestQueue(p.queue_depth)
        self._stop = threading.Event()
        self._newest_stamp_ns: int | None = None     # of the latest input cloud (label age)
        self._received: float | None = None          # time.monotonic() of the latest cloud
        self._published_stamp_ns: int | None = None  # of the latest published result
        tf2 = tf2_available()
        if transforms is None and tf2:
            transforms = Tf2Transforms(self)
        self._extrinsics = Extrinsics(lidar_to_base_matrix(p), any(p.lidar_to_base), transforms,
                                      self.get_logger().warning)
        self._poses = node_pose_source(p, self.segmenter.cfg.model.num_threads, self._extrinsics)
        self._odometry = self._poses.odometry if isinstance(self._poses, MountedPoses) else None
        self._runner = StreamRunner(self.segmenter, self._poses, to_scan, self._on_event)
        kiss_tf = p.pose_source == "kiss_icp" and p.publish_tf
        if tf_sink is None and kiss_tf and tf2:
            tf_sink = Tf2Broadcaster(self)
        self._tf_sink = tf_sink if kiss_tf else None

        out_qos = output_qos(p.output_depth)
        self._pubs = {name: self.create_publisher(PointCloud2, f"~/{name}", out_qos)
                      for name in ("labeled", "moving", "static")
                      if getattr(p, f"publish_{name}")}
        self._bev_pub = (self.create_publisher(Image, "~/motion_bev", out_qos)
                         if p.publish_motion_bev else None)
        self._odom_pub = (self.create_publisher(Odometry, "~/odometry", out_qos)
                          if p.pose_source == "kiss_icp" else None)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", diagnostics_qos())
        self.create_subscription(PointCloud2, p.points_topic, self._on_points,
                                 points_qos(p.input_reliability))
        if isinstance(self._poses, MountedPoses):
            self.create_subscription(Odometry, p.odom_topic, partial(self._on_odom, self._poses),
                                     odom_qos(p.input_reliability))
        self.create_timer(p.diagnostics_period_s, self._publish_diagnostics)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self._handoff: queue.Queue[Prepared] = queue.Queue(maxsize=1)
        if p.pipeline:
            self._workers = [self._thread("motionbev-prepare", self._take_input, self._hand_over),
                             self._thread("motionbev-infer", self._take_prepared, self._finish)]
        else:
            self._workers = [self._thread("motionbev-worker", self._take_input,
                                          lambda item: self._finish(self._prepare(*item)))]
        seg = self.segmenter
        self.get_logger().info(
            f"model {seg.model_name} ({seg.cfg.motion.mode}, {seg.delay_frames} frames delay) on "
            f"{seg.device} ({seg.cfg.model.precision}); points "
            f"'{self.resolve_topic_name(p.points_topic)}', poses from {p.pose_source}; "
            f"publishing {', '.join(self._pubs) or 'nothing'}")
        self._log_grid()
        if kiss_tf and self._tf_sink is None:
            self.get_logger().info("tf2_ros is not importable: no odom_frame -> base_frame "
                                   "transform on /tf, ~/odometry only")

    def _log_grid(self) -> None:
        """Which grid fields the model replaced, and what of the sensor lies outside its grid."""
        seg = self.segmenter
        changes = getattr(seg.predictor, "geometry_changes", [])
        outside = grid_coverage(seg.cfg.sensor, seg.cfg.grid)
        if changes or outside:
            where = "in" if self.params.static_includes_out_of_range else "not in"
            self.get_logger().info(
                f"the model's grid ({', '.join(changes) or 'as configured'}); outside it, "
                f"label 255 and {where} ~/static: {'; '.join(outside) or 'none of the sensor'}")

    # --- callbacks (executor thread): enqueue only ------------------------------------------

    def _on_points(self, msg: PointCloud2) -> None:
        self.stats.count("frames_in")
        self._newest_stamp_ns = stamp_to_ns(msg.header.stamp)
        self._received = time.monotonic()
        if self._queue.put((msg, self._received)):
            self.stats.count("dropped_queue")
            self._log.warn("queue", "worker busy: dropped the oldest queued scan (queue_depth "
                           f"{self.params.queue_depth})")

    def _on_odom(self, poses: MountedPoses, msg: Odometry) -> None:
        try:
            restarted = poses.add_msg(msg)
        except MotionBEVError as exc:
            self.stats.count("bad_odometry")
            self._log.warn("odom", f"ignored an Odometry message: {exc}")
            return
        if restarted:
            self._log.warn("odom_restart", "odometry stamp went back: pose buffer restarted")

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        for param in parameters:
            if param.name in PARAM_FIELDS:
                setattr(self.params, param.name, param.value)
        if self._odometry is not None:
            self._odometry.tolerance_s = self.params.pose_tolerance_s
            self._odometry.wait_s = self.params.pose_wait_s

    def _publish_diagnostics(self) -> None:
        seg = self.segmenter
        report = self.stats.take_period(seg.window_fill)
        info = {"mode": seg.cfg.motion.mode, "model": seg.model_name, "device": str(seg.device),
                "precision": seg.cfg.model.precision, "pose_source": self.params.pose_source,
                "delay_frames": str(seg.delay_frames),
                "points_topic": self.resolve_topic_name(self.params.points_topic)}
        if (spacing := seg.window_spacing_s) is not None:  # 0.1 s is what the model knows
            info["window_spacing_s"] = f"{spacing:.3f}"
        newest, published = self._newest_stamp_ns, self._published_stamp_ns
        if newest is not None and published is not None:  # what max_label_age_s bounds
            info["label_age_s"] = f"{(newest - published) * 1e-9:.3f}"
        self._diag_pub.publish(diagnostic_array(
            report, name=f"{self.get_fully_qualified_name()}: segmentation",
            hardware_id=str(seg.device), info=info, stamp=self.get_clock().now().to_msg()))

    # --- worker threads -----------------------------------------------------------------------

    def _thread(self, name: str, take: Callable[[], Any | None],
                process: Callable[[Any], None]) -> threading.Thread:
        thread = threading.Thread(target=self._run, args=(take, process), name=name, daemon=True)
        thread.start()
        return thread

    def _take_input(self) -> tuple[PointCloud2 | None, float] | None:
        """The next queued cloud; ``(None, now)`` when the window's pending scans are due for a
        flush (``flush_after_s`` without a cloud; latency then counts from the flush)."""
        item = self._queue.get(timeout=0.1)
        after, received, now = self.params.flush_after_s, self._received, time.monotonic()
        if item is None and after > 0 and received is not None and self.segmenter.unlabelled \
                and now - received >= after:
            return None, now
        return item

    def _take_prepared(self) -> Prepared | None:
        try:
            return self._handoff.get(timeout=0.1)
        except queue.Empty:
            return None

    def _hand_over(self, item: tuple[PointCloud2 | None, float]) -> None:
        """Prepare a cloud and wait for the network thread to take it (new clouds meanwhile
        queue up, oldest dropped: ``queue_depth``)."""
        prepared = self._prepare(*item)
        while prepared is not None and not self._stop.is_set():
            try:
                self._handoff.put(prepared, timeout=0.1)
                return
            except queue.Full:
                continue

    def _run(self, take: Callable[[], Any | None], process: Callable[[Any], None]) -> None:
        """Process items from ``take`` (None: nothing yet). An unexpected error fails that scan
        only (counted in ``errors``, logged); after WORKER_MAX_FAILURES_IN_A_ROW in a row, or
        on anything that is not an Exception, the worker stops and takes the process down (exit
        code EXIT_WORKER_FAILED) instead of leaving a node that labels nothing."""
        failures = 0
        while not self._stop.is_set():
            item = take()
            if item is None:
                continue
            try:
                process(item)
                failures = 0
            except Exception as exc:  # noqa: BLE001 - one failing scan must not stop the node
                if self._stop.is_set() or not self.context.ok():
                    return  # publishing raced with shutdown
                failures += 1
                self.stats.count("errors")
                self._log.warn("error", f"failed on a scan: {type(exc).__name__}: {exc}")
                if failures >= WORKER_MAX_FAILURES_IN_A_ROW:
                    self._give_up(f"{failures} scans in a row failed, the last with "
                                  f"{type(exc).__name__}: {exc}")
                    return
            except BaseException as exc:  # SystemExit & co.: nothing sensible to go on with
                self._give_up(f"{type(exc).__name__}: {exc}")
                return

    def _give_up(self, why: str) -> None:
        """Report ERROR and shut the context down: ``main`` then exits EXIT_WORKER_FAILED."""
        self.stats.worker_error = why
        self.get_logger().fatal(f"worker stopped: {why}; exiting so that a supervisor "
                                "(launch respawn, systemd) restarts the node")
        self._publish_diagnostics()
        self.context.try_shutdown()

    def _prepare(self, msg: PointCloud2 | None, received: float) -> Prepared | None:
        """Decode, pose, projection and motion features (and ~/odometry), or with ``msg`` None
        the window's flush; None when skipped or nothing was pending."""
        seg = self.segmenter
        if msg is None:
            flush = self._runner.prepare_flush()
            self.stats.count("flushed", len(flush.pending))
            return Prepared(flush, received) if flush.pending else None
        bad_intensity = seg.bad_intensity
        step = self._runner.prepare(msg)
        if seg.bad_intensity != bad_intensity:
            self.stats.count("bad_intensity", seg.bad_intensity - bad_intensity)
            self._log.warn("intensity", f"{seg.bad_intensity - bad_intensity} points with a NaN "
                           "or Inf intensity: fed to the network as 0")
        scan = step.scan
        if scan is None:
            return None
        if self._odom_pub is not None and scan.pose is not None:
            self._publish_odometry(scan.pose, msg.header, scan.frame_id)
        return Prepared(step, received)

    def _finish(self, prepared: Prepared | None) -> None:
        """Network and gate for the scans a prepared cloud completed; publish their labels."""
        if prepared is None:
            return
        seg, p = self.segmenter, self.params
        stale_before = (self._newest_stamp_ns - int(p.max_label_age_s * 1e9)
                        if p.max_label_age_s > 0 and self._newest_stamp_ns is not None else None)
        # (checked again before publishing, against the newest stamp by then)
        stale, gated = seg.dropped_stale, seg.gate_rejected
        step = self._runner.finish(prepared.step, stale_before_ns=stale_before)
        self.stats.count("gate_rejected", seg.gate_rejected - gated)
        if seg.dropped_stale != stale:
            self.stats.count("dropped_stale", seg.dropped_stale - stale)
            self._log.warn("stale", f"dropped {seg.dropped_stale - stale} label(s) older than "
                           f"max_label_age_s {p.max_label_age_s} s against the newest cloud's "
                           "stamp (the worker is behind, or the stamps jumped ahead)")
        newest = step.scan.stamp_ns if step.scan is not None else self._newest_stamp_ns
        assert newest is not None, "a flush follows a cloud"
        for result in step.results:
            if self._too_old(result.scan.stamp_ns):  # it aged while the network ran
                self.stats.count("dropped_stale")
                continue
            self._publish(result, newest, prepared.received)

    def _too_old(self, stamp_ns: int) -> bool:
        """Older than max_label_age_s against the newest input stamp (never with 0)."""
        limit, newest = self.params.max_label_age_s, self._newest_stamp_ns
        return limit > 0 and newest is not None and newest - stamp_ns > limit * 1e9

    def _publish_odometry(self, world_to_sensor: np.ndarray, header: Any, frame: str) -> None:
        """KISS-ICP per REP-105: odom_frame -> base_frame on ~/odometry (and /tf)."""
        p = self.params
        assert self._odom_pub is not None, "odometry is published with pose_source kiss_icp only"
        pose = odom_to_base(world_to_sensor, self._extrinsics.base_to_sensor(p.base_frame, frame))
        self._odom_pub.publish(odometry_msg(pose, header, p.odom_frame, p.base_frame,
                                            pose_covariance(*p.odometry_stddev)))
        if self._tf_sink is not None:
            self._tf_sink.send(header.stamp, p.odom_frame, p.base_frame, pose)

    def _on_event(self, event: StreamEvent) -> None:
        """A scan skipped by the runner, or a restart: count it and warn (throttled)."""
        self.stats.count(EVENT_COUNTERS[event.kind])
        self._log.warn(event.kind, event.text)

    def _publish(self, result: Result, newest_stamp_ns: int, received: float) -> None:
        t0 = time.perf_counter()
        scan = result.scan
        clouds = result_clouds(result, rclpy_cloud, self.params.static_includes_out_of_range,
                               which=self._wanted_outputs())
        for name, cloud in clouds.items():
            self._pubs[name].publish(cloud)
        if self._bev_pub is not None and result.motion_bev is not None:
            self._bev_pub.publish(motion_image_msg(result.motion_bev, scan.header))
        timings = {**result.timings_ms, "publish": (time.perf_counter() - t0) * 1e3}
        if not result.motion_complete:   # start-up, a restart or (delayed) a flush: fewer channels
            self.stats.count("partial_windows")
        self.stats.record_output(timings, (time.monotonic() - received) * 1e3,
                                 (newest_stamp_ns - scan.stamp_ns) * 1e-9)
        self._published_stamp_ns = scan.stamp_ns

    def _wanted_outputs(self) -> tuple[str, ...]:
        """The output clouds to build: every enabled one, or with ``lazy_outputs`` those that
        something subscribes to."""
        return tuple(name for name, pub in self._pubs.items()
                     if not self.params.lazy_outputs or pub.get_subscription_count() > 0)

    # --- lifecycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the workers (the scans in progress finish; queued ones are discarded)."""
        self._stop.set()
        self._queue.wake()
        if self._odometry is not None:
            self._odometry.close()
        for worker in self._workers:
            worker.join(WORKER_JOIN_S)


def motion_image_msg(image: np.ndarray, header: Any) -> Image:
    """sensor_msgs/Image 32FC1 (rows = rho bins, near first; columns = phi bins)."""
    msg = Image(header=header, height=image.shape[0], width=image.shape[1], encoding="32FC1",
                is_bigendian=False, step=image.shape[1] * 4)
    msg.data = byte_array(image.astype("<f4", copy=False))
    return msg


def _startup_error(text: str) -> int:
    print(f"motionbev_node: error: {text}", file=sys.stderr)
    return EXIT_STARTUP_ERROR


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run motionbev_ros motionbev_node``: exit 0 on Ctrl-C / SIGTERM,
    1 when the worker could not go on (for respawn / systemd to restart the node), 2 with one
    line on stderr when the parameters or the model are unusable."""
    failed = False
    try:
        try:
            rclpy.init(args=args)
        except Exception as exc:  # rcl rejects the command line (e.g. a malformed -p rule)
            hint = (" (a -p list must not mix integers and floats: write 0.0, or pass "
                    "lidar_to_base as a string, lidar_to_base:='0.1 0 0.5 0 0 0')"
                    if "Sequence should be of same type" in str(exc) else "")
            return _startup_error(f"cannot start ROS: {exc}{hint}")
        try:
            node = MotionBEVNode()
        except (MotionBEVError, ParameterException) as exc:
            return _startup_error(str(exc))
        try:
            rclpy.spin(node)
        except ExternalShutdownException:
            pass
        except Exception:
            if node.context.ok():
                raise
            # else: a callback or the wait set raced with the signal's context shutdown
        finally:
            _ignore_stop_signals()  # a second Ctrl-C must not break into the clean-up
            node.close()
            node.destroy_node()
            failed = node.stats.worker_error is not None
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()  # restores the handlers rclpy replaced: ignore them again
        _ignore_stop_signals()
    return EXIT_WORKER_FAILED if failed else 0


def _ignore_stop_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


if __name__ == "__main__":
    sys.exit(main())
