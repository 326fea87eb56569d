"""QoS of the node's topics.

- ``points``: SensorDataQoS (best effort, keep last 5) by default, which matches a best-effort
  LiDAR driver and a reliable one alike; ``input_reliability: reliable`` for bag replay, where
  no scan may be lost.
- ``odom``: best effort (keep last 50) by default: a best-effort reader matches reliable
  publishers (robot_localization, most odometry nodes) and best-effort ones; ``reliable`` with
  ``input_reliability: reliable``.
- outputs: reliable, volatile, keep last ``output_depth``; a best-effort subscriber (rviz,
  SensorDataQoS) matches them too.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

RELIABILITY = {"best_effort": ReliabilityPolicy.BEST_EFFORT, "reliable": ReliabilityPolicy.RELIABLE}
ODOM_DEPTH = 50


def _profile(reliability: str, depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=RELIABILITY[reliability], durability=DurabilityPolicy.VOLATILE)


def points_qos(reliability: str) -> QoSProfile:
    if reliability == "best_effort":
        return qos_profile_sensor_data
    return _profile(reliability, qos_profile_sensor_data.depth)


def odom_qos(reliability: str) -> QoSProfile:
    return _profile(reliability, ODOM_DEPTH)


def output_qos(depth: int) -> QoSProfile:
    return _profile("reliable", depth)


def diagnostics_qos() -> QoSProfile:
    """/diagnostics as diagnostic_updater publishes it: reliable, keep last 10."""
    return _profile("reliable", 10)
