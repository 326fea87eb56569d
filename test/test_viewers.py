"""The shipped viewer configs: RViz and Foxglove colour ~/labeled by label, unknown apart.

The colouring is checked offline: each display's colour rule is applied to real ~/labeled,
~/moving and ~/static messages from the node (real rclpy, loopback DDS).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

import yaml
from helpers.ros import (
    REPO,
    InProcessNode,
    Participant,
    cloud_msg,
    publish_sequence,
    street_sequence,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from motionbev_core.io.pointcloud2 import decode
from motionbev_core.outputs import LABEL_COLORS
from motionbev_core.scan import LABEL_MOVING, LABEL_STATIC, LABEL_UNKNOWN
from motionbev_core.stamps import stamp_to_ns
from motionbev_ros.ros_env import free_domain_id

TOPICS = {name: f"/motionbev/{name}" for name in ("labeled", "moving", "static")}


def _rviz_displays() -> dict[str, dict]:
    cfg = yaml.safe_load((REPO / "config" / "motionbev.rviz").read_text())
    return {d["Topic"]["Value"]: d for d in cfg["Visualization Manager"]["Displays"]
            if d["Class"] == "rviz_default_plugins/PointCloud2"}


def _foxglove_topics() -> dict[str, dict]:
    layout = json.loads((REPO / "config" / "foxglove-layout.json").read_text())
    return layout["configById"][layout["layout"]]["topics"]


def _rviz_colors(display: dict, rec: np.ndarray) -> np.ndarray:
    """uint32 0xRRGGBB per point as RViz colours it with this display (RGB8 or FlatColor)."""
    if display["Color Transformer"] == "RGB8":
        return rec["rgb"].astype(np.float32).view(np.uint32) & 0xFFFFFF
    assert display["Color Transformer"] == "FlatColor"
    r, g, b = (int(v) for v in display["Color"].split(";"))
    return np.full(len(rec), (r << 16) | (g << 8) | b, dtype=np.uint32)


def _foxglove_colors(topic: dict, rec: np.ndarray) -> np.ndarray:
    if topic["colorMode"] == "rgb":
        return rec[topic["colorField"]].astype(np.float32).view(np.uint32) & 0xFFFFFF
    assert topic["colorMode"] == "flat"
    return np.full(len(rec), int(topic["flatColor"][1:7], 16), dtype=np.uint32)


def _with_no_returns(cloud: PointCloud2, records: np.ndarray) -> PointCloud2:
    """``cloud`` with every 50th point a NaN "no return" (labelled unknown)."""
    rec = records.copy()
    rec["x"][::50] = np.nan
    return cloud_msg(rec, stamp_to_ns(cloud.header.stamp), cloud.header.frame_id)


@pytest.fixture(scope="module")
def outputs(tiny_model) -> dict[str, list[np.ndarray]]:
    """Decoded records of the three outputs for a short no-delay drive (untrained tiny model:
    both labels occur; the no-return points are unknown)."""
    model = tiny_model("no_delay")
    domain = free_domain_id()
    seq = street_sequence(frames=4)
    node = InProcessNode(domain, mode="no_delay", model_path=str(model),
                         input_reliability="reliable", queue_depth=10)
    part = Participant(domain)
    try:
        for topic in TOPICS.values():
            part.subscribe(PointCloud2, topic)
        clouds, odom = part.publisher(PointCloud2, "/points"), part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], TOPICS.values(), peer=node)
        publish_sequence(clouds, [_with_no_returns(c, r) for c, r in zip(seq.clouds, seq.records,
                                                                          strict=True)],
                         odom, seq.odometry)
        assert part.wait_for(lambda: all(len(part.messages(t)) == 4 for t in TOPICS.values()), 60)
    finally:
        node.close()
        part.close()
    return {name: [decode(m).records for m in part.messages(t)] for name, t in TOPICS.items()}


@pytest.mark.ros
@pytest.mark.parametrize("viewer", ["rviz", "foxglove"])
def test_labeled_is_coloured_by_label_with_unknown_apart(outputs, viewer):
    config = _rviz_displays() if viewer == "rviz" else _foxglove_topics()
    colors_of = _rviz_colors if viewer == "rviz" else _foxglove_colors
    seen = set()
    for rec in outputs["labeled"]:
        colors = colors_of(config[TOPICS["labeled"]], rec)
        for label, want in LABEL_COLORS.items():
            sel = rec["label"] == label
            assert (colors[sel] == want).all(), f"label {label} drawn in another colour"
            seen |= {label} if sel.any() else set()
    assert seen == {LABEL_STATIC, LABEL_MOVING, LABEL_UNKNOWN}
    assert len(set(LABEL_COLORS.values())) == 3, "static, moving and unknown look different"
    for name, label in (("moving", LABEL_MOVING), ("static", LABEL_STATIC)):
        for rec in outputs[name]:
            assert (colors_of(config[TOPICS[name]], rec) == LABEL_COLORS[label]).all()


def test_the_configs_show_all_three_outputs():
    assert set(_rviz_displays()) == set(TOPICS.values()) == set(_foxglove_topics())
    assert _rviz_displays()[TOPICS["labeled"]]["Enabled"]
