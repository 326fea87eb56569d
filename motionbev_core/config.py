"""One typed configuration for the whole pipeline: grid, motion window, model, sensor.

Loaded from / dumped to YAML. Sensor presets live in ``motionbev_core/sensors/*.yaml``
(installed with the package; ``config/sensors`` in the repo points at the same files). A preset
holds sensor facts only (the ``sensor`` section); the grid a network runs on is the one in its
model file.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal, get_args

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from motionbev_core.errors import ConfigError

PRESET_DIR = Path(__file__).resolve().parent / "sensors"
DEFAULT_PRESET = "hdl64"

MotionMode = Literal["delayed", "no_delay", "causal"]
FeatureGrid = Literal["reference", "network"]
Device = Literal["cpu", "cuda", "auto"]
# bfloat16: the network runs under torch.autocast (measured faster on a CPU with native bf16,
# AVX512-BF16; labels may differ near the decision boundary); auto: bfloat16 where the device is
# a CPU with native bf16 (AVX512-BF16 or AMX), float32 elsewhere (modelfile.resolve_precision)
Precision = Literal["auto", "float32", "bfloat16"]
PRECISIONS: tuple[str, ...] = get_args(Precision)


def _require(ok: bool, field: str, what: str) -> None:
    if not ok:
        raise ValueError(f"{field} {what}")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class GridConfig(_Strict):
    """Polar BEV grid of the network: bounds (sensor) and resolution (model)."""

    rho_min: float = 1.85
    rho_max: float = 50.15
    phi_min: float = -math.pi
    phi_max: float = math.pi
    z_min: float = -4.0
    z_max: float = 2.0
    rho_bins: int = 480
    phi_bins: int = 360
    z_bins: int = 32
    circular: bool = True
    mask_out_of_grid: bool = False
    # Feed the points' intensity to the network (the last of the 9 point features); false:
    # zeros. Intensity scales differ by sensor and driver and a simulator does not reproduce
    # any of them, so the round-2 models are trained without it (a property of the model file).
    intensity_feature: bool = True

    @model_validator(mode="after")
    def _check(self) -> GridConfig:
        _require(self.rho_min >= 0, "grid.rho_min", "must be >= 0")
        _require(self.rho_max > self.rho_min, "grid.rho_max", "must be > grid.rho_min")
        _require(self.phi_max > self.phi_min, "grid.phi_max", "must be > grid.phi_min")
        _require(-math.pi - 1e-6 <= self.phi_min, "grid.phi_min", "must be >= -pi")
        _require(self.phi_max <= math.pi + 1e-6, "grid.phi_max", "must be <= pi")
        _require(self.z_max > self.z_min, "grid.z_max", "must be > grid.z_min")
        for name in ("rho_bins", "phi_bins", "z_bins"):
            _require(getattr(self, name) >= 2, f"grid.{name}", "must be >= 2")
        return self

    @property
    def size(self) -> tuple[int, int, int]:
        return (self.rho_bins, self.phi_bins, self.z_bins)

    @property
    def bounds(self) -> dict[str, float]:
        """The sensor-dependent part, which a model file must agree with."""
        return {k: getattr(self, k) for k in
                ("rho_min", "rho_max", "phi_min", "phi_max", "z_min", "z_max")}


class MotionImageConfig(_Strict):
    """Geometry of the height images of the reference generator (3-D range, open bounds)."""

    rho_bins: int = 480
    phi_bins: int = 360
    range_min: float = 0.0
    range_max: float = 60.0
    z_min: float = -4.0
    z_max: float = 2.0
    yaw_limit: float = math.pi

    @model_validator(mode="after")
    def _check(self) -> MotionImageConfig:
        _require(0 < self.yaw_limit <= math.pi + 1e-6, "motion.image.yaw_limit",
                 "must be in (0, pi]")
        _require(self.range_max > self.range_min >= 0, "motion.image.range_max",
                 "must be > range_min >= 0")
        _require(self.z_max > self.z_min, "motion.image.z_max", "must be > z_min")
        _require(self.rho_bins >= 2 and self.phi_bins >= 2, "motion.image.rho_bins",
                 "rho_bins and phi_bins must be >= 2")
        return self


class MotionConfig(_Strict):
    """Sliding window of N = n_last + n_prev pose-aligned scans and its thresholds."""

    mode: MotionMode = "delayed"
    n_last: int = 4
    n_prev: int = 4
    feature_grid: FeatureGrid = "reference"
    image: MotionImageConfig = MotionImageConfig()
    min_height: float = 0.4
    max_height: float = 4.0
    ratio: float = 0.2
    occlusion: bool = True
    max_gap_s: float = 1.0

    @model_validator(mode="after")
    def _check(self) -> MotionConfig:
        _require(self.n_last >= 1, "motion.n_last", "must be >= 1")
        _require(self.n_prev >= 1, "motion.n_prev", "must be >= 1")
        _require(0 <= self.min_height < self.max_height, "motion.max_height",
                 "must be > motion.min_height >= 0")
        _require(0 < self.ratio <= 1, "motion.ratio", "must be in (0, 1]")
        _require(self.max_gap_s > 0, "motion.max_gap_s", "must be > 0")
        return self

    @property
    def window(self) -> int:
        return self.n_last + self.n_prev

    @property
    def channels(self) -> int:
        """Motion channels the network sees: N when delayed or causal, only D0 when no-delay."""
        return 1 if self.mode == "no_delay" else self.window

    @property
    def delay_frames(self) -> int:
        return self.window - 1 if self.mode == "delayed" else 0


class ModelConfig(_Strict):
    """Which model file to run, and where."""

    path: str | None = None
    device: Device = "cpu"
    num_threads: int = 2
    precision: Precision = "auto"
    # moving probability above which a point is labelled moving; None: the model file's own
    # (``modelfile.set_threshold``; 0.5, the argmax, for a file that has none)
    threshold: float | None = None

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        _require(self.num_threads >= 1, "model.num_threads", "must be >= 1")
        _require(self.threshold is None or 0.0 < self.threshold < 1.0, "model.threshold",
                 "must lie strictly between 0 and 1")
        return self


class GateConfig(_Strict):
    """The motion-evidence gate on the network's moving labels (``motionbev_core.evidence``)."""

    enabled: bool = True
    min_share: float = 0.35  # of a moving cluster's BEV columns near a motion residual
    min_cells: int = 1       # and at least this many of them
    dilate: int = 1          # columns: how near a residual counts as near
    min_channels: int = 2    # a residual: a point with this many non-zero channels (capped at
    #                          the mode's channel count)

    @model_validator(mode="after")
    def _check(self) -> GateConfig:
        _require(0 <= self.min_share <= 1, "gate.min_share", "must be in [0, 1]")
        _require(self.min_cells >= 0, "gate.min_cells", "must be >= 0")
        _require(self.dilate >= 0, "gate.dilate", "must be >= 0")
        _require(self.min_channels >= 1, "gate.min_channels", "must be >= 1")
        return self


class SensorConfig(_Strict):
    """Facts about the LiDAR (a preset): field of view, range, typical mounting height.

    They never change the grid, which belongs to the model; :func:`grid_coverage` says how
    the sensor meets it.
    """

    name: str = "hdl64"
    description: str = ""
    beams: int | None = None
    vertical_fov_deg: tuple[float, float] = (-24.8, 2.0)  # lowest, highest beam elevation
    horizontal_fov_deg: float = 360.0
    range_m: tuple[float, float] = (1.0, 120.0)           # nearest, farthest return
    mount_height_m: float = 1.73                         # sensor origin above the ground

    @model_validator(mode="after")
    def _check(self) -> SensorConfig:
        lo, hi = self.vertical_fov_deg
        _require(-90 <= lo < hi <= 90, "sensor.vertical_fov_deg", "must be [low, high] in degrees")
        _require(0 < self.horizontal_fov_deg <= 360, "sensor.horizontal_fov_deg",
                 "must be in (0, 360]")
        _require(0 <= self.range_m[0] < self.range_m[1], "sensor.range_m", "must be [min, max]")
        _require(self.beams is None or self.beams >= 1, "sensor.beams", "must be >= 1")
        return self


class MotionBEVConfig(_Strict):
    sensor: SensorConfig = SensorConfig()
    grid: GridConfig = GridConfig()
    motion: MotionConfig = MotionConfig()
    model: ModelConfig = ModelConfig()
    gate: GateConfig = GateConfig()

    def with_overrides(self, **sections: dict[str, Any]) -> MotionBEVConfig:
        """A copy with fields replaced: ``with_overrides(motion={"mode": "no_delay"})``."""
        data = self.to_dict()
        _deep_update(data, sections)
        return from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")


def _deep_update(base: dict[str, Any], new: dict[str, Any]) -> None:
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value


def from_dict(data: dict[str, Any] | None) -> MotionBEVConfig:
    """Validate a (possibly partial) nested dict; errors name the offending field."""
    try:
        return MotionBEVConfig.model_validate(data or {})
    except ValidationError as exc:
        msgs = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"])
            msg = err["msg"].removeprefix("Value error, ")
            msgs.append(msg if not loc or msg.startswith(loc) else f"{loc}: {msg}")
        raise ConfigError("invalid config: " + "; ".join(msgs)) from None


def grid_coverage(sensor: SensorConfig, grid: GridConfig) -> list[str]:
    """Where the sensor reaches beyond the (model's) grid, one sentence each ([] = none).

    The rule: the grid belongs to the model. Points outside it are labelled unknown (255) and
    go to the static output while ``static_includes_out_of_range`` is on.
    """
    notes = []
    near, far = sensor.range_m
    if far > grid.rho_max:
        notes.append(f"returns beyond rho={grid.rho_max:g} m (sensor range {far:g} m)")
    if near < grid.rho_min:
        notes.append(f"returns nearer than rho={grid.rho_min:g} m (sensor from {near:g} m)")
    ground = -sensor.mount_height_m
    if not grid.z_min <= ground <= grid.z_max:
        notes.append(f"the ground (z={ground:g} m below a sensor mounted at "
                     f"{sensor.mount_height_m:g} m) outside z={grid.z_min:g}..{grid.z_max:g} m")
    sector = math.degrees(grid.phi_max - grid.phi_min)
    if sensor.horizontal_fov_deg > sector + 1e-6:
        notes.append(f"azimuths beyond the grid's {sector:.1f} deg sector "
                     f"(sensor {sensor.horizontal_fov_deg:g} deg)")
    return notes


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def load_preset(name: str) -> MotionBEVConfig:
    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"unknown sensor preset {name!r}; known: {', '.join(preset_names())}")
    return load_yaml(path)


def read_yaml_mapping(path: str | Path, what: str = "config") -> dict[str, Any]:
    """The top-level mapping of a YAML file; ConfigError naming the file otherwise."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what} {path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path} must be a mapping at top level")
    return data


def load_yaml(path: str | Path) -> MotionBEVConfig:
    """Load a config YAML. A top-level ``preset: NAME`` starts from that sensor preset."""
    data = read_yaml_mapping(path)
    preset = data.pop("preset", None)
    if preset is None:
        return from_dict(data)
    return load_preset(str(preset)).with_overrides(**data)


def dump_yaml(cfg: MotionBEVConfig, path: str | Path | None = None) -> str:
    text = yaml.safe_dump(cfg.to_dict(), sort_keys=False)
    if path is not None:
        Path(path).write_text(text)
    return text
