"""package.xml declares what an apt-installed Jazzy workspace needs (rosdep keys), and the
README's pip step brings the rest."""

from __future__ import annotations

import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# requirement name -> rosdep key (rosdistro rosdep/python.yaml has these for Ubuntu noble)
ROSDEP_KEYS = {"numpy": "python3-numpy", "pyyaml": "python3-yaml", "pydantic": "python3-pydantic",
               "typer": "python3-typer", "rich": "python3-rich", "matplotlib": "python3-matplotlib"}
PIP_ONLY = {"torch", "numba", "kiss-icp", "rosbags", "mcap", "mcap-ros1-support",
            "velodyne-decoder"}
PYPI_ROS_WHEEL = re.compile(r"^ros-jazzy-")
# import name -> rosdep key where they differ
IMPORT_KEYS = {"tf2_ros": "tf2_ros_py", "numpy": "python3-numpy", "yaml": "python3-yaml",
               "pydantic": "python3-pydantic", "typer": "python3-typer", "rich": "python3-rich",
               "matplotlib": "python3-matplotlib"}
PIP_ONLY_IMPORTS = {"torch", "numba", "rosbags", "kiss_icp", "mcap", "mcap_ros1",
                    "velodyne_decoder"}
STDLIB_AND_OURS = set(sys.stdlib_module_names) | {"motionbev_core", "motionbev_ros"}


def _exec_depends() -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    return {e.text.strip() for e in root.iter("exec_depend")}


def _requirements(keep_ros: bool = False) -> set[str]:
    names = set()
    for line in (REPO / "requirements.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            names.add(re.split(r"[<>=!~\[; ]", line)[0].lower())
    return names if keep_ros else {n for n in names if not PYPI_ROS_WHEEL.match(n)}


def test_every_python_requirement_has_a_rosdep_key_or_is_pip_only():
    reqs = _requirements()
    assert reqs == set(ROSDEP_KEYS) | PIP_ONLY, "requirements.txt changed: map the new names"
    assert {ROSDEP_KEYS[n] for n in reqs & set(ROSDEP_KEYS)} <= _exec_depends()


def test_every_package_the_adapter_imports_is_an_exec_depend_or_pip_only():
    found = set()
    for path in [*(REPO / "motionbev_ros").rglob("*.py"), *(REPO / "launch").glob("*.py")]:
        found |= set(re.findall(r"^\s*(?:from|import) ([a-z_0-9]+)", path.read_text(), re.M))
    imported = found - STDLIB_AND_OURS - PIP_ONLY_IMPORTS
    assert {"rclpy", "launch", "launch_ros", "sensor_msgs"} <= imported
    missing = {IMPORT_KEYS.get(name, name) for name in imported} - _exec_depends()
    assert not missing, f"imported by motionbev_ros but not in package.xml: {missing}"


def test_readme_apt_section_installs_the_pip_only_packages_without_ros_wheels():
    readme = (REPO / "README.md").read_text()
    section = readme.split("### Apt-installed ROS 2 Jazzy", 1)[1].split("\n## ", 1)[0]
    for step in ("rosdep install --from-paths src --ignore-src", "colcon build",
                 "ros2 launch motionbev_ros motionbev.launch.py"):
        assert step in section, step
    pip = next(line for line in section.splitlines() if line.lstrip().startswith("pip install"))
    assert "-r src/motionbev/requirements.txt" in pip and "[ros]" not in pip.split("#")[0]
    assert not any(PYPI_ROS_WHEEL.match(n) for n in _requirements(keep_ros=True)), \
        "requirements.txt must hold no PyPI ROS wheel: the apt workspace installs it"
    for name in PIP_ONLY:
        assert name in section, f"README apt section does not name pip-only {name}"
