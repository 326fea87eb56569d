"""The stream runner: stage timings per result, restarts of window and pose source, skips."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from helpers.scenes import street

from motionbev_core import stream
from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import CloudFormatError, PoseUnavailable
from motionbev_core.motion import time_jump
from motionbev_core.poses.source import GroundTruthPoses
from motionbev_core.scan import Scan
from motionbev_core.segmenter import Segmenter
from motionbev_core.stream import (
    BAD_INPUT,
    EMPTY_SCAN,
    NO_POSE,
    RESTART,
    StreamEvent,
    StreamRunner,
)

FRAMES = street(frames=12, beams=8, azimuths=180)
STAMPS = [f.scan.stamp_ns for f in FRAMES]


class StaticPredictor:
    """Labels every in-grid point static (the runner, not the network, is under test)."""

    name = "static"
    device = "cpu"

    def __init__(self, cfg: MotionBEVConfig) -> None:
        self.cfg = cfg

    def predict(self, proj, channels):
        return np.zeros(len(channels), np.uint8), np.zeros(len(channels), np.float32)


class ScriptedPoses:
    """Ground truth, except for the stamps in ``fail``; logs every call."""

    name = "scripted"

    def __init__(self, fail: tuple[int, ...] = (), tick=None) -> None:
        self.fail, self.tick, self.calls = set(fail), tick, []

    def pose(self, scan: Scan) -> np.ndarray:
        self.calls.append(("pose", scan.stamp_ns))
        if self.tick is not None:
            self.tick(0.5e-3)
        if scan.stamp_ns in self.fail:
            raise PoseUnavailable("no odometry")
        return GroundTruthPoses().pose(scan)

    def reset(self) -> None:
        self.calls.append(("reset", None))


def _segmenter(mode: str) -> Segmenter:
    cfg = MotionBEVConfig().with_overrides(motion={"mode": mode})
    return Segmenter(cfg, predictor=StaticPredictor(cfg))


def _fresh(k: int, stamp_ns: int | None = None) -> Scan:
    scan = FRAMES[k].scan
    return Scan(xyz=scan.xyz, stamp_ns=scan.stamp_ns if stamp_ns is None else stamp_ns,
                pose=scan.pose)


def _runner(mode: str, poses, decode=_fresh):
    events: list[StreamEvent] = []
    return StreamRunner(_segmenter(mode), poses, decode, events.append), events


def test_each_result_carries_the_decode_and_pose_times_of_its_own_scan(monkeypatch):
    clock = [0.0]

    def tick(s: float) -> None:
        clock[0] += s

    monkeypatch.setattr(stream, "perf_counter", lambda: clock[0])

    def decode(k: int) -> Scan:
        tick((k + 1) * 1e-3)  # decoding scan k takes k + 1 ms
        return _fresh(k)

    runner, events = _runner("delayed", ScriptedPoses(tick=tick), decode)
    results = [r for k in range(len(FRAMES)) for r in runner.push(k).results]
    assert len(results) == len(FRAMES) - 7  # delayed: 7 scans still in the window
    results += runner.flush()
    assert [r.scan.stamp_ns for r in results] == STAMPS
    for k, result in enumerate(results):
        timings = result.timings_ms
        assert list(timings)[:2] == ["decode", "pose"]
        assert {"preprocess", "features", "network", "total"} <= set(timings)
        assert timings["decode"] == pytest.approx(k + 1)
        assert timings["pose"] == pytest.approx(0.5)
    assert runner.counts == {"frames_in": 12, "frames_out": 12} and not events


def _stamp_back(k: int) -> Scan:
    """Scan k, except that scan 4 carries the stamp of scan 0 (a looping bag)."""
    return _fresh(k, STAMPS[0] if k == 4 else None)


def test_a_time_jump_restarts_the_window_and_resets_the_pose_source_first():
    poses = ScriptedPoses()
    runner, events = _runner("no_delay", poses, _stamp_back)
    steps = [runner.push(k) for k in range(4)]
    jumped = runner.push(4)
    assert not any(s.restarted for s in steps)
    assert jumped.restarted and [r.scan.stamp_ns for r in jumped.results] == [STAMPS[0]]
    assert poses.calls[-2:] == [("reset", None), ("pose", STAMPS[0])]
    assert runner.counts[RESTART] == 1 == runner.segmenter.resets
    assert [e.kind for e in events] == [RESTART]
    assert events[0].text == (f"scan stamp went back by {(STAMPS[3] - STAMPS[0]) * 1e-9:.3f} s: "
                              "motion window restarted, pose source (scripted) reset")
    runner.push(5)  # scan 5 follows scan 0's stamp by 0.5 s (< max_gap_s): no restart
    assert runner.counts[RESTART] == 1 and poses.calls.count(("reset", None)) == 1


def _two_frames(k: int) -> Scan:
    """Scans 0-5 from ``lidar_front``, the rest from ``lidar_rear`` (another sensor)."""
    scan = _fresh(k)
    scan.frame_id = "lidar_front" if k < 6 else "lidar_rear"
    return scan


@pytest.mark.parametrize("fail", [(), (STAMPS[6],)])
def test_a_frame_change_restarts_the_window_and_labels_every_scan(fail):
    # in the delayed window, scans of the first frame must not get the second's channels; the
    # change counts where the Segmenter takes the first scan of the new frame (7, when 6 has no
    # pose), and every scan that has a pose is labelled once, in order
    poses = ScriptedPoses(fail=fail)
    runner, events = _runner("delayed", poses, _two_frames)
    steps = [runner.push(k) for k in range(len(FRAMES))]
    results = [r for s in steps for r in s.results] + runner.flush()
    first = 7 if fail else 6
    assert [k for k, s in enumerate(steps) if s.restarted] == [first]
    assert [r.scan.stamp_ns for r in steps[first].results] == STAMPS[:6]
    assert [r.scan.stamp_ns for r in results] == [t for t in STAMPS if t not in fail]
    assert runner.counts[RESTART] == 1 == runner.segmenter.resets
    assert events[-1].text == ("frame_id changed from 'lidar_front' to 'lidar_rear': motion "
                               "window restarted, pose source (scripted) reset")
    at = poses.calls.index(("pose", STAMPS[first]))
    assert poses.calls[at - 1] == ("reset", None)        # KISS-ICP starts a new map first


def test_the_restart_says_why():
    assert time_jump(None, 5, 1.0) is None and time_jump(5, 6, 1.0) is None
    assert time_jump(10**9, 10**9, 1.0) == "repeated the previous scan's (is the clock running?)"
    assert time_jump(0, 2 * 10**9, 1.0) == "jumped by 2.000 s (> max_gap_s 1 s)"
    assert time_jump(0, 10**9, 1.0) is None   # a gap of max_gap_s is allowed


def test_a_scan_without_pose_is_skipped_counted_and_logged(caplog):
    runner = StreamRunner(_segmenter("no_delay"), ScriptedPoses(fail=(STAMPS[2],)), _fresh)
    with caplog.at_level(logging.WARNING, logger="motionbev_core.stream"):
        steps = [runner.push(k) for k in range(4)]
    skipped = steps[2]
    assert skipped.scan is None and not skipped.results
    assert skipped.skipped is not None and skipped.skipped.kind == NO_POSE
    assert isinstance(skipped.skipped.error, PoseUnavailable)
    assert [r.scan.stamp_ns for s in steps for r in s.results] == [STAMPS[k] for k in (0, 1, 3)]
    assert runner.counts == {"frames_in": 4, "frames_out": 3, NO_POSE: 1}
    sec, nsec = divmod(STAMPS[2], 10**9)
    assert caplog.messages == [f"dropped the scan at {sec}.{nsec:09d}: no pose (no odometry)"]


class BadPoses(ScriptedPoses):
    """Ground truth, except for ``bad``: a translation of ``value`` (inf: an interpolation that
    overflowed; finite and huge: broken odometry)."""

    def __init__(self, bad: int, value: float) -> None:
        super().__init__()
        self.bad, self.value = bad, value

    def pose(self, scan: Scan) -> np.ndarray:
        pose = super().pose(scan).copy()
        if scan.stamp_ns == self.bad:
            pose[0, 3] = self.value
        return pose


@pytest.mark.parametrize(("value", "why"), [(np.inf, "pose contains NaN or Inf"),
                                            (1e300, "translation of 1e+300 m is beyond 1e+09 m")])
@pytest.mark.parametrize("mode", ["delayed", "no_delay"])
def test_a_bad_pose_from_the_source_is_no_pose_and_loses_no_other_scan(mode, value, why):
    # scan 6 jumps (its stamp goes back) and its pose is bad: it alone is skipped, and the
    # scans pending in a delayed window before it are all labelled
    back = STAMPS[0] + 1
    stamps = {k: back if k == 6 else None for k in range(len(FRAMES))}
    runner, events = _runner(mode, BadPoses(bad=back, value=value),
                             lambda k: _fresh(k, stamps[k]))
    steps = [runner.push(k) for k in range(len(FRAMES))]
    results = [r for s in steps for r in s.results] + runner.flush()
    assert steps[6].skipped is not None and steps[6].skipped.kind == NO_POSE
    assert why in steps[6].skipped.text
    assert [r.scan.stamp_ns for r in results] == [s for k, s in enumerate(STAMPS) if k != 6]
    assert runner.counts[NO_POSE] == 1 and [e.kind for e in events] == [NO_POSE]


def test_bad_and_empty_inputs_are_skipped_and_the_stream_goes_on():
    def decode(k: int) -> Scan:
        if k == 1:
            raise CloudFormatError("no 'z' field")
        if k == 2:
            return Scan(xyz=np.full((5, 3), np.nan, np.float32), stamp_ns=STAMPS[2])
        if k == 3:
            return Scan(xyz=np.zeros((0, 3), np.float32), stamp_ns=STAMPS[3])
        return _fresh(k)

    poses = ScriptedPoses()
    runner, events = _runner("no_delay", poses, decode)
    out = [r.scan.stamp_ns for k in range(6) for r in runner.push(k).results]
    assert out == [STAMPS[k] for k in (0, 4, 5)]
    assert [e.kind for e in events] == [BAD_INPUT, EMPTY_SCAN, EMPTY_SCAN]
    assert "no 'z' field" in events[0].text
    assert "none of its 5 points is valid" in events[1].text and "no points" in events[2].text
    assert len(poses.calls) == 3  # skipped scans never reach the pose source
    assert runner.counts[BAD_INPUT] == 1 and runner.counts[EMPTY_SCAN] == 2


def test_segmenter_errors_are_not_swallowed(monkeypatch):
    runner, _ = _runner("no_delay", ScriptedPoses())

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    for stage in ("prepare", "infer"):  # either half of Segmenter.push
        with monkeypatch.context() as patch:
            patch.setattr(runner.segmenter, stage, broken)
            with pytest.raises(RuntimeError, match="boom"):
                runner.push(0)


@pytest.mark.parametrize("mode", ["delayed", "no_delay"])
def test_prepare_ahead_of_finish_labels_like_push(mode):
    """A pipeline prepares scan k + 1 before it finishes scan k: same labels as push."""
    def run(pipelined: bool) -> list[np.ndarray]:
        cfg = MotionBEVConfig().with_overrides(motion={"mode": mode})
        runner = StreamRunner(Segmenter(cfg), GroundTruthPoses(), _fresh)
        if not pipelined:
            steps = [runner.push(k) for k in range(len(FRAMES))]
        else:
            prepared = [runner.prepare(0)]
            steps = []
            for k in range(1, len(FRAMES) + 1):
                if k < len(FRAMES):
                    prepared.append(runner.prepare(k))
                steps.append(runner.finish(prepared.pop(0)))
        results = [r for step in steps for r in step.results] + runner.flush()
        assert [r.scan.stamp_ns for r in results] == STAMPS
        return [np.stack([r.label, np.nan_to_num(r.moving_prob, nan=-1)]) for r in results]

    for a, b in zip(run(False), run(True), strict=True):
        np.testing.assert_array_equal(a, b)
