"""Segmenter: the one pipeline object behind the node, the bag tool and the KITTI tool.

``push(scan)`` returns 0 or 1 results (delayed mode: the scan N-1 frames back; no-delay:
this scan), ``flush()`` the rest at the end of a sequence. Every input point is labelled:
0 static, 1 moving, 255 unknown (non-finite, or outside the grid when the model masks it).
What labels the points is a :class:`Predictor`: the TorchScript network by default, or the
geometric baseline (``baseline.BaselinePredictor``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import ModelConfigError, PoseError
from motionbev_core.evidence import EvidenceGate
from motionbev_core.evidence import warm_up as warm_up_gate
from motionbev_core.grid import PolarGrid, PolarProjection, clean_intensity
from motionbev_core.model.columns import column_max, max_into, occupied_columns, point_margins
from motionbev_core.model.columns import warm_up as warm_up_columns
from motionbev_core.model.modelfile import (
    LoadedModel,
    geometry_changes,
    load_model,
    resolve_precision,
    with_model_geometry,
)
from motionbev_core.model.network import POINT_CHUNK
from motionbev_core.motion import MotionOutput, MotionWindow, time_jump
from motionbev_core.motion_kernels import warm_up as warm_up_motion
from motionbev_core.scan import LABEL_UNKNOWN, Result, Scan, check_pose, rows_of

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
# The defaults (weights/README.md): motionbev-rt trained on simulator v2 without intensity;
# the round-1 lite files ship beside them for comparison (``--model`` / ``model_path``).
BUNDLED_MODELS = {"delayed": "motionbev-rt-delayed.pt", "no_delay": "motionbev-rt-no-delay.pt",
                  "causal": "motionbev-rt-causal.pt"}

# the synthetic stream of Segmenter.warmup: points a beam (a 10 Hz spinning sensor's columns),
# beams where the preset does not say, and its stamp spacing
WARMUP_COLUMNS, WARMUP_BEAMS, WARMUP_PERIOD_NS = 2048, 64, 100_000_000


def bundled_model_path(mode: str) -> Path:
    """The bundled default model for a motion mode; ModelConfigError when it is not installed."""
    path = WEIGHTS_DIR / BUNDLED_MODELS[mode]
    if not path.is_file():
        raise ModelConfigError(f"no bundled model for mode={mode!r} at {path}; pass a model path")
    return path


class Predictor(Protocol):
    """Labels the in-grid points of one scan from their grid projection and motion channels."""

    cfg: MotionBEVConfig  # the effective config (grid resolution as the predictor needs it)
    name: str
    device: str

    def predict(self, proj: PolarProjection,
                channels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(label uint8 [M] 0/1, moving probability float32 [M]) for the M in-grid points of
        ``proj`` (``proj.xyz``: their coordinates)."""
        ...


@runtime_checkable
class StagedPredictor(Predictor, Protocol):
    """A predictor with a stage that needs no motion channels: :meth:`encode` runs it when a
    scan arrives (in :meth:`Segmenter.prepare`, the first half of a pipeline), and
    :meth:`predict_encoded` finishes once the scan's channels are complete."""

    def encode(self, proj: PolarProjection) -> Any:
        """The motion-free stage of ``proj``'s in-grid points (None: nothing to stage)."""
        ...

    def predict_encoded(self, proj: PolarProjection, channels: np.ndarray,
                        encoded: Any) -> tuple[np.ndarray, np.ndarray]:
        """``predict`` from the output of :meth:`encode` on the same ``proj``."""
        ...


@dataclass
class EncodedScan:
    """The motion-free part of a scan's network input (:meth:`NetworkPredictor.encode`)."""

    columns: np.ndarray    # int64 [U]: the occupied BEV columns (i_rho * phi_bins + i_phi)
    inverse: np.ndarray    # int64 [M]: each in-grid point's position in ``columns``
    pooled: np.ndarray     # float32 [U, D]: column max of the model's point features


class NetworkPredictor:
    """The TorchScript model file, on the configured device and thread count.

    On CPU, with a file that exports ``point_features`` / ``column_logits`` (every file this
    version writes; ``motionbev upgrade-model`` re-scripts older ones), a staged predictor: the
    PointNet and its column max run in :meth:`encode` when a scan arrives, the column max of the
    motion channels, the dense network and the per-point logits in :meth:`predict_encoded`, and
    the per-point scatter and gather are compiled loops (``model.columns``). Otherwise the
    whole forward runs at the end. Both give the same labels and probabilities.
    """

    def __init__(self, cfg: MotionBEVConfig, model_path: str | Path | None = None) -> None:
        path = model_path or cfg.model.path or bundled_model_path(cfg.motion.mode)
        torch.set_num_threads(cfg.model.num_threads)
        self.model: LoadedModel = load_model(path, runtime=cfg, device=cfg.model.device)
        self.geometry_changes = geometry_changes(cfg, self.model.cfg)
        self.device = self.model.device
        self.name = self.model.arch.name
        self._dev = torch.device(self.device)
        self._staged = self.device == "cpu" and hasattr(self.model.module, "column_logits")
        precision = resolve_precision(cfg.model.precision, self.device,
                                      whole_forward=not self._staged, source=str(path))
        # the effective config: the model's geometry, the precision in use (auto resolved)
        self.cfg = with_model_geometry(cfg, self.model.cfg).with_overrides(
            model={"precision": precision})
        self._bf16 = precision == "bfloat16"
        self.threshold = self.model.threshold if cfg.model.threshold is None \
            else cfg.model.threshold
        # moving iff sigmoid(margin) > threshold, i.e. margin > logit(threshold)
        self._margin_cut = math.log(self.threshold / (1.0 - self.threshold))
        rho, phi, _ = self.model.arch.grid_size
        self._cells = rho * phi
        self._point_dim = self.model.arch.pointnet_dims[-1]
        if self._staged:
            warm_up_columns()

    def predict(self, proj: PolarProjection,
                channels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.predict_encoded(proj, channels, self.encode(proj))

    def encode(self, proj: PolarProjection) -> EncodedScan | None:
        """The PointNet and its column max; None when the predictor is not staged."""
        if not self._staged:
            return None
        columns, inverse = occupied_columns(proj.cell_key, self._cells)
        features = torch.from_numpy(proj.features)
        pooled = np.full((len(columns), self._point_dim), -np.inf, dtype=np.float32)
        with torch.inference_mode(), self._precision():   # in chunks that stay in cache
            for start in range(0, len(features), POINT_CHUNK):   # (and in malloc's pool)
                part = self.model.module.point_features(features[start:start + POINT_CHUNK])
                max_into(pooled, part.float().numpy(), inverse[start:start + POINT_CHUNK])
        return EncodedScan(columns, inverse, pooled)

    def predict_encoded(self, proj: PolarProjection, channels: np.ndarray,
                        encoded: EncodedScan | None) -> tuple[np.ndarray, np.ndarray]:
        with torch.inference_mode(), self._precision():
            if encoded is None:
                margin = self._forward_margin(proj, channels)
            else:
                motion = column_max(channels, encoded.inverse, len(encoded.columns))
                head = self.model.module.column_logits(
                    torch.from_numpy(encoded.pooled), torch.from_numpy(motion),
                    torch.from_numpy(encoded.columns), 1).float().numpy()
                margin = torch.from_numpy(point_margins(head, encoded.inverse, proj.index[:, 2]))
            prob = torch.sigmoid(margin)          # = softmax(logits)[:, 1]
            pred = (margin > self._margin_cut).to(torch.uint8)  # 0.5: argmax, ties static
        return pred.cpu().numpy(), prob.cpu().numpy()

    def _precision(self) -> torch.autocast:
        """``model.precision``: bfloat16 runs the network under autocast, float32 as it is."""
        return torch.autocast(self._dev.type, dtype=torch.bfloat16, enabled=self._bf16)

    def _forward_margin(self, proj: PolarProjection, channels: np.ndarray) -> torch.Tensor:
        """moving - static logit per point from the model's whole forward, on its device."""
        dev = self._dev
        index = torch.from_numpy(proj.index).to(dev)
        logits = self.model.module(torch.from_numpy(proj.features).to(dev),
                                   torch.from_numpy(np.ascontiguousarray(channels)).to(dev),
                                   index, torch.zeros_like(index[:, 0]), 1).float()
        return logits[:, 1] - logits[:, 0]


@dataclass
class _Pending:
    """What the window keeps for a scan until its motion channels are complete."""

    scan: Scan
    point_idx: np.ndarray      # the scan's in-grid points (indices into the scan)
    sel: np.ndarray            # the same points as indices into the finite points
    proj: PolarProjection      # of those points
    encoded: Any = None        # StagedPredictor.encode of proj (None: not staged)
    timings_ms: dict[str, float] = field(default_factory=dict)


class Segmenter:
    """Streams scans through MotionWindow + PolarGrid + a predictor (the network by default)."""

    def __init__(self, cfg: MotionBEVConfig, model_path: str | Path | None = None,
                 predictor: Predictor | None = None, motion_bev: bool = False) -> None:
        """``motion_bev``: also return each scan's BEV motion image (Result.motion_bev)."""
        self.predictor = predictor or NetworkPredictor(cfg, model_path)
        self._staged = self.predictor if isinstance(self.predictor, StagedPredictor) else None
        self.motion_bev = motion_bev
        self.cfg = self.predictor.cfg
        self.grid = PolarGrid(self.cfg.grid)
        self.window = MotionWindow(self.cfg.motion, self.cfg.grid, self.cfg.model.num_threads)
        self.gate = EvidenceGate(self.cfg.gate, self.cfg.grid)
        self.gate_rejected = 0  # points the evidence gate turned from moving to static
        self.resets = 0
        self.bad_intensity = 0  # points whose intensity was NaN / Inf (fed to the network as 0)
        self.unscored = 0       # in-grid points the predictor gave no finite probability (255)
        self.dropped_stale = 0  # results dropped uninferred: older than push's stale_before_ns
        self._last_stamp_ns: int | None = None
        self._frame_id: str | None = None      # the last scan's (None after a flush, as the stamp)
        self._stamps: deque[int] = deque(maxlen=self.cfg.motion.window)

    @property
    def model_name(self) -> str:
        return self.predictor.name

    @property
    def device(self) -> str:
        return self.predictor.device

    @property
    def delay_frames(self) -> int:
        return self.cfg.motion.delay_frames

    @property
    def window_fill(self) -> int:
        return self.window.fill

    @property
    def unlabelled(self) -> int:
        """Scans in the window still without a result (delayed mode), which a flush labels."""
        return self.window.unlabelled

    @property
    def window_spacing_s(self) -> float | None:
        """Mean stamp spacing of the scans in the motion window (the models are trained on
        0.1 s); larger when scans are dropped upstream. None with fewer than two scans."""
        if len(self._stamps) < 2:
            return None
        return (self._stamps[-1] - self._stamps[0]) * 1e-9 / (len(self._stamps) - 1)

    def push(self, scan: Scan, stale_before_ns: int | None = None) -> list[Result]:
        """Add one scan (its pose is required); return the results that became complete.

        ``stale_before_ns``: results of scans stamped before it are dropped before the network
        runs (counted in ``dropped_stale``), so a worker that has fallen behind spends no time
        on labels nobody wants any more and can take the next scans sooner.
        """
        return self.infer(self.prepare(scan), stale_before_ns)

    def prepare(self, scan: Scan) -> list[MotionOutput]:
        """The stages before the network (projection, motion window) for one scan; returns the
        scans whose motion channels became complete, for :meth:`infer`. ``push`` is the two in
        one; a pipeline may run ``prepare`` of one scan while ``infer`` runs on an earlier one
        (they share no state), each from one thread at a time. The window restarts first where
        :meth:`restart_reason` gives a reason."""
        if scan.pose is None:
            raise PoseError(f"scan at stamp {scan.stamp_ns} ns has no pose")
        pose = check_pose(scan.pose)  # before a restart's flush: a bad pose loses nothing
        restart = self.restart_reason(scan) is not None
        outputs = self.prepare_flush() if restart else []
        self.resets += int(restart)
        self._last_stamp_ns, self._frame_id = scan.stamp_ns, scan.frame_id
        self._stamps.append(scan.stamp_ns)
        t0 = time.perf_counter()
        finite = scan.finite
        all_finite = bool(finite.all())
        finite_idx = None if all_finite else np.flatnonzero(finite)
        xyz = scan.xyz if finite_idx is None else rows_of(scan.xyz, finite_idx)
        intensity = None
        if scan.intensity is not None:
            intensity, bad = clean_intensity(scan.intensity if all_finite
                                             else scan.intensity[finite_idx])
            self.bad_intensity += bad
        sel, proj = self.grid.project_in_grid(xyz, intensity)
        pending = _Pending(scan, sel if finite_idx is None else finite_idx[sel], sel, proj)
        t1 = time.perf_counter()
        completed = self.window.push(xyz, pose, token=pending)
        t2 = time.perf_counter()
        self._encode(pending)
        pending.timings_ms["preprocess"] = (t1 - t0) * 1e3
        for out in completed:
            out.token.timings_ms["features"] = (t2 - t1) * 1e3
        return outputs + completed

    def infer(self, outputs: list[MotionOutput],
              stale_before_ns: int | None = None) -> list[Result]:
        """Run the network and the gate on the outputs of :meth:`prepare` (or of a flush) whose
        scan is not stale (``push``); count the others."""
        results = []
        for out in outputs:
            if stale_before_ns is not None and out.token.scan.stamp_ns < stale_before_ns:
                self.dropped_stale += 1
            else:
                results.append(self._infer(out.token, out.channels, out.filled, out.complete))
        return results

    def flush(self, stale_before_ns: int | None = None) -> list[Result]:
        """End of sequence: the results of every scan still in the window, in order."""
        return self.infer(self.prepare_flush(), stale_before_ns)

    def reset(self, stale_before_ns: int | None = None) -> list[Result]:
        """Time jump or pose loss: finish the pending scans, then start a fresh window."""
        return self.flush(stale_before_ns)

    def restart_reason(self, scan: Scan) -> str | None:
        """Why ``scan`` would restart the window, or None: its stamp (going back or repeating,
        a gap: :func:`motion.time_jump`), or a ``frame_id`` other than the last scan's (another
        sensor's points must not meet the window's)."""
        jump = time_jump(self._last_stamp_ns, scan.stamp_ns, self.cfg.motion.max_gap_s)
        if jump is not None:
            return f"scan stamp {jump}"
        if self._frame_id is not None and scan.frame_id != self._frame_id:
            return f"frame_id changed from {self._frame_id!r} to {scan.frame_id!r}"
        return None

    def warmup(self, runs: int = 2) -> None:
        """Label a synthetic stream so that the first real scans are not slow, and leave the
        window and the counters as they were (the window starts afresh). It compiles the
        motion window's and the gate's loops, lets TorchScript optimise on its first calls,
        and fills a whole motion window of scans of a real scan's size (``WARMUP_COLUMNS``
        points a beam), then ``runs`` scans more, so the buffers a full window holds are
        allocated and their pages faulted in before the first real scan (while the window
        first fills, the projection took 6-16 ms a scan instead of 2-3 otherwise:
        :mod:`motionbev_core.allocator` keeps the freed memory for reuse)."""
        warm_up_motion()
        warm_up_gate()
        counters = self._counters()
        rng = np.random.default_rng(0)
        n = WARMUP_COLUMNS * (self.cfg.sensor.beams or WARMUP_BEAMS)
        g = self.cfg.grid
        for k in range(self.cfg.motion.window + runs):
            rho = rng.uniform(g.rho_min, g.rho_max, n)
            phi = rng.uniform(g.phi_min, g.phi_max, n)
            xyz = np.stack([rho * np.cos(phi), rho * np.sin(phi),
                            rng.uniform(g.z_min, g.z_max, n)], 1).astype(np.float32)
            self.push(Scan(xyz=xyz, stamp_ns=k * WARMUP_PERIOD_NS, pose=np.eye(4)))
        self.prepare_flush()   # the scans still in the window are dropped unlabelled
        self.gate_rejected, self.resets, self.bad_intensity, self.unscored, \
            self.dropped_stale = counters

    def _counters(self) -> tuple[int, int, int, int, int]:
        return (self.gate_rejected, self.resets, self.bad_intensity, self.unscored,
                self.dropped_stale)

    def _encode(self, pending: _Pending) -> None:
        """The staged predictor's motion-free stage of a scan (``timings_ms['encode']``)."""
        if self._staged is not None:
            t0 = time.perf_counter()
            pending.encoded = self._staged.encode(pending.proj)
            pending.timings_ms["encode"] = (time.perf_counter() - t0) * 1e3

    def prepare_flush(self) -> list[MotionOutput]:
        """The :meth:`prepare` half of :meth:`flush`: every scan still in the window, with the
        channels it has, for :meth:`infer`; the window starts afresh."""
        self._last_stamp_ns = self._frame_id = None
        self._stamps.clear()
        t0 = time.perf_counter()
        outputs = self.window.flush()
        features_ms = (time.perf_counter() - t0) * 1e3
        for out in outputs:
            out.token.timings_ms["features"] = features_ms
        return outputs

    def _infer(self, pending: _Pending, channels: np.ndarray, filled: int,
               complete: bool) -> Result:
        """Label one scan; ``filled``: how many of its motion channels were computed;
        ``complete``: all of them from full windows."""
        t0 = time.perf_counter()
        scan, proj, point_idx = pending.scan, pending.proj, pending.point_idx
        label = np.full(len(scan), LABEL_UNKNOWN, dtype=np.uint8)
        moving_prob = np.full(len(scan), np.nan, dtype=np.float32)
        in_grid = channels if len(pending.sel) == len(channels) else rows_of(channels, pending.sel)
        t1 = t0
        if len(point_idx):
            if self._staged is not None:
                pred, prob = self._staged.predict_encoded(proj, in_grid, pending.encoded)
            else:
                pred, prob = self.predictor.predict(proj, in_grid)
            unscored = ~np.isfinite(prob)
            if unscored.any():  # never a 0/1 label without a probability
                pred = np.where(unscored, LABEL_UNKNOWN, pred).astype(np.uint8)
                self.unscored += int(unscored.sum())
            t1 = time.perf_counter()
            gated = self.gate.apply(proj.cell_key, pred, prob, in_grid, filled)
            self.gate_rejected += gated.rejected_points
            label[point_idx], moving_prob[point_idx] = gated.label, gated.prob
        timings = dict(pending.timings_ms)
        t2 = time.perf_counter()
        timings["network"], timings["gate"] = (t1 - t0) * 1e3, (t2 - t1) * 1e3
        timings["total"] = sum(timings.values())
        image = self._motion_image(proj, in_grid) if self.motion_bev else None
        return Result(scan=scan, label=label, moving_prob=moving_prob, timings_ms=timings,
                      motion_bev=image, motion_complete=complete)

    def _motion_image(self, proj: PolarProjection, channels: np.ndarray) -> np.ndarray:
        """Max motion channel per BEV column of the network grid (what the motion encoder sees,
        reduced over channels) from the in-grid points, float32 [rho_bins, phi_bins]."""
        grid = self.cfg.grid
        image = np.zeros(grid.rho_bins * grid.phi_bins, dtype=np.float32)
        if len(channels) and channels.shape[1]:
            np.maximum.at(image, proj.cell_key, channels.max(axis=1))
        return image.reshape(grid.rho_bins, grid.phi_bins)
