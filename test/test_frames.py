"""Frames without DDS: base <- sensor from an injected transform source, the fallback, the
warning that names both frames."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from motionbev_core.transforms import pose_from_xyzrpy
from motionbev_ros.frames import Extrinsics

MOUNT = pose_from_xyzrpy(1.2, 0.0, 0.5, 0.0, 0.0, np.pi)


class Tf:
    def __init__(self, known: dict[tuple[str, str], np.ndarray]) -> None:
        self.known, self.calls = known, 0

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        self.calls += 1
        return self.known.get((target, source))


def _extrinsics(tf, given: bool = False) -> tuple[Extrinsics, list[str]]:
    warnings: list[str] = []
    fallback = pose_from_xyzrpy(0.1, 0, 0, 0, 0, 0) if given else np.eye(4)
    return Extrinsics(fallback, given, tf, warnings.append), warnings


def test_tf_wins_and_is_looked_up_once():
    tf = Tf({("base_link", "os_sensor"): MOUNT})
    ext, warnings = _extrinsics(tf, given=True)
    for _ in range(3):
        np.testing.assert_array_equal(ext.base_to_sensor("base_link", "os_sensor"), MOUNT)
    assert tf.calls == 1 and warnings == []


def test_without_tf_the_mismatch_is_warned_once_naming_both_frames():
    ext, warnings = _extrinsics(Tf({}))
    for _ in range(3):
        np.testing.assert_array_equal(ext.base_to_sensor("base_link", "os_sensor"), np.eye(4))
    assert len(warnings) == 1
    assert "'base_link'" in warnings[0] and "'os_sensor'" in warnings[0]
    ext, warnings = _extrinsics(None)
    ext.base_to_sensor("base_link", "velodyne")
    assert "tf2_ros is not importable" in warnings[0]


def test_a_given_lidar_to_base_or_equal_frames_warn_nothing():
    ext, warnings = _extrinsics(Tf({}), given=True)
    assert ext.base_to_sensor("base_link", "velodyne")[0, 3] == 0.1
    ext2, warnings2 = _extrinsics(Tf({}))
    ext2.base_to_sensor("velodyne", "velodyne")
    ext2.base_to_sensor("", "velodyne")
    assert warnings == [] and warnings2 == []



def test_a_scan_that_waits_for_the_first_odometry_uses_that_messages_base_frame():
    """The first cloud can arrive before any odometry: its pose waits for the message, and the
    extrinsic must then be looked up for the message's child frame, not for "no frame yet"
    (that gave the lidar_to_base fallback while TF had the right transform)."""
    from motionbev_core.scan import Scan
    from motionbev_ros.frames import MountedPoses

    class FirstMessageArrivesDuringTheWait:
        def pose(self, scan: Scan) -> np.ndarray:
            mounted.base_frame = "base_link"   # what add_msg does when the message comes
            return np.eye(4)

    ext, _ = _extrinsics(Tf({("base_link", "lidar"): MOUNT}), given=True)
    mounted = MountedPoses(FirstMessageArrivesDuringTheWait(), ext)  # type: ignore[arg-type]
    scan = Scan(xyz=np.zeros((1, 3), np.float32), stamp_ns=1, frame_id="lidar")
    np.testing.assert_array_equal(mounted.pose(scan), MOUNT)
