"""The ``motionbev`` command line (typer + rich). Heavy imports happen inside commands."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from .config import MotionBEVConfig, load_preset, load_yaml
from .errors import MotionBEVError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Online LiDAR moving-object segmentation (MotionBEV).")
console = Console()
err_console = Console(stderr=True)

Mode = Annotated[str, typer.Option(help="delayed (8 channels, 0.7 s lag) or no_delay (D0 only)")]
Preset = Annotated[str, typer.Option(help="sensor preset: hdl64 vlp16 vlp32 os1-128 livox-avia")]
ConfigOpt = Annotated[Path | None, typer.Option("--config", help="config YAML (overrides preset)")]


def progress_bar() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=console, transient=False)


def runtime_config(preset: str, mode: str, config: Path | None = None,
                   model: Path | None = None, **motion: object) -> MotionBEVConfig:
    """The runtime config from a preset or YAML file plus CLI overrides."""
    cfg = load_yaml(config) if config else load_preset(preset)
    overrides: dict[str, dict[str, object]] = {"motion": {"mode": mode, **motion}}
    if model is not None:
        overrides["model"] = {"path": str(model)}
    return cfg.with_overrides(**overrides)


def timing_table(title: str, rows: dict[str, list[float]]) -> Table:
    table = Table(title=title)
    for col in ("stage", "median ms", "p90 ms", "frames"):
        table.add_column(col, justify="right" if col != "stage" else "left")
    for stage, values in rows.items():
        arr = np.asarray(values)
        table.add_row(stage, f"{np.median(arr):.1f}", f"{np.percentile(arr, 90):.1f}",
                      str(len(arr)))
    return table


@app.command()
def features(seq_dir: Path, preset: Preset = "hdl64", mode: Mode = "delayed",
             grid: Annotated[str, typer.Option(help="reference or network height images")] =
             "reference",
             frame: Annotated[int, typer.Option(help="frame to draw")] = -1,
             png: Annotated[Path, typer.Option(help="where to write the picture")] =
             Path("motion_bev.png"),
             config: ConfigOpt = None) -> None:
    """Compute motion features of a SemanticKITTI sequence; time them and draw one frame."""
    from .datasets.semantickitti import KittiSequence
    from .motion import MotionWindow
    from .render import render_values

    cfg = runtime_config(preset, mode, config, feature_grid=grid)
    seq = KittiSequence(seq_dir)
    target = frame if frame >= 0 else len(seq) // 2
    window = MotionWindow(cfg.motion, cfg.grid)
    times: list[float] = []
    stats = {"frames": 0, "points": 0, "nonzero": 0}
    picture: Path | None = None

    def consume(outputs: list) -> None:
        nonlocal picture
        for out in outputs:
            index, xyz = out.token
            stats["frames"] += 1
            stats["points"] += len(out.channels)
            stats["nonzero"] += int((out.channels != 0).any(axis=1).sum())
            if index == target:
                picture = render_values(xyz, out.channels.max(axis=1), png,
                                        title=f"{seq.name} frame {index}: max motion channel")

    with progress_bar() as bar:
        task = bar.add_task("features", total=len(seq))
        for fr in seq:
            scan = fr.to_scan()
            xyz = scan.xyz[scan.finite]
            t0 = time.perf_counter()
            outputs = window.push(xyz, fr.pose, token=(fr.index, xyz))
            times.append((time.perf_counter() - t0) * 1e3)
            consume(outputs)
            bar.advance(task)
        consume(window.flush())
    console.print(timing_table(f"motion features ({mode}, {grid} grid)", {"push": times}))
    share = stats["nonzero"] / max(stats["points"], 1)
    console.print(f"{stats['frames']} frames, {stats['points']} points, "
                  f"{100 * share:.2f}% with non-zero motion; picture: {picture}")


@app.command("eval")
def evaluate(gt: Annotated[Path, typer.Option(help="sequence folder with labels/")],
             pred: Annotated[Path, typer.Option(help="predictions folder (or its root)")]) -> None:
    """Moving IoU of predictions against SemanticKITTI labels, by range band."""
    from .evaluate import evaluate_dirs

    report = evaluate_dirs(gt, pred)
    console.print(report_table(report, f"{gt} vs {pred}"))


def report_table(report: object, title: str) -> Table:
    table = Table(title=title)
    rows = report.to_rows()
    for col in rows[0]:
        table.add_column(str(col))
    for row in rows[1:]:
        table.add_row(*[str(v) for v in row])
    return table


def main() -> None:
    """Entry point: typed errors become one actionable line and exit code 2."""
    try:
        app()
    except MotionBEVError as exc:
        err_console.print(f"[red]error:[/red] {exc}")
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
