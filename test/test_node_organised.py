"""An organised cloud (height x width, e.g. an Ouster driver's 128 x 1024) stays organised in
~/labeled; ~/moving and ~/static are unorganised by nature (real rclpy, loopback DDS)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from helpers.ros import (
    InProcessNode,
    Participant,
    publish_sequence,
    street_sequence,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from motionbev_core.io.pointcloud2 import decode
from motionbev_ros.ros_env import free_domain_id

TOPICS = [f"/motionbev/{name}" for name in ("labeled", "moving", "static")]
HEIGHT, WIDTH = 16, 1000


def _organised(cloud: PointCloud2) -> PointCloud2:
    """The first HEIGHT * WIDTH points of ``cloud`` as HEIGHT rows of WIDTH."""
    step = cloud.point_step
    cloud.data = cloud.data[:HEIGHT * WIDTH * step]
    cloud.height, cloud.width, cloud.row_step = HEIGHT, WIDTH, WIDTH * step
    return cloud


@pytest.mark.ros
def test_labeled_keeps_the_input_height_and_width(tiny_model):
    model = tiny_model("no_delay")
    domain = free_domain_id()
    seq = street_sequence(frames=3)
    clouds_in = [_organised(c) for c in seq.clouds]
    node = InProcessNode(domain, mode="no_delay", model_path=str(model),
                         input_reliability="reliable", queue_depth=10)
    part = Participant(domain)
    try:
        for topic in TOPICS:
            part.subscribe(PointCloud2, topic)
        clouds, odom = part.publisher(PointCloud2, "/points"), part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], TOPICS, peer=node)
        publish_sequence(clouds, clouds_in, odom, seq.odometry)
        assert part.wait_for(lambda: all(len(part.messages(t)) == 3 for t in TOPICS), 60)
    finally:
        node.close()
        part.close()
    for msg, cloud in zip(part.messages(TOPICS[0]), clouds_in, strict=True):
        assert (msg.height, msg.width) == (HEIGHT, WIDTH)
        assert msg.row_step == msg.point_step * WIDTH
        out, inp = decode(msg).records, decode(cloud).records
        for name in ("x", "y", "z", "ring"):  # same points, same row-major order
            np.testing.assert_array_equal(out[name], inp[name])
    for topic in TOPICS[1:]:
        assert all(m.height == 1 for m in part.messages(topic))
