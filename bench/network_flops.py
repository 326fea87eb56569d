"""Parameters, FLOPs and forward time of each network preset on an HDL-64-like scan.

    PYTHONPATH=. python bench/network_flops.py [--threads 2] [--runs 10] [--points 120000]

The scan is ray-cast (64 beams, +2..-24.8 deg) in a closed street canyon: a ground plane 1.73 m
below the sensor, side walls at y = +9 / -11 m and end walls at x = +-60 m, so every ray returns.
FLOPs are counted with torch.utils.flop_counter (2 per multiply-add; convs, linears and the head).
Forward time: eval, torch.inference_mode, best and median of ``--runs`` after two warm-ups, for
the eager module, the TorchScript module and the exported (BatchNorm-folded) model file.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from motionbev_core.config import MotionBEVConfig
from motionbev_core.grid import PolarGrid
from motionbev_core.model.arch import ARCH_PRESETS, ArchConfig
from motionbev_core.model.modelfile import config_for_arch, export_model, load_model
from motionbev_core.model.network import MotionBEVNet


def canyon_scan(n_points: int, seed: int = 0) -> np.ndarray:
    """float32 [n, 4] (x, y, z, intensity): 64 beams x n/64 azimuths ray-cast in a street canyon."""
    rng = np.random.default_rng(seed)
    n_az = n_points // 64
    elev = np.deg2rad(np.linspace(2.0, -24.8, 64))[:, None]
    az = np.linspace(-math.pi, math.pi, n_az, endpoint=False)[None, :] + 1e-4
    d = np.stack(np.broadcast_arrays(np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az),
                                     np.sin(elev) + 0 * az), -1).reshape(-1, 3)
    with np.errstate(divide="ignore"):
        t_ground = np.where(d[:, 2] < 0, -1.73 / d[:, 2], np.inf)
        t_side = np.where(d[:, 1] > 0, 9.0 / d[:, 1], -11.0 / d[:, 1])
        t_end = 60.0 / np.abs(d[:, 0])
    t = np.minimum(np.minimum(t_ground, t_side), t_end) + rng.normal(0, 0.02, len(d))
    xyz = d * t[:, None]
    intensity = rng.uniform(0, 0.99, len(d))
    return np.column_stack([xyz, intensity]).astype(np.float32)


def model_config(arch: ArchConfig) -> MotionBEVConfig:
    """The default config, no-delay for one motion channel, with the architecture's grid."""
    mode = "no_delay" if arch.motion_channels == 1 else "delayed"
    return config_for_arch(arch, MotionBEVConfig().with_overrides(motion={"mode": mode}))


def network_inputs(arch: ArchConfig, scan: np.ndarray, seed: int = 0) -> tuple:
    cfg = model_config(arch)
    proj = PolarGrid(cfg.grid).project(scan[:, :3], scan[:, 3])
    rng = np.random.default_rng(seed)
    motion = np.zeros((len(scan), arch.motion_channels), dtype=np.float32)
    moving = rng.random(len(scan)) < 0.02
    motion[moving] = rng.uniform(0.32, 4.0, (int(moving.sum()), arch.motion_channels))
    n = len(scan)
    return (torch.from_numpy(proj.features), torch.from_numpy(motion),
            torch.from_numpy(proj.index), torch.zeros(n, dtype=torch.int64), 1)


def count_flops(net: torch.nn.Module, inputs: tuple) -> int:
    counter = FlopCounterMode(display=False)
    with torch.inference_mode(), counter:
        net(*inputs)
    return counter.get_total_flops()


def time_forward(module: torch.nn.Module, inputs: tuple, runs: int) -> tuple[float, float]:
    times = []
    with torch.inference_mode():
        for i in range(runs + 2):
            t0 = time.perf_counter()
            module(*inputs)
            if i >= 2:
                times.append((time.perf_counter() - t0) * 1e3)
    return min(times), float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--points", type=int, default=120_000)
    parser.add_argument("--presets", nargs="*", default=list(ARCH_PRESETS))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    scan = canyon_scan(args.points)
    print(f"scan: {len(scan)} points, {args.threads} threads, torch {torch.__version__}")
    header = (f"{'preset':18} {'grid':>12} {'params':>10} {'GFLOP':>7} {'columns':>8} "
              f"{'eager ms':>15} {'script ms':>15} {'file ms':>15}")
    print(header)
    for name in args.presets:
        arch = ARCH_PRESETS[name]
        net = MotionBEVNet(arch).eval()
        inputs = network_inputs(arch, scan)
        params = sum(p.numel() for p in net.parameters())
        flops = count_flops(net, inputs)
        h, w, _ = arch.grid_size
        columns = torch.unique(inputs[2][:, 0] * w + inputs[2][:, 1]).numel()
        eager = time_forward(net, inputs, args.runs)
        script = time_forward(torch.jit.script(net), inputs, args.runs)
        with tempfile.TemporaryDirectory() as tmp:
            path = export_model(net, arch, model_config(arch), Path(tmp) / "m.pt",
                                {"source": "bench, random init"})
            exported = time_forward(load_model(path).module, inputs, args.runs)
        cells = "x".join(str(v) for v in arch.grid_size)
        print(f"{name:18} {cells:>12} {params:>10,} {flops / 1e9:>7.1f} {columns:>8} "
              + " ".join(f"{best:6.0f} / {med:6.0f}" for best, med in (eager, script, exported)))
    print("ms columns: best / median")


if __name__ == "__main__":
    main()
