"""Weight averages of model files ("model soups", Wortsman et al., 2022).

Files trained on from one parent usually lie in one basin of the loss, and the weighted mean of
their parameters is then a network of its own, which the authors found often better than either
end on data neither was selected on (Wortsman et al., "Robust fine-tuning of zero-shot models":
the parent and its fine-tune interpolated). The files hold BatchNorm-folded networks, so the
mean is taken over the folded convolutions: another network of the same structure, not the fold
of averaged BatchNorms. The files must agree in architecture, grid and motion configuration
(what a network is trained for) and threshold; the output has the first file's configuration
and records every input's name, checksum, weight and provenance.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

from motionbev_core import __version__
from motionbev_core.errors import ModelConfigError
from motionbev_core.model.modelfile import (
    LoadedModel,
    export_folded_weights,
    load_model,
    sha256_of,
)


def _check_alike(models: Sequence[LoadedModel], states: Sequence[dict[str, torch.Tensor]]
                 ) -> None:
    first = models[0]
    for other, state in zip(models[1:], states[1:], strict=True):
        what = f"cannot average {first.path.name} and {other.path.name}"
        if other.arch != first.arch:
            raise ModelConfigError(f"{what}: architectures {first.arch.name!r} and "
                                   f"{other.arch.name!r} differ")
        for part in ("grid", "motion"):
            if getattr(other.cfg, part) != getattr(first.cfg, part):
                raise ModelConfigError(f"{what}: they were trained for different {part} "
                                       "configurations")
        if other.threshold != first.threshold:
            raise ModelConfigError(f"{what}: thresholds {first.threshold} and "
                                   f"{other.threshold} differ")
        if state.keys() != states[0].keys():
            raise ModelConfigError(f"{what}: their networks hold different weights "
                                   "(one folded, one not?)")


def _weights(count: int, weights: Sequence[float] | None) -> list[float]:
    if weights is None:
        return [1.0 / count] * count
    if len(weights) != count:
        raise ModelConfigError(f"{len(weights)} weights for {count} model files")
    if any(w < 0 for w in weights) or sum(weights) <= 0:
        raise ModelConfigError(f"weights {list(weights)} must be >= 0 with a positive sum")
    total = float(sum(weights))
    return [w / total for w in weights]


@torch.no_grad()
def average_models(paths: Sequence[str | Path], out_path: str | Path,
                   weights: Sequence[float] | None = None) -> Path:
    """Write the weighted mean (default: the plain mean; weights are normalised to sum 1) of
    two or more model files' parameters to ``out_path``; returns the path."""
    if len(paths) < 2:
        raise ModelConfigError("averaging needs at least two model files")
    models = [load_model(p) for p in paths]
    states = [m.module.state_dict() for m in models]
    _check_alike(models, states)
    share = _weights(len(models), weights)
    mean = {}
    for key, first in states[0].items():
        if first.is_floating_point():
            total = torch.zeros_like(first, dtype=torch.float64)
            for w, state in zip(share, states, strict=True):
                total += w * state[key].double()
            mean[key] = total.to(first.dtype)
        else:   # integer buffers: the batch counters of BatchNorms not folded (unused in eval)
            mean[key] = first
    provenance = {
        "source": "weight average of model files (motionbev average-models)",
        "averaged_by": f"motionbev_core {__version__}",
        "averaged": [{"file": m.path.name, "sha256": sha256_of(m.path), "weight": w,
                      "provenance": m.provenance} for m, w in zip(models, share, strict=True)],
    }
    return export_folded_weights(mean, models[0], out_path, provenance)
