"""Training weights from an exported model file (``init_from: model.pt``).

A model file holds the network with its BatchNorms folded into the layers before or after them
(``model.fold``), so its weights do not load into a training network as they are. This module
loads them and puts every folded BatchNorm back as one that computes the identity: its running
statistics are those of its input over training batches, measured with the file's weights, and
its scale and shift undo them (``weight = sqrt(var + eps)``, ``bias = mean``). In eval mode the
training network then computes what the file computes; in training mode each such BatchNorm
normalises with the batch's statistics and rescales with the measured ones, so training starts
from the file's function up to batch-to-batch variation.

A file with fewer motion channels than the training network (a ``no_delay`` model as the start
of a ``causal`` one, whose channel 0 is D0) fills the leading channels; the layers reading the
new channels start at zero weight, so the output is unchanged until training moves them.
"""

from __future__ import annotations

import dataclasses
import zipfile
from collections.abc import Iterable
from pathlib import Path

import torch
from torch import nn

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import ConfigError
from motionbev_core.model.arch import ArchConfig
from motionbev_core.model.modelfile import LoadedModel
from motionbev_core.model.network import MotionBEVNet
from motionbev_core.training.data import Batch


def check_compatible(loaded: LoadedModel, mine: ArchConfig, runtime: MotionBEVConfig) -> None:
    """ConfigError unless ``loaded`` differs from the training architecture ``mine`` at most in
    having fewer motion channels, and was trained with the same point features."""
    theirs = dataclasses.replace(loaded.arch, motion_channels=mine.motion_channels)
    if theirs != mine or loaded.arch.motion_channels > mine.motion_channels:
        raise ConfigError(f"init_from {loaded.path}: its architecture {loaded.arch} does not fit "
                          f"the training network {mine} (only fewer motion channels may differ)")
    if loaded.cfg.grid.intensity_feature != runtime.grid.intensity_feature:
        raise ConfigError(f"init_from {loaded.path}: grid.intensity_feature is "
                          f"{loaded.cfg.grid.intensity_feature} in the file but "
                          f"{runtime.grid.intensity_feature} in the training runtime")


@torch.no_grad()
def load_model_file_weights(net: MotionBEVNet, loaded: LoadedModel,
                            batches: Iterable[Batch], device: torch.device) -> int:
    """Load ``loaded``'s weights into ``net`` (see the module docstring); ``batches`` supply the
    statistics of the folded BatchNorms. Returns how many BatchNorms were unfolded."""
    theirs = loaded.module.state_dict()
    mine = net.state_dict()     # shares the network's storage: copies into it load the weights
    unknown = sorted(set(theirs) - set(mine))
    if unknown:
        raise ConfigError(f"init_from {loaded.path}: weights the training network lacks: "
                          f"{', '.join(unknown[:3])}")
    for key, value in theirs.items():
        target = mine[key]
        if target.shape == value.shape:
            target.copy_(value)
        else:       # a layer reading the motion channels: the file's ones lead, the rest start
            if target.dim() > 1:       # at zero weight (BatchNorm vectors keep their defaults)
                target.zero_()
            target[tuple(slice(0, n) for n in value.shape)].copy_(value)
    folded = [m for name, m in net.named_modules()
              if isinstance(m, nn.modules.batchnorm._BatchNorm) and f"{name}.weight" not in theirs]
    for bn in folded:
        _set_identity(bn, torch.zeros(bn.num_features), torch.ones(bn.num_features))
    stats = _input_statistics(net, folded, batches, device)
    for bn, (mean, var) in zip(folded, stats, strict=True):
        _set_identity(bn, mean, var)
    return len(folded)


def _set_identity(bn: nn.modules.batchnorm._BatchNorm, mean: torch.Tensor,
                  var: torch.Tensor) -> None:
    """Statistics ``mean`` / ``var`` and the scale and shift that undo them (eval: identity)."""
    assert bn.running_mean is not None and bn.running_var is not None
    var = var.clamp_min(0.0)
    bn.running_mean.copy_(mean)
    bn.running_var.copy_(var)
    bn.weight.copy_(torch.sqrt(var + bn.eps))
    bn.bias.copy_(mean)


def _input_statistics(net: MotionBEVNet, norms: list[nn.modules.batchnorm._BatchNorm],
                      batches: Iterable[Batch], device: torch.device
                      ) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Per-channel mean and (biased) variance of each BatchNorm's input over ``batches``, the
    network in eval mode (the folded ones computing the identity)."""
    sums = [torch.zeros(2, bn.num_features, dtype=torch.float64) for bn in norms]
    counts = [0] * len(norms)

    def hook(k: int):
        def record(_module: nn.Module, args: tuple[torch.Tensor, ...]) -> None:
            x = args[0].detach().transpose(0, 1).reshape(norms[k].num_features, -1).double()
            sums[k] += torch.stack([x.sum(1), (x * x).sum(1)]).cpu()
            counts[k] += x.shape[1]
        return record

    handles = [bn.register_forward_pre_hook(hook(k)) for k, bn in enumerate(norms)]
    was_training = net.training
    net.eval()
    try:
        for batch in batches:
            b = batch.to(device)
            net(b.features, b.motion, b.index, b.batch_index, b.batch_size)
    finally:
        net.train(was_training)
        for h in handles:
            h.remove()
    if not all(counts):
        raise ConfigError("init_from a model file needs training batches to measure its "
                          "BatchNorm statistics; there were none")
    means = [s[0] / n for s, n in zip(sums, counts, strict=True)]
    return [(mean.float(), (s[1] / n - mean * mean).float())
            for s, n, mean in zip(sums, counts, means, strict=True)]


def is_checkpoint(path: Path) -> bool:
    """Whether ``path`` is a training checkpoint (a torch pickle) rather than a model file
    (a TorchScript archive, which holds ``constants.pkl``)."""
    try:
        with zipfile.ZipFile(path) as archive:
            return not any(n.endswith("/constants.pkl") for n in archive.namelist())
    except (OSError, zipfile.BadZipFile):
        return True     # let the checkpoint reader give its error
