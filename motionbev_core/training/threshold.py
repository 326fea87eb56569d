"""Choose a model file's moving-probability threshold on validation splits.

Every scan of the splits (``simdata`` folders with a manifest) runs once through the
``Segmenter``; the network's probabilities and the gate's inputs are kept, and for each
candidate threshold the labels are cut and the motion-evidence gate applied again, as the
Segmenter would with ``model.threshold`` at that value. Scores follow ``heldout`` (moving IoU,
semantic-kitti-api convention). Write the chosen value into the file with
``motionbev set-threshold``.

Run: ``python -m motionbev_core.training.threshold MODE=PATH SPLIT [SPLIT ...] [--out X.json]``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motionbev_core.errors import DatasetError
from motionbev_core.evidence import EvidenceGate, GateResult
from motionbev_core.io.semantickitti import KittiSequence
from motionbev_core.scan import LABEL_UNKNOWN
from motionbev_core.segmenter import Segmenter
from motionbev_core.training.heldout import Tally, runtime_for
from motionbev_core.training.simdata import MANIFEST

DEFAULT_THRESHOLDS = tuple(round(0.3 + 0.05 * k, 2) for k in range(9))   # 0.30 .. 0.70


@dataclass
class _GateCall:
    cell_key: np.ndarray
    prob: np.ndarray
    channels: np.ndarray
    filled: int | None


class _RecordingGate:
    """The Segmenter's gate, keeping each call's inputs (one call per scan with points)."""

    def __init__(self, gate: EvidenceGate) -> None:
        self.gate = gate
        self.calls: list[_GateCall] = []

    def apply(self, cell_key: np.ndarray, label: np.ndarray, prob: np.ndarray,
              channels: np.ndarray, filled: int | None = None) -> GateResult:
        self.calls.append(_GateCall(cell_key, prob.copy(), channels.copy(), filled))
        return self.gate.apply(cell_key, label, prob, channels, filled)


def sweep_sequence(seg: Segmenter, recorder: _RecordingGate, seq_dir: Path,
                   thresholds: tuple[float, ...], tallies: dict[float, Tally]) -> None:
    """Add one sequence's scores at every threshold to ``tallies`` (``seg`` runs with
    ``recorder`` as its gate; the flush at the end leaves it ready for the next sequence)."""
    recorder.calls.clear()
    frames = list(KittiSequence(seq_dir))
    results = [r for f in frames for r in seg.push(f.to_scan())] + seg.flush()
    if not len(results) == len(recorder.calls) == len(frames):
        raise DatasetError(f"{seq_dir}: every scan needs in-grid points for the sweep")
    for frame, result, call in zip(frames, results, recorder.calls, strict=True):
        if frame.labels is None:
            raise DatasetError(f"{seq_dir}: scan {frame.name} has no label file")
        scored = np.flatnonzero(result.label != LABEL_UNKNOWN)
        if len(scored) != len(call.prob):
            raise DatasetError(f"{seq_dir}: scan {frame.name} has unscored points")
        for t in thresholds:
            cut = (call.prob > t).astype(np.uint8)
            gated = recorder.gate.apply(call.cell_key, cut, call.prob, call.channels, call.filled)
            label = np.full(len(result.label), LABEL_UNKNOWN, np.uint8)
            label[scored] = gated.label
            tallies[t].add(frame.labels, label, frame.points[:, :3], ["all"])


def sweep(splits: list[Path], mode: str, model: Path,
          thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS) -> dict[float, Tally]:
    """Scores of ``model`` on every sequence of ``splits`` at each threshold."""
    cfg = runtime_for(mode).with_overrides(model={"path": str(model), "num_threads": 1})
    seg = Segmenter(cfg)
    recorder = _RecordingGate(seg.gate)
    seg.gate = recorder   # type: ignore[assignment]  # same apply() interface
    tallies = {t: Tally() for t in thresholds}
    for split in splits:
        for entry in json.loads((split / MANIFEST).read_text()):
            sweep_sequence(seg, recorder, split / "sequences" / entry["name"], thresholds,
                           tallies)
    return tallies


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="MODE=PATH")
    parser.add_argument("splits", type=Path, nargs="+", help="simdata split folders")
    parser.add_argument("--thresholds", type=float, nargs="+", default=list(DEFAULT_THRESHOLDS))
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if "=" not in args.model:
        parser.error(f"expected MODE=PATH, got {args.model!r}")
    mode, path = args.model.split("=", 1)
    tallies = sweep(args.splits, mode, Path(path), tuple(args.thresholds))
    report = {f"{t:g}": {"iou": tally.iou("all"), "tp_fp_fn": tally.counts["all"].tolist(),
                         "frames": tally.frames} for t, tally in tallies.items()}
    for t, row in report.items():
        print(f"threshold {t}: moving IoU {100 * (row['iou'] or 0):.2f} %")
    best = max(report, key=lambda t: report[t]["iou"] or 0.0)
    print(f"best: {best}")
    if args.out is not None:
        args.out.write_text(json.dumps({"mode": mode, "model": path, "best": float(best),
                                        "thresholds": report}, indent=1))


if __name__ == "__main__":
    main()
