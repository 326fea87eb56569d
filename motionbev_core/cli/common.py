"""Pieces every ``motionbev`` command shares: consoles, one-line errors, progress, tables."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal, NoReturn

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from motionbev_core.config import (
    DEFAULT_PRESET,
    MotionBEVConfig,
    MotionMode,
    load_preset,
    load_yaml,
    preset_names,
)
from motionbev_core.errors import ConfigError, MotionBEVError
from motionbev_core.io import StorageName
from motionbev_core.model.arch import ARCH_PRESETS
from motionbev_core.sim.sensors import SENSORS

console = Console()
err_console = Console(stderr=True)

if TYPE_CHECKING:
    PresetName = str
    ArchName = str
    SensorName = str
else:  # Literals of the installed presets, so that typer checks them and --help lists them
    PresetName = Literal[tuple(preset_names())]
    ArchName = Literal[tuple(ARCH_PRESETS)]
    SensorName = Literal[tuple(SENSORS)]

# Options whose value a --config file can also set default to None ("not given"), so that
# only what the command line names overrides the file.
Mode = Annotated[MotionMode | None, typer.Option(
    help="motion mode (default: the config's, else delayed): delayed (8 channels, 0.7 s lag), "
         "no_delay (D0 only) or causal (8 past-window channels)")]
Preset = Annotated[PresetName | None, typer.Option(
    help=f"sensor preset (default: {DEFAULT_PRESET}; not with --config)")]
ConfigOpt = Annotated[Path | None, typer.Option("--config", help="config YAML (instead of "
                                                "--preset)")]
ModelOpt = Annotated[Path | None, typer.Option(help="TorchScript model file (default: the "
                                               "bundled one for the mode)")]
Storage = Annotated[StorageName, typer.Option(help="output storage")]
Force = Annotated[bool, typer.Option("--force", help="overwrite OUT if it exists")]


def fail(message: str) -> NoReturn:
    """One red ``error:`` line on stderr, exit code 2."""
    err_console.print(Text("error: ", style="red") + Text(message), soft_wrap=True)
    raise typer.Exit(2)


@contextmanager
def one_line_errors() -> Iterator[None]:
    """Typed errors, and the OS errors of files and folders, become one red line on stderr
    and exit code 2."""
    try:
        yield
    except (MotionBEVError, OSError) as exc:
        fail(str(exc))


def warn(text: str) -> None:
    """One yellow ``warning:`` line on stderr."""
    err_console.print(Text(f"warning: {text}", style="yellow"), soft_wrap=True)


@contextmanager
def shown_warnings() -> Iterator[None]:
    """Python warnings raised inside the block become one ``warning:`` line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            for w in caught:
                warn(str(w.message))


@contextmanager
def progress(label: str) -> Iterator[Callable[[int, int], None]]:
    """A progress callback ``(done, total)``; the bar appears with the first call."""
    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=console)
    task = bar.add_task(label, total=None)

    def update(done: int, total: int) -> None:
        if not bar.live.is_started:
            bar.start()
        bar.update(task, completed=done, total=total)

    try:
        yield update
    finally:
        if bar.live.is_started:
            bar.stop()


def runtime_config(preset: str | None, mode: str | None, config: Path | None = None,
                   model: Path | None = None, **motion: object) -> MotionBEVConfig:
    """The runtime config from a preset or YAML file plus the CLI options given (not None)."""
    if preset is not None and config is not None:
        raise ConfigError("give --preset or --config, not both")
    cfg = load_yaml(config) if config is not None else load_preset(preset or DEFAULT_PRESET)
    overrides: dict[str, dict[str, object]] = {}
    given = {k: v for k, v in {"mode": mode, **motion}.items() if v is not None}
    if given:
        overrides["motion"] = given
    if model is not None:
        overrides["model"] = {"path": str(model)}
    return cfg.with_overrides(**overrides)


def stage_table(title: str, stage_ms: dict[str, list[float]]) -> Table:
    """Mean / median / p90 milliseconds per stage."""
    table = Table(title=title)
    for col in ("stage", "mean", "median", "p90", "frames"):
        table.add_column(col, justify="left" if col == "stage" else "right")
    for stage, values in stage_ms.items():
        arr = np.asarray(values, dtype=float)
        if len(arr):
            table.add_row(stage, f"{arr.mean():.1f}", f"{np.median(arr):.1f}",
                          f"{np.percentile(arr, 90):.1f}", str(len(arr)))
    return table


def rows_table(title: str, rows: Sequence[Sequence[object]]) -> Table:
    """A table whose first row is the header."""
    table = Table(title=title)
    for col in rows[0]:
        table.add_column(str(col))
    for row in rows[1:]:
        table.add_row(*[str(v) for v in row])
    return table
