"""model.precision: bfloat16 runs the network under torch.autocast; auto picks it on CPUs with
native bf16."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionbev_core.config import load_preset
from motionbev_core.errors import ConfigError
from motionbev_core.model.modelfile import resolve_precision
from motionbev_core.scan import LABEL_MOVING, Scan
from motionbev_core.segmenter import NetworkPredictor, Segmenter
from motionbev_core.sim.sequence import simulate_sequence


@pytest.mark.skipif(not torch.ops.mkldnn._is_mkldnn_bf16_supported(),
                    reason="this CPU has no bfloat16 support in oneDNN")
def test_bfloat16_labels_agree_with_float32():
    """The bundled delayed network on a simulated street: bfloat16 changes its probabilities a
    little (so autocast is on) and almost no label."""
    frames = list(simulate_sequence(12, "hdl64", seed=3, scenario="cruise"))
    out = {}
    for precision in ("float32", "bfloat16"):
        cfg = load_preset("hdl64").with_overrides(model={"precision": precision,
                                                         "num_threads": 1})
        seg = Segmenter(cfg)
        results = [r for f in frames for r in seg.push(
            Scan(xyz=f.points[:, :3], intensity=f.points[:, 3], stamp_ns=f.stamp_ns,
                 pose=f.pose))]
        results += seg.flush()
        out[precision] = (np.concatenate([r.label for r in results]),
                          np.concatenate([r.moving_prob for r in results]))
    (label32, prob32), (label16, prob16) = out["float32"], out["bfloat16"]
    assert (label32 == LABEL_MOVING).sum() > 1000
    assert np.mean(label32 == label16) > 0.995     # 0.9985 (width-6 file), 0.9996 (width 12)
    scored = np.isfinite(prob32)     # NaN: points outside the grid
    assert not np.array_equal(prob32[scored], prob16[scored])
    assert np.abs(prob32[scored].astype(np.float64) - prob16[scored]).max() < 0.2


def test_an_unknown_precision_is_refused():
    with pytest.raises(ConfigError, match="precision"):
        load_preset("hdl64").with_overrides(model={"precision": "float16"})


@pytest.mark.parametrize(("avx512_bf16", "amx", "device", "expected"), [
    (True, False, "cpu", "bfloat16"), (False, True, "cpu", "bfloat16"),
    (False, False, "cpu", "float32"), (True, True, "cuda", "float32")])
def test_auto_is_bfloat16_only_on_a_cpu_with_native_bf16(monkeypatch, avx512_bf16, amx, device,
                                                          expected):
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    assert resolve_precision("auto", device) == expected
    for fixed in ("float32", "bfloat16"):
        assert resolve_precision(fixed, device) == fixed


def test_the_network_predictor_reports_the_precision_it_runs(monkeypatch):
    """The effective config carries auto resolved, and that is what the network runs in."""
    for native, expected in ((True, "bfloat16"), (False, "float32")):
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda n=native: n)
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
        net = NetworkPredictor(load_preset("hdl64").with_overrides(model={"num_threads": 1}))
        assert net.cfg.model.precision == expected
        with net._precision():
            assert torch.is_autocast_enabled("cpu") is (expected == "bfloat16")
