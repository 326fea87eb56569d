"""Offline bag -> bag segmentation: round trips for every input kind, pose sources, failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import typer
from helpers.bags import (
    CLOUD_FRAME,
    CLOUD_TOPIC,
    KINDS,
    NAN_EVERY,
    ODOM_TOPIC,
    POINTCLOUD2,
    RECEIVE_DELAY_NS,
    TF_STATIC_TOPIC,
    Planned,
    cloud_msg,
    cloud_records,
    list_messages,
    make_bag,
    plan_messages,
    read_raw,
    store_for,
    street_frames,
    truncate,
    write_bag,
)
from helpers.shared_data import KITTI_SEQ, OUSTER_MCAP
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from motionbev_core.cli.bags import register
from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import BagError
from motionbev_core.io.bag_reader import BagReader
from motionbev_core.outputs import MOS_ODOM_TOPIC, MOS_TOPICS
from motionbev_core.scan import Scan
from motionbev_core.segmenter import Segmenter
from motionbev_core.tools.bag import (
    BagOdometryPoses,
    BagSegmentJob,
    BagSummary,
    select_cloud_topic,
    select_pose_topic,
)
from motionbev_core.tools.convert import kitti_to_bag
from motionbev_core.transforms import pose_from_xyzrpy

OUSTER_FIELDS = ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "noise", "range"]
N_FRAMES = 10
# Runtime config of the tests: hdl64 grid bounds (as the model was exported), one torch thread.
RUNTIME = MotionBEVConfig().with_overrides(model={"num_threads": 1})


@pytest.fixture(scope="session")
def model_files(tiny_model) -> dict[str, Path]:
    """Untrained tiny model files, one per motion mode (not the bundled weights)."""
    return {mode: tiny_model(mode) for mode in ("delayed", "no_delay")}


@pytest.fixture(scope="module")
def frames():
    return street_frames(N_FRAMES)


def _job(src: Path, out: Path, model_files, mode: str = "delayed", **kw) -> BagSegmentJob:
    cfg = RUNTIME.with_overrides(motion={"mode": mode})
    return BagSegmentJob(src, out, cfg=cfg, model_path=model_files[mode], **kw)


@pytest.fixture(scope="module", params=KINDS)
def segmented(request, tmp_path_factory, frames, model_files):
    """(kind, input bag, output bag, summary) for each input kind."""
    tmp = tmp_path_factory.mktemp(request.param)
    src = make_bag(tmp, request.param, frames)
    out = tmp / "out"
    summary = _job(src, out, model_files, storage="sqlite3" if request.param == "mcap" else
                   "mcap").run()
    return request.param, src, out, summary


def _messages(path: Path, topic: str) -> list[tuple[int, object]]:
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:  # (an empty filter would read every topic)
            return []
        return [(t, reader.deserialize(d, c.msgtype)) for c, t, d in reader.messages(conns)]


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _fields(msg) -> list[tuple[str, int, int, int]]:
    return [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]


def _rows(msg) -> np.ndarray:
    return np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(-1, msg.point_step)


def _column(msg, name: str, dtype: str) -> np.ndarray:
    offset = {f.name: f.offset for f in msg.fields}[name]
    size = np.dtype(dtype).itemsize
    return np.ascontiguousarray(_rows(msg)[:, offset:offset + size]).view(dtype).reshape(-1)


def test_every_input_message_is_copied(segmented):
    kind, src, out, summary = segmented
    copied = [m for m in read_raw(out) if m[0] not in MOS_TOPICS.values()]
    if kind in ("mcap", "sqlite3"):
        assert sorted(copied) == sorted(read_raw(src))  # byte-identical, same bag times
        with AnyReader([src]) as a, AnyReader([out]) as b:
            qos_in = {c.topic: c.ext.offered_qos_profiles for c in a.connections}
            qos_out = {c.topic: c.ext.offered_qos_profiles for c in b.connections}
        assert {t: qos_out[t] for t in qos_in} == qos_in
        assert qos_in[TF_STATIC_TOPIC]
    else:
        assert sorted(m[:3] for m in copied) == sorted(list_messages(src))
    assert summary.messages_copied == len(copied)


def test_one_labeled_moving_static_per_scan(segmented, frames):
    kind, src, out, summary = segmented
    assert (summary.frames_in, summary.frames_out) == (N_FRAMES, N_FRAMES)
    assert summary.partial_windows == N_FRAMES   # all 8 delayed channels need 15 scans in a row
    assert summary.dropped_no_pose == summary.failed == 0
    assert summary.kind == {"mcap": "rosbag2", "sqlite3": "rosbag2", "ros1": "rosbag1",
                            "mcap-ros1": "mcap-ros1"}[kind]
    stamps = [f.scan.stamp_ns for f in frames]
    # the input clouds were recorded RECEIVE_DELAY_NS after their stamp; outputs use the stamp
    assert [t for t, _ in _messages(out, CLOUD_TOPIC)] == [s + RECEIVE_DELAY_NS for s in stamps]
    for topic in MOS_TOPICS.values():
        msgs = _messages(out, topic)
        assert sorted(t for t, _ in msgs) == stamps  # bag time = the scan's header stamp
        assert all(_stamp(m) == t and m.header.frame_id == CLOUD_FRAME for t, m in msgs)
    assert not _messages(out, MOS_ODOM_TOPIC)


def test_labeled_keeps_every_point_and_field(segmented):
    kind, src, out, summary = segmented
    inputs = {_stamp(m): m for _, m in _messages(out, CLOUD_TOPIC)}
    moving = {t: m for t, m in _messages(out, MOS_TOPICS["moving"])}
    static = {t: m for t, m in _messages(out, MOS_TOPICS["static"])}
    total_points = total_moving = 0
    for t, labeled in _messages(out, MOS_TOPICS["labeled"]):
        cloud = inputs[t]
        n, step = cloud.width * cloud.height, cloud.point_step
        assert labeled.width * labeled.height == n
        in_fields = _fields(cloud)
        assert _fields(labeled)[:len(in_fields)] == in_fields
        assert [f[:3] for f in _fields(labeled)[len(in_fields):]] == [
            ("label", step, 2), ("moving_prob", step + 4, 7), ("rgb", step + 8, 7)]
        np.testing.assert_array_equal(_rows(labeled)[:, :step], _rows(cloud))
        label = _column(labeled, "label", "u1")
        prob = _column(labeled, "moving_prob", "<f4")
        assert set(np.unique(label)) <= {0, 1, 255}
        nan = np.zeros(n, dtype=bool)
        nan[::NAN_EVERY] = True
        assert (label[nan] == 255).all() and np.isnan(prob[nan]).all()
        assert np.isnan(prob[label == 255]).all() and np.isfinite(prob[label != 255]).all()
        for part, want in ((moving[t], label == 1), (static[t], (label != 1) & ~nan)):
            assert _fields(part) == in_fields and part.point_step == step
            np.testing.assert_array_equal(_rows(part), _rows(cloud)[want])
        total_points += n
        total_moving += int((label == 1).sum())
    assert (summary.points, summary.moving) == (total_points, total_moving)


def test_pose_drops_and_bad_clouds_are_counted(tmp_path, frames, model_files):
    store = store_for("sqlite3")
    # odometry starts 250 ms after the first cloud: clouds 0, 1, 2 have no pose
    plan = plan_messages(store, frames, odom_from_ns=frames[0].scan.stamp_ns + 250_000_000)
    clouds = [p for p in plan if p.topic == CLOUD_TOPIC]
    clouds[5].msg.row_step += 1  # data no longer matches row_step * height
    src = write_bag(tmp_path, "sqlite3", plan)
    summary = _job(src, tmp_path / "out", model_files).run()
    assert (summary.frames_in, summary.dropped_no_pose, summary.failed) == (N_FRAMES, 3, 1)
    assert summary.frames_out == N_FRAMES - 4
    assert summary.reasons == {
        "no pose: cloud is older than the buffer: # s before the oldest pose": 3,
        "bad cloud: data has # bytes, expected row_step * height = # * #": 1}
    expected = [f.scan.stamp_ns for k, f in enumerate(frames) if k >= 3 and k != 5]
    labeled = _messages(tmp_path / "out", MOS_TOPICS["labeled"])
    assert sorted(t for t, _ in labeled) == expected
    assert len(_messages(tmp_path / "out", CLOUD_TOPIC)) == N_FRAMES  # the bad one is copied


def test_no_delay_and_kiss_icp(tmp_path, frames, model_files):
    src = make_bag(tmp_path, "mcap", frames[:4], odom=False)
    summary = _job(src, tmp_path / "out", model_files, mode="no_delay", kiss_icp=True).run()
    assert summary.pose_source == "kiss-icp" and summary.frames_out == 4
    odom = _messages(tmp_path / "out", MOS_ODOM_TOPIC)
    assert [t for t, _ in odom] == [f.scan.stamp_ns for f in frames[:4]]
    assert all(m.child_frame_id == CLOUD_FRAME and _stamp(m) == t for t, m in odom)
    first = odom[0][1].pose.pose.position
    assert (first.x, first.y, first.z) == (0.0, 0.0, 0.0)  # KISS-ICP's world = first scan
    # the sensor turns 0.01 rad per scan; KISS-ICP sees it from the walls (the street is a
    # corridor along x, so the forward motion itself is not observable from static geometry)
    last = odom[-1][1].pose.pose.orientation
    assert 2 * np.arcsin(last.z) == pytest.approx(0.03, abs=0.02)


def test_a_stamp_going_back_restarts_kiss_icp_as_in_the_node(tmp_path, frames, model_files):
    """A looping recording: after 4 scans the stamps go back to those of scans 0..2 (with the
    clouds of scans 4..6). KISS-ICP must restart with the window, so that the first scan after
    the jump defines its world frame again (pose exactly identity), as in the node."""
    store = store_for("mcap")
    plan = plan_messages(store, frames[:4], odom=False, chatter=False)
    last = plan[-1].timestamp
    for k in range(3):
        msg = cloud_msg(store, cloud_records(frames[4 + k]), frames[k].scan.stamp_ns)
        plan.append(Planned(CLOUD_TOPIC, POINTCLOUD2, last + (k + 1) * 100_000_000, msg))
    src = write_bag(tmp_path, "mcap", plan)
    summary = _job(src, tmp_path / "out", model_files, mode="no_delay", kiss_icp=True).run()
    assert (summary.frames_in, summary.frames_out, summary.segmenter_resets) == (7, 7, 1)
    odom = _messages(tmp_path / "out", MOS_ODOM_TOPIC)
    assert len(odom) == 7
    first = [m.pose.pose for t, m in odom if t == frames[0].scan.stamp_ns]
    assert len(first) == 2  # scan 0, and the first scan after the jump
    for pose in first:  # both define KISS-ICP's world frame: exactly the identity
        p, q = pose.position, pose.orientation
        assert (p.x, p.y, p.z, q.x, q.y, q.z, q.w) == (0, 0, 0, 0, 0, 0, 1)


def test_failure_midway_leaves_no_output(tmp_path, frames, model_files, monkeypatch):
    src = make_bag(tmp_path, "mcap", frames[:4])
    calls = []

    def broken(self, scan):
        calls.append(scan)
        if len(calls) == 2:
            raise RuntimeError("boom")
        return []

    monkeypatch.setattr(Segmenter, "prepare", broken)
    with pytest.raises(RuntimeError, match="boom"):
        _job(src, tmp_path / "out", model_files).run()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


# ---------------------------------------------------------------- topic / pose selection


def test_a_segmented_bag_is_segmented_again(tmp_path, frames, model_files):
    """Its clouds carry label / moving_prob and it has /mos/* topics: once refused whole."""
    src = make_bag(tmp_path, "mcap", frames[:4])
    first = tmp_path / "first"
    _job(src, first, model_files, mode="no_delay", odom_topic=ODOM_TOPIC).run()
    again = tmp_path / "again"
    summary = _job(first, again, model_files, mode="no_delay", topic=MOS_TOPICS["labeled"],
                   odom_topic=ODOM_TOPIC).run()
    assert (summary.frames_in, summary.frames_out, summary.failed) == (4, 4, 0)
    assert summary.replaced_topics == tuple(sorted(MOS_TOPICS.values()))
    assert any("replaced by this run's output" in w for w in summary.warnings)
    for key, topic in MOS_TOPICS.items():
        msgs = _messages(again, topic)
        assert len(msgs) == 4, key
    for _, msg in _messages(again, MOS_TOPICS["labeled"]):
        assert [f.name for f in msg.fields].count("label") == 1
    assert len(_messages(again, CLOUD_TOPIC)) == 4  # the other topics are still copied


def test_topic_selection(tmp_path, frames):
    src = make_bag(tmp_path, "ros1", frames[:2], cloud_topics=(CLOUD_TOPIC, "/points2"))
    with BagReader(src) as reader:
        with pytest.raises(BagError, match="2 PointCloud2 topics, pick one with --topic: "
                                           "/points, /points2"):
            select_cloud_topic(reader, None)
        assert select_cloud_topic(reader, "/points2") == "/points2"
        with pytest.raises(BagError, match="no PointCloud2 topic '/nope'"):
            select_cloud_topic(reader, "/nope")
        assert select_pose_topic(reader, None) == ODOM_TOPIC
        with pytest.raises(BagError, match="no odometry topic '/chatter'.*candidates: /odom"):
            select_pose_topic(reader, "/chatter")


@pytest.mark.parametrize("with_tf", [True, False])
def test_odometry_child_frame_is_moved_to_the_cloud_frame(tmp_path, frames, with_tf):
    # odometry of base_link; /tf_static says lidar sits at (0.5, 0, 1) in base_link
    src = make_bag(tmp_path, "mcap", frames[:3], odom_child="base_link", chatter=with_tf)
    summary = BagSummary(src, tmp_path / "out")
    with BagReader(src) as reader:
        poses = BagOdometryPoses(reader, ODOM_TOPIC, summary, tolerance_s=0.02, max_gap_s=0.5)
    scan = frames[1].scan
    got = poses.pose(Scan(xyz=scan.xyz, stamp_ns=scan.stamp_ns, frame_id=CLOUD_FRAME))
    extrinsic = pose_from_xyzrpy(0.5, 0.0, 1.0, 0.0, 0.0, 0.0) if with_tf else np.eye(4)
    np.testing.assert_allclose(got, scan.pose @ extrinsic, atol=1e-9)
    assert bool(summary.warnings) != with_tf


# ---------------------------------------------------------------- CLI


@pytest.fixture()
def cli():
    app = typer.Typer()
    register(app)
    runner = CliRunner()
    return lambda *args: runner.invoke(app, [str(a) for a in args])


def _one_error_line(result) -> str:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


@pytest.mark.parametrize("case", ["no-cloud", "two-clouds", "missing-odom-topic", "no-odom",
                                  "truncated", "output-exists", "two-pose-sources"])
def test_cli_errors_are_one_line(tmp_path, frames, model_files, cli, case):
    kw = {"cloud_topics": ()} if case == "no-cloud" else {}
    kw |= {"cloud_topics": (CLOUD_TOPIC, "/points2")} if case == "two-clouds" else {}
    kw |= {"odom": False} if case == "no-odom" else {}
    src = make_bag(tmp_path, "mcap", frames[:2], **kw)
    out = tmp_path / "out"
    args = ["bag", src, out, "--model", model_files["delayed"]]
    if case == "missing-odom-topic":
        args += ["--odom-topic", "/nope"]
    if case == "two-pose-sources":
        args += ["--odom-topic", ODOM_TOPIC, "--kiss-icp"]
    if case == "truncated":
        truncate(src, 0.7)
    if case == "output-exists":
        out.mkdir()
        (out / "keep").write_text("old")
    expected = {
        "no-cloud": "no sensor_msgs/msg/PointCloud2 topic in the bag",
        "two-clouds": "2 PointCloud2 topics, pick one with --topic: /points, /points2",
        "missing-odom-topic": "no odometry topic '/nope'",
        "no-odom": "no pose source: the bag has no nav_msgs/msg/Odometry topic; pass "
                   "--odom-topic TOPIC or --kiss-icp",
        "truncated": "cannot read bag",
        "output-exists": f"output {out} exists; pass --force to overwrite it",
        "two-pose-sources": "choose one pose source",
    }[case]
    assert expected in _one_error_line(cli(*args))
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == (["in", "out"] if case == "output-exists" else ["in"])
    if case == "output-exists":
        assert (out / "keep").read_text() == "old"


def test_cli_force_overwrites_and_prints_summary(tmp_path, frames, model_files, cli):
    src = make_bag(tmp_path, "ros1", frames[:3])
    out = tmp_path / "out"
    out.mkdir()  # an earlier output: --force may replace it
    for name in ("metadata.yaml", "out_0.mcap"):
        (out / name).write_text("old")
    result = cli("bag", src, out, "--model", model_files["no_delay"], "--mode", "no_delay",
                 "--force", "--storage", "sqlite3", "--no-static-includes-out-of-range")
    assert result.exit_code == 0, result.output
    for text in ("frames labelled", "moving", "ms per frame by stage", "network"):
        assert text in result.output
    assert sorted(p.name for p in out.iterdir()) == ["metadata.yaml", "out.db3"]
    assert len(_messages(out, MOS_TOPICS["labeled"])) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.bag", "out"]


# ---------------------------------------------------------------- real recordings


@pytest.mark.slow
@pytest.mark.skipif(not OUSTER_MCAP.is_file(), reason="shared Ouster MCAP is absent")
def test_real_ouster_ros1_mcap_with_kiss_icp(tmp_path, model_files):
    out = tmp_path / "out"
    summary = _job(OUSTER_MCAP, out, model_files, kiss_icp=True).run()
    assert (summary.frames_in, summary.frames_out) == (2, 2)  # delayed: both come at flush
    assert summary.cloud_topic == "/os1_cloud_node/points"
    inputs = {_stamp(m): m for _, m in _messages(out, "/os1_cloud_node/points")}
    labeled = _messages(out, MOS_TOPICS["labeled"])
    assert len(labeled) == 2 and len(_messages(out, MOS_ODOM_TOPIC)) == 2
    for t, msg in labeled:
        cloud = inputs[t]
        assert msg.width * msg.height == 131072 == cloud.width * cloud.height
        assert [f[0] for f in _fields(msg)] == OUSTER_FIELDS + ["label", "moving_prob", "rgb"]
        assert _fields(msg)[:9] == _fields(cloud)
        np.testing.assert_array_equal(_rows(msg)[:, :cloud.point_step], _rows(cloud))
    assert summary.messages_copied == 273


@pytest.mark.slow
@pytest.mark.skipif(not KITTI_SEQ.is_dir(), reason="shared KITTI frames are absent")
def test_real_kitti_converts_and_segments(tmp_path, model_files):
    kitti_to_bag(KITTI_SEQ, tmp_path / "kitti")
    summary = _job(tmp_path / "kitti", tmp_path / "out", model_files).run()
    assert summary.pose_source == "odometry /odom"
    assert (summary.frames_in, summary.frames_out, summary.dropped_no_pose) == (10, 10, 0)
    sizes = sorted(p.stat().st_size // 16 for p in (KITTI_SEQ / "velodyne").glob("*.bin"))
    labeled = _messages(tmp_path / "out", MOS_TOPICS["labeled"])
    assert sorted(m.width for _, m in labeled) == sizes
    assert all(_stamp(m) == t for t, m in labeled)
