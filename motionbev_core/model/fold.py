"""Inference-time BatchNorm folding (used when a model file is exported).

Folds every eval-mode BatchNorm that follows a conv / linear in an ``nn.Sequential`` into that
layer, and a leading BatchNorm1d into the linear after it (exact for a linear: no padding). The
input BatchNorm2d of ``InConv`` stays: it precedes a zero-padded conv, where folding would change
the padded border. The folded layer computes the same function up to float32 rounding.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

_BN = (nn.BatchNorm1d, nn.BatchNorm2d)


def _scale_shift(bn: nn.modules.batchnorm._BatchNorm) -> tuple[torch.Tensor, torch.Tensor]:
    assert bn.running_var is not None and bn.running_mean is not None, "BN without statistics"
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return scale, bn.bias - bn.running_mean * scale


def _fold_after(layer: nn.Linear | nn.Conv2d, bn: nn.modules.batchnorm._BatchNorm) -> None:
    """layer -> bn  becomes  layer' with W' = W * s (per output), b' = (b - mean) * s + beta."""
    scale, shift = _scale_shift(bn)
    shape = (-1,) + (1,) * (layer.weight.dim() - 1)
    bias = layer.bias if layer.bias is not None else torch.zeros_like(scale)
    layer.weight.copy_(layer.weight * scale.view(shape))
    layer.bias = nn.Parameter(bias * scale + shift)


def _fold_before(bn: nn.BatchNorm1d, layer: nn.Linear) -> None:
    """bn -> linear  becomes  linear' with W' = W * s (per input), b' = b + W @ shift."""
    scale, shift = _scale_shift(bn)
    layer.bias.copy_(layer.bias + layer.weight @ shift)
    layer.weight.copy_(layer.weight * scale.view(1, -1))


def _first_linear(module: nn.Module) -> nn.Linear | None:
    if isinstance(module, nn.Linear):
        return module
    if isinstance(module, nn.Sequential) and len(module) and isinstance(module[0], nn.Linear):
        return module[0]
    return None


@torch.no_grad()
def fold_batchnorm(net: nn.Module) -> nn.Module:
    """An eval-mode copy of ``net`` with foldable BatchNorms merged (replaced by Identity)."""
    net = copy.deepcopy(net).eval()
    for seq in [m for m in net.modules() if isinstance(m, nn.Sequential)]:
        names = list(seq._modules)
        for i in range(len(names) - 1):
            cur, nxt = seq._modules[names[i]], seq._modules[names[i + 1]]
            if isinstance(cur, (nn.Conv2d, nn.Linear)) and isinstance(nxt, _BN):
                _fold_after(cur, nxt)
                seq._modules[names[i + 1]] = nn.Identity()
            elif isinstance(cur, nn.BatchNorm1d) and (lin := _first_linear(nxt)) is not None:
                _fold_before(cur, lin)
                seq._modules[names[i]] = nn.Identity()
    return net
