"""Training configuration (YAML): data, the runtime config trained for, arch, optimiser, loss.

Relative paths in the YAML are resolved against the YAML file's folder. ``data.root`` (if
given) is the folder the ``train`` / ``val`` entries are relative to, so a SemanticKITTI split
reads ``root: /data/kitti/sequences`` with ``train: ["00", "01", ...]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from motionbev_core.config import MotionBEVConfig, from_dict, load_preset, read_yaml_mapping
from motionbev_core.errors import ConfigError
from motionbev_core.model.arch import ArchConfig, get_preset
from motionbev_core.sim.classes import RoadUserGroup


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class DataConfig(_Strict):
    """Labelled SemanticKITTI-layout sequence folders; ``cache_dir`` keeps computed features.

    ``frames_per_epoch``: each epoch trains on that many training scans drawn at random (all
    of them when unset), so that checkpoints and validation come often on a large set.
    """

    root: Path | None = None
    train: list[Path] = Field(min_length=1)
    val: list[Path] = []
    cache_dir: Path | None = None
    num_workers: int = Field(0, ge=0)
    frames_per_epoch: int | None = Field(None, ge=1)

    def resolve(self, base: Path) -> DataConfig:
        """Absolute paths: ``root`` and ``cache_dir`` from ``base``, sequences from ``root``."""
        root = (base / self.root).resolve() if self.root is not None else base
        cache = (base / self.cache_dir).resolve() if self.cache_dir is not None else None
        return self.model_copy(update={
            "root": root, "cache_dir": cache, "train": [(root / p).resolve() for p in self.train],
            "val": [(root / p).resolve() for p in self.val]})


class ArchSpec(_Strict):
    """An architecture preset plus field overrides (see ``model.arch.ArchConfig``); the bundled
    models' by default."""

    preset: str = "motionbev-rt"
    overrides: dict[str, Any] = {}


class OptimConfig(_Strict):
    """SGD with momentum; linear warm-up over iterations, then ``gamma`` decay per epoch."""

    lr: float = Field(0.01, gt=0)
    momentum: float = Field(0.9, ge=0, lt=1)
    weight_decay: float = Field(1e-4, ge=0)
    warmup_iterations: int = Field(200, ge=0)
    gamma: float = Field(0.95, gt=0, le=1)


class AugmentConfig(_Strict):
    """Random rigid transform of each training scan (before the grid projection)."""

    enabled: bool = True
    rotate: bool = True
    flip_x: bool = True
    flip_y: bool = True
    translate_std_m: tuple[float, float, float] = (0.2, 0.2, 0.0)
    scale_range: tuple[float, float] | None = None
    # Intensity: times a log-uniform gain in this range (then clipped to [0, 1]), and all zero
    # with probability intensity_zero, so one model copes with every sensor's intensity scale.
    intensity_gain: tuple[float, float] | None = None
    intensity_zero: float = Field(0.0, ge=0, le=1)
    # With this probability a scan's motion channels are zeroed and its moving points trained as
    # static: without motion evidence nothing is moving (against guesses from shape alone).
    blank_motion: float = Field(0.0, ge=0, le=1)
    # The same within one azimuth sector (width drawn from blank_sector_deg): with this
    # probability the motion of the points in it is zeroed and its moving points trained as
    # static, so that "moving" needs local motion evidence, whatever the shape elsewhere.
    blank_sector: float = Field(0.0, ge=0, le=1)
    blank_sector_deg: tuple[float, float] = (30.0, 180.0)

    @model_validator(mode="after")
    def _check(self) -> AugmentConfig:
        if min(self.translate_std_m) < 0:
            raise ValueError("augment.translate_std_m must be >= 0")
        if self.intensity_gain is not None and not 0 < self.intensity_gain[0] <= \
                self.intensity_gain[1]:
            raise ValueError("augment.intensity_gain must be (low, high) with 0 < low <= high")
        if self.scale_range is not None and not 0 < self.scale_range[0] <= self.scale_range[1]:
            raise ValueError("augment.scale_range must be (low, high) with 0 < low <= high")
        if not 0 < self.blank_sector_deg[0] <= self.blank_sector_deg[1] <= 360:
            raise ValueError("augment.blank_sector_deg must be (low, high) in (0, 360]")
        return self


class LossConfig(_Strict):
    """Weighted cross-entropy (1/sqrt(frequency) weights) plus Lovasz-softmax, per voxel."""

    ce_weight: float = Field(1.0, ge=0)
    lovasz_weight: float = Field(1.0, ge=0)
    class_weights: Literal["inverse_sqrt", "none"] = "inverse_sqrt"
    # The cross-entropy weight of a moving voxel by the road-user group of its moving points
    # (the largest weight among them; ``sim.classes.ROAD_USER_GROUPS``), 1 for groups not named.
    group_weights: dict[RoadUserGroup, float] = {}
    # The same for a static voxel by the group of its static points: road users that stand
    # (parked, waiting, below ``sim.classes.MOVING_SPEED``).
    standing_weights: dict[RoadUserGroup, float] = {}

    @model_validator(mode="after")
    def _check(self) -> LossConfig:
        for name in ("group_weights", "standing_weights"):
            if any(w <= 0 for w in getattr(self, name).values()):
                raise ValueError(f"loss.{name} must be > 0")
        return self


class TrainConfig(_Strict):
    data: DataConfig
    runtime: dict[str, Any] = {}
    arch: ArchSpec = ArchSpec()
    optim: OptimConfig = OptimConfig()
    augment: AugmentConfig = AugmentConfig()
    loss: LossConfig = LossConfig()
    epochs: int = Field(10, ge=1)
    batch_size: int = Field(2, ge=1)
    seed: int = 0
    num_threads: int = Field(2, ge=1)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    sync_batchnorm: bool = False
    # Before each validation (so also in the best checkpoint and the exported model), recompute
    # the BatchNorm statistics as the plain average over this many training batches
    # (training.bnstats); 0: keep the running averages of training.
    bn_recalibration_batches: int = Field(0, ge=0)
    # Stochastic weight averaging (Izmailov et al., 2018): from this epoch on (1-based) the
    # weights are averaged every ``weight_averaging_every`` optimiser steps, and validation,
    # best.pt and the export use the average, with its BatchNorm statistics recomputed (needs
    # bn_recalibration_batches). None: off.
    weight_averaging_from_epoch: int | None = Field(None, ge=1)
    weight_averaging_every: int = Field(10, ge=1)
    log_every: int = Field(10, ge=1)
    # Stop once the run's training time passes this (s): the epoch under way ends early, is
    # validated and checkpointed, and the best weights are exported as usual.
    stop_after_s: float | None = Field(None, gt=0)
    # Start from the weights of this checkpoint (a last.pt / best.pt of the same architecture
    # and runtime) or model file (the same architecture, or fewer motion channels: see
    # training.unfold) instead of a random initialisation; the optimiser and schedule start afresh.
    init_from: Path | None = None
    output_dir: Path = Path("out/train")
    export_name: str = "model.pt"

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        if self.loss.ce_weight == 0 and self.loss.lovasz_weight == 0:
            raise ValueError("loss: ce_weight and lovasz_weight cannot both be 0")
        if not self.export_name.endswith(".pt") or "/" in self.export_name:
            raise ValueError("export_name must be a file name ending in .pt")
        if self.weight_averaging_from_epoch is not None and not self.bn_recalibration_batches:
            raise ValueError("weight_averaging_from_epoch needs bn_recalibration_batches > 0 "
                             "(averaged weights need their own BatchNorm statistics)")
        return self

    def runtime_config(self) -> MotionBEVConfig:
        """The MotionBEVConfig the model runs under: ``runtime`` (``preset:`` + overrides) with
        the grid resolution and circular padding of the architecture and out-of-grid masking on."""
        data = dict(self.runtime)
        preset = data.pop("preset", None)
        base = load_preset(str(preset)).with_overrides(**data) if preset else from_dict(data)
        arch = self._arch(base)
        rho, phi, z = arch.grid_size
        return base.with_overrides(grid={"rho_bins": rho, "phi_bins": phi, "z_bins": z,
                                         "circular": arch.circular, "mask_out_of_grid": True})

    def arch_config(self) -> ArchConfig:
        return self._arch(self.runtime_config())

    def _arch(self, runtime: MotionBEVConfig) -> ArchConfig:
        """Preset + overrides; motion channels from the motion mode, grid size from the overrides
        or else the preset, circular padding from the runtime grid (a conflict is an error)."""
        over = dict(self.arch.overrides)
        channels = runtime.motion.channels
        if over.get("motion_channels", channels) != channels:
            raise ConfigError(f"arch.overrides.motion_channels={over['motion_channels']} but "
                              f"motion.mode={runtime.motion.mode!r} gives {channels} channels")
        if over.get("circular", runtime.grid.circular) != runtime.grid.circular:
            raise ConfigError("arch.overrides.circular disagrees with the runtime grid.circular")
        over.update(motion_channels=channels, circular=runtime.grid.circular)
        return get_preset(self.arch.preset).replace(**over)


def train_config_from_dict(data: dict[str, Any], base_dir: Path) -> TrainConfig:
    """Validate a training config dict; relative paths are taken from ``base_dir``."""
    try:
        cfg = TrainConfig.model_validate(data)
    except ValidationError as exc:
        msgs = [".".join(str(p) for p in e["loc"]) + ": " + e["msg"].removeprefix("Value error, ")
                for e in exc.errors()]
        raise ConfigError("invalid training config: " + "; ".join(msgs)) from None
    base_dir = base_dir.resolve()
    init = (base_dir / cfg.init_from).resolve() if cfg.init_from is not None else None
    cfg = cfg.model_copy(update={"data": cfg.data.resolve(base_dir), "init_from": init,
                                 "output_dir": (base_dir / cfg.output_dir).resolve()})
    cfg.arch_config()  # fail early on a bad runtime / arch combination
    return cfg


def load_train_config(path: Path | str) -> TrainConfig:
    path = Path(path)
    data = read_yaml_mapping(path, "training config")
    return train_config_from_dict(data, path.resolve().parent)
