"""Losses on per-voxel logits: class-weighted cross-entropy plus Lovasz-softmax.

Lovasz-softmax (Berman, Rannen Triki, Blaschko, CVPR 2018): for class c, with foreground
indicator y_i = [label_i = c] and errors m_i = |y_i - p_i(c)|, the loss is the Lovasz extension
of the Jaccard loss Delta_J(M) = |M| / |{y = c} U M| (M = the mispredicted set) evaluated at m:
sort m decreasingly, and sum m_(i) * (Delta_J(top-i) - Delta_J(top-(i-1))). It is averaged over
the classes present in the labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from motionbev_core.training.targets import IGNORE


def lovasz_grad(fg_sorted: Tensor) -> Tensor:
    """Increments of Delta_J along the sorted errors: [Delta(S_1), Delta(S_2) - Delta(S_1), ...]
    for S_i = the i largest errors, given the foreground indicator in that order."""
    total = fg_sorted.sum()
    intersection = total - fg_sorted.cumsum(0)
    union = total + (1.0 - fg_sorted).cumsum(0)
    jaccard = 1.0 - intersection / union
    return torch.cat([jaccard[:1], jaccard[1:] - jaccard[:-1]])


def lovasz_softmax(probs: Tensor, labels: Tensor) -> Tensor:
    """Lovasz-softmax of probabilities [V, K] against labels [V] (already without ignored
    entries), averaged over the classes present; 0 (with a graph) when there is no label."""
    losses = []
    for c in range(probs.size(1)):
        fg = (labels == c).to(probs.dtype)
        if fg.sum() == 0:
            continue
        errors = (fg - probs[:, c]).abs()
        errors_sorted, order = torch.sort(errors, descending=True)
        losses.append(torch.dot(errors_sorted, lovasz_grad(fg[order])))
    if not losses:
        return probs.sum() * 0.0
    return torch.stack(losses).mean()


@dataclass
class LossParts:
    total: Tensor
    ce: Tensor
    lovasz: Tensor


class MosLoss(torch.nn.Module):
    """ce_weight * weighted CE + lovasz_weight * Lovasz-softmax over voxels; IGNORE targets skip."""

    class_weights: Tensor | None   # a buffer

    def __init__(self, class_weights: Tensor | None, ce_weight: float,
                 lovasz_weight: float) -> None:
        super().__init__()
        self.register_buffer("class_weights", class_weights)
        self.ce_weight = ce_weight
        self.lovasz_weight = lovasz_weight

    def forward(self, logits: Tensor, target: Tensor, weight: Tensor | None = None) -> LossParts:
        """logits [V, 2], target int64 [V] with values 0, 1 or IGNORE; ``weight`` [V]: each
        voxel's cross-entropy weight (times its class weight; the mean is over both)."""
        valid = target != IGNORE
        if not bool(valid.any()):
            zero = logits.sum() * 0.0   # keeps every parameter in the graph (DDP)
            return LossParts(zero, zero.detach(), zero.detach())
        logits, target = logits[valid], target[valid]
        if weight is None:
            ce = F.cross_entropy(logits, target, weight=self.class_weights)
        else:
            w = weight[valid] if self.class_weights is None else \
                weight[valid] * self.class_weights[target]
            ce = (F.cross_entropy(logits, target, reduction="none") * w).sum() / w.sum()
        lovasz = lovasz_softmax(F.softmax(logits, dim=1), target)
        total = self.ce_weight * ce + self.lovasz_weight * lovasz
        return LossParts(total, ce.detach(), lovasz.detach())
