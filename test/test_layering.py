"""The test layers hold: every test module that imports ROS at its top skips without rclpy, so
that ``pytest -m "not ros"`` collects where no ROS is installed."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

TEST_DIR = Path(__file__).resolve().parent
# Top-level imports that need rclpy: ROS packages and the modules built on them.
ROS_IMPORTS = ("rclpy", "helpers.ros", "sensor_msgs", "nav_msgs", "std_msgs", "diagnostic_msgs",
               "rosgraph_msgs", "builtin_interfaces", "motionbev_ros")
ROS_FREE = ("motionbev_ros.cli",)   # imports only the core


def _needs_ros(name: str) -> bool:
    def under(prefix: str) -> bool:
        return name == prefix or name.startswith(prefix + ".")
    return any(under(p) for p in ROS_IMPORTS) and not any(under(p) for p in ROS_FREE)


def _top_imports(tree: ast.Module) -> list[tuple[int, str]]:
    found = []
    for node in tree.body:
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.append((node.lineno, node.module))
    return found


def _skip_line(tree: ast.Module) -> int | None:
    """Line of a module-level ``pytest.importorskip("rclpy", ...)``."""
    for node in tree.body:
        call = node.value if isinstance(node, (ast.Expr, ast.Assign)) else None
        if (isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute)
                and call.func.attr == "importorskip" and call.args
                and isinstance(call.args[0], ast.Constant) and call.args[0].value == "rclpy"):
            return node.lineno
    return None


ROS_MODULES = sorted(p for p in TEST_DIR.glob("test_*.py")
                     if any(_needs_ros(n) for _, n in _top_imports(ast.parse(p.read_text()))))


def test_the_ros_modules_are_found():
    names = {p.name for p in ROS_MODULES}
    assert {"test_node.py", "test_player.py", "test_pointcloud2_rclpy.py"} <= names
    assert "test_cli_plugins.py" not in names and "test_pointcloud2.py" not in names


@pytest.mark.parametrize("path", ROS_MODULES, ids=lambda p: p.name)
def test_a_ros_module_skips_without_rclpy_before_importing_ros(path):
    tree = ast.parse(path.read_text())
    skip = _skip_line(tree)
    assert skip is not None, f'{path.name}: add pytest.importorskip("rclpy") after import pytest'
    early = [f"{name} (line {line})" for line, name in _top_imports(tree)
             if _needs_ros(name) and line < skip]
    assert not early, f"{path.name} imports ROS before its importorskip: {early}"
