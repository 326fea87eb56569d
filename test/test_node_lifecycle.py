"""motionbev_node start-up failures, signals, the colcon-installed executable, the launch file."""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

from diagnostic_msgs.msg import DiagnosticArray
from helpers.ros import (
    REPO,
    Participant,
    node_env,
    publish_sequence,
    start_node,
    stop_node,
    street_sequence,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from motionbev_ros.ros_env import free_domain_id

pytestmark = pytest.mark.ros

VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def model(tiny_model) -> str:
    return str(tiny_model("delayed"))


def _assert_one_line_failure(params: dict, needle: str) -> None:
    proc = start_node(free_domain_id(), params)
    out, err = proc.communicate(timeout=120)
    lines = [ln for ln in (out + err).splitlines() if ln.strip()]
    assert proc.returncode == 2, (out, err)
    assert len(lines) == 1 and "Traceback" not in err, lines
    assert lines[0].startswith("motionbev_node: error:") and needle in lines[0], lines[0]


@pytest.mark.parametrize(("params", "needle"), [
    ({"model_path": "/nonexistent/missing.pt"}, "missing.pt not found"),
    ({"sensor_preset": "nosuch"}, "sensor_preset='nosuch' must be one of: hdl64"),
    ({"num_threads": 0}, "num_threads out of range"),
    ({"pose_source": "gps"}, "pose_source='gps'"),
    ({"lidar_to_base": [0.0, 1.0]}, "lidar_to_base=[0.0, 1.0] must be 6 finite numbers"),
], ids=["missing-model", "unknown-preset", "out-of-range", "bad-choice", "bad-vector"])
def test_startup_failure_is_one_line(params, needle, model):
    _assert_one_line_failure({"model_path": model, **params}, needle)


def test_malformed_command_line_is_one_line():
    command = [sys.executable, "-m", "motionbev_ros.node", "--ros-args", "-p", "model_path:="]
    done = subprocess.run(command, env=node_env(free_domain_id()), cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    lines = [ln for ln in (done.stdout + done.stderr).splitlines() if ln.strip()]
    # rcl logs its own "[ERROR] [rcl]: Failed to parse global arguments" line first
    assert done.returncode == 2 and "Traceback" not in done.stderr, lines
    assert lines[-1].startswith("motionbev_node: error: cannot start ROS")
    assert "model_path:=" in lines[-1]


def test_model_config_mismatch_is_one_line(model):
    _assert_one_line_failure({"model_path": model, "mode": "no_delay"},
                             "was trained for motion.mode='delayed'")


def _wait_until_up(domain: int, proc: subprocess.Popen, timeout: float = 60.0) -> Participant:
    part = Participant(domain)
    part.subscribe(DiagnosticArray, "/diagnostics")
    up = part.wait_for(lambda: bool(part.latest_diagnostics()) or proc.poll() is not None,
                       timeout)
    if not (up and proc.poll() is None):
        part.close()
        _, out, err = stop_node(proc, signal.SIGKILL)
        pytest.fail(f"node did not come up (rc {proc.returncode}):\n{out}\n{err}")
    return part


def test_sigterm_while_streaming_exits_cleanly(model):
    domain = free_domain_id()
    seq = street_sequence(frames=12)
    proc = start_node(domain, {"model_path": model, "diagnostics_period_s": 0.2,
                               "mode": "delayed"})
    part = _wait_until_up(domain, proc)
    try:
        assert part.latest_diagnostics()["message"] == "waiting for scans"
        clouds = part.publisher(PointCloud2, "/points")
        odom = part.publisher(Odometry, "/odom")
        part.wait_connected([clouds, odom], [], node=proc)
        streaming = threading.Thread(target=publish_sequence,
                                     args=(clouds, seq.clouds, odom, seq.odometry))
        streaming.start()
        part.wait_diagnostics(lambda d: int(d.get("frames_in", 0)) >= 8, 30)
        returncode, _, err = stop_node(proc, signal.SIGTERM)
        streaming.join()
    finally:
        part.close()
        stop_node(proc, signal.SIGKILL)
    assert returncode == 0, err
    assert "Traceback" not in err and "worker stopped" not in err, err


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("colcon", path=f"{VENV_BIN}{os.pathsep}{os.environ['PATH']}")
                    is None, reason="colcon is not installed")
def test_colcon_installed_executable_runs(tmp_path, model):
    env = {**os.environ, "PATH": f"{VENV_BIN}{os.pathsep}{os.environ['PATH']}"}
    build = subprocess.run(
        ["colcon", "--log-base", str(tmp_path / "log"), "build", "--base-paths", str(REPO),
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    log = (tmp_path / "log" / "latest_build" / "logger_all.log").read_text()
    assert "with type 'ros.ament_python' and name 'motionbev_ros'" in log
    prefix = tmp_path / "install" / "motionbev_ros"
    exe = prefix / "lib" / "motionbev_ros" / "motionbev_node"
    share = prefix / "share" / "motionbev_ros"
    assert exe.is_file() and (share / "config" / "motionbev.yaml").is_file()
    assert (share / "config" / "fastdds_loopback.xml").is_file()
    assert (share / "config" / "motionbev.rviz").is_file()
    assert (share / "config" / "foxglove-layout.json").is_file()
    # What `ros2 run` would do after sourcing the install: its site-packages, not the repo.
    site = next((prefix / "lib").glob("python3*/site-packages"))
    domain = free_domain_id()
    run_env = node_env(domain)
    run_env.update(PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    proc = subprocess.Popen(
        [str(exe), "--ros-args", "--params-file", str(share / "config" / "motionbev.yaml"),
         "-p", f"model_path:={model}", "-p", "diagnostics_period_s:=0.2"],
        env=run_env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    part = _wait_until_up(domain, proc)
    part.close()
    returncode, _, err = stop_node(proc, signal.SIGINT)
    assert returncode == 0, err
    where = subprocess.run([sys.executable, "-c", "import motionbev_ros.node; "
                            "print(motionbev_ros.node.__file__)"],
                           env=run_env, cwd=tmp_path, capture_output=True, text=True)
    assert where.stdout.strip().startswith(str(site)), where.stdout + where.stderr


def test_launch_file_describes_the_node():
    pytest.importorskip("launch_ros", reason="launch_ros is not installed (no full ROS install)")
    spec = importlib.util.spec_from_file_location("motionbev_launch",
                                                  REPO / "launch" / "motionbev.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    from ament_index_python.packages import PackageNotFoundError
    from launch_ros.actions import Node

    try:
        description = module.generate_launch_description()
    except PackageNotFoundError as exc:  # its share directory comes from the ament index
        pytest.skip(f"motionbev_ros is not installed in the ament index: {exc}")
    nodes = [e for e in description.entities if isinstance(e, Node)]
    assert len(nodes) == 2, "motionbev_node and the conditional rviz2"
    from launch.actions import DeclareLaunchArgument

    names = {e.name for e in description.entities if isinstance(e, DeclareLaunchArgument)}
    assert {"params_file", "use_sim_time", "points", "odom", "rviz", "rviz_config"} <= names
    assert nodes[1].condition is not None, "rviz2 starts only with rviz:=true"
