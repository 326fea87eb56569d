"""Import of the authors' checkpoints (xieKKKi/MotionBEV, SemanticKITTI model).

The authors save a bare ``model.state_dict()`` (296 tensors, keys ``pt_model_in.*``,
``BEV_model.network.*``, ``fea_compression.0.*``), written from a CUDA model. Our network uses the
same keys, minus 12 AMCM tensors that never reach the output, which are dropped here. Their Livox
model (plain convs, other key names) is not supported.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from motionbev_core.errors import CheckpointError
from motionbev_core.model.arch import ARCH_PRESETS, ArchConfig
from motionbev_core.model.network import MotionBEVNet

REFERENCE_COMMIT = "233a348"
MOTION_BN_KEY = "BEV_model.network.res_inc.conv.0.weight"
DEAD_KEYS = frozenset(
    f"BEV_model.network.CGM{k}.{name}"
    for k in range(4)
    for name in ("motion_channel_attention.fc1.weight", "motion_channel_attention.fc2.weight",
                 "motion_spatial_attention.conv1.weight"))
SHOW = 5


def _read(path: Path) -> dict[str, Tensor]:
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # zip/pickle/unpickler errors of many types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"cannot read checkpoint {path}: {first}") from None
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not obj or not all(
            isinstance(k, str) and isinstance(v, Tensor) for k, v in obj.items()):
        raise CheckpointError(f"checkpoint {path} is not a state_dict (a mapping of names to "
                              "tensors)")
    if all(k.startswith("module.") for k in obj):
        obj = {k[len("module."):]: v for k, v in obj.items()}
    return obj


def reference_arch(state: dict[str, Tensor]) -> ArchConfig:
    """The reference architecture, with motion channels read from the motion input BN."""
    bn = state.get(MOTION_BN_KEY)
    channels = int(bn.shape[0]) if bn is not None and bn.dim() == 1 and bn.numel() else 8
    if channels == 1:
        return ARCH_PRESETS["motionbev-d0"]
    return ARCH_PRESETS["motionbev"].replace(motion_channels=channels,
                                            name="motionbev" if channels == 8 else
                                            f"motionbev-m{channels}")


def _listing(what: str, items: list[str]) -> str:
    more = f", ... ({len(items) - SHOW} more)" if len(items) > SHOW else ""
    return f"{len(items)} {what} ({', '.join(items[:SHOW])}{more})"


def _check_keys(path: Path, state: dict[str, Tensor], expected: dict[str, Tensor]) -> None:
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    misshaped = [f"{k}: {list(state[k].shape)} expected {list(v.shape)}"
                 for k, v in expected.items() if k in state and state[k].shape != v.shape]
    problems = [_listing(what, items) for what, items in
                (("missing", missing), ("unexpected", unexpected), ("mis-shaped", misshaped))
                if items]
    if problems:
        raise CheckpointError(f"checkpoint {path} does not fit the MotionBEV reference network: "
                              + "; ".join(problems))


def load_authors_state_dict(path: str | Path) -> dict[str, Tensor]:
    """Read an authors' checkpoint (bare state_dict; ``module.`` prefix and a ``{"state_dict":
    ...}`` wrapper tolerated), drop the 12 dead AMCM tensors and verify that it loads strictly
    into the reference network. Raises CheckpointError naming every problem."""
    path = Path(path)
    state = {k: v for k, v in _read(path).items() if k not in DEAD_KEYS}
    expected = MotionBEVNet(reference_arch(state)).state_dict()
    _check_keys(path, state, expected)
    return state


def network_from_checkpoint(path: str | Path) -> tuple[MotionBEVNet, ArchConfig]:
    """The reference network (eval mode) with the checkpoint's weights, and its architecture."""
    state = load_authors_state_dict(path)
    arch = reference_arch(state)
    net = MotionBEVNet(arch)
    net.load_state_dict(state, strict=True)
    return net.eval(), arch
