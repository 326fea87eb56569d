"""motionbev_core must never import rclpy: check every module in a clean interpreter."""

import pkgutil
import subprocess
import sys
from pathlib import Path

import motionbev_core

ROOT = Path(__file__).resolve().parents[1]


def test_core_modules_do_not_import_rclpy():
    names = [m.name for m in pkgutil.walk_packages(motionbev_core.__path__, "motionbev_core.")
             if not m.name.endswith(".__main__")]  # __main__ runs the CLI on import
    assert "motionbev_core.segmenter" in names
    code = (
        "import importlib, sys\n"
        f"for n in {names!r}: importlib.import_module(n)\n"
        "bad = sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.'))\n"
        "print(bad)\n"
        "sys.exit(1 if bad else 0)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
