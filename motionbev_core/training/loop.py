"""``motionbev train CONFIG.yaml``: the training loop, validation, checkpoints and export.

One process on CPU or GPU, or K processes under ``torchrun --nproc_per_node K`` (DDP; only rank
0 writes files and shows progress). Each epoch: shuffled, augmented scans in batches; SGD with
linear warm-up then per-epoch exponential decay; validation moving IoU per point (MosConfusion,
semantic-kitti-api convention) on the val sequences; ``last.pt`` every epoch, ``best.pt`` on a
new best IoU (without val sequences the latest epoch counts as best). At the end the best
weights are exported as a TorchScript model file with provenance.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from torch.utils.data import DataLoader, DistributedSampler, Subset

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import ConfigError, TrainingError
from motionbev_core.evaluate import MosConfusion
from motionbev_core.model.arch import ArchConfig
from motionbev_core.model.modelfile import export_model, load_model
from motionbev_core.model.network import MotionBEVNet
from motionbev_core.scan import LABEL_UNKNOWN
from motionbev_core.training.averaging import WeightAverage
from motionbev_core.training.bnstats import recalibrate_batchnorm
from motionbev_core.training.checkpoint import (
    TrainState,
    git_commit,
    load_checkpoint,
    save_checkpoint,
)
from motionbev_core.training.config import OptimConfig, TrainConfig, load_train_config
from motionbev_core.training.data import Batch, MosDataset, SequenceSet, collate, prepare_sequences
from motionbev_core.training.distributed import DistContext, init_distributed
from motionbev_core.training.logbook import Logbook, MetricsRow
from motionbev_core.training.losses import LossParts, MosLoss
from motionbev_core.training.targets import inverse_sqrt_weights
from motionbev_core.training.unfold import check_compatible, is_checkpoint, load_model_file_weights

log = logging.getLogger("motionbev.train")

# training batches whose statistics unfold the BatchNorms of an ``init_from`` model file
INIT_BATCHES = 50


@dataclass
class TrainSummary:
    output_dir: Path
    model_path: Path | None      # the exported model file (rank 0 only)
    best_val_iou: float | None
    best_epoch: int | None
    epochs: int                  # epochs completed in total (resumed runs included)
    iterations: int
    train_time_s: float          # training time in total (resumed runs included)
    metrics_csv: Path
    curve_png: Path
    last_checkpoint: Path
    class_weights: list[float]


class StopSwitch(Protocol):
    """Asks a run to end after its current step, as ``stop_after_s`` does (the CLI's
    :class:`~motionbev_core.cli.signals.StopRequest`: Ctrl-C while the epochs run)."""

    def __call__(self) -> bool: ...
    def armed(self) -> AbstractContextManager[None]: ...


class NeverStop:
    """The :class:`StopSwitch` of a run that only ``stop_after_s`` ends."""

    def __call__(self) -> bool:
        return False

    def armed(self) -> AbstractContextManager[None]:
        return nullcontext()


def train(config_path: Path, resume: bool = False, progress: bool = True,
          stop: StopSwitch | None = None) -> TrainSummary:
    """Train as a YAML training config says (see ``training.config.TrainConfig``)."""
    cfg = load_train_config(config_path)
    return run_training(cfg, resume=resume, progress=progress, config_path=Path(config_path),
                        stop=stop)


def lr_at(optim: OptimConfig, iteration: int, epoch: int) -> float:
    """Learning rate of optimiser step ``iteration`` (0-based) in ``epoch`` (0-based)."""
    warm = min(1.0, (iteration + 1) / optim.warmup_iterations) if optim.warmup_iterations else 1.0
    return optim.lr * warm * optim.gamma ** epoch


def build_network(arch: ArchConfig, seed: int) -> MotionBEVNet:
    torch.manual_seed(seed)
    return MotionBEVNet(arch)


def forward_loss(net: torch.nn.Module, loss_fn: MosLoss, batch: Batch) -> LossParts:
    """Loss of a batch, on one logit row per occupied voxel."""
    logits = net(batch.features, batch.motion, batch.index, batch.batch_index, batch.batch_size)
    return loss_fn(logits[batch.representative], batch.target, batch.weight)


@torch.no_grad()
def validate(net: torch.nn.Module, loader: DataLoader, device: torch.device,
             ctx: DistContext) -> float:
    """Moving IoU per point over the validation scans (this rank's share, summed over ranks);
    points outside the grid are predicted unknown, as the pipeline does."""
    confusion = MosConfusion()
    net.eval()
    for batch in loader:
        b = batch.to(device)
        pred = net(b.features, b.motion, b.index, b.batch_index, b.batch_size).argmax(dim=1)
        pred = pred.to(torch.uint8).cpu().numpy()
        sample_of = batch.batch_index.numpy()
        for k, sample in enumerate(batch.samples):
            full = np.full(len(sample.labels), LABEL_UNKNOWN, dtype=np.uint8)
            full[sample.keep] = pred[sample_of == k]
            confusion.add(sample.labels, full, sample.xyz)
    net.train()
    confusion.counts = ctx.sum(confusion.counts)
    return confusion.result().iou_moving


def _progress(enabled: bool) -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), TextColumn("{task.fields[info]}"),
                    disable=not enabled)


@contextmanager
def _distributed(device: str) -> Iterator[DistContext]:
    ctx = init_distributed(device)
    try:
        yield ctx
    finally:
        ctx.close()


def _prepare(cfg: TrainConfig, runtime: MotionBEVConfig, ctx: DistContext,
             bar: Progress) -> tuple[list[SequenceSet], list[SequenceSet]]:
    from motionbev_core.io.semantickitti import KittiSequence

    dirs = [*cfg.data.train, *cfg.data.val]
    total = sum(len(KittiSequence(d)) for d in dirs)
    task = bar.add_task("motion features", total=total, info="")
    sets = prepare_sequences(dirs, runtime, cfg.data.cache_dir, ctx.rank, ctx.world_size,
                             ctx.barrier, on_frame=lambda: bar.advance(task))
    bar.remove_task(task)
    return sets[:len(cfg.data.train)], sets[len(cfg.data.train):]


def _loader(dataset: torch.utils.data.Dataset, cfg: TrainConfig,
            sampler: DistributedSampler | None = None) -> DataLoader:
    return DataLoader(dataset, batch_size=cfg.batch_size, sampler=sampler, collate_fn=collate,
                      num_workers=cfg.data.num_workers, shuffle=False)


def run_training(cfg: TrainConfig, resume: bool = False, progress: bool = True,
                 config_path: Path | None = None, stop: StopSwitch | None = None) -> TrainSummary:
    """Train from a validated TrainConfig; see the module docstring."""
    torch.set_num_threads(cfg.num_threads)
    with _distributed(cfg.device) as ctx:
        return _Run(cfg, ctx, resume, progress and ctx.is_main, config_path,
                    stop or NeverStop()).run()


class _Run:
    """One training run (a process of it, under DDP)."""

    def __init__(self, cfg: TrainConfig, ctx: DistContext, resume: bool, progress: bool,
                 config_path: Path | None, stop: StopSwitch) -> None:
        self.cfg, self.ctx, self.resume, self.progress = cfg, ctx, resume, progress
        self.config_path, self.stop = config_path, stop
        self.runtime = cfg.runtime_config()
        self.arch = cfg.arch_config()
        self.out = cfg.output_dir
        self.last_path, self.best_path = self.out / "last.pt", self.out / "best.pt"
        self.logbook = Logbook(self.out / "metrics.csv", self.out / "learning_curve.png")
        self.compat = {"arch": self.arch.to_dict(), "runtime": self.runtime.to_dict()}
        self.bar = _progress(progress)
        if cfg.sync_batchnorm and ctx.distributed and ctx.device.type != "cuda":
            raise ConfigError("sync_batchnorm needs CUDA devices; turn it off for CPU training")
        if not resume and self.last_path.exists():
            raise ConfigError(f"{self.out} already holds a training run (last.pt); "
                              "resume it or choose another output_dir")

    def run(self) -> TrainSummary:
        cfg, ctx = self.cfg, self.ctx
        if ctx.is_main:
            self.out.mkdir(parents=True, exist_ok=True)
        with self.bar as bar:
            train_sets, val_sets = _prepare(cfg, self.runtime, ctx, bar)
            counts = np.sum([s.class_counts for s in train_sets], axis=0)
            weights = inverse_sqrt_weights(counts)
            self._say(f"training voxels: {counts[0]} static, {counts[1]} moving; "
                      f"class weights {', '.join(f'{w:.3f}' for w in weights)}")
            net = build_network(self.arch, cfg.seed)
            if ctx.distributed and cfg.sync_batchnorm:
                net = torch.nn.SyncBatchNorm.convert_sync_batchnorm(net)
            net = net.to(ctx.device)
            opt = torch.optim.SGD(net.parameters(), lr=cfg.optim.lr, momentum=cfg.optim.momentum,
                                  weight_decay=cfg.optim.weight_decay)
            state = TrainState()
            ckpt = None
            if self.resume:
                ckpt = load_checkpoint(self.last_path, self.compat)
                net.load_state_dict(ckpt["model"])
                opt.load_state_dict(ckpt["optimizer"])
                state = ckpt["state"]
                self._say(f"resuming after epoch {state.epoch} (iteration {state.iteration})")
            elif cfg.init_from is not None:
                self._init_weights(net, [f for s in train_sets for f in s.frames])
            average = None
            if cfg.weight_averaging_from_epoch is not None:
                average = WeightAverage(net, cfg.weight_averaging_from_epoch,
                                        cfg.weight_averaging_every)
                if ckpt is not None and ckpt.get("averaged") is not None:
                    average.load_state_dict(ckpt["averaged"])
            model = self._wrap(net)
            class_w = None if cfg.loss.class_weights == "none" else torch.from_numpy(weights)
            loss_fn = MosLoss(class_w, cfg.loss.ce_weight, cfg.loss.lovasz_weight).to(ctx.device)
            train_frames = [f for s in train_sets for f in s.frames]
            val_frames = [f for s in val_sets for f in s.frames]
            with self.stop.armed():
                self._epochs(model, net, opt, loss_fn, state, train_frames, val_frames, bar,
                             average)
        model_path = self._export(state, train_sets, val_sets, weights) if ctx.is_main else None
        return TrainSummary(self.out, model_path, state.best_iou, state.best_epoch, state.epoch,
                            state.iteration, state.elapsed_s, self.logbook.csv_path,
                            self.logbook.png_path, self.last_path, weights.tolist())

    def _say(self, text: str) -> None:
        """A status line: on the progress console when it is shown, else to the log (INFO)."""
        if not self.ctx.is_main:
            return
        if self.progress:
            self.bar.console.print(text)
        else:
            log.info(text)

    def _wrap(self, net: MotionBEVNet) -> torch.nn.Module:
        if not self.ctx.distributed:
            return net
        ids = [self.ctx.device.index] if self.ctx.device.type == "cuda" else None
        return torch.nn.parallel.DistributedDataParallel(net, device_ids=ids)

    def _epochs(self, model: torch.nn.Module, net: MotionBEVNet, opt: torch.optim.Optimizer,
                loss_fn: MosLoss, state: TrainState, train_frames: list, val_frames: list,
                bar: Progress, average: WeightAverage | None) -> None:
        cfg, ctx = self.cfg, self.ctx
        dataset = MosDataset(train_frames, self.runtime, cfg.augment, cfg.seed,
                             cfg.loss.group_weights, cfg.loss.standing_weights)
        sampler: DistributedSampler = DistributedSampler(
            dataset, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=True, seed=cfg.seed,
            drop_last=False)
        loader = _loader(dataset, cfg, sampler)
        val_loader = _loader(Subset(MosDataset(val_frames, self.runtime),
                                    range(ctx.rank, len(val_frames), ctx.world_size)), cfg)
        torch.manual_seed(cfg.seed + 1 + ctx.rank)  # dropout / DropBlock differ per rank
        model.train()
        for epoch in range(state.epoch, cfg.epochs):
            start = time.perf_counter()
            if state.epoch and self._out_of_time(state, start):  # resumed past stop_after_s
                self._say(f"not starting epoch {epoch + 1}: trained {state.elapsed_s:.0f} s")
                break
            dataset.set_epoch(epoch)
            if cfg.data.frames_per_epoch is not None:
                loader, sampler = self._epoch_subset(dataset, epoch)
            sampler.set_epoch(epoch)
            task = bar.add_task(f"epoch {epoch + 1}/{cfg.epochs}", total=len(loader), info="")
            epoch_sum, window = np.zeros(4), np.zeros(4)   # loss, ce, lovasz, count
            for batch in loader:
                lr = lr_at(cfg.optim, state.iteration, epoch)
                for group in opt.param_groups:
                    group["lr"] = lr
                parts = forward_loss(model, loss_fn, batch.to(ctx.device))
                if not torch.isfinite(parts.total):
                    raise TrainingError(f"loss is {parts.total.item()} at iteration "
                                             f"{state.iteration} (epoch {epoch}); lower optim.lr")
                opt.zero_grad(set_to_none=True)
                parts.total.backward()
                opt.step()
                state.iteration += 1
                if average is not None:
                    average.step(net, epoch, state.iteration)
                values = np.array([parts.total.item(), parts.ce.item(), parts.lovasz.item(), 1])
                epoch_sum += values
                window += values
                bar.update(task, advance=1, info=f"loss {values[0]:.4f} lr {lr:.2e}")
                if state.iteration % cfg.log_every == 0:
                    self._log("train", epoch + 1, state, window, lr, None, start)
                    window[:] = 0
                if self._out_of_time(state, start):
                    break
            bar.remove_task(task)
            # what this epoch validates and may keep as best: the average once it has weights
            scored = average.module if average is not None and average.count else net
            if cfg.bn_recalibration_batches:
                recalibrate_batchnorm(
                    scored, self._sample_batches(dataset, cfg.bn_recalibration_batches, epoch, 1),
                    ctx.device)
            val_iou = validate(scored, val_loader, ctx.device, ctx) if val_frames else None
            state.epoch = epoch + 1
            state.elapsed_s += time.perf_counter() - start
            self._end_epoch(net, scored, opt, state, ctx.sum(epoch_sum), val_iou, lr,
                            None if average is None else average.state_dict())
            if self._out_of_time(state, time.perf_counter()):
                why = "asked to stop" if self.stop() else "stop_after_s"
                self._say(f"stopping after {state.elapsed_s:.0f} s ({why})")
                break

    def _init_weights(self, net: MotionBEVNet, train_frames: list) -> None:
        """``init_from``: a training checkpoint of the same architecture and runtime, or a model
        file (``training.unfold``: BatchNorms unfolded on training batches, fewer motion
        channels allowed)."""
        cfg = self.cfg
        assert cfg.init_from is not None
        if is_checkpoint(cfg.init_from):
            net.load_state_dict(load_checkpoint(cfg.init_from,
                                                {"arch": self.compat["arch"]})["model"])
        else:
            loaded = load_model(cfg.init_from)
            check_compatible(loaded, self.arch, self.runtime)
            dataset = MosDataset(train_frames, self.runtime, cfg.augment, cfg.seed)
            count = load_model_file_weights(net, loaded,
                                            self._sample_batches(dataset, INIT_BATCHES, 0, 2),
                                            self.ctx.device)
            self._say(f"{count} BatchNorms of the model file unfolded")
        self._say(f"starting from the weights of {cfg.init_from}")

    def _sample_batches(self, dataset: MosDataset, batches: int, *draw: int) -> DataLoader:
        """``batches`` batches of training scans (augmented as in training), drawn with the
        seed ``(seed, *draw)``; every rank draws the same (BatchNorm statistics are not
        synchronised, so each computes the whole average)."""
        cfg = self.cfg
        n = min(len(dataset), batches * cfg.batch_size)
        picks = np.random.default_rng([cfg.seed, *draw]).choice(len(dataset), n, replace=False)
        return _loader(Subset(dataset, picks.tolist()), cfg)

    def _out_of_time(self, state: TrainState, start: float) -> bool:
        """Whether the training time (this epoch's so far included) passed ``stop_after_s``, or
        ``stop`` asks to end; rank 0 decides for all ranks."""
        limit = self.cfg.stop_after_s
        over = float(self.stop() or limit is not None
                     and state.elapsed_s + time.perf_counter() - start > limit)
        return bool(self.ctx.sum(np.array([over if self.ctx.is_main else 0.0]))[0] > 0)

    def _epoch_subset(self, dataset: MosDataset, epoch: int
                      ) -> tuple[DataLoader, DistributedSampler]:
        """A loader over ``frames_per_epoch`` scans drawn for ``epoch`` (same on every rank)."""
        cfg, ctx = self.cfg, self.ctx
        pick = np.random.default_rng([cfg.seed, 99, epoch]).permutation(len(dataset))
        subset = Subset(dataset, pick[:cfg.data.frames_per_epoch].tolist())
        sampler: DistributedSampler = DistributedSampler(
            subset, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=True, seed=cfg.seed,
            drop_last=False)
        return _loader(subset, cfg, sampler), sampler

    def _log(self, kind: str, epoch: int, state: TrainState, sums: np.ndarray, lr: float,
             val_iou: float | None, start: float) -> None:
        if not self.ctx.is_main or sums[3] == 0:
            return
        loss, ce, lovasz = sums[:3] / sums[3]
        elapsed = state.elapsed_s + (time.perf_counter() - start if kind == "train" else 0.0)
        self.logbook.append(MetricsRow(kind, epoch, state.iteration, float(loss), float(ce),
                                       float(lovasz), lr, val_iou, round(elapsed, 3)))

    def _end_epoch(self, net: MotionBEVNet, scored: torch.nn.Module, opt: torch.optim.Optimizer,
                   state: TrainState, epoch_sum: np.ndarray, val_iou: float | None, lr: float,
                   averaged: dict | None) -> None:
        """Keep ``scored`` (the network or its weight average) as best.pt when ``val_iou``
        improved; write last.pt (the network, its optimiser and the average) for resume."""
        improved = (val_iou is None or state.best_epoch is None
                    or _score(val_iou) > _score(state.best_iou))
        if improved:
            state.best_iou, state.best_epoch = val_iou, state.epoch
        if not self.ctx.is_main:
            return
        if improved:
            save_checkpoint(self.best_path, scored, None, state, self.compat)
        save_checkpoint(self.last_path, net, opt, state, self.compat, averaged)
        self._log("epoch", state.epoch, state, epoch_sum, lr, val_iou, 0.0)
        self.logbook.plot()
        iou = "n/a" if val_iou is None else f"{100 * val_iou:.2f}"
        self._say(f"epoch {state.epoch}: loss {epoch_sum[0] / max(epoch_sum[3], 1):.4f}, "
                  f"val moving IoU {iou}%")

    def _export(self, state: TrainState, train_sets: list[SequenceSet],
                val_sets: list[SequenceSet], weights: np.ndarray) -> Path:
        best = load_checkpoint(self.best_path, self.compat)
        net = MotionBEVNet(self.arch)
        net.load_state_dict(best["model"])
        net.eval()
        cfg = self.cfg
        provenance = {
            "config": cfg.model_dump(mode="json"),
            "config_path": None if self.config_path is None else str(self.config_path.resolve()),
            "train_sequences": [str(s.seq_dir) for s in train_sets],
            "val_sequences": [str(s.seq_dir) for s in val_sets],
            "train_frames": sum(len(s.frames) for s in train_sets),
            "val_frames": sum(len(s.frames) for s in val_sets),
            "nonfinite_points_dropped": sum(s.nonfinite_points for s in train_sets + val_sets),
            "class_weights": weights.tolist(),
            "seed": cfg.seed,
            "git_commit": git_commit(),
            "epochs": state.epoch,
            "iterations": state.iteration,
            "best_epoch": state.best_epoch,
            "best_val_iou": _finite_or_none(state.best_iou),
            "training_time_s": round(state.elapsed_s, 1),
            "world_size": self.ctx.world_size,
            "device": str(self.ctx.device),
            "torch": torch.__version__,
            "command": " ".join(sys.argv),
        }
        path = self.out / cfg.export_name
        export_model(net, self.arch, self.runtime, path, provenance)
        return path


def _finite_or_none(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _score(iou: float | None) -> float:
    """Validation IoU for comparisons: -inf when undefined (no moving point in GT or output)."""
    value = _finite_or_none(iou)
    return -math.inf if value is None else value
