"""``motionbev play``, ``record`` and ``demo``: the ROS-side commands of the ``motionbev`` CLI.

setup.py registers each function in the ``motionbev.commands`` entry-point group, so the core
CLI adds them without importing this package. They import rclpy (through ``tools``) only when
they run: ``motionbev --help`` works without ROS, and ``motionbev play`` there answers with one
line naming the ROS extra. Typed errors become one line on stderr and exit code 2.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.table import Table
from rich.text import Text

from motionbev_core.cli.common import (
    Force,
    Mode,
    SensorName,
    Storage,
    console,
    fail,
    one_line_errors,
)
from motionbev_core.cli.plugins import needs_ros

if TYPE_CHECKING:
    from motionbev_ros.tools.demo import DemoSummary


def _ros_module(command: str, name: str) -> ModuleType:
    """Import ``motionbev_ros.tools.<name>``; without rclpy, one line and exit code 2."""
    try:
        return importlib.import_module(f"motionbev_ros.tools.{name}")
    except ImportError as exc:
        fail(needs_ros(command, str(exc)))


def _topic_list(values: list[str] | None) -> tuple[str, ...]:
    """``--topics a --topics b`` and ``--topics a,b`` alike."""
    return tuple(t for v in values or () for t in v.split(",") if t)


def play(
    bag: Annotated[Path, typer.Argument(help="rosbag2 folder, .mcap, .db3 or ROS 1 .bag")],
    rate: Annotated[float, typer.Option(help="speed factor on the bag's timing")] = 1.0,
    loop: Annotated[bool, typer.Option("--loop", help="start over after the end")] = False,
    clock: Annotated[bool, typer.Option("--clock", help="publish /clock (bag time) for "
                                        "use_sim_time")] = False,
    clock_hz: Annotated[float, typer.Option(help="/clock rate between messages")] = 40.0,
    topics: Annotated[list[str] | None, typer.Option(
        help="topics to play (repeat or comma-separate; default: all)")] = None,
    start_delay: Annotated[float, typer.Option(help="seconds to wait before the first "
                                               "message")] = 0.0,
    wait_for_subscribers: Annotated[int, typer.Option(
        help="wait until every played topic has N subscribers")] = 0,
    wait_timeout: Annotated[float, typer.Option(help="seconds to wait for them")] = 30.0,
) -> None:
    """Publish a bag onto ROS 2 in real time (for machines without rosbag2)."""
    player = _ros_module("play", "player")
    with one_line_errors():
        options = player.PlayOptions(rate=rate, loop=loop, clock=clock, clock_hz=clock_hz,
                                     topics=_topic_list(topics), start_delay_s=start_delay,
                                     wait_for_subscribers=wait_for_subscribers,
                                     wait_timeout_s=wait_timeout)
        summary = player.play_bag(bag, options)
    table = Table(title=f"played {summary.bag}")
    table.add_column("topic")
    table.add_column("messages", justify="right")
    for topic in summary.topics:
        table.add_row(topic, str(summary.messages[topic]))
    if clock:
        table.add_row("/clock", str(summary.clock_messages))
    console.print(table)
    state = "interrupted" if summary.interrupted else "done"
    console.print(f"{state}: {summary.total} messages, {summary.passes} pass(es), "
                  f"{summary.wall_s:.1f} s")
    for warning in summary.warnings:
        console.print(Text(f"warning: {warning}", style="yellow"), soft_wrap=True)


def record(
    out_bag: Annotated[Path, typer.Argument(metavar="OUT", help="output rosbag2 folder")],
    topics: Annotated[list[str], typer.Option(help="topics to record (repeat or "
                                              "comma-separate)")],
    duration: Annotated[float | None, typer.Option(help="seconds (default: until Ctrl-C)")]
    = None,
    stamp: Annotated[str, typer.Option(help="bag time: header (the header stamp where the "
                                       "type has one) or receipt")] = "header",
    reliability: Annotated[str, typer.Option(help="reliable or best_effort")] = "reliable",
    wait_timeout: Annotated[float, typer.Option(help="seconds to wait for the topics to "
                                                "appear")] = 30.0,
    storage: Storage = "mcap",
    force: Force = False,
) -> None:
    """Record topics into a rosbag2 (for machines without rosbag2)."""
    recorder = _ros_module("record", "recorder")
    with one_line_errors():
        summary = recorder.record_topics(out_bag, _topic_list(topics), duration, storage, force,
                                         stamp, reliability, wait_timeout)
    table = Table(title=f"recorded {summary.out}")
    table.add_column("topic")
    table.add_column("messages", justify="right")
    for topic, count in sorted(summary.messages.items()):
        table.add_row(topic, str(count))
    console.print(table)


def demo(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("out/demo"),
    frames: Annotated[int, typer.Option(help="frames to simulate")] = 30,
    sensor: Annotated[SensorName, typer.Option(help="simulated sensor and node preset")] =
    "hdl64",
    model: Annotated[Path | None, typer.Option(help="TorchScript model (default: the "
                                               "bundled one)")] = None,
    mode: Mode = None,
    rate: Annotated[float, typer.Option(help="playback speed factor")] = 0.5,
) -> None:
    """Simulate a drive, run it through motionbev_node on loopback ROS 2, score it, draw it."""
    demo_module = _ros_module("demo", "demo")
    with one_line_errors():
        options = demo_module.DemoOptions(out=out, frames=frames, sensor=sensor, model=model,
                                          mode=mode or demo_module.DemoOptions.mode, rate=rate)
        summary = demo_module.run_demo(options, say=lambda text: console.print(
            Text(f"- {text}"), soft_wrap=True))
    _print_demo_summary(summary)


def _print_demo_summary(s: DemoSummary) -> None:
    table = Table(title="motionbev demo", show_header=False)
    table.add_column(style="bold")
    table.add_column(overflow="fold")
    latency = np.asarray(s.latency_ms)
    lat = (f"median {np.median(latency):.0f} ms, p90 {np.percentile(latency, 90):.0f} ms, "
           f"max {latency.max():.0f} ms" if len(latency) else "n/a")
    iou = "n/a" if np.isnan(s.iou_moving) else f"{100 * s.iou_moving:.1f} %"
    rows = [
        ("model", s.model),
        ("frames in (played)", str(s.frames_in)),
        ("frames out (labelled)", f"{s.frames_out} of {s.frames_expected} expected"),
        ("output bag", f"{s.output_bag}: " + ", ".join(
            f"{t} {n}" for t, n in s.output_messages.items())),
        ("points labelled", str(s.points)),
        ("moving predicted", f"{s.moving} ({s.moving_pct:.2f} %)"),
        ("moving in ground truth", str(s.gt_moving)),
        ("moving IoU vs simulator", f"{iou} (TP {s.tp}, FP {s.fp}, FN {s.fn})"),
        ("latency", lat),
        ("picture", f"{s.picture} (frame {s.picture_frame})"),
        ("steps", ", ".join(f"{k} {v:.1f} s" for k, v in s.step_s.items())),
        ("wall time", f"{s.wall_s:.1f} s"),
    ]
    for key, value in rows:
        table.add_row(key, value)
    console.print(table)
