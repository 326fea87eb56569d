"""``motionbev play`` / ``motionbev record`` over real rclpy on loopback DDS, and the equivalence of
the live node fed by ``play`` with the offline bag tool.

Timing is never asserted: only what arrives, in which order, with which bytes.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from helpers.bags import (
    CHATTER_TOPIC,
    CLOUD_TOPIC,
    ODOM_TOPIC,
    TF_STATIC_TOPIC,
    TRANSIENT_LOCAL,
    make_bag,
    read_raw,
    street_frames,
)
from helpers.ros import REPO, Participant, node_env, start_node, stop_node
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rosbags.interfaces import QosReliability
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from typer.testing import CliRunner

from motionbev_core.cli.main import app
from motionbev_core.config import load_preset
from motionbev_core.io.bag_messages import POINTCLOUD2
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.io.pointcloud2 import decode
from motionbev_core.outputs import MOS_TOPICS
from motionbev_core.stamps import stamp_to_ns
from motionbev_core.tools.bag import BagSegmentJob
from motionbev_ros.ros_env import free_domain_id
from motionbev_ros.tools.player import playback_qos

pytestmark = pytest.mark.ros

DELAY = 7
LABELED = "/motionbev/labeled"
CLI = [sys.executable, "-m", "motionbev_core.cli"]


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A small rosbag2: 6 clouds, 20 Hz odometry, 3 strings, a latched /tf_static."""
    return make_bag(tmp_path_factory.mktemp("bag"), "mcap", street_frames(6))


def _bag_messages(path, topic):
    """(bag time, raw bytes) of ``topic`` in bag order."""
    return [(t, data) for name, _, t, data in read_raw(path) if name == topic]


def _run_cli(domain: int, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], env=node_env(domain), cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def _start_cli(domain: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *args], env=node_env(domain), cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)


def test_play_publishes_every_message_in_order_with_clock(bag):
    domain = free_domain_id()
    part = Participant(domain)
    types = {CLOUD_TOPIC: PointCloud2, ODOM_TOPIC: Odometry, CHATTER_TOPIC: String,
             "/clock": Clock}
    for topic, msg_type in types.items():
        part.subscribe(msg_type, topic)
    try:
        done = _run_cli(domain, "play", str(bag), "--clock", "--rate", "3",
                        "--wait-for-subscribers", "1")
        assert done.returncode == 0, done.stdout + done.stderr
        expected = {t: _bag_messages(bag, t) for t in (CLOUD_TOPIC, ODOM_TOPIC, CHATTER_TOPIC)}
        assert part.wait_for(lambda: all(len(part.messages(t)) == len(m)
                                         for t, m in expected.items()), 10)
        clock = [stamp_to_ns(m.clock) for m in part.messages("/clock")]
    finally:
        part.close()
    # clouds and odometry arrive in bag order, carrying the bag's content
    clouds = part.messages(CLOUD_TOPIC)
    with BagReader(bag) as reader:
        for msg, (_, data) in zip(clouds, expected[CLOUD_TOPIC], strict=True):
            original = reader.deserialize(data, POINTCLOUD2)
            assert msg.header.stamp.sec == original.header.stamp.sec
            assert msg.header.stamp.nanosec == original.header.stamp.nanosec
            assert bytes(msg.data) == bytes(original.data)
    stamps = [stamp_to_ns(m.header.stamp) for m in part.messages(ODOM_TOPIC)]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert [m.data for m in part.messages(CHATTER_TOPIC)] == ["hello 0", "hello 1", "hello 2"]
    # /clock: the bag time, never going back, from the first message to the last
    bag_times = [t for m in expected.values() for t, _ in m]
    assert len(clock) >= sum(len(m) for m in expected.values())
    assert clock == sorted(clock)
    assert (clock[0], clock[-1]) == (min(bag_times), max(bag_times))
    # tf2_msgs has no Python package here: /tf_static is skipped, and said so
    assert f"skipped {TF_STATIC_TOPIC} (tf2_msgs/msg/TFMessage)" in done.stdout


def test_playback_qos_follows_the_recorded_profiles(bag):
    with BagReader(bag) as reader:
        topics = {t.topic: t for t in reader.topics}
    latched = playback_qos(topics[TF_STATIC_TOPIC])  # recorded transient local, depth 1
    assert (latched.reliability, latched.durability, latched.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 10)
    plain = playback_qos(topics[CLOUD_TOPIC])  # no profile recorded
    assert (plain.reliability, plain.durability, plain.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)
    cloud = topics[CLOUD_TOPIC]
    sensor = TRANSIENT_LOCAL._replace(reliability=QosReliability.BEST_EFFORT, depth=50)
    mixed = (sensor, TRANSIENT_LOCAL)
    for profiles, want in (((sensor,), (ReliabilityPolicy.BEST_EFFORT, 50)),
                           (mixed, (ReliabilityPolicy.RELIABLE, 50))):
        spec = replace(cloud.spec, offered_qos_profiles=profiles)
        qos = playback_qos(replace(cloud, spec=spec))
        assert (qos.reliability, qos.depth) == want
        assert qos.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_play_loop_stops_cleanly_on_ctrl_c(bag):
    domain = free_domain_id()
    part = Participant(domain)
    part.subscribe(String, CHATTER_TOPIC)
    proc = _start_cli(domain, "play", str(bag), "--loop", "--rate", "5", "--topics",
                      CHATTER_TOPIC, "--wait-for-subscribers", "1")
    try:
        looped = part.wait_for(lambda: len(part.messages(CHATTER_TOPIC)) >= 7, 30)
    finally:
        returncode, out, err = stop_node(proc, signal.SIGINT)
        part.close()
    assert looped, out + err
    got = [m.data for m in part.messages(CHATTER_TOPIC)]
    assert got[:7] == ["hello 0", "hello 1", "hello 2"] * 2 + ["hello 0"]
    assert returncode == 0, err
    assert "interrupted" in out and "Traceback" not in err


def test_record_round_trip_keeps_bytes_and_uses_header_stamps(bag, tmp_path):
    domain = free_domain_id()
    out = tmp_path / "recorded"
    recorder = _start_cli(domain, "record", str(out), "--topics",
                          f"{CLOUD_TOPIC},{CHATTER_TOPIC}")
    try:
        played = _run_cli(domain, "play", str(bag), "--topics", CLOUD_TOPIC, "--topics",
                          CHATTER_TOPIC, "--wait-for-subscribers", "1", "--rate", "3",
                          "--start-delay", "0.2")
        assert played.returncode == 0, played.stdout + played.stderr
    finally:
        returncode, rec_out, rec_err = stop_node(recorder, signal.SIGINT)
    assert returncode == 0, rec_out + rec_err
    clouds = _bag_messages(out, CLOUD_TOPIC)
    original = _bag_messages(bag, CLOUD_TOPIC)
    assert [data for _, data in clouds] == [data for _, data in original]
    with BagReader(out) as reader:  # bag time = header stamp (not the source's receipt time)
        assert [t for t, _ in clouds] == [
            stamp_to_ns(reader.deserialize(d, POINTCLOUD2).header.stamp) for _, d in clouds]
    assert [d for _, d in _bag_messages(out, CHATTER_TOPIC)] == [
        d for _, d in _bag_messages(bag, CHATTER_TOPIC)]


@pytest.mark.parametrize("case", ["unknown-topic", "no-subscriber", "bad-rate"])
def test_play_errors_are_one_line(bag, case):
    args = {"unknown-topic": ["--topics", "/nope"],
            "no-subscriber": ["--topics", CHATTER_TOPIC, "--wait-for-subscribers", "1",
                              "--wait-timeout", "0.5"],
            "bad-rate": ["--rate", "0"]}[case]
    result = CliRunner().invoke(app, ["play", str(bag), *args])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert {"unknown-topic": "no topic /nope", "no-subscriber": f"{CHATTER_TOPIC} (0)",
            "bad-rate": "rate must be > 0"}[case] in lines[0]


def _labels_by_stamp(messages) -> dict[int, np.ndarray]:
    return {stamp_to_ns(m.header.stamp): np.asarray(decode(m).records["label"])
            for m in messages}


@pytest.mark.slow
def test_live_node_fed_by_play_labels_like_the_offline_bag_tool(tmp_path, tiny_model):
    frames = street_frames(14)
    src = make_bag(tmp_path, "mcap", frames)
    model = tiny_model("delayed")
    offline = BagSegmentJob(src, tmp_path / "offline", cfg=load_preset("hdl64"),
                            model_path=model).run()
    assert offline.frames_out == len(frames)
    with BagReader(tmp_path / "offline") as reader:
        expected = _labels_by_stamp(reader.deserialize(m.data, POINTCLOUD2)
                                    for m in reader.messages([MOS_TOPICS["labeled"]]))

    domain = free_domain_id()
    part = Participant(domain)
    part.subscribe(PointCloud2, LABELED)
    node = start_node(domain, {"model_path": str(model), "input_reliability": "reliable",
                               "queue_depth": 100, "output_depth": 100, "pose_wait_s": 2.0})
    try:
        part.wait_connected([], [LABELED], timeout=60, node=node)
        played = _run_cli(domain, "play", str(src), "--topics", f"{CLOUD_TOPIC},{ODOM_TOPIC}",
                          "--wait-for-subscribers", "1", "--rate", "2")
        assert played.returncode == 0, played.stdout + played.stderr
        # the last DELAY come from the node's flush, flush_after_s after the last cloud
        part.wait_for(lambda: len(part.messages(LABELED)) >= len(frames), 60)
    finally:
        returncode, _, err = stop_node(node)
        part.close()
    assert returncode == 0, err
    live = _labels_by_stamp(part.messages(LABELED))
    assert sorted(live) == sorted(expected)   # the flushed ones too, as the bag tool's flush
    for stamp, label in live.items():
        np.testing.assert_array_equal(label, expected[stamp], err_msg=f"stamp {stamp}")
    assert any((label == 1).any() for label in live.values())  # not trivially all static
