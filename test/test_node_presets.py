"""Every sensor preset runs the bundled models on the live node (real rclpy, loopback DDS).

The grid belongs to the model: a preset brings sensor facts only, and the points outside the
model's grid are labelled unknown (255) whatever the preset.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from helpers.ros import InProcessNode, Participant, publish_sequence, street_sequence
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from motionbev_core.config import preset_names
from motionbev_core.errors import ModelConfigError
from motionbev_core.io.pointcloud2 import decode
from motionbev_core.scan import LABEL_UNKNOWN
from motionbev_core.segmenter import bundled_model_path
from motionbev_ros.ros_env import free_domain_id

LABELED = "/motionbev/labeled"
LOSSLESS = {"input_reliability": "reliable", "queue_depth": 50}
FRAMES = 9


@pytest.mark.ros
@pytest.mark.parametrize("mode", ["delayed", "no_delay"])
@pytest.mark.parametrize("preset", preset_names())
def test_every_preset_labels_with_the_bundled_model(preset, mode):
    try:
        model = bundled_model_path(mode)
    except ModelConfigError as exc:
        pytest.skip(f"needs the bundled model: {exc}")
    domain = free_domain_id()
    seq = street_sequence(frames=FRAMES)
    node = InProcessNode(domain, sensor_preset=preset, mode=mode, model_path="", **LOSSLESS)
    part = Participant(domain)
    try:
        grid = node.node.segmenter.cfg.grid
        part.subscribe(PointCloud2, LABELED)
        clouds, odom = part.publisher(PointCloud2, "/points"), part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], [LABELED], peer=node)
        publish_sequence(clouds, seq.clouds, odom, seq.odometry)
        # delayed: the last scans come from the flush, flush_after_s after the last cloud
        assert part.wait_for(lambda: len(part.messages(LABELED)) >= FRAMES, 60)
    finally:
        node.close()
        part.close()
    assert model.is_file() and grid.mask_out_of_grid, "the bundled models mask outside points"
    assert (grid.rho_min, grid.rho_max) == (1.85, 50.15), "the grid is the model's"
    labeled = part.messages(LABELED)
    assert len(labeled) == FRAMES
    for msg in labeled:
        rec = decode(msg).records
        label = np.asarray(rec["label"])
        finite = np.isfinite(rec["x"])
        rho, z = np.hypot(rec["x"], rec["y"]).astype(np.float64), rec["z"].astype(np.float64)
        outside = finite & ((rho < grid.rho_min) | (rho > grid.rho_max + 1e-3)
                            | (z < grid.z_min) | (z > grid.z_max + 1e-3))
        inside = finite & (rho < grid.rho_max - 1e-3) & (rho > grid.rho_min) \
            & (z > grid.z_min) & (z < grid.z_max - 1e-3)
        assert outside.any() and (label[outside] == LABEL_UNKNOWN).all()
        assert np.isin(label[inside], (0, 1)).all() and (label[~finite] == LABEL_UNKNOWN).all()
