"""Shared rclpy test harness: loopback DDS, synthetic LiDAR messages, a collecting participant.

Importing this module confines the test process's own DDS participants to 127.0.0.1 (Fast DDS
reads its profile once per process, so this must happen before the first rclpy.init). Each
test then passes its own domain id (:func:`motionbev_ros.ros_env.free_domain_id`) to
:class:`Participant`, :class:`InProcessNode` and :func:`node_env`.
"""

from __future__ import annotations

import array
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motionbev_ros.ros_env import loopback_env

loopback_env(apply=True)

import rclpy  # noqa: E402  (after the loopback environment is in place)
from builtin_interfaces.msg import Time  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import PointCloud2, PointField  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from motionbev_core.stamps import stamp_to_ns  # noqa: E402
from motionbev_core.transforms import quat_from_matrix  # noqa: E402
from motionbev_ros.spin import spin_in_thread  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SCAN_PERIOD_NS = 100_000_000
BEAM_ELEVATIONS_DEG = (2.0, -24.8)  # the scenes.street beam fan
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)

# x, y, z, intensity, ring, time (s since the sweep start): a Velodyne-like layout with padding.
POINT_FIELDS = (("x", 7, 0), ("y", 7, 4), ("z", 7, 8), ("intensity", 7, 12), ("ring", 4, 16),
                ("time", 7, 20))
POINT_STEP = 24
_NP_TYPES = {4: "u2", 7: "f4"}


def point_dtype(bigendian: bool = False) -> np.dtype:
    order = ">" if bigendian else "<"
    return np.dtype({"names": [n for n, _, _ in POINT_FIELDS],
                     "formats": [order + _NP_TYPES[d] for _, d, _ in POINT_FIELDS],
                     "offsets": [o for _, _, o in POINT_FIELDS], "itemsize": POINT_STEP})


def scan_records(xyz: np.ndarray, intensity: np.ndarray | None = None, beams: int = 32,
                 bigendian: bool = False) -> np.ndarray:
    """Records with a ring (from the elevation) and a time (from the azimuth) per point."""
    xyz = np.asarray(xyz, dtype=np.float32)
    rec = np.zeros(len(xyz), dtype=point_dtype(bigendian))
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["intensity"] = 0.5 if intensity is None else intensity
    with np.errstate(invalid="ignore"):
        elev = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
        top, bottom = BEAM_ELEVATIONS_DEG
        ring = np.rint((top - elev) / (top - bottom) * (beams - 1))
        rec["ring"] = np.nan_to_num(np.clip(ring, 0, beams - 1)).astype(np.uint16)
        azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
        rec["time"] = np.nan_to_num((azimuth + np.pi) / (2 * np.pi)) * SCAN_PERIOD_NS * 1e-9
    return rec


def ros_time(stamp_ns: int) -> Time:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def cloud_msg(records: np.ndarray, stamp_ns: int, frame_id: str = "lidar",
              fields: Iterable[tuple[str, int, int]] = POINT_FIELDS,
              point_step: int | None = None, bigendian: bool | None = None) -> PointCloud2:
    """An unorganised PointCloud2 of ``records``; ``fields``/``point_step`` may lie (bad clouds)."""
    data = array.array("B")
    data.frombytes(memoryview(np.ascontiguousarray(records).view(np.uint8)))
    if bigendian is None:
        bigendian = records.dtype[0].byteorder == ">"
    step = records.dtype.itemsize if point_step is None else point_step
    return PointCloud2(
        header=Header(stamp=ros_time(stamp_ns), frame_id=frame_id), height=1,
        width=len(records), point_step=step, row_step=step * len(records),
        fields=[PointField(name=n, datatype=d, offset=o, count=1) for n, d, o in fields],
        is_bigendian=bigendian, is_dense=False, data=data)


def odometry_msg(pose: np.ndarray, stamp_ns: int, frame_id: str = "odom",
                 child_frame_id: str = "base_link") -> Odometry:
    msg = Odometry()
    msg.header = Header(stamp=ros_time(stamp_ns), frame_id=frame_id)
    msg.child_frame_id = child_frame_id
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in pose[:3, 3])
    q.x, q.y, q.z, q.w = (float(v) for v in quat_from_matrix(pose[:3, :3]))
    return msg


@dataclass
class Sequence:
    """A synthetic drive: one cloud and one odometry message per scan, with ground truth."""

    clouds: list[PointCloud2]
    odometry: list[Odometry]
    records: list[np.ndarray]
    poses: list[np.ndarray]    # T_world_lidar per scan
    on_box: list[np.ndarray]   # bool [N] per scan: the point hit the moving box

    @property
    def stamps(self) -> list[int]:
        return [stamp_to_ns(c.header.stamp) for c in self.clouds]


def street_sequence(frames: int = 12, base_to_lidar: np.ndarray | None = None,
                    **street_kw: Any) -> Sequence:
    """scenes.street (a box driving past a moving sensor) as ROS messages.

    Odometry is T_world_base = T_world_lidar @ inv(base_to_lidar) (identity by default).
    """
    from helpers.scenes import street

    lidar_to_base = np.eye(4) if base_to_lidar is None else np.linalg.inv(base_to_lidar)
    seq = Sequence([], [], [], [], [])
    for frame in street(frames=frames, **street_kw):
        scan = frame.scan
        rec = scan_records(scan.xyz, scan.intensity)
        seq.clouds.append(cloud_msg(rec, scan.stamp_ns, scan.frame_id))
        seq.odometry.append(odometry_msg(scan.pose @ lidar_to_base, scan.stamp_ns))
        seq.records.append(rec)
        seq.poses.append(scan.pose)
        seq.on_box.append(frame.on_box)
    return seq


# --- participants -----------------------------------------------------------------------------

class Spinner:
    """A context with an executor spinning in a daemon thread."""

    def __init__(self, domain_id: int) -> None:
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._thread: threading.Thread | None = None

    def start(self, *nodes: Node) -> None:
        for node in nodes:
            self.executor.add_node(node)
        self._thread = spin_in_thread(self.executor, self.context)

    def shutdown(self) -> None:
        rclpy.try_shutdown(context=self.context)
        if self._thread is not None:
            self._thread.join(5.0)
        self.executor.shutdown()


class Participant(Spinner):
    """The test's own participant: publishers, and subscribers that collect messages."""

    def __init__(self, domain_id: int, name: str = "motionbev_test") -> None:
        super().__init__(domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.received: defaultdict[str, list[Any]] = defaultdict(list)
        self._lock = threading.Lock()
        self._subs: dict[str, Any] = {}
        self.start(self.node)

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile = RELIABLE) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile = RELIABLE) -> None:
        def collect(msg: Any) -> None:
            with self._lock:
                self.received[topic].append(msg)
        self._subs[topic] = self.node.create_subscription(msg_type, topic, collect, qos)

    def messages(self, topic: str) -> list[Any]:
        with self._lock:
            return list(self.received[topic])

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return predicate()

    def wait_connected(self, publishers: Iterable[Any], topics: Iterable[str],
                       timeout: float = 20.0, node: subprocess.Popen | None = None,
                       peer: InProcessNode | None = None) -> None:
        """Until every publisher has a subscriber and every subscribed topic a publisher.

        With ``node`` (a node subprocess), fail at once with its output if it exits meanwhile.
        With ``peer`` (an in-process node), also until its publishers on ``topics`` see a
        subscriber: discovery matches each side on its own, and a volatile writer that has not
        matched this reader yet does not deliver to it (a first label lost once under load fits
        this; not reproduced).
        """
        pubs, topics = list(publishers), list(topics)
        writers = [] if peer is None else [w for w in peer.node.publishers
                                           if w.topic_name in topics]
        ok = self.wait_for(lambda: (node is not None and node.poll() is not None)
                           or (all(p.get_subscription_count() > 0 for p in pubs + writers)
                               and all(self._subs[t].get_publisher_count() > 0 for t in topics)),
                           timeout)
        if node is not None and node.poll() is not None:
            out, err = node.communicate()
            raise AssertionError(f"the node exited with {node.returncode}:\n{out}\n{err}")
        assert ok, f"no DDS match within {timeout} s (domain {self.domain_id})"

    def latest_diagnostics(self, topic: str = "/diagnostics") -> dict[str, str]:
        """Key/values of the newest motionbev status on /diagnostics ({} when none yet)."""
        for msg in reversed(self.messages(topic)):
            for status in msg.status:
                if "motionbev" in status.name:
                    values = {kv.key: kv.value for kv in status.values}
                    return {"level": str(status.level[0]), "message": status.message, **values}
        return {}

    def wait_diagnostics(self, predicate: Callable[[dict[str, str]], bool],
                         timeout: float) -> dict[str, str]:
        ok = self.wait_for(lambda: predicate(self.latest_diagnostics()), timeout)
        diag = self.latest_diagnostics()
        assert ok, f"diagnostics never satisfied the condition; last: {diag}"
        return diag

    def close(self) -> None:
        self.shutdown()


def publish_sequence(cloud_pub: Any, clouds: Iterable[PointCloud2], odom_pub: Any = None,
                     odometry: Iterable[Odometry] = (), period_s: float = 0.1) -> None:
    """Publish each cloud, then its odometry (so the node must wait for it: pairing by stamp)."""
    odometry = list(odometry)
    for k, cloud in enumerate(clouds):
        cloud_pub.publish(cloud)
        if odom_pub is not None and k < len(odometry):
            odom_pub.publish(odometry[k])
        time.sleep(period_s)


class InProcessNode(Spinner):
    """The MotionBEVNode in this process, in its own context, spun in a thread."""

    def __init__(self, domain_id: int, node_kwargs: dict[str, Any] | None = None,
                 **params: Any) -> None:
        """``node_kwargs`` go to MotionBEVNode (e.g. an injected ``transforms`` source)."""
        from motionbev_ros.node import MotionBEVNode

        super().__init__(domain_id)
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        try:
            self.node = MotionBEVNode(context=self.context, parameter_overrides=overrides,
                                      **(node_kwargs or {}))
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise
        self.start(self.node)

    def close(self) -> None:
        self.node.close()
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.shutdown()


# --- the node as a subprocess -----------------------------------------------------------------

def node_env(domain_id: int) -> dict[str, str]:
    """Environment of a node subprocess: this one + loopback DDS + the repo on PYTHONPATH."""
    env = {**os.environ, **loopback_env(domain_id)}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def ros_args(params: dict[str, Any], params_file: Path | None = None) -> list[str]:
    """``--ros-args [--params-file F] -p k:=v ...`` with every value written as YAML."""
    args = ["--ros-args"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for key, value in params.items():
        if isinstance(value, list):
            value = [float(v) for v in value]
        args += ["-p", f"{key}:={json.dumps(value)}"]  # JSON is YAML: "" and "1.0" stay strings
    return args


def start_node(domain_id: int, params: dict[str, Any], command: list[str] | None = None,
               params_file: Path | None = None) -> subprocess.Popen:
    """Start motionbev_node as a subprocess: by default the installed console script next to
    this interpreter (what ``ros2 run`` starts after colcon), else ``python -m``."""
    script = Path(sys.executable).parent / "motionbev_node"
    command = command or ([str(script)] if script.is_file() else
                          [sys.executable, "-m", "motionbev_ros.node"])
    return subprocess.Popen(command + ros_args(params, params_file), env=node_env(domain_id),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def stop_node(proc: subprocess.Popen, sig: int = signal.SIGINT,
              timeout: float = 20.0) -> tuple[int, str, str]:
    """Send ``sig`` and wait; (returncode, stdout, stderr). Kills it after ``timeout``."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


# --- which sockets are bound where ------------------------------------------------------------

def _is_loopback(host: str) -> bool:
    host = host.strip("[]").split("%")[0]
    if host.startswith("::ffff:"):
        host = host[len("::ffff:"):]
    return host == "::1" or host.startswith("127.")


def sockets_ss(pids: Iterable[int]) -> list[str]:
    """Local addresses ('proto host:port') of the UDP/TCP sockets of ``pids``, from ``ss``."""
    pids = set(pids)
    out = subprocess.run(["ss", "-tuanpH"], capture_output=True, text=True, check=True).stdout
    found = []
    for line in out.splitlines():
        owners = {int(p) for p in re.findall(r"pid=(\d+)", line)}
        if owners & pids:
            cols = line.split()
            found.append(f"{cols[0]} {cols[4]}")
    return found


def _hex_addr(hex_addr: str) -> str:
    """Address of /proc/net/{udp,tcp}[6] (little-endian 32-bit words) as text."""
    host_hex, port_hex = hex_addr.split(":")
    raw = bytes.fromhex(host_hex)
    words = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    if len(words) == 4:
        host = ".".join(str(b) for b in words)
    else:
        import ipaddress

        host = "[" + str(ipaddress.IPv6Address(words)) + "]"
    return f"{host}:{int(port_hex, 16)}"


def sockets_proc(pids: Iterable[int]) -> list[str]:
    """Like :func:`sockets_ss`, from /proc/net and /proc/PID/fd (for machines without ss)."""
    inodes = set()
    for pid in pids:
        fd_dir = Path(f"/proc/{pid}/fd")
        for fd in fd_dir.iterdir() if fd_dir.is_dir() else ():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    found = []
    for proto in ("udp", "udp6", "tcp", "tcp6"):
        path = Path("/proc/net") / proto
        for line in path.read_text().splitlines()[1:] if path.exists() else ():
            cols = line.split()
            if cols[9] in inodes:
                found.append(f"{proto.rstrip('6')} {_hex_addr(cols[1])}")
    return found


def bound_sockets(pids: Iterable[int]) -> list[str]:
    return sockets_ss(pids) if shutil.which("ss") else sockets_proc(pids)


def non_loopback(sockets: Iterable[str]) -> list[str]:
    """The sockets whose local address is not on the loopback interface (0.0.0.0, ::, ...)."""
    return [s for s in sockets if not _is_loopback(s.split()[1].rsplit(":", 1)[0])]
