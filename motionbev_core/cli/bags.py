"""``motionbev bag`` and ``motionbev convert ...``: thin typer commands over ``tools``.

``register(app)`` adds them to the main app. Heavy imports (torch, rosbags) happen inside the
commands. Typed errors become one line on stderr and exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table
from rich.text import Text

from motionbev_core.cli.common import (
    ConfigOpt,
    Force,
    Mode,
    ModelOpt,
    Preset,
    Storage,
    console,
    one_line_errors,
    progress,
    runtime_config,
    stage_table,
)

if TYPE_CHECKING:
    from motionbev_core.tools.bag import BagSummary
    from motionbev_core.tools.convert import ConvertSummary


def register(app: typer.Typer) -> None:
    """Add ``bag`` and the ``convert`` group (``convert kitti``, ``convert bag``) to ``app``."""
    app.command("bag")(bag)
    convert_app = typer.Typer(no_args_is_help=True, help="Convert recordings to rosbag2.")
    convert_app.command("kitti")(convert_kitti)
    convert_app.command("bag")(convert_bag)
    convert_app.command("recover")(convert_recover)
    app.add_typer(convert_app, name="convert")


def bag(
    in_bag: Annotated[Path, typer.Argument(metavar="IN", help="rosbag2 folder, .mcap, .db3 or "
                                           "ROS 1 .bag")],
    out_bag: Annotated[Path, typer.Argument(metavar="OUT", help="output rosbag2 folder")],
    topic: Annotated[str | None, typer.Option(help="PointCloud2 topic (default: the only one)")]
    = None,
    odom_topic: Annotated[str | None, typer.Option(
        help="nav_msgs/Odometry topic (default: the only one)")] = None,
    kiss_icp: Annotated[bool, typer.Option("--kiss-icp", help="estimate poses with KISS-ICP; "
                                           "adds /mos/odometry")] = False,
    mode: Mode = None,
    model: ModelOpt = None,
    preset: Preset = None,
    config: ConfigOpt = None,
    storage: Storage = "mcap",
    force: Force = False,
    static_includes_out_of_range: Annotated[bool, typer.Option(
        help="put finite points outside the grid into /mos/static")] = True,
) -> None:
    """Segment a bag: a new rosbag2 with every input message plus /mos/labeled|moving|static."""
    with one_line_errors():
        from motionbev_core.tools.bag import BagSegmentJob

        cfg = runtime_config(preset, mode, config)
        job = BagSegmentJob(in_bag, out_bag, cfg=cfg, model_path=model, topic=topic,
                            odom_topic=odom_topic, kiss_icp=kiss_icp, storage=storage,
                            overwrite=force,
                            static_includes_out_of_range=static_includes_out_of_range)
        with progress("segmenting") as on_progress:
            summary = job.run(on_progress)
    _print_bag_summary(summary)


def convert_kitti(
    seq_dir: Annotated[Path, typer.Argument(help="SemanticKITTI sequence folder")],
    out_bag: Annotated[Path, typer.Argument(help="output rosbag2 folder")],
    storage: Storage = "mcap",
    force: Force = False,
) -> None:
    """SemanticKITTI sequence -> rosbag2 with /points (PointCloud2) and /odom (Odometry)."""
    _convert("kitti_to_bag", seq_dir, out_bag, storage, force)


def convert_bag(
    in_bag: Annotated[Path, typer.Argument(metavar="IN", help="ROS 1 .bag, ROS1-profile .mcap "
                                           "or rosbag2")],
    out_bag: Annotated[Path, typer.Argument(metavar="OUT", help="output rosbag2 folder")],
    storage: Storage = "mcap",
    force: Force = False,
) -> None:
    """Any readable bag -> rosbag2 (ROS 1 messages converted to ROS 2 CDR)."""
    _convert("convert_bag", in_bag, out_bag, storage, force)


def convert_recover(
    partial: Annotated[Path, typer.Argument(help="an MCAP file that was never closed, e.g. "
                                            ".OUT.tmp-*/OUT/OUT.mcap after a killed record")],
    out_bag: Annotated[Path, typer.Argument(help="output rosbag2 folder")],
    storage: Storage = "mcap",
    force: Force = False,
) -> None:
    """Save the complete messages of an unclosed MCAP file (a writer killed by SIGKILL)."""
    _convert("recover_mcap", partial, out_bag, storage, force)


def _convert(converter: str, src: Path, out_bag: Path, storage: str, force: bool) -> None:
    """Run a converter of ``convert`` (imported late: it pulls in rosbags) with a progress bar."""
    with one_line_errors():
        from motionbev_core.tools import convert

        with progress("converting") as on_progress:
            summary = getattr(convert, converter)(src, out_bag, storage, force, on_progress)
    _print_convert_summary(summary)


def _print_bag_summary(s: BagSummary) -> None:
    table = Table(title="motionbev bag", show_header=False)
    table.add_column(style="bold")
    table.add_column(overflow="fold")
    rows = [
        ("input", f"{s.input} ({s.kind})"),
        ("output", str(s.output)),
        ("cloud topic", s.cloud_topic),
        ("pose source", s.pose_source),
        ("model", f"{s.model} ({s.mode})"),
        ("frames read", str(s.frames_in)),
        ("frames labelled", str(s.frames_out)),
        ("of them with partial motion windows", str(s.partial_windows)),
        ("dropped: no pose", str(s.dropped_no_pose)),
        ("failed: bad cloud", str(s.failed)),
        ("points", str(s.points)),
        ("moving", f"{s.moving_pct:.2f} %"),
        ("unknown", f"{s.unknown_pct:.2f} %"),
        ("messages copied", str(s.messages_copied)),
        ("window resets", str(s.segmenter_resets)),
        ("NaN/Inf intensities", str(s.bad_intensity)),
        ("gated: moving without motion evidence", str(s.gate_rejected)),
        ("wall time", f"{s.wall_s:.1f} s"),
    ]
    for key, value in rows:
        table.add_row(key, value)
    console.print(table)
    console.print(stage_table("ms per frame by stage", s.stage_ms))
    for reason, count in s.reasons.most_common():
        console.print(Text(f"{count} x {reason}", style="yellow"), soft_wrap=True)
    for warning in s.warnings:
        console.print(Text(f"warning: {warning}", style="yellow"), soft_wrap=True)
    if s.frames_in and not s.frames_out:
        console.print(Text("warning: no frame was labelled", style="yellow"))


def _print_convert_summary(s: ConvertSummary) -> None:
    table = Table(title=f"{s.kind} -> rosbag2")
    table.add_column("topic")
    table.add_column("messages", justify="right")
    for topic, count in sorted(s.messages.items()):
        table.add_row(topic, str(count))
    table.add_row("total", str(s.total), style="bold")
    console.print(table)
    console.print(f"{s.source} -> {s.output}", soft_wrap=True, highlight=False)
    if s.warning:
        console.print(Text(f"warning: {s.warning}", style="yellow"), soft_wrap=True)
