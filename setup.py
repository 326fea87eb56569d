"""motionbev_ros: one ament_python package holding motionbev_core and the ROS adapter.

``pip install .`` installs the ROS-free core (requirements.txt); the ``ros`` extra adds the PyPI
ROS 2 Jazzy wheels (requirements-ros.txt), which an apt-installed ROS 2 already provides.
"""

from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "motionbev_ros"
HERE = Path(__file__).resolve().parent


def requirements(name: str) -> list[str]:
    lines = (HERE / name).read_text().splitlines()
    return [ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")]


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["motionbev_core", "motionbev_core.*", "motionbev_ros",
                                    "motionbev_ros.*"]),
    package_data={"motionbev_core": ["sensors/*.yaml", "weights/*.pt", "weights/*.md", "py.typed"],
                  "motionbev_ros": ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml") + glob("config/*.xml")
         + glob("config/*.rviz") + glob("config/*.json")),
        ("share/" + PACKAGE + "/config/sensors", glob("motionbev_core/sensors/*.yaml")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.py")),
    ],
    install_requires=requirements("requirements.txt"),
    extras_require={"ros": requirements("requirements-ros.txt")},
    zip_safe=False,
    maintainer="motionbev developers",
    maintainer_email="maintainers@motionbev.dev",
    description="Online LiDAR moving-object segmentation (MotionBEV) for ROS 2 Jazzy",
    license="MIT",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "motionbev = motionbev_core.cli.main:main",
            "motionbev_node = motionbev_ros.node:main",
        ],
        # The ROS-side commands of `motionbev` (motionbev_core.cli.plugins loads this group).
        "motionbev.commands": [
            "play = motionbev_ros.cli:play",
            "record = motionbev_ros.cli:record",
            "demo = motionbev_ros.cli:demo",
        ],
    },
)
