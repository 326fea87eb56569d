"""torch.distributed wiring for ``torchrun --nproc_per_node K``: initialised only when
WORLD_SIZE > 1 (NCCL on CUDA, gloo on CPU); a single process needs no process group."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

from motionbev_core.errors import ConfigError


@dataclass
class DistContext:
    rank: int
    world_size: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()

    def sum(self, values: np.ndarray) -> np.ndarray:
        """Element-wise sum of a numeric array over all ranks (float64 / int64 kept)."""
        if not self.distributed:
            return values
        dtype = torch.float64 if np.issubdtype(values.dtype, np.floating) else torch.int64
        device = self.device if dist.get_backend() == "nccl" else torch.device("cpu")
        tensor = torch.as_tensor(values, dtype=dtype, device=device)
        dist.all_reduce(tensor)
        return tensor.cpu().numpy().astype(values.dtype)

    def close(self) -> None:
        if self.distributed and dist.is_initialized():
            dist.destroy_process_group()


def resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device: cuda requested but torch sees no CUDA device")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def init_distributed(device_name: str) -> DistContext:
    """Read RANK / WORLD_SIZE / LOCAL_RANK (set by torchrun) and join the process group."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    device = resolve_device(device_name)
    if world_size <= 1:
        return DistContext(0, 1, device)
    rank = int(os.environ["RANK"])
    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return DistContext(rank, world_size, device)
