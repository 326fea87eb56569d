"""motionbev_core never imports rclpy or motionbev_ros: read from its source, and checked in a
clean interpreter that imports every core module."""

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import motionbev_core

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "motionbev_core"


def _core_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(motionbev_core.__path__, "motionbev_core.")
             if not m.name.endswith(".__main__")]  # __main__ runs the CLI on import
    assert "motionbev_core.segmenter" in names and "motionbev_core.cli.main" in names
    return names


def _imported_in_clean_interpreter(prelude: str, prefixes: tuple[str, ...]) -> list[str]:
    code = (
        f"{prelude}\n"
        "import importlib, sys\n"
        f"for n in {_core_modules()!r}: importlib.import_module(n)\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {prefixes!r}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ast.literal_eval(proc.stdout.strip().splitlines()[-1])


def test_core_source_never_names_motionbev_ros():
    """No ``import motionbev_ros...`` and no module-name string for importlib either."""
    offenders = []
    for path in sorted(CORE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                names = [node.value.split(":")[0]]   # "motionbev_ros.cli:play" too
            else:
                continue
            offenders += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in names
                          if n == "motionbev_ros" or n.startswith("motionbev_ros.")]
    assert not offenders


def test_core_modules_do_not_import_rclpy():
    """With the installed entry points (the ROS commands registered): still no rclpy."""
    assert _imported_in_clean_interpreter("", ("rclpy",)) == []


def test_core_alone_imports_nothing_of_motionbev_ros():
    """Without the entry points, importing the whole core (CLI included) loads no adapter."""
    prelude = ("import importlib.metadata as md\n"
               "md.entry_points = lambda **kw: ()")
    assert _imported_in_clean_interpreter(prelude, ("motionbev_ros", "rclpy")) == []
