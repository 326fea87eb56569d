"""MotionBEV network: PointNet, column max, BEV images, co-attention U-Net, per-point logits.

Plain PyTorch, TorchScript-scriptable. With the reference ``ArchConfig`` the state_dict keys are
the authors' keys (``pt_model_in.*``, ``BEV_model.network.*``, ``fea_compression.0.*``) minus the
12 dead AMCM tensors.

Columns are keyed by (sample, i_rho, i_phi) with a 1-D key; only occupied columns are pooled,
compressed and, at the end, read by the 1x1 head (the dense [B, 2, H, W, Z] output is never built).
"""

from __future__ import annotations

from collections import OrderedDict

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from motionbev_core.model.amcm import AMCM
from motionbev_core.model.arch import POINT_FEATURES, ArchConfig
from motionbev_core.model.blocks import Down, InConv, Up

POINT_CHUNK = 8192   # points per PointNet chunk at inference


class PointNet(nn.Sequential):
    """BN1d(in) -> [Linear -> BN -> ReLU] per hidden size -> Linear ``out`` (no BN, no
    activation). Keys ``bn1``, ``layer1``.., ``out`` as the authors'."""

    def __init__(self, in_dim: int, dims: tuple[int, ...]) -> None:
        layers: OrderedDict[str, nn.Module] = OrderedDict(bn1=nn.BatchNorm1d(in_dim))
        prev = in_dim
        for k, dim in enumerate(dims[:-1], start=1):
            layers[f"layer{k}"] = nn.Sequential(nn.Linear(prev, dim), nn.BatchNorm1d(dim),
                                                nn.ReLU(inplace=True))
            prev = dim
        layers["out"] = nn.Linear(prev, dims[-1])
        super().__init__(layers)
        self.before_out = len(dims)       # bn1 and the hidden layers

    def forward_unbiased(self, x: Tensor) -> Tensor:
        """The output without the ``out`` bias: a per-channel constant commutes with the column
        max (exactly, float rounding is monotonic), so it is added to the few pooled columns."""
        for i, layer in enumerate(self):
            if i < self.before_out:
                x = layer(x)
        # mypy sees a submodule as Tensor | Module; TorchScript rejects type comments on returns
        weight = self.out.weight  # type: ignore[union-attr]
        assert isinstance(weight, Tensor)
        return F.linear(x, weight)


class PointwiseHead(nn.Module):
    """The 1x1 output conv, evaluated on gathered column features [U, C] -> [U, out]."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_ch, out_ch, 1)

    def forward(self, x: Tensor) -> Tensor:
        return F.linear(x, self.conv.weight.flatten(1), self.conv.bias)


class CoAttentionUNet(nn.Module):
    """Appearance U-Net with a motion encoder fused by AMCM at levels 0-3."""

    def __init__(self, arch: ArchConfig) -> None:
        super().__init__()
        w, c = arch.width, arch.circular
        a = [w, 2 * w, 4 * w, 8 * w, 8 * w]          # appearance widths per level
        m = [w // 2, w, 2 * w, 4 * w]                # motion widths per level
        self.inc = InConv(arch.compression, a[0], c)
        self.down1 = Down(a[0], a[1], c)
        self.down2 = Down(a[1], a[2], c)
        self.down3 = Down(a[2], a[3], c)
        self.down4 = Down(a[3], a[4], c)
        self.res_inc = InConv(arch.motion_channels, m[0], c)
        self.res_down1 = Down(m[0], m[1], c)
        self.res_down2 = Down(m[1], m[2], c)
        self.res_down3 = Down(m[2], m[3], c)
        self.CGM0 = AMCM(a[0], m[0], w, c)
        self.CGM1 = AMCM(a[1], m[1], w, c)
        self.CGM2 = AMCM(a[2], m[2], w, c)
        self.CGM3 = AMCM(a[3], m[3], w, c)
        drop = arch.dropout if arch.dropblock else 0.0
        self.up3 = Up(a[4], a[3], 4 * w, c, drop)
        self.up2 = Up(4 * w, a[2], 2 * w, c, drop)
        self.up1 = Up(2 * w, a[1], w, c, drop)
        self.up0 = Up(w, a[0], w, c, drop)
        self.dropout = nn.Dropout(0.0 if arch.dropblock else arch.dropout)
        self.outc = PointwiseHead(w, 2 * arch.z_bins)

    def forward(self, appearance: Tensor, motion: Tensor, columns: Tensor) -> Tensor:
        """appearance [B, Ca, H, W], motion [B, Cm, H, W], columns [U] flat (b, h, w) indices
        -> head output [U, 2Z] at those columns (channel 2z + class)."""
        m0 = self.res_inc(motion)
        m1 = self.res_down1(m0)
        m2 = self.res_down2(m1)
        m3 = self.res_down3(m2)
        a0 = self.CGM0(self.inc(appearance), m0)
        a1 = self.CGM1(self.down1(a0), m1)
        a2 = self.CGM2(self.down2(a1), m2)
        a3 = self.CGM3(self.down3(a2), m3)
        a4 = self.down4(a3)
        x = self.up0(self.up1(self.up2(self.up3(a4, a3), a2), a1), a0)
        cells = x.permute(0, 2, 3, 1).reshape(-1, x.size(1))
        return self.outc(self.dropout(cells.index_select(0, columns)))


class BEVModel(nn.Module):
    """Holds the U-Net under the authors' ``BEV_model.network`` prefix."""

    def __init__(self, arch: ArchConfig) -> None:
        super().__init__()
        self.network = CoAttentionUNet(arch)

    def forward(self, appearance: Tensor, motion: Tensor, columns: Tensor) -> Tensor:
        return self.network(appearance, motion, columns)


def occupied_columns(key: Tensor, n_cells: int) -> tuple[Tensor, Tensor]:
    """Sorted distinct values of ``key`` [M] (flat column indices in [0, n_cells)) and each
    point's position among them: ``torch.unique(key, sorted=True, return_inverse=True)`` through a
    dense table, without a sort."""
    occupied = torch.zeros(n_cells, dtype=torch.bool, device=key.device)
    occupied.index_fill_(0, key, True)
    columns = occupied.nonzero().squeeze(1)
    slot = torch.empty(n_cells, dtype=torch.int64, device=key.device)
    slot.index_copy_(0, columns, torch.arange(columns.numel(), device=key.device))
    return columns, slot.index_select(0, key)


def max_into(out: Tensor, values: Tensor, inverse: Tensor) -> Tensor:
    """out[c] = max(out[c], max of values [M, C] over the points with inverse == c), in place."""
    index = inverse.unsqueeze(1).expand(-1, values.size(1))
    return out.scatter_reduce_(0, index, values, "amax", include_self=True)


def column_max(values: Tensor, inverse: Tensor, n_columns: int) -> Tensor:
    """Element-wise max of ``values`` [M, C] over the points of each column -> [n_columns, C].
    Every column has a point, so the -inf start never survives (same result as
    ``include_self=False``, at half the cost)."""
    out = values.new_full((n_columns, values.size(1)), float("-inf"))
    return max_into(out, values, inverse)


def scatter_image(values: Tensor, columns: Tensor, batch_size: int, h: int, w: int) -> Tensor:
    """Column values [U, C] at flat indices ``columns`` -> image [B, C, H, W] (channels-last
    memory), exactly 0 at empty columns."""
    image = values.new_zeros(batch_size * h * w, values.size(1))
    image.index_copy_(0, columns, values)
    return image.view(batch_size, h, w, values.size(1)).permute(0, 3, 1, 2)


class MotionBEVNet(nn.Module):
    """Per-point static/moving logits from point features, motion channels and voxel indices."""

    def __init__(self, arch: ArchConfig) -> None:
        super().__init__()
        self.grid_rho, self.grid_phi, self.grid_z = arch.grid_size
        self.motion_channels = arch.motion_channels
        self.point_features_in = POINT_FEATURES
        self.point_dim = arch.pointnet_dims[-1]
        self.point_chunk = POINT_CHUNK
        self.pt_model_in = PointNet(POINT_FEATURES, arch.pointnet_dims)
        self.BEV_model = BEVModel(arch)
        self.fea_compression = nn.Sequential(nn.Linear(arch.pointnet_dims[-1], arch.compression),
                                             nn.ReLU())

    def pooled_point_features(self, point_feat: Tensor, inverse: Tensor, n: int) -> Tensor:
        """Column max of :meth:`point_features` -> [n, D]. In eval mode the points run in
        chunks that are max-reduced in place (same values, a fraction of the memory traffic);
        training runs them at once so that the BatchNorm statistics cover the whole batch."""
        if self.training:
            return column_max(self.point_features(point_feat), inverse, n)
        pooled = point_feat.new_full((n, self.point_dim), float("-inf"))
        chunk = self.point_chunk
        for start in range(0, point_feat.size(0), chunk):
            max_into(pooled, self.point_features(point_feat[start:start + chunk]),
                     inverse[start:start + chunk])
        return pooled

    def forward(self, point_feat: Tensor, motion: Tensor, voxel_index: Tensor,
                batch_index: Tensor, batch_size: int) -> Tensor:
        """point_feat float32 [M, 9], motion float32 [M, C], voxel_index int64 [M, 3]
        (i_rho, i_phi, i_z), batch_index int64 [M] -> logits float32 [M, 2] (static, moving)."""
        if point_feat.size(1) != self.point_features_in or motion.size(1) != self.motion_channels:
            raise ValueError(f"expected point_feat [M, {self.point_features_in}] and motion "
                             f"[M, {self.motion_channels}]")
        h, w = self.grid_rho, self.grid_phi
        key = voxel_index[:, 0] * w + voxel_index[:, 1]
        if batch_size > 1:
            key = key + batch_index * (h * w)
        columns, inverse = occupied_columns(key, batch_size * h * w)
        n = columns.numel()
        pooled = self.pooled_point_features(point_feat, inverse, n)
        logits = self.column_logits(pooled, column_max(motion, inverse, n), columns, batch_size)
        return logits.view(n * self.grid_z, 2).index_select(0, inverse * self.grid_z
                                                             + voxel_index[:, 2])

    @torch.jit.export
    def point_features(self, point_feat: Tensor) -> Tensor:
        """The PointNet output [M, D] less its ``out`` bias: a per-channel constant commutes
        with the column max (exactly: float rounding is monotonic), so :meth:`column_logits`
        adds it to the few pooled columns."""
        return self.pt_model_in.forward_unbiased(point_feat)

    @torch.jit.export
    def column_logits(self, pooled: Tensor, motion_max: Tensor, columns: Tensor,
                      batch_size: int) -> Tensor:
        """Head output [U, 2Z] (channel 2z + class) at the occupied ``columns`` [U] (flat
        (b, rho, phi) indices) from the column max of :meth:`point_features` [U, D] and of the
        motion channels [U, C]. With the per-point column max and gather done outside, this is
        the network's dense part (a pipeline runs the PointNet when a scan arrives)."""
        bias = self.pt_model_in.out.bias  # type: ignore[union-attr]
        assert isinstance(bias, Tensor)
        h, w = self.grid_rho, self.grid_phi
        appearance = scatter_image(self.fea_compression(pooled + bias), columns, batch_size, h, w)
        motion_image = scatter_image(motion_max, columns, batch_size, h, w)
        return self.BEV_model(appearance, motion_image, columns)

