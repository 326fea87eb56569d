"""BatchNorm statistics recomputed over many training batches ("precise BN").

Training runs BatchNorm on batches of two scans, so its running statistics are an exponential
average (momentum 0.1) over the last ten or so batches: whatever scenes happened to come last.
:func:`recalibrate_batchnorm` replaces them with the plain average over many batches (train-mode
forward passes without gradients; no weight changes), which is what the network then sees at
inference.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from motionbev_core.training.data import Batch


@torch.no_grad()
def recalibrate_batchnorm(net: nn.Module, batches: Iterable[Batch], device: torch.device) -> int:
    """Reset every BatchNorm's running mean and variance and average them over ``batches``;
    returns how many batches ran (0: the statistics are left as they were)."""
    norms = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    saved = {m: (m.running_mean.clone(), m.running_var.clone(), m.num_batches_tracked.clone(),
                 m.momentum) for m in norms
             if m.running_mean is not None and m.running_var is not None
             and m.num_batches_tracked is not None}
    for m in saved:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches below
    was_training, count = net.training, 0
    net.train()
    try:
        for batch in batches:
            b = batch.to(device)
            net(b.features, b.motion, b.index, b.batch_index, b.batch_size)
            count += 1
    finally:
        net.train(was_training)
        for m, (mean, var, tracked, momentum) in saved.items():
            m.momentum = momentum
            if count == 0:
                m.running_mean.copy_(mean)   # type: ignore[union-attr]
                m.running_var.copy_(var)     # type: ignore[union-attr]
                m.num_batches_tracked.copy_(tracked)  # type: ignore[union-attr]
    return count
