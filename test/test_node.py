"""motionbev_node over real rclpy on loopback DDS: outputs, pose pairing, KISS-ICP, bad input.

Delayed mode: for K input scans the node publishes the first K-7 during the run; the last 7,
which no later scan completes, once no cloud has come for ``flush_after_s`` (the flush).
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from diagnostic_msgs.msg import DiagnosticArray
from helpers.ros import (
    POINT_FIELDS,
    REPO,
    InProcessNode,
    Participant,
    bound_sockets,
    cloud_msg,
    non_loopback,
    odometry_msg,
    publish_sequence,
    scan_records,
    sockets_proc,
    start_node,
    stop_node,
    street_sequence,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from motionbev_core.errors import ModelConfigError
from motionbev_core.io.pointcloud2 import decode
from motionbev_core.model.modelfile import resolve_precision
from motionbev_core.segmenter import bundled_model_path
from motionbev_core.stamps import stamp_to_ns
from motionbev_core.transforms import pose_from_xyzrpy
from motionbev_ros.ros_env import free_domain_id

pytestmark = pytest.mark.ros

OUTPUTS = ("/motionbev/labeled", "/motionbev/moving", "/motionbev/static")
K = 12
DELAY = 7
# Reliable input and a deep queue: no scan may be lost, so counts are exact.
LOSSLESS = {"input_reliability": "reliable", "queue_depth": 50, "diagnostics_period_s": 0.5}


@pytest.fixture(scope="module")
def models(tiny_model) -> dict[str, str]:
    return {mode: str(tiny_model(mode)) for mode in ("delayed", "no_delay")}


def _participant(domain: int, odometry: bool = False) -> Participant:
    part = Participant(domain)
    for topic in OUTPUTS:
        part.subscribe(PointCloud2, topic)
    part.subscribe(DiagnosticArray, "/diagnostics")
    if odometry:
        part.subscribe(Odometry, "/motionbev/odometry")
    return part


@dataclass
class Run:
    seq: Any
    outputs: dict[str, list[PointCloud2]]
    diagnostics: dict[str, str]
    sockets: list[str]
    sockets_from_proc: list[str]
    returncode: int
    stderr: str


def _drive_subprocess(models: dict[str, str], model_path: str | None = None,
                      frames: int = K) -> Run:
    """The node as a subprocess with the shipped params file; publish a drive; SIGINT it."""
    domain = free_domain_id()
    seq = street_sequence(frames=frames)
    part = _participant(domain)
    params = {**LOSSLESS, "model_path": models["delayed"] if model_path is None else model_path}
    proc = start_node(domain, params, params_file=REPO / "config" / "motionbev.yaml")
    try:
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], OUTPUTS, timeout=60, node=proc)
        publish_sequence(clouds, seq.clouds, odom, seq.odometry)
        # the last DELAY scans come from the flush, flush_after_s (1 s) after the last cloud
        part.wait_for(lambda: all(len(part.messages(t)) >= frames for t in OUTPUTS), 60)
        diag = part.wait_diagnostics(lambda d: d.get("frames_out") == str(frames), 10)
        pids = [proc.pid, os.getpid()]
        sockets, from_proc = bound_sockets(pids), sockets_proc(pids)
        time.sleep(0.3)  # nothing more may arrive
        outputs = {t: part.messages(t) for t in OUTPUTS}
    finally:
        returncode, _, stderr = stop_node(proc, signal.SIGINT)
        part.close()
    return Run(seq, outputs, diag, sockets, from_proc, returncode, stderr)


@pytest.fixture(scope="module")
def delayed_run(models) -> Run:
    return _drive_subprocess(models)


def _labels(msg: PointCloud2) -> np.ndarray:
    return np.asarray(decode(msg).records["label"])


def test_delayed_outputs_label_every_input_point(delayed_run):
    run = delayed_run
    labeled = run.outputs["/motionbev/labeled"]
    assert [stamp_to_ns(m.header.stamp) for m in labeled] == run.seq.stamps
    for msg, cloud, rec in zip(labeled, run.seq.clouds, run.seq.records, strict=True):
        assert msg.header.frame_id == cloud.header.frame_id
        assert msg.width * msg.height == cloud.width * cloud.height
        out = decode(msg).records
        assert list(out.dtype.names) == [f.name for f in cloud.fields] + ["label", "moving_prob",
                                                                        "rgb"]
        for name in rec.dtype.names:  # every input field survives, in input order
            np.testing.assert_array_equal(out[name], rec[name])
        assert set(np.unique(out["label"])) <= {0, 1, 255}
        prob = out["moving_prob"]
        assert np.all(np.isnan(prob) == (out["label"] == 255))


def test_moving_and_static_partition_the_finite_points(delayed_run):
    run = delayed_run
    for k, labeled in enumerate(run.outputs["/motionbev/labeled"]):
        label = _labels(labeled)
        rec = run.seq.records[k]
        finite = np.isfinite(np.stack([rec["x"], rec["y"], rec["z"]], 1)).all(1)
        parts = {"moving": label == 1, "static": ((label == 0) | (label == 255)) & finite}
        assert not (parts["moving"] & parts["static"]).any()
        assert np.array_equal(parts["moving"] | parts["static"], finite)
        for name, mask in parts.items():
            msg = run.outputs[f"/motionbev/{name}"][k]
            assert msg.header.stamp == labeled.header.stamp
            assert msg.header.frame_id == labeled.header.frame_id
            out = decode(msg).records
            assert list(out.dtype.names) == list(rec.dtype.names)
            np.testing.assert_array_equal(out["x"], rec["x"][mask])
            np.testing.assert_array_equal(out["time"], rec["time"][mask])


def test_delayed_diagnostics(delayed_run):
    diag = delayed_run.diagnostics
    assert diag["level"] == "0", diag
    assert diag["frames_in"] == str(K) and diag["frames_out"] == str(K)
    for counter in ("dropped_queue", "pose_failures", "bad_messages", "empty_scans", "errors"):
        assert diag[counter] == "0", counter
    assert diag["flushed"] == str(DELAY) and diag["window_fill"] == "0"
    assert diag["partial_windows"] == str(K)   # a full-window scan needs 2 * DELAY + 1 in a row
    assert diag["device"] == "cpu" and diag["model"] == "test-tiny" and diag["mode"] == "delayed"
    assert diag["precision"] == resolve_precision("auto", "cpu")   # the params file's auto
    # the period's mean: 0.7 s for a scan completed by a later one, 0.6 .. 0 for the flushed
    assert 0.0 <= float(diag["stamp_lag_s"]) <= 0.7 + 1e-6
    for key in ("network_ms", "features_ms", "total_ms", "publish_ms", "latency_ms"):
        assert float(diag[key]) > 0, key


def test_only_loopback_sockets(delayed_run):
    run = delayed_run
    assert run.sockets, "found no sockets of the node and the test participant"
    assert non_loopback(run.sockets) == []
    assert non_loopback(run.sockets_from_proc) == []
    if shutil.which("ss"):  # both readers agree, so the /proc fallback is trustworthy
        assert sorted(run.sockets) == sorted(run.sockets_from_proc)


def test_sigint_exits_cleanly(delayed_run):
    assert delayed_run.returncode == 0, delayed_run.stderr
    assert "Traceback" not in delayed_run.stderr


def test_trained_model_finds_the_moving_box(models):
    try:
        bundled_model_path("delayed")
    except ModelConfigError as exc:
        pytest.skip(f"needs the bundled trained model: {exc}")
    run = _drive_subprocess(models, model_path="", frames=2 * DELAY + 6)
    moving = on_box = hits = 0
    # scans 0..6 have only the channels of windows after them, the last 7 (flushed) only those
    # of windows before them; score the complete ones
    for k, msg in list(enumerate(run.outputs["/motionbev/labeled"]))[DELAY:-DELAY]:
        is_moving = _labels(msg) == 1
        box = run.seq.on_box[k]
        moving += is_moving.sum()
        hits += (is_moving & box).sum()
        on_box += box.sum()
    assert moving > 0 and hits / moving >= 0.5, "most moving points must lie on the box"
    assert hits / on_box >= 0.3, "a good part of the box must be found moving"


def _recording_push(node) -> list:
    """Record the scans the node hands to its Segmenter."""
    pushed = []
    prepare = node.segmenter.prepare

    def record(scan):
        pushed.append(scan)
        return prepare(scan)

    node.segmenter.prepare = record
    return pushed


def test_in_process_no_delay_pairs_poses_by_stamp(models):
    """Odometry only at every other scan stamp, each message published after a later cloud: the
    node must interpolate at the cloud stamps (through lidar_to_base), not take the newest pose."""
    domain = free_domain_id()
    lidar_to_base = [0.5, -0.1, 1.2, 0.0, 0.02, 0.1]
    seq = street_sequence(frames=8, base_to_lidar=pose_from_xyzrpy(*lidar_to_base))
    n = len(seq.clouds)
    node = InProcessNode(domain, mode="no_delay", model_path=models["no_delay"],
                         lidar_to_base=lidar_to_base, pose_wait_s=2.0, **LOSSLESS)
    part = _participant(domain)
    try:
        pushed = _recording_push(node.node)
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], OUTPUTS, peer=node)
        published_after = {j: j + 1 for j in range(0, n, 2)} | {n - 1: n - 1}
        for k, cloud in enumerate(seq.clouds):
            clouds.publish(cloud)
            for j in (j for j, after in published_after.items() if after == k):
                odom.publish(seq.odometry[j])
            time.sleep(0.1)
        part.wait_for(lambda: len(part.messages(OUTPUTS[0])) >= n, 30)
        labeled = part.messages(OUTPUTS[0])
        assert [stamp_to_ns(m.header.stamp) for m in labeled] == seq.stamps
        assert [s.stamp_ns for s in pushed] == seq.stamps
        for scan, pose in zip(pushed, seq.poses, strict=True):
            # odd scans are interpolated between base poses: exact up to the lever-arm curvature
            np.testing.assert_allclose(scan.pose, pose, atol=1e-4)
        assert node.node.stats.totals["pose_failures"] == 0
    finally:
        node.close()
        part.close()


def test_parameters_read_only_ranges_and_dynamic(models):
    from rclpy.parameter import Parameter

    node = InProcessNode(free_domain_id(), mode="no_delay", model_path=models["no_delay"])
    try:
        n = node.node
        (rejected,) = n.set_parameters([Parameter("mode", value="delayed")])
        assert not rejected.successful and n.get_parameter("mode").value == "no_delay"
        (out_of_range,) = n.set_parameters([Parameter("pose_tolerance_s", value=5.0)])
        assert not out_of_range.successful
        (ok,) = n.set_parameters([Parameter("pose_tolerance_s", value=0.05)])
        assert ok.successful and n.params.pose_tolerance_s == 0.05
        (flag,) = n.set_parameters([Parameter("static_includes_out_of_range", value=False)])
        assert flag.successful and n.params.static_includes_out_of_range is False
        desc = n.describe_parameter("num_threads")
        assert desc.read_only and desc.integer_range[0].from_value == 1
    finally:
        node.close()


def test_kiss_icp_without_odometry(models):
    domain = free_domain_id()
    seq = street_sequence(frames=6)
    node = InProcessNode(domain, mode="no_delay", model_path=models["no_delay"],
                         pose_source="kiss_icp", **LOSSLESS)
    part = _participant(domain, odometry=True)
    try:
        clouds = part.publisher(PointCloud2, "/points")
        part.wait_connected([clouds], OUTPUTS + ("/motionbev/odometry",), peer=node)
        assert node.node.count_subscribers("/odom") == 0
        assert clouds.get_subscription_count() == 1
        publish_sequence(clouds, seq.clouds)
        n = len(seq.clouds)
        part.wait_for(lambda: len(part.messages(OUTPUTS[0])) >= n
                      and len(part.messages("/motionbev/odometry")) >= n, 60)
        assert [stamp_to_ns(m.header.stamp) for m in part.messages(OUTPUTS[0])] == seq.stamps
        odoms = part.messages("/motionbev/odometry")
        assert [stamp_to_ns(m.header.stamp) for m in odoms] == seq.stamps
        assert all(m.header.frame_id == "odom" and m.child_frame_id == "base_link" for m in odoms)
        first = odoms[0].pose.pose  # KISS-ICP's world frame is the first scan's
        assert (first.position.x, first.position.y, first.orientation.w) == (0.0, 0.0, 1.0)
        # (the street is a corridor: its x motion is unobservable, so no accuracy check here)
        assert np.isfinite([m.pose.pose.position.x for m in odoms]).all()
    finally:
        node.close()
        part.close()


def test_bad_messages_are_counted_and_the_node_goes_on(models, capfd):
    domain = free_domain_id()
    seq = street_sequence(frames=11)
    node = InProcessNode(domain, mode="no_delay", model_path=models["no_delay"], **LOSSLESS)
    part = _participant(domain)
    rec0, stamp0 = seq.records[0], seq.stamps[0]
    fields_no_z = [f for f in POINT_FIELDS if f[0] != "z"]
    nan = scan_records(np.full((50, 3), np.nan))
    bad = {
        1: cloud_msg(rec0, stamp0 + 1, fields=fields_no_z),               # no z field
        2: cloud_msg(rec0, stamp0 + 2, point_step=16),                      # fields overflow
        3: _truncated(cloud_msg(rec0, stamp0 + 3)),                         # data too short
        4: cloud_msg(nan, stamp0 + 4),                                      # NaN only
        5: cloud_msg(scan_records(np.zeros((0, 3))), stamp0 + 5),           # empty
    }
    big = scan_records(decode(seq.clouds[7]).xyz, bigendian=True)
    clouds_in = list(seq.clouds)
    clouds_in[7] = cloud_msg(big, seq.stamps[7], "lidar")                   # valid big-endian
    try:
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], OUTPUTS, peer=node)
        bad_odom = odometry_msg(np.eye(4), seq.stamps[0] + 7)
        bad_odom.pose.pose.orientation.w = 0.0                              # zero quaternion
        stats = node.node.stats.totals
        for k, cloud in enumerate(clouds_in):
            if k == 9:  # odometry gap: no pose newer than scan 9 arrives within pose_wait_s
                part.wait_for(lambda: stats["frames_out"] == 9, 30)  # the worker is idle
                odom.publish(bad_odom)
                clouds.publish(cloud)
                part.wait_for(lambda: stats["pose_failures"] == 1, 10)
            else:
                odom.publish(seq.odometry[k])
                clouds.publish(cloud)
                time.sleep(0.1)
            if k in bad:
                clouds.publish(bad[k])
                time.sleep(0.1)
        good = [s for k, s in enumerate(seq.stamps) if k != 9]
        part.wait_for(lambda: len(part.messages(OUTPUTS[0])) >= len(good), 30)
        diag = part.wait_diagnostics(lambda d: d.get("frames_in") == str(len(clouds_in) + 5)
                                     and d.get("frames_out") == str(len(good)), 10)
        labeled = part.messages(OUTPUTS[0])
        assert [stamp_to_ns(m.header.stamp) for m in labeled] == good
        assert labeled[7].width == clouds_in[7].width  # the big-endian scan was decoded
        np.testing.assert_array_equal(decode(labeled[7]).records["x"], big["x"])
        expected = {"bad_messages": 3, "empty_scans": 2, "pose_failures": 1, "bad_odometry": 1,
                    "dropped_queue": 0, "errors": 0}
        assert {k: int(diag[k]) for k in expected} == expected
        levels = {m.status[0].level[0] for m in part.messages("/diagnostics")}
        assert 1 in levels  # WARN in the periods with failures
        logged = "".join(capfd.readouterr())
        for text in ("no 'z' field", "does not fit in point_step", "data has",
                     "none of its 50 points is valid", "no points", "no pose",
                     "ignored an Odometry message"):
            assert text in logged, text
    finally:
        node.close()
        part.close()


def _truncated(msg: PointCloud2) -> PointCloud2:
    msg.data = msg.data[:-7]
    return msg


def test_stamp_going_back_restarts_the_window(models, capfd):
    """A bag looping: the pending results of the first pass come out first, then a new window."""
    domain = free_domain_id()
    seq = street_sequence(frames=K)
    replay = 4
    # (no flush: the replay may come more than flush_after_s after the first pass)
    node = InProcessNode(domain, model_path=models["delayed"], flush_after_s=0.0, **LOSSLESS)
    part = _participant(domain)
    try:
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], OUTPUTS, peer=node)
        publish_sequence(clouds, seq.clouds, odom, seq.odometry)
        # Let the worker catch up first: a restarted pose buffer would strand queued old scans.
        part.wait_for(lambda: node.node.stats.totals["frames_out"] == K - DELAY, 30)
        publish_sequence(clouds, seq.clouds[:replay], odom, seq.odometry[:replay])
        # (frames_in counts arrivals: wait until the worker has pushed every replayed scan too)
        diag = part.wait_diagnostics(lambda d: d.get("frames_in") == str(K + replay)
                                     and d.get("frames_out") == str(K)
                                     and d.get("window_fill") == str(replay), 30)
        assert diag["window_resets"] == "1"
        labeled = part.messages(OUTPUTS[0])
        assert [stamp_to_ns(m.header.stamp) for m in labeled] == seq.stamps
        logged = "".join(capfd.readouterr())
        assert "motion window restarted" in logged
        assert "odometry stamp went back: pose buffer restarted" in logged
    finally:
        node.close()
        part.close()


def test_motion_bev_debug_image(models):
    """publish_motion_bev: one 32FC1 image per labelled scan, rho x phi bins of the model's grid,
    stamped like the scan; the moving box lights it up once the window is full."""
    from sensor_msgs.msg import Image

    domain = free_domain_id()
    seq = street_sequence(frames=10)
    node = InProcessNode(domain, mode="no_delay", model_path=models["no_delay"],
                         publish_motion_bev=True, **LOSSLESS)
    part = _participant(domain)
    part.subscribe(Image, "/motionbev/motion_bev")
    try:
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], OUTPUTS, peer=node)
        publish_sequence(clouds, seq.clouds, odom, seq.odometry)
        part.wait_for(lambda: len(part.messages("/motionbev/motion_bev")) >= len(seq.clouds), 30)
        images = part.messages("/motionbev/motion_bev")
        assert [stamp_to_ns(m.header.stamp) for m in images] == seq.stamps
        grid = node.node.segmenter.cfg.grid
        for img in images:
            assert (img.height, img.width, img.encoding) == (grid.rho_bins, grid.phi_bins, "32FC1")
        values = [np.frombuffer(bytes(m.data), "<f4") for m in images]
        assert not values[0].any()                 # no motion before the window is full
        assert values[-1].max() > 0.3              # the box has moved by then
    finally:
        node.close()
        part.close()


def test_lazy_outputs_build_only_the_clouds_someone_takes(models):
    """With only ~/labeled subscribed, ~/moving and ~/static are not built; a subscriber that
    joins later gets the clouds from then on; lazy_outputs false builds every enabled one."""
    domain = free_domain_id()
    seq = street_sequence(frames=8)
    node = InProcessNode(domain, mode="no_delay", model_path=models["no_delay"], **LOSSLESS)
    part = Participant(domain)
    labeled, static = OUTPUTS[0], OUTPUTS[2]
    from rclpy.parameter import Parameter

    try:
        part.subscribe(PointCloud2, labeled)
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], [labeled], peer=node)
        assert node.node._wanted_outputs() == ("labeled",)
        publish_sequence(clouds, seq.clouds[:4], odom, seq.odometry[:4])
        assert part.wait_for(lambda: len(part.messages(labeled)) == 4, 30)
        part.subscribe(PointCloud2, static)
        part.wait_connected([], [static], peer=node)
        assert node.node._wanted_outputs() == ("labeled", "static")
        publish_sequence(clouds, seq.clouds[4:], odom, seq.odometry[4:])
        assert part.wait_for(lambda: len(part.messages(static)) == 4, 30)
        assert [stamp_to_ns(m.header.stamp) for m in part.messages(static)] == seq.stamps[4:]
        node.node.set_parameters([Parameter("lazy_outputs", value=False)])
        assert node.node._wanted_outputs() == ("labeled", "moving", "static")
    finally:
        node.close()
        part.close()
