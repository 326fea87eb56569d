"""Benchmark the LiDAR simulator: ms per frame and point counts per sensor, one CPU thread.

Run: PYTHONPATH=. python bench/simulator.py [--frames 200] [--every 10] [--seeds 0 1 2]
    [--sensors hdl64 ...]
For every seed one scenario (drawn from the seed, lasting --frames sweeps) is built once;
then every sensor renders every --every-th frame. Prints per sensor: median / p90 ms per frame,
median points per frame, ray-primitive tests per frame, and the moving share of points
(median and max over frames), plus the scene build time.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from motionbev_core.sim.scene import build_scenario  # noqa: E402
from motionbev_core.sim.sensors import SENSORS, SWEEP_PERIOD_S  # noqa: E402
from motionbev_core.sim.sequence import frame_rng, render_sweep  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--every", type=int, default=10)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--sensors", nargs="+", default=list(SENSORS))
    args = parser.parse_args()

    scenes, build_ms = [], []
    for seed in args.seeds:
        t0 = time.perf_counter()
        scenes.append((seed, build_scenario(args.frames * SWEEP_PERIOD_S, seed)))
        build_ms.append((time.perf_counter() - t0) * 1e3)
    names = ", ".join(f"{seed}: {scn.name}" for seed, scn in scenes)
    print(f"scenarios ({args.frames} frames each, every {args.every}th rendered): {names}; "
          f"build {np.median(build_ms):.0f} ms median")
    print(f"{'sensor':<11} {'rays':>7} {'ms med':>7} {'ms p90':>7} {'points':>8} "
          f"{'tests':>8} {'moving % med':>12} {'max':>6}")
    for name in args.sensors:
        sensor = SENSORS[name]
        ms, points, tests, moving = [], [], [], []
        for seed, scn in scenes:
            for k in range(0, args.frames, args.every):
                stats: dict[str, int] = {}
                t0 = time.perf_counter()
                frame = render_sweep(scn, sensor, k, frame_rng(seed, k), stats)
                ms.append((time.perf_counter() - t0) * 1e3)
                points.append(len(frame.points))
                tests.append(stats["tests"])
                moving.append(100.0 * float(((frame.labels & 0xFFFF) >= 250).mean()))
        print(f"{name:<11} {sensor.rays_per_sweep:>7} {np.median(ms):>7.0f} "
              f"{np.percentile(ms, 90):>7.0f} {np.median(points):>8.0f} {np.median(tests):>8.0f} "
              f"{np.median(moving):>12.2f} {np.max(moving):>6.2f}")


if __name__ == "__main__":
    main()
