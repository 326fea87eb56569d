"""Node glue without DDS traffic: parameters vs the config schema, the shipped YAML, the loopback
environment, the worker queue, throttled logging and the diagnostics level."""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import typing
import xml.etree.ElementTree as ET
from dataclasses import replace

import pytest

pytest.importorskip("rclpy", reason="needs ROS 2: the ros extra or a sourced Jazzy")

import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from helpers.ros import REPO

from motionbev_core.config import ModelConfig, MotionBEVConfig, load_preset
from motionbev_core.errors import ConfigError
from motionbev_ros import params as P
from motionbev_ros.diagnostics import NodeStats, ThrottledLog, level_and_message
from motionbev_ros.node import LatestQueue
from motionbev_ros.ros_env import domain_in_use, free_domain_id, loopback_env, profile_path

pytestmark = pytest.mark.ros

# Config fields a running node must be able to set: all of model.*, plus these.
RUNTIME_FIELDS = {f"model.{k}" for k in ModelConfig.model_fields} | {
    "motion.mode", "motion.max_gap_s", "sensor.name", "gate.enabled", "gate.min_share"}


def _mapped() -> dict[str, str]:
    return {name: f.metadata["config"] for name, f in P.PARAM_FIELDS.items()
            if f.metadata["config"]}


# Node defaults that differ from the core schema's, on purpose: with its two worker threads the
# node does best with one torch thread on 2 cores (README, Numbers); the offline tools run one
# thread of work and keep the schema's 2. A ROS parameter cannot be None: threshold 0 stands for
# the schema's None (the model file's own).
NODE_DEFAULTS = {"num_threads": 1, "moving_threshold": 0.0}


def test_every_mapped_parameter_is_a_schema_field_with_its_default_and_choices():
    schema_defaults = MotionBEVConfig().to_dict()
    for name, path in _mapped().items():
        section, key = path.split(".")
        default = NODE_DEFAULTS.get(name, schema_defaults[section][key])
        assert P.default_of(name) == ("" if default is None else default), name
        annotation = P.schema_field(path).annotation
        if typing.get_origin(annotation) is typing.Literal:
            assert P.PARAM_FIELDS[name].metadata["choices"] == typing.get_args(annotation), name
    assert P.PARAM_FIELDS["mode"].metadata["choices"] == ("delayed", "no_delay", "causal")


def test_every_runtime_config_field_has_a_parameter():
    assert set(_mapped().values()) == RUNTIME_FIELDS


def test_shipped_params_file_lists_every_parameter_with_its_default():
    data = yaml.safe_load((REPO / "config" / "motionbev.yaml").read_text())
    values = data["/**"]["ros__parameters"]
    assert values == {name: P.default_of(name) for name in P.PARAM_FIELDS}


def test_descriptors_read_only_except_the_dynamic_ones():
    dynamic = {n for n in P.PARAM_FIELDS if not P.descriptor(n).read_only}
    assert dynamic == {"pose_tolerance_s", "pose_wait_s", "static_includes_out_of_range",
                       "max_label_age_s", "lazy_outputs", "flush_after_s"}
    assert P.descriptor("num_threads").integer_range[0].to_value == 256
    fp = P.descriptor("pose_wait_s").floating_point_range[0]
    assert (fp.from_value, fp.to_value) == (0.0, 10.0)
    assert "motion.mode" in P.descriptor("mode").description
    assert P.descriptor("mode").additional_constraints == "one of: delayed, no_delay, causal"


def test_build_config_maps_parameters_onto_the_preset():
    params = replace(P.NodeParams(), sensor_preset="vlp16", mode="no_delay", device="auto",
                     num_threads=3, max_gap_s=0.5, model_path="/m.pt")
    cfg = P.build_config(params)
    assert cfg.grid == load_preset("vlp16").grid
    assert (cfg.motion.mode, cfg.motion.max_gap_s) == ("no_delay", 0.5)
    assert (cfg.model.path, cfg.model.device, cfg.model.num_threads) == ("/m.pt", "auto", 3)
    assert P.build_config(P.NodeParams()).model.path is None
    assert P.build_config(P.NodeParams()).model.threshold is None
    assert P.build_config(replace(P.NodeParams(), moving_threshold=0.4)).model.threshold == 0.4


def test_config_file_replaces_the_preset_and_parameters_still_win(tmp_path):
    path = tmp_path / "cfg.yaml"
    path.write_text("preset: os1-128\nmotion: {min_height: 0.3, mode: no_delay}\n")
    cfg = P.build_config(replace(P.NodeParams(), config_file=str(path), mode="delayed"))
    assert cfg.grid == load_preset("os1-128").grid
    assert cfg.motion.min_height == 0.3 and cfg.motion.mode == "delayed"


@pytest.mark.parametrize(("change", "needle"), [
    ({"pose_source": "gps"}, "pose_source='gps' must be one of: odometry, kiss_icp"),
    ({"input_reliability": "sometimes"}, "input_reliability"),
    ({"sensor_preset": "hdl65"}, "sensor_preset='hdl65'"),
    ({"lidar_to_base": [0.0] * 5}, "6 finite numbers"),
    ({"lidar_to_base": [0.0] * 5 + [math.nan]}, "6 finite numbers"),
])
def test_invalid_parameters_raise_config_error(change, needle):
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        P.validate(replace(P.NodeParams(), **change))


def test_loopback_env_and_profile():
    env = loopback_env(domain_id=42)
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert env["ROS_DOMAIN_ID"] == "42"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == env["FASTDDS_DEFAULT_PROFILES_FILE"]
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"  # see ros_env's docstring
    assert env["ROS_STATIC_PEERS"] == env["ROS_LOCALHOST_ONLY"] == ""
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(profile_path()).getroot()
    participant = root.find("f:participant", ns)
    assert participant.get("is_default_profile") == "true"
    assert participant.findtext("f:rtps/f:useBuiltinTransports", namespaces=ns) == "false"
    whitelist = root.findall(".//f:transport_descriptor/f:interfaceWhiteList/f:address", ns)
    assert [a.text for a in whitelist] == ["127.0.0.1"]
    for where in ("builtin/f:metatrafficUnicastLocatorList", "builtin/f:initialPeersList",
                  "defaultUnicastLocatorList"):
        addresses = participant.findall(f"f:rtps/f:{where}//f:address", ns)
        assert [a.text for a in addresses] == ["127.0.0.1"], where


def test_ros_env_does_not_import_rclpy():
    code = ("import sys, motionbev_ros.ros_env as e; e.loopback_env(apply=True); "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True)


def test_free_domain_ids_differ_and_skip_domains_in_use():
    ids = [free_domain_id() for _ in range(5)]
    assert len(set(ids)) == 5 and all(1 <= d <= 100 for d in ids)
    domain = next(d for d in range(1, 101) if not domain_in_use(d))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 7400 + 250 * domain + 10))  # participant 0's discovery port
        assert domain_in_use(domain)
    assert not domain_in_use(domain)


def test_latest_queue_drops_the_oldest():
    queue = LatestQueue(depth=2)
    assert [queue.put(i) for i in range(4)] == [False, False, True, True]
    assert [queue.get(0.0), queue.get(0.0), queue.get(0.0)] == [2, 3, None]


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)


def test_throttled_log_per_kind_and_message_shape():
    logger = _Logger()
    log = ThrottledLog(logger, period_s=60.0)
    for n in range(3):
        log.warn("bad", f"data has {n} bytes")
    log.warn("bad", "no 'x' field")
    log.warn("pose", "data has 1 bytes")
    assert logger.lines == ["data has 0 bytes", "no 'x' field", "data has 1 bytes"]
    log._period_s = 0.0
    log.warn("bad", "data has 9 bytes")
    assert logger.lines[-1] == "data has 9 bytes (2 similar suppressed in the last 0 s)"
    silent = ThrottledLog(logger, active=lambda: False)  # the context is shutting down
    silent.warn("bad", "anything")
    assert logger.lines[-1] != "anything"


def test_diagnostics_level():
    stats = NodeStats()
    assert level_and_message(stats.take_period()) == (DiagnosticStatus.OK, "waiting for scans")
    stats.count("frames_in", 3)
    stats.record_output({"network": 2.0}, latency_ms=5.0, stamp_lag_s=0.7)
    report = stats.take_period(window_fill=7)
    assert level_and_message(report) == (DiagnosticStatus.OK, "segmenting")
    assert report.stage_ms == {"network": 2.0} and report.latency_ms == (5.0, 5.0)
    stats.count("dropped_queue")
    stats.count("pose_failures", 2)
    assert level_and_message(stats.take_period()) == (
        DiagnosticStatus.WARN, "1 dropped queue; 2 pose failures")
    assert level_and_message(stats.take_period())[0] == DiagnosticStatus.OK  # a new period
    stats.worker_error = "RuntimeError: boom"
    assert level_and_message(stats.take_period())[0] == DiagnosticStatus.ERROR


@pytest.mark.parametrize("value", [[0.1, 0.0, 0.5, 0.0, 0.0, 0.0], [0, 0, 1, 0, 0, 0],
                                   "0.1 0 0.5 0 0 0", "[0.1, 0, 0.5, 0, 0, 0]"])
def test_lidar_to_base_takes_floats_integers_or_a_string(value):
    vec = P.numbers_of("lidar_to_base", value)
    assert len(vec) == 6 and all(isinstance(v, float) for v in vec)
    assert vec[2] in (0.5, 1.0)
    assert P.descriptor("lidar_to_base").dynamic_typing


@pytest.mark.parametrize("value", ["0.1 zero", [True] * 6, 3.0])
def test_lidar_to_base_rejects_what_is_not_numbers(value):
    with pytest.raises(ConfigError, match="lidar_to_base"):
        P.numbers_of("lidar_to_base", value)
