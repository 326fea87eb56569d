"""Converters: ROS 1 .bag / ROS1-profile MCAP / rosbag2 -> rosbag2, SemanticKITTI -> rosbag2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import typer
from helpers.bags import (
    CHATTER_TOPIC,
    CLOUD_TOPIC,
    KINDS,
    ODOM_TOPIC,
    POINTCLOUD2,
    TF_STATIC_TOPIC,
    make_bag,
    plan_messages,
    read_raw,
    store_for,
    street_frames,
    truncate,
    write_bag,
)
from helpers.shared_data import DATA, KITTI_SEQ, OUSTER_MCAP
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability
from typer.testing import CliRunner

from motionbev_core.cli.bags import register
from motionbev_core.errors import BagError
from motionbev_core.io.semantickitti import KittiSequence, write_sequence
from motionbev_core.tools.convert import KITTI_EPOCH_NS, convert_bag, kitti_to_bag


@pytest.fixture(scope="module")
def frames():
    return street_frames(4)


@pytest.fixture()
def cli():
    app = typer.Typer()
    register(app)
    runner = CliRunner()
    return lambda *args: runner.invoke(app, [str(a) for a in args])


def _topics(path: Path) -> dict[str, tuple[str, int, list]]:
    with AnyReader([path]) as reader:
        return {c.topic: (c.msgtype, c.msgcount, c.ext.offered_qos_profiles)
                for c in reader.connections}


def _decoded(path: Path, topic: str) -> list[tuple[int, object]]:
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, f"no topic {topic} in {path}"
        return [(t, reader.deserialize(d, c.msgtype)) for c, t, d in reader.messages(conns)]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_rosbag2_copy_is_byte_identical(tmp_path, frames, storage):
    src = make_bag(tmp_path, "sqlite3" if storage == "mcap" else "mcap", frames)
    summary = convert_bag(src, tmp_path / "out", storage=storage)
    assert read_raw(tmp_path / "out") == read_raw(src)
    assert summary.kind == "rosbag2" and summary.total == len(read_raw(src))
    assert _topics(tmp_path / "out") == _topics(src)
    assert (tmp_path / "out" / f"out.{'db3' if storage == 'sqlite3' else 'mcap'}").is_file()


@pytest.mark.parametrize("kind", ["ros1", "mcap-ros1"])
def test_ros1_becomes_ros2_with_same_content(tmp_path, frames, kind):
    plan = plan_messages(store_for(kind), frames)
    src = write_bag(tmp_path, kind, plan)
    out = tmp_path / "out"
    convert_bag(src, out)
    with AnyReader([out]) as reader:
        assert reader.is2
        got = [(c.topic, c.msgtype, t, reader.deserialize(d, c.msgtype))
               for c, t, d in reader.messages()]
    assert [(g[0], g[1], g[2]) for g in got] == [(p.topic, p.msgtype, p.timestamp) for p in plan]
    for (topic, _, _, msg), p in zip(got, plan, strict=True):
        if topic == CLOUD_TOPIC:
            assert bytes(msg.data) == bytes(p.msg.data)
            assert [f.name for f in msg.fields] == [f.name for f in p.msg.fields]
            assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (
                p.msg.header.stamp.sec, p.msg.header.stamp.nanosec, p.msg.header.frame_id)
        elif topic == ODOM_TOPIC:
            assert msg.pose.pose.position.x == p.msg.pose.pose.position.x
            assert msg.pose.pose.orientation.z == p.msg.pose.pose.orientation.z
            assert msg.child_frame_id == p.msg.child_frame_id
        elif topic == CHATTER_TOPIC:
            assert msg.data == p.msg.data
    qos = _topics(out)[TF_STATIC_TOPIC][2]
    assert qos and qos[0].durability == QosDurability.TRANSIENT_LOCAL
    assert _topics(out)[CHATTER_TOPIC][2] == []


@pytest.mark.skipif(not OUSTER_MCAP.is_file(), reason="shared Ouster MCAP is absent")
def test_real_ros1_mcap_converts(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory

    summary = convert_bag(OUSTER_MCAP, tmp_path / "out")
    assert summary.kind == "mcap-ros1" and summary.total == 273
    clouds = _decoded(tmp_path / "out", "/os1_cloud_node/points")
    with OUSTER_MCAP.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        originals = [(m.log_time, msg) for _, _, m, msg in
                     reader.iter_decoded_messages(topics=["/os1_cloud_node/points"])]
    assert len(clouds) == len(originals) == 2
    for (t, msg), (t0, ref) in zip(clouds, originals, strict=True):
        assert t == t0
        assert (msg.height, msg.width, msg.point_step) == (ref.height, ref.width, ref.point_step)
        assert [(f.name, f.offset, f.datatype) for f in msg.fields] == [
            (f.name, f.offset, f.datatype) for f in ref.fields]
        assert bytes(msg.data) == bytes(ref.data)
        assert msg.header.stamp.sec == ref.header.stamp.secs
        assert msg.header.frame_id == ref.header.frame_id
    assert _topics(tmp_path / "out")["/rosout"][0] == "rosgraph_msgs/msg/Log"


def _check_kitti_bag(out: Path, seq: KittiSequence) -> None:
    clouds = _decoded(out, "/points")
    odoms = _decoded(out, "/odom")
    assert len(clouds) == len(odoms) == len(seq)
    for frame, (t, cloud), (t_odom, odom) in zip(seq, clouds, odoms, strict=True):
        stamp = KITTI_EPOCH_NS + frame.stamp_ns
        assert t == t_odom == stamp
        assert cloud.header.stamp.sec * 10**9 + cloud.header.stamp.nanosec == stamp
        assert cloud.header.frame_id == "velodyne"
        assert [(f.name, f.offset, f.datatype) for f in cloud.fields] == [
            ("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7)]
        points = np.frombuffer(bytes(cloud.data), dtype="<f4").reshape(-1, 4)
        np.testing.assert_array_equal(points, frame.points)
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "velodyne")
        p = odom.pose.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], frame.pose[:3, 3], atol=1e-9)
        q = odom.pose.pose.orientation
        # the rotation's z column from the quaternion equals the pose's
        z_axis = [2 * (q.x * q.z + q.y * q.w), 2 * (q.y * q.z - q.x * q.w),
                  1 - 2 * (q.x**2 + q.y**2)]
        np.testing.assert_allclose(z_axis, frame.pose[:3, 2], atol=1e-9)


def test_kitti_folder_to_bag(tmp_path, frames):
    poses = [f.scan.pose for f in frames]
    points = [np.hstack([f.scan.xyz, f.scan.intensity[:, None]]) for f in frames]
    seq_dir = write_sequence(tmp_path / "seq", [(p, None, t) for p, t in
                                                zip(points, poses, strict=True)],
                             times=[0.1 * k for k in range(len(frames))])
    summary = kitti_to_bag(seq_dir, tmp_path / "out", storage="sqlite3")
    assert summary.messages == {"/points": len(frames), "/odom": len(frames)}
    _check_kitti_bag(tmp_path / "out", KittiSequence(seq_dir))


@pytest.mark.skipif(not KITTI_SEQ.is_dir(), reason="shared KITTI frames are absent")
def test_real_kitti_to_bag(tmp_path):
    kitti_to_bag(KITTI_SEQ, tmp_path / "out")
    _check_kitti_bag(tmp_path / "out", KittiSequence(KITTI_SEQ))


def test_cli_convert_bag_and_refusals(tmp_path, frames, cli):
    src = make_bag(tmp_path, "ros1", frames)
    out = tmp_path / "out"
    result = cli("convert", "bag", src, out, "--storage", "sqlite3")
    assert result.exit_code == 0, result.output
    assert "total" in result.output and (out / "metadata.yaml").is_file()

    before = sorted(p.name for p in tmp_path.iterdir())
    result = cli("convert", "bag", src, out)
    assert _one_error_line(result) == f"error: output {out} exists; pass --force to overwrite it"
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert cli("convert", "bag", src, out, "--force").exit_code == 0

    result = cli("convert", "bag", src, src.with_suffix(".bag2"))
    assert result.exit_code == 0  # any name is fine for a rosbag2 folder


def _one_error_line(result, *needles: object) -> str:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    for needle in needles:
        assert str(needle) in lines[0]
    return lines[0]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("keep", [0.5, 0.999])
def test_cli_convert_truncated_bag(tmp_path, frames, cli, kind, keep):
    src = make_bag(tmp_path, kind, frames)
    truncate(src, keep)
    _one_error_line(cli("convert", "bag", src, tmp_path / "out"), src, "cannot read bag")
    assert sorted(p.name for p in tmp_path.iterdir()) == [src.name]


@pytest.mark.parametrize("bad", ["garbage", "missing", "not-a-bag"])
def test_cli_convert_bad_input(tmp_path, cli, bad):
    src = tmp_path / ("in.mcap" if bad != "not-a-bag" else "in.txt")
    if bad != "missing":
        src.write_bytes(b"not an mcap file at all" * 10)
    _one_error_line(cli("convert", "bag", src, tmp_path / "out"), src)
    assert sorted(p.name for p in tmp_path.iterdir()) == ([] if bad == "missing" else [src.name])


def test_cli_convert_kitti_bad_folder(tmp_path, cli):
    (tmp_path / "seq").mkdir()
    result = cli("convert", "kitti", tmp_path / "seq", tmp_path / "out")
    assert _one_error_line(result) == f"error: {tmp_path / 'seq'}: no velodyne/ folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_convert_refuses_output_inside_input(tmp_path, frames):
    src = make_bag(tmp_path, "mcap", frames)
    with pytest.raises(BagError, match="overlaps input"):
        convert_bag(src, src / "nested")
    with pytest.raises(BagError, match="overlaps input"):
        convert_bag(src, src, overwrite=True)
    assert read_raw(src)  # input untouched


def test_cloud_topic_names_survive(tmp_path, frames):
    src = make_bag(tmp_path, "ros1", frames, cloud_topics=(CLOUD_TOPIC, "/points2"))
    convert_bag(src, tmp_path / "out")
    topics = _topics(tmp_path / "out")
    assert topics[CLOUD_TOPIC][:2] == topics["/points2"][:2] == (POINTCLOUD2, len(frames))


NEBULA_VLP16 = DATA / "nebula-velodyne-rosbag2" / "vlp16" / "1673400471837873222"


@pytest.mark.skipif(not NEBULA_VLP16.is_dir(), reason="shared Nebula bag is absent")
def test_topic_without_definition_is_reported_not_copied(tmp_path):
    # a Humble-era sqlite3 bag: no message definitions, velodyne_msgs unknown to Jazzy
    summary = convert_bag(NEBULA_VLP16, tmp_path / "out")
    assert summary.total == 0
    assert "/velodyne_packets (velodyne_msgs/msg/VelodyneScan, 4 messages)" in summary.warning
    assert _topics(tmp_path / "out") == {}
