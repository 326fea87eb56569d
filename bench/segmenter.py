"""End-to-end Segmenter timing per stage on simulated HDL-64 scans (~120k points).

    PYTHONPATH=. python bench/segmenter.py [--threads 2] [--frames 30] [--warmup 10] [--archs A B]
        [--authors]

(``MOTIONBEV_MALLOC_TUNING=0`` keeps glibc's default malloc thresholds, which the node and CLI
tune: :mod:`motionbev_core.allocator`.)

For each architecture: a model file (the bundled delayed one for motionbev-lite and
motionbev-rt12, else random weights: timing does not depend on the weights) runs in a Segmenter
over a simulated street (delayed mode, 8 motion channels). Stages come from Result.timings_ms
(features = MotionWindow, preprocess = PolarGrid projection, encode = the PointNet and its
column max, which a pipeline runs when the scan arrives, network = the rest: the motion column
max, the dense network and the per-point logits, gate = the motion-evidence gate); the network
is then split into PointNet (+ column max,
compression, scatter), U-Net and head with the eager module on the same scan. Also prints
parameters and FLOPs (torch.utils.flop_counter). The first ``--warmup`` frames are pushed once,
untimed, before the timed pass: the first real scans fault their buffers' pages in (the first
architecture of a run measured twice the preprocess time without it).

``--authors``: for the reference architecture (``motionbev``), after each scan's push the same
scan also runs through a stand-in for the authors' network forward: the eager module (BatchNorm
not folded) with their pre-processing - ``torch.unique(dim=0)`` of the (batch, rho, phi) rows,
a scatter max over all points at once (``scatter_reduce``, for their ``torch_scatter``), dense
BEV images, the dense 1x1 head over every cell and a per-point gather. Prints the ratio of the
Segmenter's total (features + preprocess + network) to that forward, per scan, median.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from motionbev_core import allocator
from motionbev_core.config import PRECISIONS, load_preset
from motionbev_core.model.arch import get_preset
from motionbev_core.model.modelfile import config_for_arch, export_model, resolve_precision
from motionbev_core.model.network import (
    MotionBEVNet,
    column_max,
    occupied_columns,
    scatter_image,
)
from motionbev_core.scan import Scan
from motionbev_core.segmenter import WEIGHTS_DIR, Segmenter
from motionbev_core.sim.sequence import SimFrame, simulate_sequence

# the bundled delayed-mode file of each architecture (random weights for the others)
BUNDLED_BY_ARCH = {"motionbev-lite": "motionbev-lite-delayed.pt",
                   "motionbev-rt12": "motionbev-rt-delayed.pt"}


def model_file(arch_name: str, folder: Path) -> tuple[Path, str]:
    bundled = WEIGHTS_DIR / BUNDLED_BY_ARCH.get(arch_name, "-")
    if bundled.is_file():
        return bundled, "bundled"
    arch = get_preset(arch_name)
    cfg = config_for_arch(arch, load_preset("hdl64"))
    torch.manual_seed(0)
    path = folder / f"{arch_name}.pt"
    export_model(MotionBEVNet(arch).eval(), arch, cfg, path, {"source": "benchmark, random"})
    return path, "random weights"


def split_network(net: MotionBEVNet, feat: torch.Tensor, motion: torch.Tensor,
                  index: torch.Tensor) -> dict[str, float]:
    """ms of PointNet (+pooling, compression, scatter), U-Net and head, eager, one scan."""
    h, w = net.grid_rho, net.grid_phi
    t0 = time.perf_counter()
    columns, inverse = occupied_columns(index[:, 0] * w + index[:, 1], h * w)
    n = columns.numel()
    pooled = net.pooled_point_features(feat, inverse, n) + net.pt_model_in.out.bias
    appearance = scatter_image(net.fea_compression(pooled), columns, 1, h, w)
    motion_image = scatter_image(column_max(motion, inverse, n), columns, 1, h, w)
    t1 = time.perf_counter()
    unet = net.BEV_model.network
    outc, unet.outc = unet.outc, torch.nn.Identity()
    cells = unet(appearance, motion_image, columns)
    unet.outc = outc
    t2 = time.perf_counter()
    logits = outc(cells).view(n * net.grid_z, 2)
    logits.index_select(0, inverse * net.grid_z + index[:, 2])
    t3 = time.perf_counter()
    return {"pointnet": (t1 - t0) * 1e3, "unet": (t2 - t1) * 1e3, "head": (t3 - t2) * 1e3}


def time_authors(net: MotionBEVNet, seg: Segmenter, points: np.ndarray) -> float:
    """ms of :func:`authors_forward` on a scan's in-grid points (motion channels zero)."""
    proj = seg.grid.project(points[:, :3], points[:, 3])
    sel = proj.in_grid
    feat, index = torch.from_numpy(proj.features[sel]), torch.from_numpy(proj.index[sel])
    motion = torch.zeros(len(index), net.motion_channels)
    with torch.inference_mode():
        t0 = time.perf_counter()
        authors_forward(net, feat, motion, index)
        return (time.perf_counter() - t0) * 1e3


def scan_of(frame: SimFrame) -> Scan:
    return Scan(xyz=frame.points[:, :3], intensity=frame.points[:, 3], stamp_ns=frame.stamp_ns,
                pose=frame.pose)


def authors_forward(net: MotionBEVNet, feat: torch.Tensor, motion: torch.Tensor,
                    index: torch.Tensor) -> torch.Tensor:
    """Per-point logits as the authors' forward computes them (see the module docstring)."""
    h, w, z = net.grid_rho, net.grid_phi, net.grid_z
    rows = torch.cat([torch.zeros_like(index[:, :1]), index[:, :2]], dim=1)
    unq, inv = torch.unique(rows, return_inverse=True, dim=0)
    values = torch.cat([net.pt_model_in(feat), motion], dim=1)
    pooled = values.new_zeros(len(unq), values.size(1)).scatter_reduce(
        0, inv.unsqueeze(1).expand(-1, values.size(1)), values, "amax", include_self=False)
    d = net.point_dim
    images = []
    for part in (net.fea_compression(pooled[:, :d]), pooled[:, d:]):
        dense = part.new_zeros(1, h, w, part.size(1))
        dense[unq[:, 0], unq[:, 1], unq[:, 2]] = part
        images.append(dense.permute(0, 3, 1, 2).contiguous())
    u = net.BEV_model.network
    m0 = u.res_inc(images[1])
    m1 = u.res_down1(m0)
    m2 = u.res_down2(m1)
    m3 = u.res_down3(m2)
    a0 = u.CGM0(u.inc(images[0]), m0)
    a1 = u.CGM1(u.down1(a0), m1)
    a2 = u.CGM2(u.down2(a1), m2)
    a3 = u.CGM3(u.down3(a2), m3)
    x = u.up0(u.up1(u.up2(u.up3(u.down4(a3), a3), a2), a1), a0)
    head = u.outc.conv(x).view(1, z, 2, h, w).permute(0, 2, 3, 4, 1)   # [1, 2, H, W, Z]
    return head[0, :, index[:, 0], index[:, 1], index[:, 2]].t()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=10,
                        help="of those frames, pushed once untimed before the timed pass")
    parser.add_argument("--archs", nargs="+", default=["motionbev", "motionbev-lite"])
    parser.add_argument("--authors", action="store_true",
                        help="also time the authors' forward stand-in (reference arch)")
    parser.add_argument("--precision", choices=PRECISIONS, default="auto",
                        help="model.precision of the Segmenter, auto as in the node (the "
                             "stand-in runs float32)")
    args = parser.parse_args()
    tuned = allocator.tune()
    torch.set_num_threads(args.threads)
    frames = list(simulate_sequence(args.frames, "hdl64", seed=7, scenario="cruise"))
    points = np.median([len(f.points) for f in frames])
    print(f"{len(frames)} simulated HDL-64 frames, median {points:.0f} points, "
          f"{args.threads} threads, malloc tuning {'on' if tuned else 'off'}, "
          f"precision {args.precision} ({resolve_precision(args.precision, 'cpu')} here)\n")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for arch_name in args.archs:
            path, source = model_file(arch_name, Path(tmp))
            cfg = load_preset("hdl64").with_overrides(model={"num_threads": args.threads,
                                                             "precision": args.precision})
            seg = Segmenter(cfg, path)
            seg.warmup()
            for f in frames[:args.warmup]:   # untimed: first-touch memory of the real scans
                seg.push(scan_of(f))
            seg.flush()
            stages: dict[str, list[float]] = {}
            wall, authors = [], []
            arch = seg.predictor.model.arch
            net = MotionBEVNet(arch).eval()
            standin = args.authors and arch.name == "motionbev"
            for f in frames:
                t0 = time.perf_counter()
                results = seg.push(scan_of(f))
                wall.append((time.perf_counter() - t0) * 1e3)
                for r in results:
                    for k, v in r.timings_ms.items():
                        stages.setdefault(k, []).append(v)
                if standin and results:
                    authors.append(results[-1].timings_ms["total"]
                                   / time_authors(net, seg, f.points))
            if not stages:
                raise SystemExit(f"{arch_name}: no scan labelled in {args.frames} frames (the "
                                 "delayed window needs more): raise --frames")
            if authors:
                print(f"{arch_name}: Segmenter total / authors' forward stand-in, same scans: "
                      f"median {np.median(authors):.2f}x ({len(authors)} scans)")
            f = frames[len(frames) // 2]
            proj = seg.grid.project(f.points[:, :3], f.points[:, 3])
            sel = proj.in_grid
            feat = torch.from_numpy(proj.features[sel])
            motion = torch.zeros(int(sel.sum()), arch.motion_channels)
            index = torch.from_numpy(proj.index[sel])
            with torch.inference_mode():
                split = [split_network(net, feat, motion, index) for _ in range(5)]
                with FlopCounterMode(display=False) as counter:
                    net(feat, motion, index, torch.zeros(len(index), dtype=torch.int64), 1)
            params = sum(p.numel() for p in net.parameters())
            row = {k: float(np.median(v)) for k, v in stages.items()}
            row.update({k: float(np.median([s[k] for s in split])) for k in split[0]})
            row["push_wall_p90"] = float(np.percentile(wall, 90))
            rows.append((arch_name, source, params, counter.get_total_flops(), row))
    cols = ["features", "preprocess", "encode", "network", "gate", "total", "pointnet", "unet",
            "head"]
    print("| model | weights | params | GFLOP | " + " | ".join(cols) + " | total p90 |")
    print("|---" * (len(cols) + 5) + "|")
    for name, source, params, flops, row in rows:
        vals = " | ".join(f"{row[c]:.1f}" for c in cols)
        print(f"| {name} | {source} | {params:,} | {flops / 1e9:.1f} | {vals} | "
              f"{row['push_wall_p90']:.1f} |")
    print("\nms per frame, medians. features/preprocess/encode/network/gate/total: Segmenter "
          "stages (encode + network = the network, split as the node's pipeline runs it) "
          "and the motion-evidence gate; pointnet/unet/head: eager split "
          "of the network on one scan.")


if __name__ == "__main__":
    main()
