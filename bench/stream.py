"""What the stream runner adds per scan on top of Segmenter.push (simulated HDL-64 scans).

    PYTHONPATH=. python bench/stream.py [--frames 20] [--rounds 3]

The same scans (with their ground-truth poses) go through ``Segmenter.push`` directly and
through ``StreamRunner.push`` (identity decode, GroundTruthPoses), alternating per round in
one process so that machine load hits both alike; the network is replaced by a constant
predictor so that the difference is not buried in its noise. Prints the median ms per scan
of each and their difference (the runner's own cost: empty check, time-jump check, pose check,
stage timings).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from motionbev_core.config import MotionBEVConfig, load_preset
from motionbev_core.poses.source import GroundTruthPoses
from motionbev_core.scan import Scan
from motionbev_core.segmenter import Segmenter
from motionbev_core.sim.sequence import simulate_sequence
from motionbev_core.stream import StreamRunner


class StaticPredictor:
    """Every in-grid point static, at no cost."""

    name = "static"
    device = "cpu"

    def __init__(self, cfg: MotionBEVConfig) -> None:
        self.cfg = cfg

    def predict(self, proj, xyz, channels):
        return np.zeros(len(xyz), np.uint8), np.zeros(len(xyz), np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    frames = list(simulate_sequence(args.frames, "hdl64", seed=7, scenario="cruise"))
    print(f"{len(frames)} simulated HDL-64 frames, median "
          f"{np.median([len(f.points) for f in frames]):.0f} points")
    cfg = load_preset("hdl64")

    def scans() -> list[Scan]:
        return [Scan(xyz=f.points[:, :3], intensity=f.points[:, 3], stamp_ns=f.stamp_ns,
                     pose=f.pose) for f in frames]

    times: dict[str, list[float]] = {"Segmenter.push": [], "StreamRunner.push": []}
    for _ in range(args.rounds):
        seg = Segmenter(cfg, predictor=StaticPredictor(cfg))
        for scan in scans():
            t0 = time.perf_counter()
            seg.push(scan)
            times["Segmenter.push"].append((time.perf_counter() - t0) * 1e3)
        runner = StreamRunner(Segmenter(cfg, predictor=StaticPredictor(cfg)), GroundTruthPoses(),
                              lambda scan: scan)
        for scan in scans():
            t0 = time.perf_counter()
            runner.push(scan)
            times["StreamRunner.push"].append((time.perf_counter() - t0) * 1e3)
    medians = {name: float(np.median(v)) for name, v in times.items()}
    for name, ms in medians.items():
        print(f"{name:18s} median {ms:7.2f} ms per scan over {len(times[name])} scans")
    extra = medians["StreamRunner.push"] - medians["Segmenter.push"]
    print(f"runner overhead    median {extra:7.2f} ms per scan (same process, alternating rounds)")


if __name__ == "__main__":
    main()
