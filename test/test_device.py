"""``model.device: cuda`` without a GPU: the device check is mocked, the rest runs for real.

No GPU is lent to this project's machines, so these tests pin down what a CUDA run relies on:
the model file is loaded with ``map_location='cuda'``, every network input is moved to the
device, and the results come back as CPU numpy arrays.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers.scenes import street

from motionbev_core.config import MotionBEVConfig
from motionbev_core.errors import ModelConfigError
from motionbev_core.model.arch import ArchConfig
from motionbev_core.model.modelfile import config_for_arch, export_model, resolve_device
from motionbev_core.model.network import MotionBEVNet
from motionbev_core.segmenter import Segmenter

ARCH = ArchConfig("device-test", motion_channels=1, grid_size=(32, 32, 4), width=4,
                  pointnet_dims=(8, 8), compression=4)


def test_device_check(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == "cpu"
    with pytest.raises(ModelConfigError, match="CUDA is not available"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == "cuda" and resolve_device("cuda") == "cuda"


def test_cuda_segmenter_moves_inputs_to_the_device_and_results_back(monkeypatch, tmp_path):
    cfg = MotionBEVConfig().with_overrides(motion={"mode": "no_delay"},
                                           grid={"mask_out_of_grid": True})
    cfg = config_for_arch(ARCH, cfg)
    torch.manual_seed(0)
    path = export_model(MotionBEVNet(ARCH).eval(), ARCH, cfg, tmp_path / "m.pt", {"test": "x"})

    real_load, real_to = torch.jit.load, torch.Tensor.to
    requested: list[object] = []
    moved: list[tuple[int, ...]] = []

    def load(f, map_location=None, _extra_files=None):
        requested.append(map_location)
        return real_load(f, map_location="cpu", _extra_files=_extra_files)

    def to(self, *args, **kwargs):
        dev = args[0] if args else kwargs.get("device")
        if isinstance(dev, (str, torch.device)) and torch.device(dev).type == "cuda":
            moved.append(tuple(self.shape))
            return self      # stands in for the device copy
        return real_to(self, *args, **kwargs)

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.jit, "load", load)
    monkeypatch.setattr(torch.Tensor, "to", to)
    seg = Segmenter(cfg.with_overrides(model={"device": "cuda"}), path)
    assert seg.device == "cuda" and requested == ["cuda"]
    assert seg.cfg.model.precision == "float32"   # auto: bfloat16 only on a CPU
    scan = street(frames=1)[0].scan
    (result,) = seg.push(scan)
    n = int((result.label != 255).sum())
    assert n > 0
    assert (n, 9) in moved and (n, 1) in moved and (n, 3) in moved   # features, motion, index
    assert isinstance(result.label, np.ndarray) and result.label.dtype == np.uint8
    assert set(np.unique(result.label)) <= {0, 1, 255}
