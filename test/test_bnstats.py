"""Precise BatchNorm statistics: the plain average over many batches, weights untouched."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from motionbev_core.training.bnstats import recalibrate_batchnorm


@dataclass
class FakeBatch:
    features: torch.Tensor
    motion: None = None
    index: None = None
    batch_index: None = None
    batch_size: int = 1

    def to(self, device: torch.device) -> FakeBatch:
        return self


class Tiny(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.lin = nn.Linear(3, 3)
        self.bn = nn.BatchNorm1d(3)

    def forward(self, features, motion, index, batch_index, batch_size):
        return self.bn(features)


def test_running_stats_become_the_average_over_all_batches():
    torch.manual_seed(0)
    net = Tiny().eval()
    weights = {k: v.clone() for k, v in net.state_dict().items() if "running" not in k
               and "tracked" not in k}
    batches = [FakeBatch(torch.randn(64, 3) * (k + 1) + k) for k in range(5)]
    assert recalibrate_batchnorm(net, batches, torch.device("cpu")) == 5
    means = torch.stack([b.features.mean(0) for b in batches]).mean(0)
    variances = torch.stack([b.features.var(0) for b in batches]).mean(0)
    torch.testing.assert_close(net.bn.running_mean, means)
    torch.testing.assert_close(net.bn.running_var, variances)
    assert net.bn.momentum == 0.1 and not net.training  # restored
    for key, value in weights.items():
        assert torch.equal(net.state_dict()[key], value)


def test_no_batches_leave_the_statistics_alone():
    net = Tiny()
    net.bn.running_mean.fill_(3.0)
    assert recalibrate_batchnorm(net, [], torch.device("cpu")) == 0
    assert torch.equal(net.bn.running_mean, torch.full((3,), 3.0)) and net.training
