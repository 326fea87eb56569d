"""Segmenter: the one pipeline object behind the node, the bag tool and the KITTI tool.

``push(scan)`` returns 0 or 1 results (delayed mode: the scan N-1 frames back; no-delay:
this scan), ``flush()`` the rest at the end of a sequence. Every input point is labelled:
0 static, 1 moving, 255 unknown (non-finite, or outside the grid when the model masks it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .config import MotionBEVConfig
from .errors import ModelConfigError, PoseError
from .grid import PolarGrid, PolarProjection
from .model.modelfile import LoadedModel, load_model
from .motion import MotionWindow
from .scan import LABEL_UNKNOWN, Result, Scan

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
BUNDLED_MODELS = {"delayed": "motionbev-lite-delayed.pt", "no_delay": "motionbev-lite-no-delay.pt"}


def bundled_model_path(mode: str) -> Path:
    """The bundled default model for a motion mode; ModelConfigError when it is not installed."""
    path = WEIGHTS_DIR / BUNDLED_MODELS[mode]
    if not path.is_file():
        raise ModelConfigError(f"no bundled model for mode={mode!r} at {path}; pass a model path")
    return path


@dataclass
class _Pending:
    """What the window keeps for a scan until its motion channels are complete."""

    scan: Scan
    finite_idx: np.ndarray
    proj: PolarProjection
    timings_ms: dict[str, float] = field(default_factory=dict)


class Segmenter:
    """Streams scans through MotionWindow + PolarGrid + the TorchScript model."""

    def __init__(self, cfg: MotionBEVConfig, model_path: str | Path | None = None) -> None:
        path = model_path or cfg.model.path or bundled_model_path(cfg.motion.mode)
        torch.set_num_threads(cfg.model.num_threads)
        self.model: LoadedModel = load_model(path, runtime=cfg, device=cfg.model.device)
        mg = self.model.cfg.grid
        self.cfg = cfg.with_overrides(grid={"rho_bins": mg.rho_bins, "phi_bins": mg.phi_bins,
                                            "z_bins": mg.z_bins,
                                            "mask_out_of_grid": mg.mask_out_of_grid})
        self.device = torch.device(self.model.device)
        self.grid = PolarGrid(self.cfg.grid)
        self.window = MotionWindow(self.cfg.motion, self.cfg.grid)
        self.resets = 0
        self._last_stamp_ns: int | None = None

    @property
    def model_name(self) -> str:
        return self.model.arch.name

    @property
    def delay_frames(self) -> int:
        return self.cfg.motion.delay_frames

    @property
    def window_fill(self) -> int:
        return self.window.fill

    def push(self, scan: Scan) -> list[Result]:
        """Add one scan (its pose is required); return the results that became complete."""
        if scan.pose is None:
            raise PoseError(f"scan at stamp {scan.stamp_ns} ns has no pose")
        results = self._check_time(scan.stamp_ns)
        t0 = time.perf_counter()
        finite_idx = np.flatnonzero(scan.finite)
        xyz = scan.xyz[finite_idx]
        intensity = None if scan.intensity is None else scan.intensity[finite_idx]
        pending = _Pending(scan, finite_idx, self.grid.project(xyz, intensity))
        t1 = time.perf_counter()
        outputs = self.window.push(xyz, scan.pose, token=pending)
        t2 = time.perf_counter()
        pending.timings_ms["preprocess"] = (t1 - t0) * 1e3
        for out in outputs:
            out.token.timings_ms["features"] = (t2 - t1) * 1e3
            results.append(self._infer(out.token, out.channels))
        return results

    def flush(self) -> list[Result]:
        """End of sequence: the results of every scan still in the window, in order."""
        self._last_stamp_ns = None
        return [self._infer(o.token, o.channels) for o in self.window.flush()]

    def reset(self) -> list[Result]:
        """Time jump or pose loss: finish the pending scans, then start a fresh window."""
        return self.flush()

    def _check_time(self, stamp_ns: int) -> list[Result]:
        last, self._last_stamp_ns = self._last_stamp_ns, stamp_ns
        if last is None:
            return []
        gap_s = (stamp_ns - last) * 1e-9
        if gap_s <= 0 or gap_s > self.cfg.motion.max_gap_s:
            self.resets += 1
            results = self.reset()
            self._last_stamp_ns = stamp_ns
            return results
        return []

    def _infer(self, pending: _Pending, channels: np.ndarray) -> Result:
        t0 = time.perf_counter()
        scan, proj = pending.scan, pending.proj
        label = np.full(len(scan), LABEL_UNKNOWN, dtype=np.uint8)
        moving_prob = np.full(len(scan), np.nan, dtype=np.float32)
        sel = np.flatnonzero(proj.in_grid)
        if len(sel):
            dev = self.device
            feat = torch.from_numpy(proj.features[sel]).to(dev)
            motion = torch.from_numpy(np.ascontiguousarray(channels[sel])).to(dev)
            index = torch.from_numpy(proj.index[sel]).to(dev)
            batch = torch.zeros(len(sel), dtype=torch.int64, device=dev)
            with torch.inference_mode():
                logits = self.model.module(feat, motion, index, batch, 1)
                prob = torch.softmax(logits.float(), dim=1)[:, 1].cpu().numpy()
                pred = logits.argmax(dim=1).to(torch.uint8).cpu().numpy()
            point_idx = pending.finite_idx[sel]
            label[point_idx] = pred
            moving_prob[point_idx] = prob
        timings = dict(pending.timings_ms)
        timings["network"] = (time.perf_counter() - t0) * 1e3
        timings["total"] = sum(timings.values())
        return Result(scan=scan, label=label, moving_prob=moving_prob, timings_ms=timings)
