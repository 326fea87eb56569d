"""The labels a grid can express: every point gets the training target of its voxel (or BEV
column), the ground-truth vote of ``training.targets.voxel_targets`` (a tie is moving, ignored
points do not vote), scored like ``heldout``. The network predicts one label per voxel of its
grid, so this is about the best any model on that grid can score; it separates what the grid's
resolution costs from what the network fails to learn.

Run: ``python -m motionbev_core.training.ceiling DATA_SPLIT_DIR [--model PATH] [--out X.json]``
(the model file gives the grid; default the bundled delayed file), beside the authors' grid
(the hdl64 preset's, 480 x 360 x 32).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Literal

import numpy as np

from motionbev_core.config import GridConfig, load_preset
from motionbev_core.grid import PolarGrid
from motionbev_core.io.semantickitti import KittiSequence, mos_classes
from motionbev_core.model.modelfile import load_model
from motionbev_core.scan import LABEL_MOVING, LABEL_UNKNOWN
from motionbev_core.segmenter import bundled_model_path
from motionbev_core.training.heldout import SUMMARY_KEYS, Tally
from motionbev_core.training.simdata import MANIFEST
from motionbev_core.training.targets import MOVING, voxel_targets

Level = Literal["voxel", "column"]
LEVELS: tuple[Level, ...] = ("voxel", "column")


def ceiling_labels(grid: PolarGrid, xyz: np.ndarray, raw: np.ndarray, level: Level) -> np.ndarray:
    """uint8 [M] labels of a scan's points, each its voxel's (or column's) training target;
    points outside the grid unknown (as the Segmenter leaves them)."""
    proj = grid.project(xyz)
    keys = proj.voxel_key if level == "voxel" else proj.cell_key
    targets = voxel_targets(keys[proj.in_grid], mos_classes(raw)[proj.in_grid])
    labels = np.full(len(xyz), LABEL_UNKNOWN, np.uint8)
    labels[proj.in_grid] = np.where(targets.point_target == MOVING, LABEL_MOVING, 0)
    return labels


def model_grid(path: Path) -> GridConfig:
    """The grid a model file was trained on."""
    return load_model(path, device="cpu").cfg.grid


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("split", type=Path, help="a simdata split folder (manifest.json)")
    parser.add_argument("--model", type=Path, default=None,
                        help="the model file whose grid to score (default: the bundled delayed)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    grids = {"model": model_grid(args.model or bundled_model_path("delayed")),
             "authors": load_preset("hdl64").grid}
    projectors = {name: PolarGrid(g.model_copy(update={"mask_out_of_grid": True}))
                  for name, g in grids.items()}
    tallies: dict[str, Tally] = defaultdict(Tally)
    for e in json.loads((args.split / MANIFEST).read_text()):
        tags = ["all", f"sensor {e['sensor']}", f"family {e['family']}"]
        for frame in KittiSequence(args.split / "sequences" / e["name"]):
            if frame.labels is None:
                parser.error(f"{e['name']}: scan {frame.name} has no label file")
            xyz = np.ascontiguousarray(frame.points[:, :3], dtype=np.float32)
            for name, grid in projectors.items():
                for level in LEVELS:
                    tallies[f"{name} {level}"].add(
                        frame.labels, ceiling_labels(grid, xyz, frame.labels, level), xyz, tags)
    for name, g in grids.items():
        print(f"{name} grid: {g.rho_bins} x {g.phi_bins} x {g.z_bins}")
    for k, t in tallies.items():
        print(k, t.line([*SUMMARY_KEYS, "all|person", "all|person < 10 m"]))
    if args.out is not None:
        args.out.write_text(json.dumps({k: {"frames": t.frames, "scores": t.summary()}
                                        for k, t in tallies.items()}, indent=1))


if __name__ == "__main__":
    main()
