"""What the stream runner adds per scan on top of Segmenter.push (simulated HDL-64 scans).

    PYTHONPATH=. python bench/stream.py [--frames 20] [--rounds 5]

The runner's own work per scan (empty check, time-jump check, the pose call to
GroundTruthPoses, stage timings) is measured around a stand-in Segmenter that only does what
every real push does first, computing ``scan.finite``, so that the difference is not buried in
the noise of motion features and the network. Each scan is pushed once directly and once
through the runner, alternating scan by scan in one process (machine load hits both alike).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from motionbev_core.config import load_preset
from motionbev_core.motion import MotionOutput, time_jump
from motionbev_core.poses.source import GroundTruthPoses
from motionbev_core.scan import Result, Scan
from motionbev_core.sim.sequence import simulate_sequence
from motionbev_core.stream import StreamRunner


class FiniteOnlySegmenter:
    """The Segmenter interface the runner uses; push computes the finite mask, nothing more."""

    def __init__(self) -> None:
        self.cfg = load_preset("hdl64")
        self.resets = 0
        self._last: int | None = None

    def restart_reason(self, scan: Scan) -> str | None:
        return time_jump(self._last, scan.stamp_ns, self.cfg.motion.max_gap_s)

    def prepare(self, scan: Scan) -> list[MotionOutput]:
        self.resets += int(self.restart_reason(scan) is not None)
        self._last = scan.stamp_ns
        scan.finite.any()
        return []

    def infer(self, outputs: list[MotionOutput],
              stale_before_ns: int | None = None) -> list[Result]:
        return []

    def push(self, scan: Scan) -> list[Result]:
        return self.infer(self.prepare(scan))

    def prepare_flush(self) -> list[MotionOutput]:
        return []


def fixed_cost_us(pushes: int = 2000) -> float:
    """Median µs the runner adds per push of a 100-point scan: its per-scan fixed cost
    (per-point work is the finite mask alone, which the Segmenter would compute anyway)."""
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-20, 20, (100, 3)).astype(np.float32)
    direct = FiniteOnlySegmenter()
    runner = StreamRunner(FiniteOnlySegmenter(), GroundTruthPoses(),  # type: ignore[arg-type]
                          lambda scan: scan)
    pose = np.eye(4)
    extra = []
    for k in range(pushes):
        a, b = (Scan(xyz=xyz, stamp_ns=k * 100_000_000, pose=pose) for _ in range(2))
        t0 = time.perf_counter()
        direct.push(a)
        t1 = time.perf_counter()
        runner.push(b)
        t2 = time.perf_counter()
        extra.append(((t2 - t1) - (t1 - t0)) * 1e6)
    return float(np.median(extra))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    frames = list(simulate_sequence(args.frames, "hdl64", seed=7, scenario="cruise"))
    print(f"{len(frames)} simulated HDL-64 frames, median "
          f"{np.median([len(f.points) for f in frames]):.0f} points")
    direct = FiniteOnlySegmenter()
    runner = StreamRunner(FiniteOnlySegmenter(), GroundTruthPoses(),  # type: ignore[arg-type]
                          lambda scan: scan)
    times: dict[str, list[float]] = {"Segmenter.push": [], "StreamRunner.push": []}
    for r in range(args.rounds):
        for f in frames:
            stamp = f.stamp_ns + r * len(frames) * 100_000_000  # one continuous stream
            a, b = (Scan(xyz=f.points[:, :3], intensity=f.points[:, 3], stamp_ns=stamp,
                         pose=f.pose) for _ in range(2))
            t0 = time.perf_counter()
            direct.push(a)
            t1 = time.perf_counter()
            runner.push(b)
            t2 = time.perf_counter()
            times["Segmenter.push"].append((t1 - t0) * 1e3)
            times["StreamRunner.push"].append((t2 - t1) * 1e3)
    for name, values in times.items():
        print(f"{name:18s} median {np.median(values):7.3f} ms per scan over {len(values)} scans "
              "(finite mask only)")
    extra = np.subtract(times["StreamRunner.push"], times["Segmenter.push"])
    print(f"runner overhead    median {np.median(extra):7.3f} ms per scan (same process, "
          "alternating scan by scan)")
    print(f"runner fixed cost  median {fixed_cost_us():7.1f} µs per scan (100-point scans)")


if __name__ == "__main__":
    main()
