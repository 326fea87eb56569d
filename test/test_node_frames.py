"""Frames on the live node (real rclpy, loopback DDS): base <- sensor from an injected TF
source, the frame-mismatch warning, integer / string ``lidar_to_base``, and KISS-ICP odometry
per REP-105 (odom_frame, base_frame, covariance, TF broadcast)."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from helpers.ros import (
    REPO,
    InProcessNode,
    Participant,
    node_env,
    publish_sequence,
    street_sequence,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from motionbev_core.transforms import pose_from_xyzrpy
from motionbev_ros.frames import tf2_available
from motionbev_ros.ros_env import free_domain_id

pytestmark = pytest.mark.ros

LABELED = "/motionbev/labeled"
LOSSLESS = {"input_reliability": "reliable", "queue_depth": 50, "pose_wait_s": 2.0}
MOUNT_XYZRPY = (1.2, 0.0, 0.5, 0.0, 0.0, np.pi)   # yaw 180 deg, 1.2 m ahead of the base
MOUNT = pose_from_xyzrpy(*MOUNT_XYZRPY)
FRAMES = 5


class StaticTf:
    """An injected TF source: one static transform."""

    def __init__(self, target: str, source: str, transform: np.ndarray) -> None:
        self.known = {(target, source): transform}

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        return self.known.get((target, source))


class RecordingSink:
    def __init__(self) -> None:
        self.sent: list[tuple[str, str, np.ndarray]] = []

    def send(self, stamp, parent: str, child: str, transform: np.ndarray) -> None:
        self.sent.append((parent, child, transform))


def _drive(tiny_model, node_kwargs=None, frames: int = FRAMES, odometry: bool = True,
           **params) -> tuple[list, object, InProcessNode, list]:
    """Publish a street drive (lidar mounted by MOUNT on the base) to an in-process no-delay
    node; return (the scans it segmented, the sequence, the closed node, ~/odometry msgs)."""
    domain = free_domain_id()
    seq = street_sequence(frames=frames, base_to_lidar=MOUNT)
    node = InProcessNode(domain, node_kwargs, mode="no_delay",
                         model_path=str(tiny_model("no_delay")), **LOSSLESS, **params)
    pushed = []
    prepare = node.node.segmenter.prepare

    def record(scan):
        pushed.append(scan)
        return prepare(scan)

    node.node.segmenter.prepare = record
    part = Participant(domain)
    try:
        part.subscribe(PointCloud2, LABELED)
        part.subscribe(Odometry, "/motionbev/odometry")
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom] if odometry else [clouds], [LABELED], peer=node)
        publish_sequence(clouds, seq.clouds, odom if odometry else None,
                         seq.odometry if odometry else ())
        assert part.wait_for(lambda: len(part.messages(LABELED)) >= frames, 60)
        time.sleep(0.2)
    finally:
        node.close()
        part.close()
    return pushed, seq, node, part.messages("/motionbev/odometry")


def test_tf_gives_base_to_sensor_and_lidar_to_base_is_only_the_fallback(tiny_model, capfd):
    tf = StaticTf("base_link", "lidar", MOUNT)
    wrong = [0.0, 0.0, 0.0, 0.0, 0.0, 0.3]   # the fallback would rotate every pose
    pushed, seq, _, _ = _drive(tiny_model, {"transforms": tf}, lidar_to_base=wrong)
    assert len(pushed) == FRAMES
    for scan, pose in zip(pushed, seq.poses, strict=True):
        np.testing.assert_allclose(scan.pose, pose, atol=1e-4)
    assert "differs from the cloud frame" not in "".join(capfd.readouterr())


def test_frame_mismatch_without_tf_or_extrinsic_is_warned_once_naming_both(tiny_model, capfd):
    pushed, seq, _, _ = _drive(tiny_model, {"transforms": StaticTf("a", "b", MOUNT)})
    logged = "".join(capfd.readouterr())
    assert logged.count("the base frame 'base_link' differs from the cloud frame 'lidar'") == 1
    # identity was used: the poses are the base's, not the lidar's
    np.testing.assert_allclose(pushed[0].pose, seq.poses[0] @ np.linalg.inv(MOUNT), atol=1e-4)


@pytest.mark.parametrize("value", [[1, 0, 0, 0, 0, 3], "1.2 0 0.5 0 0 3.141592653589793"],
                         ids=["integers", "string"])
def test_lidar_to_base_as_integers_or_a_string(tiny_model, value):
    pushed, seq, _, _ = _drive(tiny_model, frames=2, lidar_to_base=value)
    expected = seq.poses[0] @ np.linalg.inv(MOUNT) @ pose_from_xyzrpy(*(
        [1.0, 0, 0, 0, 0, 3.0] if isinstance(value, list) else MOUNT_XYZRPY))
    np.testing.assert_allclose(pushed[0].pose, expected, atol=1e-4)


def test_a_mixed_list_on_the_command_line_gets_a_hint():
    """rcl refuses a -p list mixing integers and floats before the node runs: one line, with
    the way out."""
    done = subprocess.run([sys.executable, "-m", "motionbev_ros.node", "--ros-args", "-p",
                           "lidar_to_base:=[0.1, 0, 0.5, 0, 0, 0]"],
                          env=node_env(free_domain_id()), cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    error = next(ln for ln in done.stderr.splitlines() if ln.startswith("motionbev_node: error"))
    assert "Sequence should be of same type" in error and "lidar_to_base:='0.1 0 0.5" in error


def test_kiss_icp_odometry_follows_rep_105(tiny_model, capfd):
    sink = RecordingSink()
    pushed, seq, _, odometry = _drive(
        tiny_model, {"transforms": StaticTf("base_footprint", "lidar", MOUNT), "tf_sink": sink},
        frames=4, odometry=False, pose_source="kiss_icp", odom_frame="lidar_odom",
        base_frame="base_footprint", odometry_stddev=[0.1, 0.02])
    assert len(odometry) == 4 and len(sink.sent) == 4
    for msg, (parent, child, transform) in zip(odometry, sink.sent, strict=True):
        assert (msg.header.frame_id, msg.child_frame_id) == ("lidar_odom", "base_footprint")
        assert (parent, child) == ("lidar_odom", "base_footprint")
        cov = np.array(msg.pose.covariance).reshape(6, 6)
        np.testing.assert_allclose(np.diag(cov), [0.01] * 3 + [0.0004] * 3)
        assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
        assert msg.pose.pose.position.x == pytest.approx(transform[0, 3])
    # odom = the base at the first scan: T_odom_base = T_base_lidar T_world_lidar T_lidar_base
    for scan, (_, _, transform) in zip(pushed, sink.sent, strict=True):
        np.testing.assert_allclose(transform, MOUNT @ scan.pose @ np.linalg.inv(MOUNT),
                                   atol=1e-9)
    np.testing.assert_allclose(sink.sent[0][2], np.eye(4), atol=1e-6)


@pytest.mark.skipif(tf2_available(), reason="tf2_ros is importable: the node broadcasts")
def test_kiss_icp_without_tf2_says_so(tiny_model, capfd):
    _drive(tiny_model, frames=2, odometry=False, pose_source="kiss_icp")
    logged = "".join(capfd.readouterr())
    assert "tf2_ros is not importable: no odom_frame -> base_frame transform" in logged
