"""Model files: TorchScript with the model's configuration embedded.

A model file is ``torch.jit.script`` of the (BatchNorm-folded, eval-mode) network, saved with
``_extra_files={"motionbev.json": ...}``::

    {"format": 1, "arch": ArchConfig dict, "config": MotionBEVConfig dict, "provenance": {...},
     "threshold": 0.5}

``threshold`` (optional; 0.5, the argmax, when absent) is the moving probability above which a
point is labelled moving, for example chosen on validation data (:func:`set_threshold`).

It runs with only torch installed: ``torch.jit.load(path)(feat, motion, index, batch, 1)``.
Loading checks the embedded config against the runtime config (``check_compatible``).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from motionbev_core import __version__
from motionbev_core.config import MotionBEVConfig, from_dict
from motionbev_core.errors import ConfigError, ModelConfigError
from motionbev_core.model.arch import ArchConfig
from motionbev_core.model.checkpoint import REFERENCE_COMMIT, network_from_checkpoint
from motionbev_core.model.fold import fold_batchnorm
from motionbev_core.model.network import MotionBEVNet

FORMAT = 1
EXTRA_FILE = "motionbev.json"
FLOAT_TOL = 1e-6
ARGMAX_THRESHOLD = 0.5


@dataclass
class LoadedModel:
    module: torch.jit.ScriptModule
    arch: ArchConfig
    cfg: MotionBEVConfig        # the configuration the model was trained with
    provenance: dict[str, Any]
    path: Path
    device: str
    threshold: float = ARGMAX_THRESHOLD   # the file's moving-probability threshold


def config_for_arch(arch: ArchConfig, base: MotionBEVConfig) -> MotionBEVConfig:
    """``base`` with the grid sizes and ``circular`` the architecture fixes."""
    rho, phi, z = arch.grid_size
    cfg = base.with_overrides(grid={"rho_bins": rho, "phi_bins": phi, "z_bins": z,
                                    "circular": arch.circular})
    if cfg.motion.channels != arch.motion_channels:
        raise ModelConfigError(
            f"architecture {arch.name!r} takes {arch.motion_channels} motion channel(s) but "
            f"motion.mode={cfg.motion.mode!r} with n_last={cfg.motion.n_last}, "
            f"n_prev={cfg.motion.n_prev} gives {cfg.motion.channels}")
    return cfg


def _check_consistent(arch: ArchConfig, cfg: MotionBEVConfig, what: str) -> None:
    problems = []
    if cfg.grid.size != arch.grid_size:
        problems.append(f"grid size {cfg.grid.size} != arch.grid_size {arch.grid_size}")
    if cfg.grid.circular != arch.circular:
        problems.append(f"grid.circular={cfg.grid.circular} != arch.circular={arch.circular}")
    if cfg.motion.channels != arch.motion_channels:
        problems.append(f"motion channels {cfg.motion.channels} != "
                        f"arch.motion_channels {arch.motion_channels}")
    if problems:
        raise ModelConfigError(f"{what}: config and architecture disagree: " + "; ".join(problems))


def export_model(net: nn.Module, arch: ArchConfig, cfg: MotionBEVConfig, path: str | Path,
                 provenance: dict[str, Any], fold_bn: bool = True,
                 threshold: float = ARGMAX_THRESHOLD) -> Path:
    """Script ``net`` (an eval-mode copy, BatchNorms folded unless ``fold_bn`` is False) and
    save it with its config and moving-probability threshold to ``path``; returns the path."""
    path = Path(path)
    _check_consistent(arch, cfg, f"cannot export {path}")
    try:
        meta = json.dumps({"format": FORMAT, "arch": arch.to_dict(), "config": cfg.to_dict(),
                           "provenance": provenance, "threshold": threshold}, indent=1,
                          sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ModelConfigError(f"cannot export {path}: provenance is not JSON-serialisable "
                               f"({exc})") from None
    model = fold_batchnorm(net) if fold_bn else net
    scripted = torch.jit.script(model.eval())
    path.parent.mkdir(parents=True, exist_ok=True)
    scripted.save(str(path), _extra_files={EXTRA_FILE: meta})
    return path


def resolve_device(device: str) -> str:
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise ModelConfigError("model.device='cuda' but CUDA is not available "
                               "(use 'cpu' or 'auto')")
    if device not in ("cpu", "cuda"):
        raise ModelConfigError(f"model.device must be 'cpu', 'cuda' or 'auto', got {device!r}")
    return device


def native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX), not by emulation."""
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def resolve_precision(precision: str, device: str, whole_forward: bool = False,
                      source: str = "the model file") -> str:
    """``model.precision`` on a resolved ``device``: auto is bfloat16 on a CPU with native
    bf16 and float32 elsewhere (CUDA included); float32 and bfloat16 stay as they are.

    ``whole_forward``: the network runs the file's whole forward (on CUDA, or a file without
    ``column_logits``), which fails under bfloat16 autocast: auto is then float32 and an
    explicit bfloat16 is refused."""
    if precision == "auto":
        bf16 = device == "cpu" and not whole_forward and native_bf16()
        return "bfloat16" if bf16 else "float32"
    if precision == "bfloat16" and whole_forward:
        raise ModelConfigError(
            f"model.precision 'bfloat16' needs the staged network on a CPU; {source} on "
            f"{device} runs its whole forward (use float32 or auto; a file without "
            f"column_logits is re-scripted by motionbev upgrade-model)")
    return precision


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _load(path: Path, device: str) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    if not path.is_file():
        raise ModelConfigError(f"model file {path} not found")
    extra = {EXTRA_FILE: ""}
    try:
        module = torch.jit.load(str(path), map_location=device, _extra_files=extra)
    except Exception as exc:  # torch raises RuntimeError / ValueError / pickle errors
        raise ModelConfigError(f"model file {path} is not a readable TorchScript model: "
                               f"{_first_line(exc)}") from None
    raw = extra[EXTRA_FILE]
    if not raw:
        raise ModelConfigError(f"model file {path} has no embedded {EXTRA_FILE} "
                               "(not a motionbev model file)")
    try:
        meta = json.loads(raw)
    except ValueError as exc:
        raise ModelConfigError(f"model file {path}: embedded {EXTRA_FILE} is not valid JSON "
                               f"({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise ModelConfigError(f"model file {path}: unsupported format {found!r} "
                               f"(this version reads format {FORMAT})")
    return module, meta


def load_model(path: str | Path, runtime: MotionBEVConfig | None = None,
               device: str = "cpu") -> LoadedModel:
    """Load a model file onto ``device`` ('cpu' | 'cuda' | 'auto'); when ``runtime`` is given,
    check it against the model's config (ModelConfigError naming every mismatch)."""
    path = Path(path)
    dev = resolve_device(device)
    module, meta = _load(path, dev)
    try:
        arch = ArchConfig.from_dict(meta["arch"])
        cfg = from_dict(meta["config"])
    except (KeyError, ConfigError) as exc:
        raise ModelConfigError(f"model file {path}: bad embedded config ({exc})") from None
    _check_consistent(arch, cfg, f"model file {path}")
    if runtime is not None:
        check_compatible(cfg, arch, runtime, source=f"model file {path.name}")
    threshold = meta.get("threshold", ARGMAX_THRESHOLD)
    if not isinstance(threshold, (int, float)) or not 0.0 < threshold < 1.0:
        raise ModelConfigError(f"model file {path}: embedded threshold {threshold!r} must lie "
                               "strictly between 0 and 1")
    module.eval()
    return LoadedModel(module, arch, cfg, dict(meta.get("provenance", {})), path, dev,
                       float(threshold))


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(float(a), float(b), rel_tol=0.0, abs_tol=FLOAT_TOL)
    return a == b


MOTION_FIELDS = ("mode", "n_last", "n_prev", "feature_grid", "min_height", "max_height",
                 "ratio", "occlusion")


def with_model_geometry(runtime: MotionBEVConfig, model_cfg: MotionBEVConfig) -> MotionBEVConfig:
    """``runtime`` on the model's grid and motion-image geometry: the grid belongs to the model.

    A sensor preset brings sensor facts only; points outside the model's grid are labelled
    unknown (255) and go to the static output while ``static_includes_out_of_range`` is on.
    """
    return runtime.with_overrides(grid=model_cfg.grid.model_dump(),
                                  motion={"image": model_cfg.motion.image.model_dump()})


def geometry_changes(runtime: MotionBEVConfig, model_cfg: MotionBEVConfig) -> list[str]:
    """The grid / motion-image fields where ``runtime`` asked for other values than the model's
    (``grid.rho_min=1.0 -> 1.85``); they are replaced by :func:`with_model_geometry`."""
    pairs = [(f"grid.{k}", v, getattr(model_cfg.grid, k)) for k, v in runtime.grid.bounds.items()]
    pairs.append(("grid.circular", runtime.grid.circular, model_cfg.grid.circular))
    pairs += [(f"motion.image.{k}", v, getattr(model_cfg.motion.image, k))
              for k, v in runtime.motion.image.model_dump().items()]
    return [f"{name}={asked!r} -> {used!r}" for name, asked, used in pairs
            if not _same(asked, used)]


def check_compatible(model_cfg: MotionBEVConfig, arch: ArchConfig, runtime: MotionBEVConfig,
                     source: str = "the model") -> None:
    """Raise ModelConfigError naming every field where ``runtime`` cannot run this model.

    The motion window and its thresholds must equal the model's. The grid (bounds, sizes,
    ``circular``, ``mask_out_of_grid``) and the motion-image geometry follow the model and are
    not compared (:func:`with_model_geometry`).
    """
    pairs: list[tuple[str, Any, Any]] = []
    for key in MOTION_FIELDS:
        pairs.append((f"motion.{key}", getattr(model_cfg.motion, key),
                      getattr(runtime.motion, key)))
    pairs.append(("motion channels", arch.motion_channels, runtime.motion.channels))
    bad = [f"{name}={mine!r} but the runtime config has {theirs!r}"
           for name, mine, theirs in pairs if not _same(mine, theirs)]
    if bad:
        raise ModelConfigError(f"{source} was trained for " + "; for ".join(bad))


def export_folded_weights(state: dict[str, torch.Tensor], like: LoadedModel,
                          out_path: str | Path, provenance: dict[str, Any]) -> Path:
    """Script the weights ``state`` of a model file's (BatchNorm-folded) network with this
    version's network code, with ``like``'s architecture, config and threshold."""
    net = fold_batchnorm(MotionBEVNet(like.arch))   # the structure of an exported file
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        raise ModelConfigError(f"model file {like.path}: its weights do not fit architecture "
                               f"{like.arch.name!r} ({_first_line(exc)})") from None
    return export_model(net.eval(), like.arch, like.cfg, out_path, provenance, fold_bn=False,
                        threshold=like.threshold)


def rescript_model(path: str | Path, out_path: str | Path) -> Path:
    """Re-script a model file with this version's network code: the same weights, config and
    provenance (plus ``rescripted_by``), and the methods this version adds (``point_features`` /
    ``column_logits``, which let a pipeline run the PointNet before the motion channels are
    done)."""
    loaded = load_model(path)
    provenance = {**loaded.provenance, "rescripted_by": f"motionbev_core {__version__}"}
    return export_folded_weights(loaded.module.state_dict(), loaded, out_path, provenance)


def set_threshold(path: str | Path, out_path: str | Path, threshold: float,
                  note: str) -> Path:
    """Write ``path`` to ``out_path`` (may be the same) with its moving-probability threshold
    set (the network, config and provenance unchanged; ``note`` says how it was chosen, kept in
    the provenance as ``threshold_note``)."""
    if not 0.0 < threshold < 1.0:
        raise ModelConfigError(f"threshold {threshold!r} must lie strictly between 0 and 1")
    module, meta = _load(Path(path), "cpu")
    meta = {**meta, "threshold": float(threshold),
            "provenance": {**meta.get("provenance", {}), "threshold_note": note}}
    module.save(str(out_path), _extra_files={EXTRA_FILE: json.dumps(meta, indent=1,
                                                                     sort_keys=True)})
    return Path(out_path)


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def import_checkpoint_to_model(authors_pt: str | Path, out_path: str | Path,
                               cfg: MotionBEVConfig) -> Path:
    """Import the authors' state_dict (SemanticKITTI model) and write our model file."""
    authors_pt = Path(authors_pt)
    net, arch = network_from_checkpoint(authors_pt)
    model_cfg = config_for_arch(arch, cfg)
    provenance = {
        "source": "authors' checkpoint (xieKKKi/MotionBEV)",
        "checkpoint": authors_pt.name,
        "checkpoint_sha256": sha256_of(authors_pt),
        "reference_commit": REFERENCE_COMMIT,
        "converter": f"motionbev_core {__version__} import_checkpoint_to_model",
    }
    return export_model(net, arch, model_cfg, out_path, provenance)
