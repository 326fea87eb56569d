"""Appearance-motion co-attention module (AMCM, the authors' ``CGM``).

The authors' state_dict also holds ``motion_channel_attention`` / ``motion_spatial_attention``
tensors that never reach the output; this port does not declare them (checkpoint import drops
exactly those keys).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .blocks import RingConv2d, SingleConv


class CoAttention(nn.Module):
    """Motion-guided spatial attention, then channel attention on the appearance features."""

    def __init__(self, app_ch: int, motion_ch: int) -> None:
        super().__init__()
        self.conv1x1_channel_wise = nn.Conv2d(app_ch, app_ch, 1)
        self.conv1x1_spatial = nn.Conv2d(motion_ch, 1, 1)

    def forward(self, g_a: Tensor, g_m: Tensor) -> Tensor:
        s = torch.sigmoid(self.conv1x1_spatial(g_m))                       # [B, 1, H, W]
        f_s = s * g_a
        v = self.conv1x1_channel_wise(f_s.mean(dim=(2, 3), keepdim=True))  # [B, C, 1, 1]
        w = torch.softmax(v, dim=1) * float(g_a.size(1))
        return torch.addcmul(g_a, f_s, w)


class AMCM(nn.Module):
    """Gates appearance and motion by two learned per-sample scalars, then co-attention.

    Returns the new appearance features; the motion stream is left unchanged by the caller.
    """

    def __init__(self, app_ch: int, motion_ch: int, fuse_ch: int, circular: bool) -> None:
        super().__init__()
        self.fuse_feature1 = SingleConv(app_ch + motion_ch, fuse_ch, circular)
        self.fuse_feature2 = RingConv2d(fuse_ch, 2, circular)
        self.attention_module = CoAttention(app_ch, motion_ch)

    def forward(self, f_a: Tensor, f_m: Tensor) -> Tensor:
        g = self.fuse_feature1(torch.cat([f_a, f_m], dim=1))
        alpha = torch.sigmoid(self.fuse_feature2(g)).mean(dim=(2, 3), keepdim=True)  # [B, 2, 1, 1]
        return self.attention_module(alpha[:, 0:1] * f_a, alpha[:, 1:2] * f_m)
