"""Held-out evaluation of model files on simulated sequences with a manifest (``simdata``).

For every sequence and every mode's model file, the scans run through the ``Segmenter`` (with
the poses in ``poses.txt``, KISS-ICP for simulated data) and, on the same motion channels, the
geometric baseline. Scores (semantic-kitti-api convention: raw 0/1 ignored; unknown counts as
not moving) are split by range band, by road-user group (cars and vans, large vehicles = bus
and truck, two-wheelers, people), by sensor and by scenario family. A group's score is its
recall (moving points of the group found), and its IoU counts the false positives on static
points of the same range band, since a false positive belongs to no group. ``large < 10 m`` is
that IoU for large vehicles within 10 m. Also: false moving points per frame, in all and on each
static surface (vegetation, terrain, ground, structure: ``false on NAME``) and on road users that
stand (parked, waiting: ``false on road users``).

Run: ``python -m motionbev_core.training.heldout DATA_SPLIT_DIR --model delayed=PATH ...
[--out results.json]``.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from motionbev_core.baseline import BaselinePredictor
from motionbev_core.config import PRECISIONS, MotionBEVConfig, Precision, load_preset
from motionbev_core.errors import DatasetError
from motionbev_core.io.semantickitti import MOS_MOVING, MOS_STATIC, KittiSequence, mos_classes
from motionbev_core.scan import LABEL_MOVING, LABEL_UNKNOWN
from motionbev_core.segmenter import NetworkPredictor, Segmenter
from motionbev_core.sim.classes import (
    ROAD_USER_GROUPS,
    STATIC_SURFACES,
    road_user_group,
    static_surface,
)
from motionbev_core.training.simdata import MANIFEST

BANDS = ((0.0, 10.0), (10.0, 20.0), (20.0, 30.0), (30.0, 50.0), (50.0, np.inf))
# what the command line prints of every tally
SUMMARY_KEYS = ["all", *(f"all|{lo:g}-{hi:g} m" for lo, hi in BANDS), "all|large < 10 m"]


class _Tee:
    """The network predictor, with the baseline's labels on the same input kept aside."""

    def __init__(self, network: NetworkPredictor, baseline: BaselinePredictor | None) -> None:
        self.network, self.baseline = network, baseline
        self.cfg, self.name, self.device = network.cfg, network.name, network.device
        self.side: list[np.ndarray] = []

    def predict(self, proj, channels):
        if self.baseline is not None:
            self.side.append(self.baseline.predict(proj, channels)[0])
        return self.network.predict(proj, channels)


class Tally:
    """TP / FP / FN counts of the moving class under named slices, and frames seen."""

    def __init__(self) -> None:
        self.counts: dict[str, np.ndarray] = defaultdict(lambda: np.zeros(3, np.int64))
        self.frames = 0

    def add(self, raw: np.ndarray, pred: np.ndarray, xyz: np.ndarray, tags: list[str]) -> None:
        mos = mos_classes(raw)
        gt_m, gt_s = mos == MOS_MOVING, mos == MOS_STATIC
        pm = pred == LABEL_MOVING
        r = np.linalg.norm(xyz, axis=1)
        band = np.digitize(r, [b[1] for b in BANDS[:-1]])
        group, surface = road_user_group(raw), static_surface(raw)
        tp, fp, fn = gt_m & pm, gt_s & pm, gt_m & ~pm
        none = np.zeros_like(fp)
        self.frames += 1
        for tag in tags:
            self._put(tag, tp, fp, fn)
            for b, (lo, hi) in enumerate(BANDS):
                self._put(f"{tag}|{lo:g}-{hi:g} m", tp & (band == b), fp & (band == b),
                          fn & (band == b))
            for g, name in enumerate(ROAD_USER_GROUPS):
                sel = group == g
                self._put(f"{tag}|{name}", tp & sel, none, fn & sel)
                near = sel & (band == 0)
                self._put(f"{tag}|{name} < 10 m", tp & near, fp & (band == 0), fn & near)
            for s, surface_name in enumerate(STATIC_SURFACES):
                self._put(f"{tag}|false on {surface_name}", none, fp & (surface == s), none)
            self._put(f"{tag}|false on road users", none, fp & (group >= 0), none)

    def _put(self, key: str, tp, fp, fn) -> None:
        self.counts[key] += (int(tp.sum()), int(fp.sum()), int(fn.sum()))

    def iou(self, key: str) -> float | None:
        tp, fp, fn = self.counts[key]
        return None if tp + fp + fn == 0 else float(tp / (tp + fp + fn))

    def false_line(self) -> str:
        """False moving points a frame, in all, on each static surface and on standing road
        users, on one line."""
        n = max(self.frames, 1)
        parts = [f"false moving a frame: {self.counts['all'][1] / n:.1f}"]
        parts += [f"on {name} {self.counts[f'all|false on {name}'][1] / n:.1f}"
                  for name in [*STATIC_SURFACES, "road users"]]
        return ", ".join(parts)

    def line(self, keys: list[str]) -> str:
        """IoU % of each key on one line (the ``all|`` prefix dropped)."""
        ious = ((key.removeprefix("all|"), self.iou(key)) for key in keys)
        return "  ".join(f"{key}: n/a" if iou is None else f"{key}: {100 * iou:.1f}"
                         for key, iou in ious)

    def summary(self) -> dict[str, dict[str, float | int | None]]:
        out = {}
        for key, (tp, fp, fn) in sorted(self.counts.items()):
            out[key] = {"iou": self.iou(key), "recall": None if tp + fn == 0 else tp / (tp + fn),
                        "tp": int(tp), "fp": int(fp), "fn": int(fn)}
        return out


def runtime_for(mode: str, gate: dict[str, Any] | None = None,
                precision: Precision = "float32") -> MotionBEVConfig:
    """The runtime config of the bundled models: the hdl64 preset (the models' own grid), with
    ``gate`` fields overridden and the network at ``precision`` (``model.precision``)."""
    return load_preset("hdl64").with_overrides(motion={"mode": mode}, gate=gate or {},
                                               model={"precision": precision})


def evaluate_sequence(seq_dir: Path, tags: list[str], models: dict[str, Path],
                      tallies: dict[str, Tally], gate: dict[str, Any] | None = None,
                      precision: Precision = "float32") -> None:
    """Score every model (and the baseline of delayed / no-delay) on one sequence."""
    seq = KittiSequence(seq_dir)
    for mode, path in models.items():
        cfg = runtime_for(mode, gate, precision)
        base = BaselinePredictor(cfg) if mode in ("delayed", "no_delay") else None
        tee = _Tee(NetworkPredictor(cfg, path), base)
        seg = Segmenter(cfg, predictor=tee)
        frames = list(seq)
        results = []
        for frame in frames:
            results += seg.push(frame.to_scan())
        results += seg.flush()
        for frame, result, k in zip(frames, results, range(len(results)), strict=True):
            if frame.labels is None:
                raise DatasetError(f"{seq_dir}: scan {frame.name} has no label file")
            tallies[mode].add(frame.labels, result.label, frame.points[:, :3], tags)
            if base is not None:
                side = np.full(len(result.label), LABEL_UNKNOWN, np.uint8)
                side[result.label != LABEL_UNKNOWN] = tee.side[k]
                tallies[f"baseline-{mode}"].add(frame.labels, side, frame.points[:, :3], tags)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("split", type=Path, help="a simdata split folder (manifest.json)")
    parser.add_argument("--model", action="append", required=True, help="MODE=PATH")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--sequences", nargs="+", help="only these sequence names")
    parser.add_argument("--manifest", type=Path, help="default: SPLIT/manifest.json")
    parser.add_argument("--gate", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a motion-evidence gate field (repeat), e.g. dilate=0")
    parser.add_argument("--precision", choices=PRECISIONS, default="float32",
                        help="model.precision of the networks")
    args = parser.parse_args(argv)
    bad = [a for a in args.model + args.gate if "=" not in a]
    if bad:
        parser.error(f"expected NAME=VALUE, got {bad[0]!r}")
    models = dict(m.split("=", 1) for m in args.model)
    gate = {k: yaml.safe_load(v) for k, v in (g.split("=", 1) for g in args.gate)}
    manifest = json.loads((args.manifest or args.split / MANIFEST).read_text())
    if args.sequences:
        manifest = [e for e in manifest if e["name"] in args.sequences]
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)   # before the first sequence's minutes
    tallies: dict[str, Tally] = defaultdict(Tally)
    for e in manifest:
        tags = ["all", f"sensor {e['sensor']}", f"family {e['family']}"]
        evaluate_sequence(args.split / "sequences" / e["name"], tags,
                          {k: Path(v) for k, v in models.items()}, tallies, gate,
                          args.precision)
        print(f"{e['name']} {e['family']} {e['sensor']}: " + ", ".join(
            f"{k} {100 * (tallies[k].iou('all') or 0):.1f}" for k in sorted(tallies)), flush=True)
        if args.out is not None:   # after every sequence, so a cut-short run leaves its numbers
            report = {k: {"frames": t.frames, "sequences_done": e["name"],
                          "false_moving_per_frame": t.counts["all"][1] / t.frames,
                          "scores": t.summary()} for k, t in tallies.items()}
            args.out.write_text(json.dumps(report, indent=1))
    keys = [*SUMMARY_KEYS, "all|large", "all|car"]
    for k, t in sorted(tallies.items()):
        print(k, t.line(keys))
        print(k, t.false_line())


if __name__ == "__main__":
    main()
