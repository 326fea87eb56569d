"""The stream runner: decode -> pose -> Segmenter, one scan at a time, for every front end.

The node, the bag tool and the KITTI tool each feed their own inputs to one
:class:`StreamRunner` and write its results their own way. The runner

- times the decode and pose stages and adds them (ms) to the ``timings_ms`` of the result of
  the same scan, in front of the Segmenter's stages;
- skips a scan that cannot be decoded, has no valid point or has no pose (none, or one that
  is not a finite rigid transform within 1e9 m), counts it and reports it (one line) instead
  of failing the stream;
- restarts where :meth:`Segmenter.restart_reason` says so (a time jump,
  :func:`motionbev_core.motion.time_jump`: a stamp going back or a gap above
  ``motion.max_gap_s``; a change of the scans' ``frame_id``): the Segmenter finishes and
  restarts its window and the pose source is reset before it poses the new scan (KISS-ICP
  starts a new map).

Errors of the Segmenter itself are not caught: they are bugs, or fatal for the front end.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from time import perf_counter
from typing import Generic, TypeVar

from motionbev_core.errors import MotionBEVError, PoseError, PoseUnavailable, ScanError
from motionbev_core.motion import MotionOutput
from motionbev_core.poses.source import PoseSource
from motionbev_core.scan import Result, Scan, check_pose
from motionbev_core.segmenter import Segmenter
from motionbev_core.stamps import split_stamp

BAD_INPUT = "bad_input"
EMPTY_SCAN = "empty_scan"
NO_POSE = "no_pose"
RESTART = "restart"
EVENTS = (BAD_INPUT, EMPTY_SCAN, NO_POSE, RESTART)

_log = logging.getLogger(__name__)

M = TypeVar("M")


@dataclass(frozen=True)
class StreamEvent:
    """Something the runner reports: a skipped scan (the first three kinds) or a restart."""

    kind: str                       # one of EVENTS
    text: str                       # one line for a log
    error: Exception | None = None  # why the scan was skipped


@dataclass
class Step:
    """What one :meth:`StreamRunner.push` did (or :meth:`~StreamRunner.prepare`, with the
    network still to run on ``pending``)."""

    scan: Scan | None               # the decoded scan with its pose; None: skipped, or a flush
    results: list[Result] = field(default_factory=list)
    skipped: StreamEvent | None = None
    restarted: bool = False
    pending: list[MotionOutput] = field(default_factory=list)  # for StreamRunner.finish


def log_event(event: StreamEvent) -> None:
    """The default reporter: a warning on the ``motionbev_core.stream`` logger."""
    _log.warning(event.text)


class StreamRunner(Generic[M]):
    """Drives one stream of inputs ``M`` (a message, a file index...) through ``decode``,
    ``poses`` and ``segmenter``; ``report`` gets every :class:`StreamEvent`.

    ``counts`` holds ``frames_in``, ``frames_out`` and one count per event kind.
    """

    def __init__(self, segmenter: Segmenter, poses: PoseSource, decode: Callable[[M], Scan],
                 report: Callable[[StreamEvent], None] = log_event) -> None:
        self.segmenter = segmenter
        self.poses = poses
        self.decode = decode
        self.report = report
        self.counts: Counter[str] = Counter()

    def push(self, item: M, stale_before_ns: int | None = None) -> Step:
        """Decode, pose and segment one input; the results that became complete (those of
        scans stamped before ``stale_before_ns`` are dropped: :meth:`Segmenter.push`)."""
        return self.finish(self.prepare(item), stale_before_ns)

    def prepare(self, item: M) -> Step:
        """:meth:`push` up to the network: decode, pose, :meth:`Segmenter.prepare`. A pipeline
        runs it on one thread and :meth:`finish` on another."""
        self.counts["frames_in"] += 1
        t0 = perf_counter()
        try:
            scan = self.decode(item)
        except MotionBEVError as exc:
            return self._skip(BAD_INPUT, f"dropped a bad input scan: {exc}", exc)
        if not scan.finite.any():
            what = f"none of its {len(scan)} points is valid" if len(scan) else "no points"
            return self._skip(EMPTY_SCAN, f"skipped the scan at {_stamp(scan)}: {what}")
        t1 = perf_counter()
        seg = self.segmenter
        why = seg.restart_reason(scan)
        if why is not None:
            self.poses.reset()  # the Segmenter restarts its window for the same reason
        try:
            scan.pose = check_pose(self.poses.pose(scan))  # a NaN / non-rigid one: no pose
        except (PoseUnavailable, PoseError, ScanError) as exc:
            return self._skip(NO_POSE, f"dropped the scan at {_stamp(scan)}: no pose ({exc})", exc)
        t2 = perf_counter()
        scan.timings_ms.update(decode=(t1 - t0) * 1e3, pose=(t2 - t1) * 1e3)
        pending = seg.prepare(scan)
        if why is not None:
            self.counts[RESTART] += 1
            self.report(StreamEvent(RESTART, f"{why}: motion window restarted, "
                                    f"pose source ({self.poses.name}) reset"))
        return Step(scan, restarted=why is not None, pending=pending)

    def finish(self, step: Step, stale_before_ns: int | None = None) -> Step:
        """The network and the gate for a step from :meth:`prepare`: its results filled in."""
        results = self.segmenter.infer(step.pending, stale_before_ns)
        return replace(step, results=self._finish(results), pending=[])

    def flush(self) -> list[Result]:
        """End of the stream: the results of every scan still in the window."""
        return self.finish(self.prepare_flush()).results

    def prepare_flush(self) -> Step:
        """:meth:`flush` up to the network (for :meth:`finish`, as from :meth:`prepare`): the
        scans still in the window, pending; the window starts afresh."""
        return Step(None, pending=self.segmenter.prepare_flush())

    def _finish(self, results: list[Result]) -> list[Result]:
        for result in results:
            result.timings_ms = {**result.scan.timings_ms, **result.timings_ms}
        self.counts["frames_out"] += len(results)
        return results

    def _skip(self, kind: str, text: str, error: Exception | None = None) -> Step:
        event = StreamEvent(kind, text, error)
        self.counts[kind] += 1
        self.report(event)
        return Step(None, skipped=event)


def _stamp(scan: Scan) -> str:
    sec, nanosec = split_stamp(scan.stamp_ns)
    return f"{sec}.{nanosec:09d}"
