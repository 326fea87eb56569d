"""One typed configuration for the whole pipeline: grid, motion window, model, sensor.

Loaded from / dumped to YAML. Sensor presets live in ``motionbev_core/sensors/*.yaml``
(installed with the package; ``config/sensors`` in the repo points at the same files).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from motionbev_core.errors import ConfigError

PRESET_DIR = Path(__file__).resolve().parent / "sensors"
DEFAULT_PRESET = "hdl64"

MotionMode = Literal["delayed", "no_delay", "causal"]
FeatureGrid = Literal["reference", "network"]
Device = Literal["cpu", "cuda", "auto"]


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

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        _require(self.num_threads >= 1, "model.num_threads", "must be >= 1")
        return self


class SensorConfig(_Strict):
    name: str = "hdl64"
    description: str = ""


class MotionBEVConfig(_Strict):
    sensor: SensorConfig = SensorConfig()
    grid: GridConfig = GridConfig()
    motion: MotionConfig = MotionConfig()
    model: ModelConfig = ModelConfig()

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
