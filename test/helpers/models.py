"""Small random networks, their inputs, and the tiny model file every pipeline test runs."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from motionbev_core.config import load_preset
from motionbev_core.model.arch import ArchConfig, get_preset
from motionbev_core.model.modelfile import config_for_arch, export_model
from motionbev_core.model.network import MotionBEVNet

# The authors' network on their fixture, float32: the largest logit difference was below 1e-4
# on AVX-512 CPUs and 2.1e-4 on an AVX2-only one (Zen 3, other convolution kernels, with or
# without oneDNN); a wrong layer differs by 0.1 or more. The labels must match exactly.
FIXTURE_LOGIT_ATOL = 5e-4

# A tiny architecture: phi 32 so that every level has an even width (exact phi-shift
# equivariance by 16 columns); rho 20 is odd after two poolings (20 -> 10 -> 5 -> 2 -> 1).
TINY = ArchConfig("tiny", motion_channels=3, grid_size=(20, 32, 4), width=4,
                  pointnet_dims=(8, 16), compression=6)


@torch.no_grad()
def randomize_batchnorm(net: nn.Module, seed: int = 0) -> nn.Module:
    """Non-trivial BN affine and running statistics, so that BN is never an identity."""
    gen = torch.Generator().manual_seed(seed)
    for bn in net.modules():
        if isinstance(bn, nn.modules.batchnorm._BatchNorm):
            n = bn.num_features
            bn.weight.copy_(torch.rand(n, generator=gen) * 0.8 + 0.6)
            bn.bias.copy_(torch.randn(n, generator=gen) * 0.2)
            bn.running_mean.copy_(torch.randn(n, generator=gen) * 0.3)
            bn.running_var.copy_(torch.rand(n, generator=gen) + 0.5)
    return net


def random_net(arch: ArchConfig = TINY, seed: int = 0) -> MotionBEVNet:
    torch.manual_seed(seed)
    return randomize_batchnorm(MotionBEVNet(arch), seed).eval()


def random_inputs(arch: ArchConfig, n: int, seed: int = 0, batch_size: int = 1,
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, int]:
    """Features, motion (mostly zero, some positive), voxel indices, batch indices, batch size."""
    gen = torch.Generator().manual_seed(seed)
    h, w, z = arch.grid_size
    feat = torch.randn(n, 9, generator=gen)
    motion = torch.rand(n, arch.motion_channels, generator=gen) * 4.0
    motion[torch.rand(n, generator=gen) < 0.7] = 0.0
    index = torch.stack([torch.randint(0, h, (n,), generator=gen),
                         torch.randint(0, w, (n,), generator=gen),
                         torch.randint(0, z, (n,), generator=gen)], dim=1)
    batch = torch.randint(0, batch_size, (n,), generator=gen)
    return feat, motion, index, batch, batch_size


TINY_FILE = ArchConfig("test-tiny", motion_channels=8, grid_size=(64, 64, 8), width=4,
                       pointnet_dims=(8, 16), compression=4)


def export_tiny_model(path: Path, mode: str = "delayed", preset: str = "hdl64",
                      arch: str | None = None, **grid: object) -> Path:
    """An untrained model file for ``preset`` and ``mode``: :data:`TINY_FILE` (fast on CPU), or
    the architecture preset ``arch`` at random initialisation.

    ``grid`` fields (e.g. ``mask_out_of_grid=True``) are embedded in its config. Tests take it
    through the ``tiny_model`` fixture (conftest.py), which builds each variant once.
    """
    base = load_preset(preset).with_overrides(motion={"mode": mode}, grid=grid)
    net_arch = (TINY_FILE if arch is None else get_preset(arch)).replace(
        motion_channels=base.motion.channels)
    torch.manual_seed(0)
    return export_model(MotionBEVNet(net_arch).eval(), net_arch, config_for_arch(net_arch, base),
                        path, provenance={"test": "untrained"})
