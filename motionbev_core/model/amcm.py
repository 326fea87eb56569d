"""Appearance-motion co-attention module (AMCM, the authors' ``CGM``).

The authors' state_dict also holds ``motion_channel_attention`` / ``motion_spatial_attention``
tensors that never reach the output; this port does not declare them (checkpoint import drops
exactly those keys).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from motionbev_core.model.blocks import RingConv2d, SingleConv


class CoAttention(nn.Module):
    """Motion-guided spatial attention, then channel attention on the appearance features.

    With g_a = a_a f_a, g_m = a_m f_m (a: the two AMCM gates): s = sigmoid(conv_s(g_m)),
    f_s = s g_a, w = C softmax(conv_c(mean_hw f_s)), out = f_s w + g_a. Computed as
    out = f_a (a_a + s a_a w) on the [B, HW, C] view of channels-last features, with the mean as
    per-row matrix products (summed over rows, which keeps float32 sums accurate), so that no
    full-size intermediate other than the gain is written.
    """

    def __init__(self, app_ch: int, motion_ch: int) -> None:
        super().__init__()
        self.conv1x1_channel_wise = nn.Conv2d(app_ch, app_ch, 1)
        self.conv1x1_spatial = nn.Conv2d(motion_ch, 1, 1)

    def forward(self, f_a: Tensor, f_m: Tensor, gates: Tensor) -> Tensor:
        b, c, h, w = f_a.shape
        a_a = gates[:, 0].view(b, 1, 1)
        a_m = gates[:, 1].view(b, 1, 1)
        fa = _rows(f_a)                                                           # [B, HW, C]
        bias = self.conv1x1_spatial.bias
        assert bias is not None
        spatial = torch.matmul(_rows(f_m), self.conv1x1_spatial.weight.view(1, -1).t())
        s = torch.sigmoid(a_m * spatial + bias)                                   # [B, HW, 1]
        rows = torch.bmm(s.view(b * h, 1, w), fa.view(b * h, w, c)).view(b, h, c)
        mean_fs = rows.sum(dim=1, keepdim=True) * (a_a / float(h * w))            # [B, 1, C]
        v = self.conv1x1_channel_wise(mean_fs.view(b, c, 1, 1)).view(b, 1, c)
        weights = torch.softmax(v, dim=2) * float(c)
        out = fa * torch.addcmul(a_a, s, a_a * weights)
        return out.view(b, h, w, c).permute(0, 3, 1, 2)


def _rows(x: Tensor) -> Tensor:
    """[B, C, H, W] -> [B, H*W, C]; a view when x is in channels-last memory."""
    return x.permute(0, 2, 3, 1).reshape(x.size(0), x.size(2) * x.size(3), x.size(1))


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
        gates = torch.sigmoid(self.fuse_feature2(g)).mean(dim=(2, 3))              # [B, 2]
        return self.attention_module(f_a, f_m, gates)
