"""Stochastic weight averaging (``TrainConfig.weight_averaging_from_epoch``).

SGD on batches of two scans ends each epoch at a different point around the minimum it
circles (the validation IoU of consecutive epochs swings by several points). The running mean of
the weights over many steps sits nearer its centre (Izmailov et al., 2018, "Averaging Weights
Leads to Wider Optima and Better Generalization"). BatchNorm statistics are not averaged: the
loop recomputes them for the average (``training.bnstats``) before each use.
"""

from __future__ import annotations

from typing import Any

from torch import nn
from torch.optim.swa_utils import AveragedModel


class WeightAverage:
    """The mean of a network's parameters after every ``every``-th optimiser step from epoch
    ``from_epoch`` (1-based) on."""

    def __init__(self, net: nn.Module, from_epoch: int, every: int) -> None:
        self._average = AveragedModel(net, use_buffers=False)
        self.from_epoch, self.every = from_epoch, every

    @property
    def count(self) -> int:
        """Weight snapshots averaged so far."""
        return int(self._average.n_averaged.item())

    @property
    def module(self) -> nn.Module:
        """The averaged network (same class and state-dict keys as the trained one)."""
        return self._average.module

    def step(self, net: nn.Module, epoch: int, iteration: int) -> None:
        """Called after optimiser step ``iteration`` (1-based, over the run) of ``epoch``
        (0-based)."""
        if epoch + 1 >= self.from_epoch and iteration % self.every == 0:
            self._average.update_parameters(net)

    def state_dict(self) -> dict[str, Any]:
        return self._average.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._average.load_state_dict(state)
