"""Benchmark MotionWindow.push on 120k-point HDL-64-like synthetic scans, 1 and 2 threads.

Run: PYTHONPATH=. python bench/motion_features.py [--frames 60] [--threads 1 2]
[--azimuth auto|fused|numpy]
(``MOTIONBEV_MALLOC_TUNING=0``: glibc's default malloc thresholds, as without the node's tuning.)
Prints ms per push (median, p90) for the reference and network-grid paths after warm-up, per
MotionWindow thread count (the Segmenter gives it ``model.num_threads``, default 2), and the
per-cell max/min reduction backends measured on the same cell keys (one thread). ``--azimuth``
picks how the cell keys get their azimuth (``motion_kernels.FUSED_ATAN2``; the keys are the same):
the fused polynomial or numpy's arctan2 (auto: the fused one where numpy's loop is scalar).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from motionbev_core import allocator, motion_kernels  # noqa: E402
from motionbev_core.config import GridConfig, MotionConfig  # noqa: E402
from motionbev_core.motion import MotionWindow  # noqa: E402
from motionbev_core.motion_kernels import span_into, warm_up  # noqa: E402

SENSOR_HEIGHT = 1.73
# static boxes (x0, y0, z0, x1, y1, z1) in world: two building rows, end walls, parked cars
STATIC_BOXES = np.array([
    [-120.0, 12.0, -SENSOR_HEIGHT, 260.0, 14.0, 20.0],
    [-120.0, -17.0, -SENSOR_HEIGHT, 260.0, -15.0, 20.0],
    [-122.0, -17.0, -SENSOR_HEIGHT, -120.0, 14.0, 20.0],
    [260.0, -17.0, -SENSOR_HEIGHT, 262.0, 14.0, 20.0],
    [15.0, 7.0, -SENSOR_HEIGHT, 19.5, 9.0, -0.3],
    [40.0, -11.0, -SENSOR_HEIGHT, 44.5, -9.0, -0.3],
    [70.0, 7.5, -SENSOR_HEIGHT, 74.5, 9.5, -0.3],
])


def beam_directions(beams: int = 64, azimuths: int = 1900) -> np.ndarray:
    """Unit ray directions [beams * azimuths, 3] of an HDL-64-like sensor (+2 .. -24.8 deg)."""
    elev = np.deg2rad(np.linspace(2.0, -24.8, beams))[:, None]
    azim = np.linspace(-np.pi, np.pi, azimuths, endpoint=False)[None, :]
    dirs = np.stack(np.broadcast_arrays(np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim),
                                        np.sin(elev)), axis=-1)
    return dirs.reshape(-1, 3)


def ray_cast(origin: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Range of the first hit of each ray on the ground or a box (inf for none)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        t_lo = (boxes[None, :, :3] - origin) * inv[:, None, :]
        t_hi = (boxes[None, :, 3:] - origin) * inv[:, None, :]
        t_in = np.nanmax(np.minimum(t_lo, t_hi), axis=2)
        t_out = np.nanmin(np.maximum(t_lo, t_hi), axis=2)
        box_t = np.where((t_out >= t_in) & (t_in > 0), t_in, np.inf).min(axis=1)
        ground_t = np.where(dirs[:, 2] < 0, (-SENSOR_HEIGHT - origin[2]) / dirs[:, 2], np.inf)
    return np.minimum(box_t, ground_t)


def synthetic_sequence(frames: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(points float32 [M, 3] in the sensor frame, T_world_sensor) per frame; sensor and one
    car move along the street, the sensor turns slowly."""
    rng = np.random.default_rng(seed)
    dirs = beam_directions()
    out = []
    for i in range(frames):
        yaw = np.deg2rad(0.2 * i)
        pose = np.eye(4)
        pose[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
        pose[:3, 3] = [1.0 * i, 0.3 * i * np.sin(yaw), 0.0]
        car = np.array([[60.0 - 1.5 * i, -4.0, -SENSOR_HEIGHT, 64.5 - 1.5 * i, -2.0, -0.2]])
        world_dirs = dirs @ pose[:3, :3].T
        rng_t = ray_cast(pose[:3, 3], world_dirs, np.vstack([STATIC_BOXES, car]))
        hit = rng_t < 120.0
        r = rng_t[hit] + rng.normal(0.0, 0.01, hit.sum())
        out.append(((dirs[hit] * r[:, None]).astype(np.float32), pose))
    return out


def time_pushes(windows: dict[tuple[str, str, int], MotionWindow],
                seq: list[tuple[np.ndarray, np.ndarray]],
                warmup: int) -> dict[tuple[str, str, int], tuple[np.ndarray, np.ndarray]]:
    """Wall-clock and process CPU ms of each push after the warm-up. The windows take turns
    on every scan, so that load from other processes affects them alike."""
    wall: dict[tuple[str, str, int], list[float]] = {name: [] for name in windows}
    cpu: dict[tuple[str, str, int], list[float]] = {name: [] for name in windows}
    names = list(windows)
    for i, (xyz, pose) in enumerate(seq):
        for name in names[i % len(names):] + names[:i % len(names)]:
            start, start_cpu = time.perf_counter(), time.process_time()
            windows[name].push(xyz, pose, i)
            if i >= warmup:
                wall[name].append(time.perf_counter() - start)
                cpu[name].append(time.process_time() - start_cpu)
    return {name: (np.array(wall[name]) * 1e3, np.array(cpu[name]) * 1e3) for name in names}


def reduction_backends(keys: np.ndarray, z: np.ndarray, size: int) -> dict[str, Callable]:
    """Ways to get per-cell max and min of z over int64 keys."""
    tkeys, tz = torch.from_numpy(keys), torch.from_numpy(z)

    def compiled() -> None:
        bounds = np.empty((size, 2), np.float32)
        bounds[:, 0], bounds[:, 1] = -np.inf, np.inf
        span_into(keys, z, bounds)

    def numpy_at() -> None:
        top = np.full(size, -np.inf, np.float32)
        bottom = np.full(size, np.inf, np.float32)
        np.maximum.at(top, keys, z)
        np.minimum.at(bottom, keys, z)

    def torch_scatter() -> None:
        top = torch.zeros(size)
        bottom = torch.zeros(size)
        top.scatter_reduce_(0, tkeys, tz, "amax", include_self=False)
        bottom.scatter_reduce_(0, tkeys, tz, "amin", include_self=False)

    def numpy_sort() -> None:
        order = np.lexsort((z, keys))
        k, zs = keys[order], z[order]
        edge = np.flatnonzero(np.diff(k)) + 1
        np.full(size, 0, np.float32)[k[np.r_[edge - 1, len(k) - 1]]] = zs[np.r_[edge - 1, -1]]
        np.full(size, 0, np.float32)[k[np.r_[0, edge]]] = zs[np.r_[0, edge]]

    return {"numba span_into (used)": compiled, "numpy ufunc.at": numpy_at,
            "torch scatter_reduce": torch_scatter,
            "numpy lexsort": numpy_sort}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="timed pushes per path")
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                        help="MotionWindow thread counts to time")
    parser.add_argument("--azimuth", choices=("auto", "fused", "numpy"), default="auto",
                        help="cell keys' azimuth: the fused polynomial or numpy's arctan2")
    args = parser.parse_args()
    if args.azimuth != "auto":
        motion_kernels.FUSED_ATAN2 = args.azimuth == "fused"
    tuned = allocator.tune()
    torch.set_num_threads(1)
    warm_up()
    seq = synthetic_sequence(args.frames + args.warmup)
    points = np.mean([len(xyz) for xyz, _ in seq])
    print(f"{len(seq)} synthetic scans, {points:,.0f} points each on average, "
          f"window N=8, torch threads {torch.get_num_threads()}, BLAS/OMP threads 1, "
          f"malloc tuning {'on' if tuned else 'off'}, azimuth "
          f"{'fused polynomial' if motion_kernels.FUSED_ATAN2 else 'numpy arctan2'} "
          f"(numpy's float32 arctan2 loop: {motion_kernels.numpy_atan2_loop()})")
    print("(cpu = this process's CPU time; it differs from wall time when the cores are shared)")
    windows = {(grid, mode, n): MotionWindow(MotionConfig(feature_grid=grid, mode=mode),
                                             GridConfig(), threads=n)
               for grid in ("reference", "network") for mode in ("delayed", "no_delay")
               for n in args.threads}
    times = time_pushes(windows, seq, args.warmup)
    print(f"{'feature_grid':<12} {'mode':<9} {'threads':>7} {'median ms':>10} {'p90 ms':>8} "
          f"{'cpu median ms':>14}")
    for (grid, mode, n), (wall, cpu) in times.items():
        print(f"{grid:<12} {mode:<9} {n:>7} {np.median(wall):>10.2f} "
              f"{np.percentile(wall, 90):>8.2f} {np.median(cpu):>14.2f}")

    window = MotionWindow(MotionConfig())
    keys = np.concatenate([window.geometry.cell_keys(np.ascontiguousarray(xyz.T))
                           for xyz, _ in seq[:4]])
    z = np.concatenate([xyz[:, 2] for xyz, _ in seq[:4]])
    print(f"\nper-cell max+min of {len(keys):,} points (4 scans), median of 10 runs:")
    for name, fn in reduction_backends(keys, z, window.geometry.num_cells + 1).items():
        fn()
        runs = []
        for _ in range(10):
            start = time.perf_counter()
            fn()
            runs.append(time.perf_counter() - start)
        print(f"  {name:<22} {np.median(runs) * 1e3:>7.2f} ms")


if __name__ == "__main__":
    main()
