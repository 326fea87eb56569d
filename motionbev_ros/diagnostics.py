"""Counters and timings of the node, reported on /diagnostics (diagnostic_msgs/DiagnosticArray).

diagnostic_updater is not on PyPI, so the node builds the DiagnosticArray itself: one
DiagnosticStatus per period with cumulative counters, the period's mean stage timings,
end-to-end latency (receipt of the input that completed a result -> publish) and stamp lag
(newest input stamp - published stamp; ~(N-1) scan periods in delayed mode by design).
"""

from __future__ import annotations

import re
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

COUNTERS = ("frames_in", "frames_out", "dropped_queue", "dropped_stale", "pose_failures",
            "bad_messages", "empty_scans", "bad_odometry", "bad_intensity", "window_resets",
            "gate_rejected", "flushed", "partial_windows", "errors")
# Counters whose increase within a period makes the status WARN / ERROR.
WARN_COUNTERS = ("dropped_queue", "dropped_stale", "pose_failures", "bad_messages", "empty_scans",
                 "bad_odometry", "bad_intensity", "window_resets")
ERROR_COUNTERS = ("errors",)


@dataclass
class PeriodReport:
    """What happened since the previous report."""

    totals: dict[str, int]
    period: dict[str, int]
    stage_ms: dict[str, float]           # mean per stage over the period's results
    latency_ms: tuple[float, float] | None  # (mean, max) over the period
    stamp_lag_s: float | None            # mean over the period
    duration_s: float
    worker_error: str | None = None
    window_fill: int = 0


@dataclass
class NodeStats:
    """Thread-safe counters and per-period accumulators."""

    totals: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    worker_error: str | None = None
    _period: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    _stages: defaultdict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    _latency_ms: list[float] = field(default_factory=list)
    _stamp_lag_s: list[float] = field(default_factory=list)
    _since: float = field(default_factory=time.monotonic)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self.totals[name] += n
            self._period[name] += n

    def record_output(self, timings_ms: dict[str, float], latency_ms: float,
                      stamp_lag_s: float) -> None:
        with self._lock:
            self.totals["frames_out"] += 1
            self._period["frames_out"] += 1
            for stage, ms in timings_ms.items():
                self._stages[stage].append(ms)
            self._latency_ms.append(latency_ms)
            self._stamp_lag_s.append(stamp_lag_s)

    def take_period(self, window_fill: int = 0) -> PeriodReport:
        """The report of the period that ends now; starts the next one."""
        now = time.monotonic()
        with self._lock:
            lat = self._latency_ms
            report = PeriodReport(
                totals=dict(self.totals),
                period=dict(self._period),
                stage_ms={k: sum(v) / len(v) for k, v in self._stages.items() if v},
                latency_ms=(sum(lat) / len(lat), max(lat)) if lat else None,
                stamp_lag_s=(sum(self._stamp_lag_s) / len(self._stamp_lag_s)
                             if self._stamp_lag_s else None),
                duration_s=now - self._since,
                worker_error=self.worker_error,
                window_fill=window_fill,
            )
            self._period = dict.fromkeys(COUNTERS, 0)
            self._stages.clear()
            self._latency_ms = []
            self._stamp_lag_s = []
            self._since = now
        return report


def level_and_message(report: PeriodReport) -> tuple[bytes, str]:
    """ERROR when the worker died or failed, WARN on drops/failures in the period, else OK."""
    if report.worker_error:
        return DiagnosticStatus.ERROR, f"worker stopped: {report.worker_error}"
    problems = [f"{report.period[k]} {k.replace('_', ' ')}" for k in ERROR_COUNTERS + WARN_COUNTERS
                if report.period[k]]
    if any(report.period[k] for k in ERROR_COUNTERS):
        return DiagnosticStatus.ERROR, "; ".join(problems)
    if problems:
        return DiagnosticStatus.WARN, "; ".join(problems)
    if report.totals["frames_in"] == 0:
        return DiagnosticStatus.OK, "waiting for scans"
    return DiagnosticStatus.OK, "segmenting"


def diagnostic_array(report: PeriodReport, name: str, hardware_id: str,
                     info: dict[str, str], stamp: Any) -> DiagnosticArray:
    """One DiagnosticStatus: counters, rates, stage means, latency, lag, and static ``info``."""
    level, message = level_and_message(report)
    values = dict(info)
    values.update({k: str(v) for k, v in report.totals.items()})
    values["window_fill"] = str(report.window_fill)
    span = max(report.duration_s, 1e-9)
    values["input_rate_hz"] = f"{report.period['frames_in'] / span:.2f}"
    values["output_rate_hz"] = f"{report.period['frames_out'] / span:.2f}"
    for stage, ms in report.stage_ms.items():
        values[f"{stage}_ms"] = f"{ms:.2f}"
    if report.latency_ms is not None:
        values["latency_ms"] = f"{report.latency_ms[0]:.2f}"
        values["latency_max_ms"] = f"{report.latency_ms[1]:.2f}"
    if report.stamp_lag_s is not None:
        values["stamp_lag_s"] = f"{report.stamp_lag_s:.3f}"
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=v) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg


class ThrottledLog:
    """At most one warning per ``kind`` and message shape (digits ignored) every ``period_s``;
    the next one says how many were suppressed. Silent while ``active()`` is False (shutdown)."""

    def __init__(self, logger: Any, period_s: float = 5.0,
                 active: Callable[[], bool] = lambda: True) -> None:
        self._logger = logger
        self._active = active
        self._period_s = period_s
        self._last: dict[str, float] = {}
        self._suppressed: defaultdict[str, int] = defaultdict(int)
        self._lock = threading.Lock()

    def warn(self, kind: str, text: str) -> None:
        if not self._active():
            return
        key = kind + ":" + re.sub(r"\d+", "#", text)
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(key, -float("inf")) < self._period_s:
                self._suppressed[key] += 1
                return
            self._last[key] = now
            suppressed, self._suppressed[key] = self._suppressed[key], 0
        if suppressed:
            text += f" ({suppressed} similar suppressed in the last {self._period_s:.0f} s)"
        self._logger.warning(text)
