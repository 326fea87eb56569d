"""Copies of labelled sequences whose poses carry the error of a real odometry.

The motion channels compare pose-aligned scans, so an odometry error shifts static structure
between the scans of a window, and walls and parked cars show residual. KISS-ICP on simulated
scans is more accurate than on real ones (a few cm over a window), so a model trained on it
learns that such a residual means motion. Each copy links the scans and labels of its source
and writes a perturbed ``poses.txt``: every frame-to-frame increment (in the LiDAR frame) gets
its translation scaled by ``1 + s`` (``s`` per sequence, ``scale_bias`` + N(0, scale_std),
plus per frame noise) and a small random rotation. The labels stay: static is static, whatever
the poses say.

A calibration error is the other way poses go wrong: odometry of the vehicle combined with a
wrong LiDAR-to-base transform. With the true extrinsic E and the one used E', every LiDAR pose
becomes P_i D, D = E^-1 E' (one per sequence: a rotation by ``extrinsic_deg`` about a random axis
and a shift of ``extrinsic_m`` in a random direction), so relative poses are D^-1 P_i^-1 P_j D:
a straight drive is seen slightly askew, a turn about a tilted axis.

Run: ``python -m motionbev_core.training.posejitter SRC_SPLIT OUT_SPLIT [--seed S]
[--extrinsic-deg A] [--extrinsic-m T] [--scale-bias B] [--scale-std S] [--no-odometry]``; a
split is a folder with ``sequences/NN``. ``--scale-bias`` and ``--scale-std`` set the odometry's
scale error; with ``--no-odometry`` they are its only noise (the bias alone, every step scaled by
1 + B, unless a spread is given). Sequence NN's
noise is seeded by (S, NN), and existing copies are kept, so a rerun only adds the new
sequences. The source split's ``manifest.json`` (the scenario family and sensor of each
sequence, which the held-out evaluation slices by) is linked into the copy.
"""

from __future__ import annotations

import argparse
import os
import shutil
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionbev_core.io.semantickitti import (
    camera_poses,
    read_calib_tr,
    read_poses_file,
    write_poses_file,
)
from motionbev_core.training.simdata import MANIFEST
from motionbev_core.transforms import pose_from_xyzrpy

LINKED = ("velodyne", "labels", "calib.txt", "times.txt", "poses_gt.txt")


@dataclass(frozen=True)
class PoseJitter:
    """Odometry error model (translation scale error and per-frame rotation noise) and a
    constant extrinsic calibration error."""

    scale_std: float = 0.04        # per-sequence scale error of the translation increments
    frame_scale_std: float = 0.01  # and per frame on top
    rot_std_deg: float = 0.1       # per-frame rotation noise, each axis
    shift_std_m: float = 0.01      # per-frame translation noise, each axis
    extrinsic_deg: float = 0.0     # calibration error: rotation about a random axis
    extrinsic_m: float = 0.0       # and a shift in a random direction
    scale_bias: float = 0.0        # the mean of the per-sequence scale error

    def apply(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Perturbed copies of LiDAR poses [K, 4, 4] (without a calibration error the first
        one is unchanged; the odometry noise draws come first, so adding one keeps them)."""
        out = [poses[0]]
        scale = self.scale_bias + rng.normal(0.0, self.scale_std)
        for prev, cur in zip(poses[:-1], poses[1:], strict=True):
            step = np.linalg.inv(prev) @ cur
            step[:3, 3] *= 1.0 + scale + rng.normal(0.0, self.frame_scale_std)
            noise = pose_from_xyzrpy(*rng.normal(0.0, self.shift_std_m, 3),
                                     *np.deg2rad(rng.normal(0.0, self.rot_std_deg, 3)))
            out.append(out[-1] @ step @ noise)
        if self.extrinsic_deg == 0 and self.extrinsic_m == 0:
            return np.array(out)
        return np.array(out) @ self.extrinsic_error(rng)

    def extrinsic_error(self, rng: np.random.Generator) -> np.ndarray:
        """D = E^-1 E' [4, 4]: a rotation by ``extrinsic_deg`` about a random axis and a shift
        of ``extrinsic_m`` in a random direction."""
        axis, direction = (v / np.linalg.norm(v) for v in rng.normal(0.0, 1.0, (2, 3)))
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                      [-axis[1], axis[0], 0.0]])
        angle = np.deg2rad(self.extrinsic_deg)
        out = np.eye(4)
        out[:3, :3] += np.sin(angle) * k + (1 - np.cos(angle)) * k @ k   # Rodrigues
        out[:3, 3] = self.extrinsic_m * direction
        return out


def jitter_sequence(src: Path, dst: Path, jitter: PoseJitter, seed: int | list[int]) -> None:
    """``dst``: ``src``'s scans and labels (linked) with perturbed poses (written via a temporary
    folder, so an interrupted run leaves no half-made copy)."""
    tr = read_calib_tr(src / "calib.txt")
    lidar = np.linalg.inv(tr) @ read_poses_file(src / "poses.txt") @ tr
    perturbed = jitter.apply(lidar, np.random.default_rng(seed))
    tmp = dst.with_name(f".{dst.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir(parents=True)
        for name in LINKED:
            if (src / name).exists():
                (tmp / name).symlink_to((src / name).resolve())
        write_poses_file(tmp / "poses.txt", camera_poses(perturbed, tr))
        tmp.rename(dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("src", type=Path, help="split folder with sequences/NN")
    parser.add_argument("out", type=Path, help="split folder for the copies")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--extrinsic-deg", type=float, default=0.0,
                        help="calibration error: rotation (deg) about a random axis")
    parser.add_argument("--extrinsic-m", type=float, default=0.0,
                        help="calibration error: shift (m) in a random direction")
    parser.add_argument("--scale-bias", type=float, default=0.0,
                        help="mean scale error of the odometry's steps (-0.1: 10 %% short)")
    parser.add_argument("--scale-std", type=float, default=None,
                        help="per-sequence spread of that scale error (default 0.04)")
    parser.add_argument("--no-odometry", action="store_true",
                        help="no odometry noise but the calibration error and the scale "
                             "error given")
    args = parser.parse_args(argv)
    odometry = {"scale_std": 0.0, "frame_scale_std": 0.0, "rot_std_deg": 0.0,
                "shift_std_m": 0.0} if args.no_odometry else {}
    if args.scale_std is not None:
        odometry["scale_std"] = args.scale_std
    jitter = PoseJitter(**odometry, scale_bias=args.scale_bias, extrinsic_deg=args.extrinsic_deg,
                        extrinsic_m=args.extrinsic_m)
    (args.out / "sequences").mkdir(parents=True, exist_ok=True)
    manifest = args.src / MANIFEST
    if manifest.exists() and not os.path.lexists(args.out / MANIFEST):
        (args.out / MANIFEST).symlink_to(manifest.resolve())
    seqs = sorted(p for p in (args.src / "sequences").iterdir() if not p.name.startswith("."))
    for seq in seqs:
        dst = args.out / "sequences" / seq.name
        if not dst.exists():
            jitter_sequence(seq, dst, jitter, [args.seed, zlib.crc32(seq.name.encode())])
            print(f"{dst}", flush=True)


if __name__ == "__main__":
    main()
