"""Node parameters: one typed table, declared with ParameterDescriptors, mapped onto the config.

Parameters with a ``config`` path take their default and their allowed values from the
``motionbev_core.config`` schema and override that field of the runtime config; the rest of the
config (grid, thresholds) comes from ``sensor_preset`` or, when set, ``config_file``.
Parameters that need a restart are read-only (dynamic changes are rejected by rclpy).
"""

from __future__ import annotations

import math
import typing
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

import numpy as np
from pydantic import BaseModel
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from motionbev_core.config import (
    MotionBEVConfig,
    SensorConfig,
    from_dict,
    load_preset,
    load_yaml,
    preset_names,
)
from motionbev_core.errors import ConfigError
from motionbev_core.transforms import pose_from_xyzrpy

# The config field that sensor_preset names: it selects the preset, it is not an override.
PRESET_FIELD = "sensor.name"
# Parameter values that leave a config field at None (the model's own choice).
_UNSET: dict[str, object] = {"model.path": "", "model.threshold": 0.0}


def schema_field(path: str) -> Any:
    """The pydantic FieldInfo of a dotted config path, e.g. ``motion.mode``."""
    model: type[BaseModel] = MotionBEVConfig
    *parents, leaf = path.split(".")
    for part in parents:
        section = model.model_fields[part].annotation
        assert isinstance(section, type) and issubclass(section, BaseModel), path
        model = section
    return model.model_fields[leaf]


def _schema_default(path: str) -> Any:
    default = schema_field(path).default
    return "" if default is None else default


def _schema_choices(path: str) -> tuple[str, ...] | None:
    annotation = schema_field(path).annotation
    return typing.get_args(annotation) if typing.get_origin(annotation) is typing.Literal else None


def _param(default: Any, description: str, *, config: str | None = None,
           choices: tuple[str, ...] | None = None, bounds: tuple[float, float] | None = None,
           dynamic: bool = False, any_type: bool = False) -> Any:
    meta = {"description": description, "config": config, "choices": choices,
            "bounds": bounds, "dynamic": dynamic, "any_type": any_type}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


def _schema_param(path: str, description: str, *,
                  bounds: tuple[float, float] | None = None) -> Any:
    return _param(_schema_default(path), description, config=path,
                  choices=_schema_choices(path), bounds=bounds)


@dataclass
class NodeParams:
    """Every parameter of motionbev_node, with its default."""

    points_topic: str = _param("points", "sensor_msgs/PointCloud2 input topic")
    odom_topic: str = _param(
        "odom", "nav_msgs/Odometry input (pose_source=odometry): the pose of the base frame")
    pose_source: str = _param(
        "odometry", "odometry: poses from odom_topic, interpolated at each cloud stamp; "
        "kiss_icp: KISS-ICP in-process, published on ~/odometry", choices=("odometry", "kiss_icp"))
    lidar_to_base: list[float] = _param(
        [0.0] * 6, "pose of the lidar in the base frame (T_base_lidar): x y z (m) roll pitch yaw "
        "(rad), as 6 floats, 6 integers or a string '0.1 0 0.5 0 0 0'; used when TF has no "
        "base <- cloud frame transform; all zeros = not given", any_type=True)
    odom_frame: str = _param(
        "odom", "pose_source=kiss_icp: frame_id of ~/odometry and parent of the TF broadcast")
    base_frame: str = _param(
        "base_link", "pose_source=kiss_icp: child_frame_id of ~/odometry and of the TF broadcast")
    publish_tf: bool = _param(
        True, "pose_source=kiss_icp: broadcast odom_frame -> base_frame on /tf (needs tf2_ros)")
    odometry_stddev: list[float] = _param(
        [0.05, 0.01], "pose_source=kiss_icp: standard deviations of ~/odometry, position (m) "
        "and rotation (rad), written on the pose covariance diagonal")
    pose_tolerance_s: float = _param(
        0.02, "how far (s) a cloud stamp may lie outside the buffered odometry and still get an "
        "extrapolated pose", bounds=(0.0, 1.0), dynamic=True)
    pose_wait_s: float = _param(
        0.25, "how long (s, wall clock) a cloud waits for an odometry message newer than its "
        "stamp before it is dropped", bounds=(0.0, 10.0), dynamic=True)
    sensor_preset: str = _param(
        SensorConfig().name, "sensor preset: sensor facts (FoV, range, mounting); the grid is the "
        "model's",
        config=PRESET_FIELD, choices=tuple(preset_names()))
    config_file: str = _param(
        "", "core config YAML (may start with 'preset: NAME'); replaces sensor_preset as the base "
        "config; the parameters below still override their fields")
    mode: str = _schema_param(
        "motion.mode", "delayed: 8 motion channels, labels ~0.7 s late; no_delay: immediate, D0 "
        "only; causal: immediate, 8 channels of the last windows")
    max_gap_s: float = _schema_param(
        "motion.max_gap_s", "a stamp gap above this (or going backwards) restarts the window",
        bounds=(0.001, 3600.0))
    model_path: str = _schema_param(
        "model.path", "TorchScript model file; empty: the bundled default for the mode")
    device: str = _schema_param("model.device", "torch device")
    precision: str = _schema_param(
        "model.precision", "auto: bfloat16 on a CPU with native bf16 (AVX512-BF16 or AMX), "
        "float32 elsewhere; float32; or bfloat16: the network under torch autocast (labels "
        "may differ near the decision boundary)")
    moving_threshold: float = _param(
        0.0, "moving probability above which a point is labelled moving; 0: the model file's own "
        "(0.5, the argmax, unless written with motionbev set-threshold; so for every bundled file)",
        config="model.threshold", bounds=(0.0, 1.0))
    num_threads: int = _param(
        1, "torch CPU threads of the network (and, at 2 or more, the motion features' two "
        "threads): with pipeline each of the two worker threads keeps a core busy, so 1 on a "
        "2-core machine (measured best); without pipeline, the cores the node has to itself",
        config="model.num_threads", bounds=(1, 256))
    evidence_gate: bool = _schema_param(
        "gate.enabled", "motion-evidence gate: a predicted-moving cluster with too little motion "
        "residual (shape alone) is labelled static")
    gate_min_share: float = _schema_param(
        "gate.min_share", "share of a moving cluster's BEV cells that must lie near a motion "
        "residual for the cluster to stay moving", bounds=(0.0, 1.0))
    pipeline: bool = _param(
        True, "two worker threads: the network and publishing of one scan overlap the decode, "
        "pose and motion features of the next (labels are the same; more scans a second on "
        "2 cores)")
    queue_depth: int = _param(
        1, "scans waiting for the worker; when full the oldest is dropped (newest wins)",
        bounds=(1, 100))
    max_label_age_s: float = _param(
        0.0, "labels older than this (s: newest input stamp - stamp of the labelled scan) are "
        "dropped, before the network runs and again before publishing, and counted "
        "(dropped_stale); 0: no limit. Delayed-mode labels are (N-1) scan periods old by design "
        "(0.7 s at 10 Hz)", bounds=(0.0, 3600.0), dynamic=True)
    flush_after_s: float = _param(
        1.0, "delayed mode: after this long (s, wall time) without an input cloud, label and "
        "publish the scans still in the motion window, with the channels they have (the "
        "stream's last N-1, which no later scan completes; counted in flushed) and start a "
        "fresh window; 0: never", bounds=(0.0, 3600.0), dynamic=True)
    input_reliability: str = _param(
        "best_effort", "QoS of points and odom: best_effort (SensorDataQoS, live drivers) or "
        "reliable (bag replay, no scan lost)", choices=("best_effort", "reliable"))
    output_depth: int = _param(
        10, "history depth of the reliable outputs (>= 8 keeps the burst after a window reset)",
        bounds=(1, 1000))
    publish_labeled: bool = _param(
        True, "publish ~/labeled: every input point and field + label (uint8) + moving_prob + rgb")
    publish_moving: bool = _param(True, "publish ~/moving: the points labelled moving")
    publish_static: bool = _param(True, "publish ~/static: the points labelled static")
    lazy_outputs: bool = _param(
        True, "build and publish an output cloud only while something subscribes to it (each "
        "cloud of a 120k-point scan costs milliseconds of the worker's time)", dynamic=True)
    publish_motion_bev: bool = _param(
        False, "publish ~/motion_bev (debug): sensor_msgs/Image 32FC1, rho x phi, max motion "
        "channel per BEV column")
    static_includes_out_of_range: bool = _param(
        True, "~/static also holds the finite points outside the grid (unknown label)",
        dynamic=True)
    diagnostics_period_s: float = _param(
        1.0, "period of the /diagnostics report", bounds=(0.05, 60.0))


PARAM_FIELDS = {f.name: f for f in fields(NodeParams)}


def descriptor(name: str) -> ParameterDescriptor:
    """The ParameterDescriptor of one parameter (description, range, read_only)."""
    f = PARAM_FIELDS[name]
    meta = f.metadata
    desc = ParameterDescriptor(name=name, description=meta["description"],
                               read_only=not meta["dynamic"], dynamic_typing=meta["any_type"])
    if meta["config"]:
        desc.description += f" (config: {meta['config']})"
    if meta["choices"]:
        desc.additional_constraints = "one of: " + ", ".join(meta["choices"])
    if meta["bounds"]:
        lo, hi = meta["bounds"]
        if isinstance(default_of(name), int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
    return desc


def default_of(name: str) -> Any:
    f = PARAM_FIELDS[name]
    if f.default is not MISSING:
        return f.default
    assert callable(f.default_factory), f"parameter {name} has no default"
    return f.default_factory()


def declare(node: Any) -> NodeParams:
    """Declare every parameter on ``node``; return the values, validated (ConfigError)."""
    values = {}
    for name in PARAM_FIELDS:
        node.declare_parameter(name, default_of(name), descriptor(name))
        values[name] = node.get_parameter(name).value
    values["lidar_to_base"] = numbers_of("lidar_to_base", values["lidar_to_base"])
    values["odometry_stddev"] = [float(v) for v in values["odometry_stddev"]]
    params = NodeParams(**values)
    validate(params)
    return params


def numbers_of(name: str, value: Any) -> list[float]:
    """A list of floats from a double or integer array, or a string of numbers separated by
    spaces or commas (brackets allowed); ConfigError otherwise. (rcl itself refuses a ``-p`` list
    that mixes integers and floats, before the node starts.)"""
    if isinstance(value, str):
        items: Any = value.replace(",", " ").strip().strip("[]").split()
    elif isinstance(value, (list, tuple)) and not any(isinstance(v, bool) for v in value):
        items = value
    else:
        raise ConfigError(f"parameter {name}={value!r} must be a list of numbers or a string of "
                          "numbers")
    try:
        return [float(v) for v in items]
    except (TypeError, ValueError):
        raise ConfigError(f"parameter {name}={value!r} is not a list of numbers") from None


def validate(params: NodeParams) -> None:
    """What descriptors cannot express: choices of string parameters, the lidar_to_base vector."""
    for name, f in PARAM_FIELDS.items():
        choices = f.metadata["choices"]
        value = getattr(params, name)
        if choices and value not in choices:
            raise ConfigError(f"parameter {name}={value!r} must be one of: {', '.join(choices)}")
    vec = params.lidar_to_base
    if len(vec) != 6 or not all(math.isfinite(v) for v in vec):
        raise ConfigError(f"parameter lidar_to_base={vec} must be 6 finite numbers "
                          "(x y z roll pitch yaw)")
    std = params.odometry_stddev
    if len(std) != 2 or not all(math.isfinite(v) and v > 0 for v in std):
        raise ConfigError(f"parameter odometry_stddev={std} must be 2 positive numbers "
                          "(position m, rotation rad)")


def build_config(params: NodeParams) -> MotionBEVConfig:
    """The runtime config: preset or config_file, then the parameters that map onto fields.

    Invalid values raise ConfigError naming the field (validated by the core schema).
    """
    base = load_yaml(params.config_file) if params.config_file else load_preset(
        params.sensor_preset)
    data = base.to_dict()
    for name, f in PARAM_FIELDS.items():
        path = f.metadata["config"]
        if path is None or path == PRESET_FIELD:
            continue
        section, key = path.split(".")
        value = getattr(params, name)
        data[section][key] = None if _UNSET.get(path, object()) == value else value
    return from_dict(data)


def lidar_to_base_matrix(params: NodeParams) -> np.ndarray:
    """T_base_lidar as a 4x4 matrix."""
    return pose_from_xyzrpy(*params.lidar_to_base)
