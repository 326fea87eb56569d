"""ROS-side commands join ``motionbev`` by entry point; without them, one line names the extra."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from motionbev_core.cli.plugins import GROUP, ROS_COMMANDS, register_plugins

ROOT = Path(__file__).resolve().parents[1]
ROS_ENTRY_POINTS = {name: f"motionbev_ros.cli:{name}" for name in ROS_COMMANDS}
runner = CliRunner(env={"COLUMNS": "200"})


def _app(found: list[EntryPoint]) -> tuple[typer.Typer, list[str]]:
    app = typer.Typer()
    return app, register_plugins(app, found)


def _eps(values: dict[str, str]) -> list[EntryPoint]:
    return [EntryPoint(name, value, GROUP) for name, value in values.items()]


def test_the_installed_package_registers_play_record_demo():
    assert {ep.name: ep.value for ep in entry_points(group=GROUP)} == ROS_ENTRY_POINTS


def test_registered_commands_are_the_adapters_own():
    app, added = _app(_eps(ROS_ENTRY_POINTS))
    assert added == list(ROS_COMMANDS)
    result = runner.invoke(app, ["play", "--help"])
    assert result.exit_code == 0 and "--wait-for-subscribers" in result.output
    assert "--reliability" in runner.invoke(app, ["record", "--help"]).output


@pytest.mark.parametrize("args", [["play", "x.mcap", "--rate", "2"], ["demo"]])
def test_unregistered_ros_commands_answer_with_one_line(args):
    app, added = _app([])
    assert added == []
    listed = runner.invoke(app, ["--help"]).output
    assert all(name in listed for name in ROS_COMMANDS)
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: `motionbev {args[0]}` needs ROS 2")
    assert "pip install '.[ros]'" in lines[0]


def test_a_broken_entry_point_becomes_a_one_line_error():
    app, added = _app(_eps({"play": "motionbev_ros.no_such_module:play",
                            "record": ROS_ENTRY_POINTS["record"]}))
    assert added == ["record"]
    result = runner.invoke(app, ["play", "x.mcap"])
    assert result.exit_code == 2
    assert "motionbev_ros.no_such_module:play failed to load" in result.stderr


def test_play_without_rclpy_says_it_needs_the_ros_extra():
    """A registered adapter on a machine without rclpy: ``play`` fails in one line."""
    code = ("import sys\n"
            "sys.modules['rclpy'] = None  # as if no ROS were installed\n"
            "from importlib.metadata import EntryPoint\n"
            "import typer\n"
            "from motionbev_core.cli.plugins import GROUP, register_plugins\n"
            "app = typer.Typer()\n"
            "register_plugins(app, [EntryPoint('play', 'motionbev_ros.cli:play', GROUP)])\n"
            "app(['play', 'x.mcap'])\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "`motionbev play` needs ROS 2" in lines[0], proc.stderr
    assert "rclpy" in lines[0] and "ROS extra" in lines[0]
