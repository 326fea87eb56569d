"""Node throughput: the installed motionbev_node fed a 120k-point HDL-64 stream over loopback DDS.

    PYTHONPATH=. python bench/node_throughput.py [--rate 10] [--duration 60] \
        [--modes delayed no_delay] [--frames 40] [-p num_threads=2 ...] \
        [--model delayed=A.pt --model no_delay=B.pt]

``--frames`` simulated HDL-64 sweeps (motionbev_core.sim, ~120k points) are played forwards and
backwards (poses stay continuous) for ``--duration`` s at ``--rate`` Hz, each cloud stamped with
the wall clock when it is published and followed by its odometry. Per mode a fresh node is
started as the tests start it (the console script next to this interpreter, else
``python -m motionbev_ros.node``; loopback DDS, its own domain) and this process subscribes to
``/motionbev/labeled`` (with ``--all-outputs`` also to ``~/moving`` and ``~/static``, which the
node builds only while something subscribes). Reported per mode:

- scans in (published), labelled (received; in delayed mode the last N-1 come from the node's
  flush after ``flush_after_s`` without input, counted apart), dropped (published - labelled,
  less those last N-1 when ``-p flush_after_s=0``), the node's own ``dropped_queue`` counter;
- latency: receipt of a labelled cloud - publish of the scan that completed it (for no_delay
  that scan itself, for delayed the one N-1 scans later; the flushed ones are left out),
  p50 / p90 / max;
- label age: receipt - stamp of the labelled scan, p50;
- the node's CPU (percent of one core, over the stream) and peak RSS (VmHWM);
- the node's own stage timings (decode, pose, preprocess, features, encode, network, gate, publish,
  total: the ``*_ms`` means of its ``/diagnostics`` periods during the stream, median over the
  periods).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np

from motionbev_ros.ros_env import free_domain_id, loopback_env

loopback_env(apply=True)

import rclpy  # noqa: E402  (after the loopback environment is in place)
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from motionbev_core.io.pointcloud2 import encode  # noqa: E402
from motionbev_core.sim.sequence import simulate_sequence  # noqa: E402
from motionbev_core.stamps import split_stamp, stamp_to_ns  # noqa: E402
from motionbev_core.transforms import quat_from_matrix  # noqa: E402
from motionbev_ros.cloud_factory import rclpy_cloud  # noqa: E402
from motionbev_ros.params import default_of  # noqa: E402
from motionbev_ros.spin import spin_in_thread  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
STAGES = ("decode", "pose", "preprocess", "features", "encode", "network", "gate", "publish",
          "total")
NODE = "/motionbev"
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
RECORD = np.dtype({"names": ["x", "y", "z", "intensity", "ring", "time"],
                   "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
                   "offsets": [0, 4, 8, 12, 16, 20], "itemsize": 24})


@dataclass
class Frame:
    records: np.ndarray
    pose: np.ndarray


@dataclass
class ModeResult:
    mode: str
    published: int = 0
    labelled: int = 0
    flushed: int = 0      # of those labelled: the delayed window's last scans, at the flush
    expected: int = 0
    node_dropped: int = 0
    latency_ms: list[float] = field(default_factory=list)
    age_ms: list[float] = field(default_factory=list)
    cpu_percent: float = 0.0
    rss_peak_mb: float = 0.0
    stage_ms: dict[str, float] = field(default_factory=dict)
    missing: list[int] = field(default_factory=list)   # stream indices never labelled

    @property
    def dropped(self) -> int:
        return self.expected - self.labelled


def velodyne_records(points: np.ndarray, beams: int = 64) -> np.ndarray:
    """x, y, z, intensity float32, ring (from the elevation) and time (from the azimuth)."""
    rec = np.zeros(len(points), dtype=RECORD)
    for k, name in enumerate(("x", "y", "z", "intensity")):
        rec[name] = points[:, k]
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        elev = np.degrees(np.arctan2(z, np.hypot(x, y)))
        ring = np.rint((2.0 - elev) / 26.8 * (beams - 1))
        rec["ring"] = np.nan_to_num(np.clip(ring, 0, beams - 1)).astype(np.uint16)
        rec["time"] = np.nan_to_num((np.arctan2(y, x) + np.pi) / (2 * np.pi)) * 0.1
    return rec


def simulated_frames(frames: int, seed: int) -> list[Frame]:
    return [Frame(velodyne_records(f.points), f.pose)
            for f in simulate_sequence(frames, "hdl64", seed=seed, scenario="cruise")]


def ping_pong(n: int, count: int) -> list[int]:
    """0, 1, .., n-1, n-2, .., 1, 0, 1, ..: ``count`` indices with continuous neighbours."""
    cycle = list(range(n)) + list(range(n - 2, 0, -1)) or [0]
    return [cycle[k % len(cycle)] for k in range(count)]


def header(stamp_ns: int, frame_id: str) -> Header:
    sec, nanosec = split_stamp(stamp_ns)
    head = Header(frame_id=frame_id)
    head.stamp.sec, head.stamp.nanosec = sec, nanosec
    return head


def odometry(pose: np.ndarray, stamp_ns: int) -> Odometry:
    msg = Odometry(header=header(stamp_ns, "odom"), child_frame_id="base_link")
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in pose[:3, 3])
    q.x, q.y, q.z, q.w = (float(v) for v in quat_from_matrix(pose[:3, :3]))
    return msg


def proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_rss_peak_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def start_node(domain_id: int, params: dict[str, object], log: IO[str]) -> subprocess.Popen:
    """The node with its stderr to ``log`` (a file: a pipe nobody reads would block the node
    once its warnings fill the pipe's buffer)."""
    script = Path(sys.executable).parent / "motionbev_node"
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "motionbev_ros.node"]
    args = ["--ros-args"]
    for key, value in params.items():
        args += ["-p", f"{key}:={json.dumps(value)}"]
    env = {**os.environ, **loopback_env(domain_id), "PYTHONUNBUFFERED": "1"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    return subprocess.Popen(command + args, env=env, cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=log, text=True, start_new_session=True)


class Bench:
    """This process's participant: publishes the stream, collects labelled clouds."""

    def __init__(self, domain_id: int, all_outputs: bool = False) -> None:
        """``all_outputs``: also subscribe to ~/moving and ~/static (the node builds a cloud
        only while it has a subscriber: parameter ``lazy_outputs``)."""
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("motionbev_throughput", context=self.context)
        self.cloud_pub = self.node.create_publisher(PointCloud2, "points", QOS)
        self.odom_pub = self.node.create_publisher(Odometry, "odom", QOS)
        self.received: list[tuple[int, int]] = []    # (labelled stamp ns, receipt ns)
        self.dropped_queue = 0
        self.stage_ms: dict[str, list[float]] = {}   # the node's per-period stage means
        self._lock = threading.Lock()
        self.labeled_sub = self.node.create_subscription(PointCloud2, f"{NODE}/labeled",
                                                         self._on_labeled, QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.other_subs = [self.node.create_subscription(PointCloud2, f"{NODE}/{name}",
                                                         lambda msg: None, QOS)
                           for name in (("moving", "static") if all_outputs else ())]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = spin_in_thread(self.executor, self.context)

    def _on_labeled(self, msg: PointCloud2) -> None:
        now = time.time_ns()
        with self._lock:
            self.received.append((stamp_to_ns(msg.header.stamp), now))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if "motionbev" in status.name:
                values = {kv.key: kv.value for kv in status.values}
                if "dropped_queue" in values:
                    self.dropped_queue = int(values["dropped_queue"])
                with self._lock:
                    for key, value in values.items():
                        if key.endswith("_ms") and not key.startswith("latency"):
                            self.stage_ms.setdefault(key[:-3], []).append(float(value))

    def wait_connected(self, node: subprocess.Popen, log: IO[str],
                       timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if node.poll() is not None:
                log.seek(0)
                raise SystemExit(f"the node exited with {node.returncode}: {log.read()}")
            if (self.cloud_pub.get_subscription_count() and self.odom_pub.get_subscription_count()
                    and all(sub.get_publisher_count()
                            for sub in [self.labeled_sub, *self.other_subs])):
                return
            time.sleep(0.1)
        raise SystemExit(f"no DDS match with the node within {timeout} s")

    def publish_frame(self, msg: PointCloud2, frame: Frame) -> int:
        """Publish a cloud and its odometry, stamped now; returns the stamp (ns)."""
        stamp = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_stamp(stamp)
        self.cloud_pub.publish(msg)
        self.odom_pub.publish(odometry(frame.pose, stamp))
        return stamp

    def close(self) -> None:
        rclpy.try_shutdown(context=self.context)
        self._thread.join(5.0)
        self.executor.shutdown()


def paced(items: list[int], rate: float, start_ns: int) -> Iterator[tuple[int, int]]:
    """(k, item) of ``items``, each at ``start_ns + k / rate`` on the monotonic clock."""
    period_ns = int(1e9 / rate)
    for k, item in enumerate(items):
        while (delay := start_ns + k * period_ns - time.monotonic_ns()) > 0:
            time.sleep(delay / 1e9)
        yield k, item


def run_mode(mode: str, frames: list[Frame], msgs: list[PointCloud2], args: argparse.Namespace,
             params: dict[str, object]) -> ModeResult:
    domain = free_domain_id()
    bench = Bench(domain, args.all_outputs)
    models = dict(item.split("=", 1) for item in args.model)
    log = tempfile.TemporaryFile("w+")
    node = start_node(domain, {"mode": mode, **params,
                               **({"model_path": models[mode]} if mode in models else {})}, log)
    result = ModeResult(mode)
    try:
        bench.wait_connected(node, log)
        time.sleep(args.settle)
        count = int(round(args.duration * args.rate))
        order = ping_pong(len(frames), count)
        with bench._lock:
            bench.stage_ms.clear()  # the warm-up's periods
        cpu0, t_start = proc_cpu_s(node.pid), time.monotonic_ns()
        published: dict[int, int] = {}       # stamp -> publish index
        publish_ns: list[int] = []
        for k, idx in paced(order, args.rate, t_start):
            stamp = bench.publish_frame(msgs[idx], frames[idx])
            published[stamp] = k
            publish_ns.append(stamp)
        time.sleep(args.drain)
        result.cpu_percent = 100 * (proc_cpu_s(node.pid) - cpu0) / (
            (time.monotonic_ns() - t_start) / 1e9)
        result.rss_peak_mb = proc_rss_peak_mb(node.pid)
        delay = 7 if mode == "delayed" else 0
        result.published = count
        result.expected = count - (0 if params.get("flush_after_s", default_of("flush_after_s"))
                                   else delay)
        with bench._lock:
            received = list(bench.received)
            result.stage_ms = {k: float(np.median(v)) for k, v in bench.stage_ms.items()}
        labelled = set()
        for stamp, receipt in received:
            k = published.get(stamp)
            if k is None:
                continue       # a warm-up or stray message
            labelled.add(k)
            result.labelled += 1
            if k + delay >= count:  # no later scan completed it: the flush did
                result.flushed += 1
                continue
            result.latency_ms.append((receipt - publish_ns[k + delay]) / 1e6)
            result.age_ms.append((receipt - stamp) / 1e6)
        result.node_dropped = bench.dropped_queue
        result.missing = sorted(set(range(result.expected)) - labelled)
    finally:
        if node.poll() is None:
            node.send_signal(2)
        try:
            node.wait(20)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()
        bench.close()
        log.close()
    return result


def parse_params(items: list[str]) -> dict[str, object]:
    params: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"-p wants key=value, got {item!r}")
        try:
            params[key] = json.loads(value)
        except ValueError:
            params[key] = value
    return params


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=10.0, help="scans per second")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of stream per mode")
    parser.add_argument("--modes", nargs="+", default=["delayed", "no_delay"])
    parser.add_argument("--frames", type=int, default=40, help="distinct simulated sweeps")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--settle", type=float, default=3.0, help="s after DDS match")
    parser.add_argument("--drain", type=float, default=3.0, help="s after the last scan")
    parser.add_argument("--model", action="append", default=[], metavar="MODE=PATH",
                        help="model file for a mode (default: the bundled one)")
    parser.add_argument("--all-outputs", action="store_true",
                        help="subscribe to ~/moving and ~/static too (else ~/labeled only)")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        help="node parameter key=value (repeatable), e.g. -p num_threads=1")
    args = parser.parse_args()
    params = parse_params(args.params)
    frames = simulated_frames(args.frames, args.seed)
    points = int(np.median([len(f.records) for f in frames]))
    msgs = [encode(f.records, {}, header(0, "lidar"), rclpy_cloud) for f in frames]
    print(f"{len(frames)} simulated HDL-64 sweeps, median {points:,} points, {args.rate:g} Hz for "
          f"{args.duration:g} s per mode, node params {params or 'defaults'}, "
          f"{os.cpu_count()} CPUs, subscribed: labeled"
          f"{', moving, static' if args.all_outputs else ''}\n")
    results = [run_mode(mode, frames, msgs, args, params) for mode in args.modes]
    print("| mode | scans in | labelled | dropped | node dropped_queue | latency p50 / p90 / max "
          "ms | label age p50 ms | node CPU % | node RSS peak MB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        flushed = f" ({r.flushed} at the flush)" if r.flushed else ""
        print(f"| {r.mode} | {r.published} | {r.labelled}{flushed} | {r.dropped} | "
              f"{r.node_dropped} | "
              f"{percentile(r.latency_ms, 50):.0f} / {percentile(r.latency_ms, 90):.0f} / "
              f"{max(r.latency_ms, default=float('nan')):.0f} | {percentile(r.age_ms, 50):.0f} | "
              f"{r.cpu_percent:.0f} | {r.rss_peak_mb:.0f} |")
    stages = [k for k in STAGES if any(k in r.stage_ms for r in results)]
    print(f"\nnode stages, ms (mean per /diagnostics period, median over the stream)\n"
          f"| mode | {' | '.join(stages)} |\n|---|{'---|' * len(stages)}")
    for r in results:
        print(f"| {r.mode} | " + " | ".join(f"{r.stage_ms.get(k, float('nan')):.1f}"
                                            for k in stages) + " |")
    for r in results:
        if r.missing:
            more = f" and {len(r.missing) - 12} more" if len(r.missing) > 12 else ""
            print(f"{r.mode}: scans never labelled, by index in the stream: "
                  f"{', '.join(map(str, r.missing[:12]))}{more}")
    print("\nsummary: " + "; ".join(
        f"{r.mode} {r.labelled}/{r.expected} labelled, {r.dropped} dropped, latency p50 "
        f"{percentile(r.latency_ms, 50):.0f} ms" for r in results))


if __name__ == "__main__":
    main()
