"""Architecture config of the MotionBEV network and its named presets.

Channel widths scale with ``width``: appearance encoder ``w, 2w, 4w, 8w, 8w``, motion encoder
``w/2, w, 2w, 4w``, AMCM fusion ``w``, decoder ``4w, 2w, w, w``. The reference (``width=32``)
gives the authors' 32-64-128-256-256 / 16-32-64-128 network.

Grid constraint: the U-Net pools four times by 2 (flooring), so ``rho`` and ``phi`` need at least
``MIN_BEV_BINS`` = 16 bins; odd sizes are fine (the decoder pads like the reference, which breaks
the phi wrap at any level whose width is odd, e.g. 45 -> 22 for 360 bins).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from motionbev_core.errors import ConfigError

POINT_FEATURES = 9          # grid.FEATURE_NAMES
DOWNSAMPLING = 16           # four 2x2 max pools
MIN_BEV_BINS = DOWNSAMPLING


@dataclass(frozen=True)
class ArchConfig:
    """Everything needed to build the network; JSON-serialisable via to_dict / from_dict."""

    name: str
    motion_channels: int
    grid_size: tuple[int, int, int]
    width: int = 32
    pointnet_dims: tuple[int, ...] = (32, 64, 128, 256)
    compression: int = 32
    circular: bool = True
    dropout: float = 0.5
    dropblock: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "grid_size", tuple(int(v) for v in self.grid_size))
        object.__setattr__(self, "pointnet_dims", tuple(int(v) for v in self.pointnet_dims))
        _check_grid(self.grid_size)
        _check(self.motion_channels >= 1, "motion_channels", "must be >= 1")
        _check(self.width >= 2 and self.width % 2 == 0, "width",
               "must be an even number >= 2 (the motion encoder uses width/2)")
        _check(len(self.pointnet_dims) >= 2 and min(self.pointnet_dims) >= 1, "pointnet_dims",
               "needs at least two positive sizes (hidden layers, then the output)")
        _check(self.compression >= 1, "compression", "must be >= 1")
        _check(0.0 <= self.dropout < 1.0, "dropout", "must be in [0, 1)")

    @property
    def z_bins(self) -> int:
        return self.grid_size[2]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["grid_size"] = list(self.grid_size)
        data["pointnet_dims"] = list(self.pointnet_dims)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArchConfig:
        if not isinstance(data, dict):
            raise ConfigError(f"arch must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"arch: unknown field(s) {', '.join(unknown)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise ConfigError(f"arch: {exc}") from None

    def replace(self, **changes: Any) -> ArchConfig:
        return ArchConfig.from_dict({**self.to_dict(), **changes})


def _check(ok: bool, name: str, what: str) -> None:
    if not ok:
        raise ConfigError(f"arch.{name} {what}")


def _check_grid(grid_size: tuple[int, ...]) -> None:
    _check(len(grid_size) == 3, "grid_size", f"must be (rho, phi, z) bins, got {grid_size}")
    rho, phi, z = grid_size
    _check(rho >= MIN_BEV_BINS and phi >= MIN_BEV_BINS, "grid_size",
           f"needs rho and phi bins >= {MIN_BEV_BINS} (four 2x2 poolings), got {grid_size}")
    _check(z >= 1, "grid_size", f"needs z bins >= 1, got {grid_size}")


REFERENCE_GRID = (480, 360, 32)

# motionbev-lite: half the reference resolution (0.2 m x 2 deg x 0.4 m cells), U-Net width 8 and a
# one-hidden-layer PointNet. On 2 CPU cores a 120k-point scan takes ~25 ms (best of 12, shared
# machine) against ~27 ms with PointNet (32, 64), ~29 ms with (16, 32, 64) and ~38 ms with
# (16, 32, 64, 64); width 16 costs ~1.6x (1-thread CPU time). See bench/network_flops.py.

_LITE = ArchConfig("motionbev-lite", motion_channels=8, grid_size=(240, 180, 16), width=8,
                   pointnet_dims=(32, 32), compression=16)

# motionbev-rt: the real-time preset (a 10 Hz, 120k-point scan on 2 CPU cores). The network
# forward of a 120k-point scan costs mostly per point (PointNet, column max, the final gather) and
# at the full-resolution U-Net level, so the grid is 160 x 128 x 16 (0.30 m x 2.8 deg x 0.375 m
# over the HDL-64 bounds; 128 phi bins halve evenly down to 8, so the ring padding wraps at every
# level), the PointNet is (16, 16), compression 8 and width 6. Forward of the exported file,
# interleaved in one process on a shared machine (1 thread, 30 runs): 0.54x the median of
# motionbev-lite (width 8: 0.57x, width 4: 0.48x). See bench/network_flops.py.

_RT = ArchConfig("motionbev-rt", motion_channels=8, grid_size=(160, 128, 16), width=6,
                 pointnet_dims=(16, 16), compression=8)
# motionbev-rt12: motionbev-rt at twice the U-Net width (PointNet and compression unchanged), the
# bundled delayed model since session 10: on val + val2 70.2 % against 61.8 % for the width-6 file
# and 67.7 % for width 8, for a network stage of 1.5x (random weights, one thread, interleaved:
# 17.0 against 11.3 ms; width 8: 11.8 ms). See models/README.md.
_RT12 = _RT.replace(name="motionbev-rt12", width=12)

ARCH_PRESETS: dict[str, ArchConfig] = {
    "motionbev": ArchConfig("motionbev", motion_channels=8, grid_size=REFERENCE_GRID),
    "motionbev-d0": ArchConfig("motionbev-d0", motion_channels=1, grid_size=REFERENCE_GRID),
    "motionbev-lite": _LITE,
    "motionbev-lite-d0": _LITE.replace(name="motionbev-lite-d0", motion_channels=1),
    "motionbev-rt": _RT,
    "motionbev-rt-d0": _RT.replace(name="motionbev-rt-d0", motion_channels=1),
    "motionbev-rt12": _RT12,
}


def get_preset(name: str) -> ArchConfig:
    try:
        return ARCH_PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown architecture {name!r}; known: "
                          f"{', '.join(sorted(ARCH_PRESETS))}") from None
