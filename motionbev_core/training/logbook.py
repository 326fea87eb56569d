"""Training metrics: appended to a CSV (kept across resumes) and drawn as a PNG learning curve."""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path


@dataclass
class MetricsRow:
    """``kind`` is ``train`` (mean over the last ``log_every`` iterations) or ``epoch`` (the
    epoch's mean training loss and its validation moving IoU)."""

    kind: str
    epoch: int
    iteration: int
    loss: float
    ce: float
    lovasz: float
    lr: float
    val_iou: float | None
    time_s: float


COLUMNS = tuple(f.name for f in fields(MetricsRow))


class Logbook:
    def __init__(self, csv_path: Path, png_path: Path) -> None:
        self.csv_path = csv_path
        self.png_path = png_path

    def append(self, row: MetricsRow) -> None:
        new = not self.csv_path.is_file()
        with self.csv_path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            if new:
                writer.writeheader()
            values = asdict(row)
            values["val_iou"] = "" if row.val_iou is None else row.val_iou
            writer.writerow(values)

    def rows(self) -> list[MetricsRow]:
        if not self.csv_path.is_file():
            return []
        with self.csv_path.open(newline="") as f:
            return [MetricsRow(kind=r["kind"], epoch=int(r["epoch"]), iteration=int(r["iteration"]),
                               loss=float(r["loss"]), ce=float(r["ce"]), lovasz=float(r["lovasz"]),
                               lr=float(r["lr"]), time_s=float(r["time_s"]),
                               val_iou=float(r["val_iou"]) if r["val_iou"] else None)
                    for r in csv.DictReader(f)]

    def plot(self) -> None:
        """Loss against iteration, validation moving IoU against iteration (right axis)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        rows = self.rows()
        train = [r for r in rows if r.kind == "train"]
        val = [(r.iteration, r.val_iou) for r in rows if r.kind == "epoch"
               and r.val_iou is not None and math.isfinite(r.val_iou)]
        fig = Figure(figsize=(8, 4.5), dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        ax.plot([r.iteration for r in train], [r.loss for r in train], color="tab:blue",
                label="training loss")
        ax.set_xlabel("iteration")
        ax.set_ylabel("loss (CE + Lovasz)")
        ax.grid(alpha=0.3)
        if val:
            ax2 = ax.twinx()
            ax2.plot([it for it, _ in val], [100 * iou for _, iou in val], "o-",
                     color="tab:red", label="val moving IoU")
            ax2.set_ylabel("validation moving IoU (%)")
            ax2.set_ylim(0, 100)
            ax2.legend(loc="upper right")
        ax.legend(loc="upper left")
        fig.tight_layout()
        fig.savefig(self.png_path)
