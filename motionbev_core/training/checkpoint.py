"""Training checkpoints (``last.pt`` for resume, ``best.pt``) and the final model export."""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from motionbev_core.errors import CheckpointError, ConfigError

FORMAT = "motionbev-train-checkpoint/1"
PACKAGE_DIR = Path(__file__).resolve().parents[1]


@dataclass
class TrainState:
    """Progress of a run: epochs completed, optimiser steps, best validation score so far."""

    epoch: int = 0
    iteration: int = 0
    best_iou: float | None = None
    best_epoch: int | None = None
    elapsed_s: float = 0.0


def save_checkpoint(path: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer | None,
                    state: TrainState, compat: dict[str, Any],
                    averaged: dict[str, Any] | None = None) -> None:
    """Write atomically: state dict, optimiser state, progress, the arch / runtime config and,
    for a resumable run with weight averaging, the average's state (``averaged``)."""
    payload = {"format": FORMAT, "model": model.state_dict(), "compat": compat,
               "optimizer": None if optimizer is None else optimizer.state_dict(),
               "state": vars(state).copy(), "averaged": averaged}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path, compat: dict[str, Any]) -> dict[str, Any]:
    """Read a checkpoint written by save_checkpoint; its arch / runtime must equal ``compat``."""
    payload = _read(path)
    for key, value in compat.items():
        if payload["compat"].get(key) != value:
            raise ConfigError(f"{path}: the checkpoint was trained with a different {key} "
                              f"({payload['compat'].get(key)} vs {value}); start a new run")
    payload["state"] = TrainState(**payload["state"])
    return payload


def read_weights(path: Path) -> dict[str, torch.Tensor]:
    """The model state dict of a training checkpoint (any arch / runtime)."""
    return _read(path)["model"]


def _read(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"no training checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt file
        raise CheckpointError(f"{path}: cannot read checkpoint ({exc})") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a motionbev training checkpoint")
    return payload


def git_commit() -> str | None:
    """HEAD of the repository this package lives in, with ``-dirty`` for local changes."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PACKAGE_DIR, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=PACKAGE_DIR, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
