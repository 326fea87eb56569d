"""U-Net building blocks: ring conv, CBL, double conv, Down, Up, DropBlock.

Attribute names follow the authors' modules so that state_dict keys are theirs
(``conv1.0`` conv, ``conv1.1`` BN, ``mpconv.1``, ``up``, ``conv``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

LEAKY_SLOPE = 0.01
DROPBLOCK_SIZE = 7   # the reference's up blocks
RING_STRIP_MIN_WIDTH = 128   # >= 2; measured on CPU: the strip wins above ~100 columns


class RingConv2d(nn.Conv2d):
    """3x3 conv keeping H x W: zero padding on H (rho); on W (phi) a ring pad (last column
    left, first column right) when ``circular``, else zero padding.

    On wide maps the ring pad is not materialised: the zero-padded conv is right except in the
    first and last columns, which are recomputed from a 4-column strip (last two + first two
    columns). On narrow maps, where the strip conv's fixed cost dominates, the pad is copied.
    Both give the same values.
    """

    def __init__(self, in_ch: int, out_ch: int, circular: bool) -> None:
        super().__init__(in_ch, out_ch, 3, padding=1)
        self.circular = circular
        self.strip_min_width = RING_STRIP_MIN_WIDTH

    def forward(self, x: Tensor) -> Tensor:
        if not self.circular:
            return self._conv_forward(x, self.weight, self.bias)
        if x.size(3) < self.strip_min_width:
            padded = torch.cat([x[:, :, :, -1:], x, x[:, :, :, :1]], dim=3)
            return F.conv2d(padded, self.weight, self.bias, 1, (1, 0))
        out = self._conv_forward(x, self.weight, self.bias)
        edge = F.conv2d(torch.cat([x[:, :, :, -2:], x[:, :, :, :2]], dim=3),
                        self.weight, self.bias, 1, (1, 0))
        out[:, :, :, -1:] = edge[:, :, :, :1]
        out[:, :, :, :1] = edge[:, :, :, -1:]
        return out


def cbl(in_ch: int, out_ch: int, circular: bool) -> nn.Sequential:
    """Ring conv -> BN -> LeakyReLU(0.01)."""
    return nn.Sequential(RingConv2d(in_ch, out_ch, circular), nn.BatchNorm2d(out_ch),
                         nn.LeakyReLU(LEAKY_SLOPE, inplace=True))


class SingleConv(nn.Module):
    """One CBL (the AMCM's ``fuse_feature1``)."""

    def __init__(self, in_ch: int, out_ch: int, circular: bool) -> None:
        super().__init__()
        self.conv1 = cbl(in_ch, out_ch, circular)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv1(x)


class DoubleConv(nn.Module):
    """CBL(in -> out) then CBL(out -> out)."""

    def __init__(self, in_ch: int, out_ch: int, circular: bool) -> None:
        super().__init__()
        self.conv1 = cbl(in_ch, out_ch, circular)
        self.conv2 = cbl(out_ch, out_ch, circular)

    def forward(self, x: Tensor) -> Tensor:
        return self.conv2(self.conv1(x))


class InConv(nn.Module):
    """Input BN on the raw image, then a double conv."""

    def __init__(self, in_ch: int, out_ch: int, circular: bool) -> None:
        super().__init__()
        self.conv = nn.Sequential(nn.BatchNorm2d(in_ch), DoubleConv(in_ch, out_ch, circular))

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(x)


class Down(nn.Module):
    """2x2 max pool (stride 2, flooring odd sizes), then a double conv."""

    def __init__(self, in_ch: int, out_ch: int, circular: bool) -> None:
        super().__init__()
        self.mpconv = nn.Sequential(nn.MaxPool2d(2), DoubleConv(in_ch, out_ch, circular))

    def forward(self, x: Tensor) -> Tensor:
        return self.mpconv(x)


class DropBlock2D(nn.Module):
    """DropBlock (Ghiasi et al. 2018): drops ``block_size`` squares, shared over channels,
    then rescales by kept / total. Identity in eval mode or when ``drop_prob`` is 0."""

    def __init__(self, drop_prob: float, block_size: int) -> None:
        super().__init__()
        if block_size % 2 != 1:
            raise ValueError(f"DropBlock2D block_size must be odd, got {block_size}")
        self.drop_prob = drop_prob
        self.block_size = block_size

    def forward(self, x: Tensor) -> Tensor:
        if not self.training or self.drop_prob == 0.0:
            return x
        gamma = self.drop_prob / float(self.block_size * self.block_size)
        shape = [x.size(0), 1, x.size(2), x.size(3)]
        seeds = (torch.rand(shape, dtype=x.dtype, device=x.device) < gamma).to(x.dtype)
        dropped = F.max_pool2d(seeds, self.block_size, 1, self.block_size // 2)
        keep = 1.0 - dropped
        return x * keep * (keep.numel() / keep.sum().clamp_min(1.0))


class Up(nn.Module):
    """2x2 transposed conv (stride 2), zero pad to the skip's size (floor(d/2) before, rest after),
    concat [skip, up], double conv, DropBlock."""

    def __init__(self, in_ch: int, skip_ch: int, out_ch: int, circular: bool,
                 drop_prob: float) -> None:
        super().__init__()
        self.up = nn.ConvTranspose2d(in_ch, in_ch, 2, stride=2)
        self.conv = DoubleConv(skip_ch + in_ch, out_ch, circular)
        self.dropblock = DropBlock2D(drop_prob, DROPBLOCK_SIZE)

    def forward(self, x: Tensor, skip: Tensor) -> Tensor:
        x = self.up(x)
        dy = skip.size(2) - x.size(2)
        dx = skip.size(3) - x.size(3)
        if dy != 0 or dx != 0:
            x = F.pad(x, [dx // 2, dx - dx // 2, dy // 2, dy - dy // 2])
        return self.dropblock(self.conv(torch.cat([skip, x], dim=1)))
