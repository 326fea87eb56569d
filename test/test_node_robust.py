"""motionbev_node under hostile input: labelled clouds fed back in, failing scans, a worker that
cannot go on, and stale labels under overload."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from helpers.ros import (
    POINT_FIELDS,
    InProcessNode,
    Participant,
    cloud_msg,
    node_env,
    publish_sequence,
    ros_args,
    start_node,
    stop_node,
    street_sequence,
)
from sensor_msgs.msg import PointCloud2

from motionbev_core.io.pointcloud2 import decode
from motionbev_core.stamps import stamp_to_ns
from motionbev_ros.ros_env import free_domain_id

pytestmark = pytest.mark.ros

LABELED = "/motionbev/labeled"
LOSSLESS = {"input_reliability": "reliable", "queue_depth": 50, "diagnostics_period_s": 0.5,
            "pose_source": "kiss_icp"}


@pytest.fixture(scope="module")
def models(tiny_model) -> dict[str, str]:
    return {mode: str(tiny_model(mode)) for mode in ("delayed", "no_delay")}


def _run(node_params: dict, clouds: list[PointCloud2], wait_for: int, timeout: float = 60.0,
         patch=None) -> tuple[list[PointCloud2], dict[str, int]]:
    domain = free_domain_id()
    node = InProcessNode(domain, **node_params)
    part = Participant(domain)
    part.subscribe(PointCloud2, LABELED)
    try:
        if patch is not None:
            patch(node.node)
        pub = part.publisher(PointCloud2, "/points")
        part.wait_connected([pub], (LABELED,), peer=node)
        publish_sequence(pub, clouds)
        part.wait_for(lambda: len(part.messages(LABELED)) >= wait_for, timeout)
        time.sleep(0.5)
        return part.messages(LABELED), dict(node.node.stats.totals)
    finally:
        node.close()
        part.close()


def _with_output_fields(seq) -> list[PointCloud2]:
    """The sequence's clouds as one node's ~/labeled would carry them: + label, moving_prob."""
    out = []
    for rec, cloud in zip(seq.records, seq.clouds, strict=True):
        dtype = np.dtype({"names": [*rec.dtype.names, "label", "moving_prob"],
                          "formats": [rec.dtype.fields[n][0] for n in rec.dtype.names]
                          + ["u1", "<f4"],
                          "offsets": [rec.dtype.fields[n][1] for n in rec.dtype.names]
                          + [rec.dtype.itemsize, rec.dtype.itemsize + 4],
                          "itemsize": rec.dtype.itemsize + 8})
        full = np.zeros(len(rec), dtype=dtype)
        for name in rec.dtype.names:
            full[name] = rec[name]
        full["label"], full["moving_prob"] = 7, 0.25
        fields = [*POINT_FIELDS, ("label", 2, rec.dtype.itemsize),
                  ("moving_prob", 7, rec.dtype.itemsize + 4)]
        out.append(cloud_msg(full, stamp_to_ns(cloud.header.stamp), fields=fields))
    return out


def test_labelled_input_is_labelled_again(models):
    """A cloud that already had label / moving_prob once killed the worker for good."""
    seq = street_sequence(frames=4)
    params = {"mode": "no_delay", "model_path": models["no_delay"], **LOSSLESS}
    labeled, totals = _run(params, _with_output_fields(seq), wait_for=4)
    assert [stamp_to_ns(m.header.stamp) for m in labeled] == seq.stamps
    for msg in labeled:
        cloud = decode(msg)
        assert [f.name for f in msg.fields].count("label") == 1
        assert set(np.unique(cloud.records["label"])) <= {0, 1, 255}
    assert totals["errors"] == 0 and totals["frames_out"] == 4


def test_a_failing_scan_is_counted_and_the_next_is_labelled(models):
    seq = street_sequence(frames=4)

    def fail_first_publish(node) -> None:
        original, calls = node._publish, []

        def publish(*args):
            calls.append(1)
            if len(calls) == 1:
                raise RuntimeError("injected publish failure")
            return original(*args)

        node._publish = publish

    params = {"mode": "no_delay", "model_path": models["no_delay"], **LOSSLESS}
    labeled, totals = _run(params, seq.clouds, wait_for=3, patch=fail_first_publish)
    assert [stamp_to_ns(m.header.stamp) for m in labeled] == seq.stamps[1:]
    assert totals["errors"] == 1


WORKER_CANNOT_GO_ON = """
import sys
from motionbev_ros import node
def broken(self, *args):
    raise RuntimeError("injected: every scan fails")
setattr(node.MotionBEVNode, sys.argv.pop(1), broken)
sys.exit(node.main(sys.argv[1:]))
"""


@pytest.mark.parametrize(("stage", "pipeline"), [("_prepare", True), ("_finish", True),
                                                 ("_finish", False)],
                         ids=["prepare-thread", "network-thread", "one-worker"])
def test_worker_that_cannot_go_on_exits_non_zero(models, stage, pipeline):
    """The worker once died while the process stayed up, so no supervisor restarted it."""
    domain = free_domain_id()
    params = {"mode": "no_delay", "model_path": models["no_delay"], "pipeline": pipeline,
              **LOSSLESS}
    proc = subprocess.Popen([sys.executable, "-c", WORKER_CANNOT_GO_ON, stage,
                             *ros_args(params)],
                            env=node_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    part = Participant(domain)
    try:
        pub = part.publisher(PointCloud2, "/points")
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        seq = street_sequence(frames=15)
        for cloud in seq.clouds:
            if proc.poll() is not None:
                break
            pub.publish(cloud)
            time.sleep(0.1)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        part.close()
    assert proc.returncode == 1, err
    assert "worker stopped" in err and "injected: every scan fails" in err
    assert "Traceback" not in err


def test_stale_labels_are_dropped_and_counted(models):
    """Delayed labels are 0.7 s old by design: with max_label_age_s 0.3 none may go out."""
    seq = street_sequence(frames=10)
    params = {"mode": "delayed", "model_path": models["delayed"], "max_label_age_s": 0.3,
              "flush_after_s": 0.0, **LOSSLESS}
    labeled, totals = _run(params, seq.clouds, wait_for=1, timeout=5.0)
    assert labeled == []
    assert totals["dropped_stale"] == 10 - 7 and totals["frames_out"] == 0


@pytest.mark.parametrize("pipeline", [True, False], ids=["pipeline", "one-worker"])
def test_a_stream_that_stops_is_flushed(models, pipeline):
    """Delayed mode: the 7 scans no later scan completes come out flush_after_s after the last
    cloud, in order, and the window starts afresh."""
    seq = street_sequence(frames=9)
    params = {"mode": "delayed", "model_path": models["delayed"], "pipeline": pipeline,
              "flush_after_s": 0.3, **LOSSLESS}
    labeled, totals = _run(params, seq.clouds, wait_for=9, timeout=30.0)
    assert [stamp_to_ns(m.header.stamp) for m in labeled] == seq.stamps
    assert totals["flushed"] == 7 and totals["frames_out"] == 9 and totals["errors"] == 0
    # no scan of 9 has the 7 before and the 7 after it that all 8 channels need
    assert totals["partial_windows"] == 9


def test_double_sigint_exits_cleanly(models):
    domain = free_domain_id()
    proc = start_node(domain, {"mode": "no_delay", "model_path": models["no_delay"],
                               **LOSSLESS})
    part = Participant(domain)
    try:
        pub = part.publisher(PointCloud2, "/points")
        deadline = time.monotonic() + 60
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        publish_sequence(pub, street_sequence(frames=3).clouds)
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
        returncode, _, err = stop_node(proc, signal.SIGINT)
    finally:
        part.close()
        stop_node(proc, signal.SIGKILL)
    assert returncode == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
